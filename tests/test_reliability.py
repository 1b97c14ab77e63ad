"""Nothing crashes, nothing is lost: memory and disk checked before work starts,
writes that fail for real (a file-size limit in a subprocess), damaged
checkpoints, one writer per output, and bad input files; every case one clear
error (exit status 2 on the command line) or a resumed run with the same bits."""

from __future__ import annotations

import dataclasses
import errno
import importlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from granjax._plan import Plan
import granjax as gj
from granjax import checkpoint, dataset, locks, observables, resources
from granjax.cli import main
from granjax.errors import InputError, ResourceError
from granjax.granular import _jax
from test_resume import count_units, crash_after, snapshot
from test_simulate import assert_same_bits

sim = importlib.import_module("granjax.simulate")
plan_module = importlib.import_module("granjax._plan")
ROOT = Path(__file__).resolve().parents[1]
N, R, TIMES, CHUNK = 40, 3, (0.5, 1.0, 3.0), 2
UNITS = 2 * len(TIMES)


LIMITED = """
import resource, runpy, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
limit = int(sys.argv.pop(1))
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.argv[0] = "granjax"
runpy.run_module("granjax", run_name="__main__")
"""


def granjax_command(*args, limit=None, env=None, timeout=300):
    """``python -m granjax ARGS`` in a subprocess; with ``limit``, its file-size
    limit (RLIMIT_FSIZE) is ``limit`` bytes from its start on (set in the child,
    not by forking this multithreaded process)."""
    command = ["-m", "granjax"] if limit is None else ["-c", LIMITED, str(limit)]
    return subprocess.run([sys.executable, *command, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "JAX_PLATFORMS": "cpu", **(env or {})}, timeout=timeout)


def one_line_error(done, *fragments):
    """Exit status 2, one line ``granjax: error: ...`` with ``fragments``, no traceback."""
    err = done.stderr.strip()
    assert done.returncode == 2, done.stderr
    assert err.startswith("granjax: error:") and "\n" not in err and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


def simulate_args(out, *extra, n=N, realizations=R):
    return ["simulate", "--model", "sticky", "--n", str(n), "--realizations", str(realizations), "--seed", "3",
            "--times", ",".join(map(str, TIMES)), "--realization-chunk", str(CHUNK), "--observables",
            "rho2,C_rhorho", "--save-state", "--output", str(out), *extra]


@pytest.fixture(scope="module")
def expected(tmp_path_factory):
    """The run of :func:`simulate_args` without any fault."""
    out = tmp_path_factory.mktemp("expected") / "out.nc"
    assert main(simulate_args(out)) == 0
    return gj.open_dataset(out)


# ------------------------------------------------------------ memory


def test_memory_estimates_cover_what_xla_allocates():
    guard = gj.CollapseGuard().for_gas(True).values()
    exact = gj.restitution.CollisionLaw.of(gj.velocity_dependent(0.5, 0.001, 3.0))
    for (rows, n), memory in itertools.product([(1, 1000), (4, 20000)], (False, True)):
        x = jax.ShapeDtypeStruct((rows, n), jnp.float64)
        stop = jax.ShapeDtypeStruct((rows,), jnp.float64)
        last = x if memory else jax.ShapeDtypeStruct((rows, 0), jnp.float64)
        law = dataclasses.replace(exact, tc_time=jnp.float64(0.1)) if memory else exact
        kernel = _jax._kernel.lower(x, x, stop, last, law, guard, length=float(n), events_per_turn=8,
                                    portable=True).compile().memory_analysis()
        run = resources.Run(n, rows, rows, gj.GranularGas(gj.velocity_dependent(), engine=gj.JaxEngine()), boxes=n,
                            times=1, fixed_values=1, memory=memory)
        parts = resources.estimate(run)
        assert parts["engine work space"] + parts["chunk state"] >= (
            kernel.temp_size_in_bytes + kernel.argument_size_in_bytes + kernel.output_size_in_bytes)
    for rows, n in [(1, 1000), (4, 20000)]:
        x = jax.ShapeDtypeStruct((rows, n), jnp.float64)
        stop = jax.ShapeDtypeStruct((rows,), jnp.float64)
        run = resources.Run(n, rows, rows, gj.StickyGas(), boxes=n, times=1, fixed_values=1)
        projection = gj.sticky._project.lower(gj.State(x, x, stop, float(n)), stop,
                                              keep_still=False).compile().memory_analysis()
        parts = resources.estimate(run)
        assert parts["engine work space"] + parts["chunk state"] >= (
            projection.temp_size_in_bytes + projection.argument_size_in_bytes + projection.output_size_in_bytes)
    for n, boxes, names in [(1000, 1000, "all"), (20000, 2000, "all"), (2000, 32000, "all"), (20000, 20000, "rho2")]:
        x = jax.ShapeDtypeStruct((1, n), jnp.float64)
        state = gj.State(x, x, jax.ShapeDtypeStruct((1,), jnp.float64), float(n))
        names = observables.resolve_names(names)
        measured = observables._measure.lower(state, names, *observables._options(
            names, n, boxes, None, 5.0, 200)).compile().memory_analysis()
        run = resources.describe_run(gj.StickyGas(), n, 1, gj.SaveAt([1.0], names, boxes))
        assert resources.estimate(run)["observables"] >= measured.temp_size_in_bytes + measured.output_size_in_bytes


def test_refusal_says_how_much_how_much_there_is_and_a_change_that_fits(monkeypatch):
    run = resources.describe_run(gj.GranularGas(gj.velocity_dependent(), engine=gj.JaxEngine()), 200_000, 64,
                                 gj.SaveAt([1.0, 10.0], "rho2"), 64, initial_state=True)
    need = sum(resources.estimate(run).values())
    monkeypatch.setenv(resources.ENVIRONMENT, str(need // 2))
    with pytest.raises(ResourceError) as caught:
        resources.check_memory(run)
    message = str(caught.value)
    assert f"needs about {resources.format_bytes(need)}" in message
    assert f"{resources.format_bytes(need // 2)} is available ({resources.ENVIRONMENT}=" in message
    assert "engine work space" in message and "\n" not in message
    chunk = int(message.split("--realization-chunk ")[1].split(",")[0])
    resources.check_memory(run.with_changes(chunk=chunk))  # the suggestion fits
    with pytest.raises(ResourceError):
        resources.check_memory(run.with_changes(chunk=chunk + 1))  # and is the largest that does
    monkeypatch.setenv(resources.ENVIRONMENT, "off")
    resources.check_memory(run)


def test_available_memory_and_sizes():
    available, source = resources.available_memory()
    if sys.platform.startswith("linux"):
        assert available > 0 and source
    assert resources.parse_size("8G") == 8 << 30 and resources.parse_size("1.5K") == 1536
    assert resources.parse_size("512MiB") == 512 << 20 and resources.parse_size("1000") == 1000
    with pytest.raises(InputError, match="GRANJAX_MEMORY_LIMIT"):
        resources.parse_size("lots")


@pytest.mark.parametrize("args", [
    ["--n", "300000000", "--length", "3e8", "--realizations", "64"],
    ["--n", "100000000000"],
], ids=["3e8 x 64", "1e11"])
def test_runs_that_do_not_fit_end_with_one_line_before_drawing_anything(tmp_path, args):
    out = tmp_path / "b.nc"
    for env in ({resources.ENVIRONMENT: "16G"}, {}):
        done = granjax_command("simulate", "--model", "granular", *args, "--times", "1", "--output", out, env=env)
        one_line_error(done, "this run needs about", "TiB of memory but", "use fewer particles")
        assert not os.listdir(tmp_path)
    done = granjax_command("evolve", "--model", "granular", *args, "--t", "1", "--output", tmp_path / "b.npz",
                           env={resources.ENVIRONMENT: "16G"})
    one_line_error(done, "this run needs about", "engine work space")
    assert not os.listdir(tmp_path)


def test_library_run_that_does_not_fit_touches_no_file(tmp_path, monkeypatch):
    monkeypatch.setenv(resources.ENVIRONMENT, "400M")
    state = gj.initial_state(0, 100_000, 100_000.0, 8)
    output = gj.Output(tmp_path / "out.nc", checkpoint=tmp_path / "ck")
    with pytest.raises(ResourceError, match="--realization-chunk"):
        gj.simulate(gj.StickyGas(), state, gj.SaveAt([1.0, 2.0]), output=output)
    assert not os.listdir(tmp_path)


def test_allocation_failures_outside_the_check_are_one_line(tmp_path, monkeypatch, capsys):
    def exhausted(*args, **kwargs):
        raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 153600000000 bytes.")

    monkeypatch.setattr("granjax.cli.simulate.simulate", exhausted)
    assert main(simulate_args(tmp_path / "out.nc")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("granjax: error: out of memory (RESOURCE_EXHAUSTED") and "\n" not in err
    monkeypatch.setattr("granjax.cli.simulate.simulate", lambda *a, **k: (_ for _ in ()).throw(MemoryError()))
    assert main(simulate_args(tmp_path / "out.nc")) == 2
    assert "out of memory (MemoryError)" in capsys.readouterr().err


def test_an_engine_out_of_memory_ends_the_command_with_one_line(tmp_path, monkeypatch, capsys):
    def no_memory(self, state, t):
        result = gj.EngineResult(state, jnp.zeros(state.realizations, jnp.int64),
                                 jnp.zeros(state.realizations, jnp.int64),
                                 jnp.full(state.realizations, gj.Status.NO_MEMORY, jnp.int32), state.time, "native",
                                 jnp.zeros(state.realizations))
        result.raise_for_status()

    monkeypatch.setattr(gj.GranularGas, "evolve", no_memory)
    args = simulate_args(tmp_path / "out.nc")
    args[args.index("sticky")] = "granular"
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("granjax: error: the native engine ran out of memory") and "\n" not in err


# ------------------------------------------------------------ writes that fail


def test_netcdf_write_past_the_file_size_limit_keeps_the_old_file_and_the_checkpoint(tmp_path, expected):
    out, ck = tmp_path / "out.nc", tmp_path / "out.nc.checkpoint"
    out.write_bytes(b"the previous output")
    limit = 20_000  # the checkpoint's files (< 5 kB) fit, the netCDF file (36 kB) does not
    done = granjax_command(*simulate_args(out, "--overwrite"), limit=limit)
    one_line_error(done, f"{out}: writing failed", "ulimit -f", f"{out} is unchanged", "--resume")
    assert out.read_bytes() == b"the previous output"
    assert sorted(os.listdir(tmp_path)) == ["out.nc", "out.nc.checkpoint"]  # no temporary, no lock
    assert checkpoint.load(ck, parameters_of(out)).done == UNITS
    done = granjax_command(*simulate_args(out, "--overwrite", "--resume"))
    assert done.returncode == 0, done.stderr
    assert_same_bits(expected, gj.open_dataset(out))
    assert sorted(os.listdir(tmp_path)) == ["out.nc"]


def parameters_of(out):
    """The checkpoint parameters of :func:`simulate_args` (the CLI's run)."""
    state = gj.initial_state(3, N, float(N), R)
    saveat = gj.SaveAt(TIMES, "rho2,C_rhorho", state=True)
    return Plan.build(gj.StickyGas(), state, saveat, CHUNK).parameters


CHECKPOINT_FILLS_UP = """
import resource, signal, sys
from granjax import checkpoint
from granjax.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
real, saves = checkpoint.save, []
def save(*args, **kwargs):
    saves.append(1)
    if len(saves) == 3:  # the file-size limit drops to 100 bytes before the third unit
        resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100))
    real(*args, **kwargs)
checkpoint.save = save
sys.exit(main(sys.argv[1:]))
"""


def test_checkpoint_write_that_fails_keeps_the_completed_units(tmp_path, expected):
    out, ck = tmp_path / "out.nc", tmp_path / "out.nc.checkpoint"
    done = subprocess.run([sys.executable, "-c", CHECKPOINT_FILLS_UP, *simulate_args(out)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    one_line_error(done, f"checkpoint {ck}", "File too large", "ulimit -f", "the 2 units completed before this one")
    assert checkpoint.load(ck, parameters_of(out)).done == 2
    assert sorted(os.listdir(tmp_path)) == ["out.nc.checkpoint"]
    assert not [name for name in os.listdir(ck) if name.endswith(".tmp")]
    done = granjax_command(*simulate_args(out, "--resume"))
    assert done.returncode == 0, done.stderr
    assert_same_bits(expected, gj.open_dataset(out))


def test_a_file_size_limit_below_the_results_is_refused_before_work(tmp_path):
    done = granjax_command(*simulate_args(tmp_path / "out.nc"), limit=2000)
    one_line_error(done, "at most 1.95 KiB (ulimit -f)", "raise the limit")
    assert not os.listdir(tmp_path)


@pytest.fixture
def small_disk(tmp_path):
    """A 64 kB tmpfs (root on Linux only, skipped elsewhere), unmounted afterwards."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if not sys.platform.startswith("linux") or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small file system needs root on Linux")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], capture_output=True,
                          text=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_really_full_disk_keeps_the_checkpoint_and_resumes_once_there_is_room(small_disk, expected, capsys):
    out = small_disk / "out.nc"
    assert main(simulate_args(out)) == 2  # the checkpoint (30 kB) fits, the netCDF file (36 kB) does not
    err = capsys.readouterr().err.strip()
    assert f"{out}: writing failed" in err and f"the disk holding {small_disk} is full" in err and "\n" not in err
    assert checkpoint.load(Path(str(out) + ".checkpoint"), parameters_of(out)).done == UNITS
    subprocess.run(["mount", "-o", "remount,size=1m", str(small_disk)], check=True)
    assert main(simulate_args(out, "--resume")) == 0
    assert_same_bits(expected, gj.open_dataset(out))
    assert os.listdir(small_disk) == ["out.nc"]


def test_a_full_disk_is_a_resource_error_and_leaves_the_old_file(tmp_path, monkeypatch):
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    if os.path.exists("/dev/full"):  # the kernel's own ENOSPC
        with pytest.raises(OSError) as caught, open("/dev/full", "wb") as handle:
            handle.write(b"x")
            handle.flush()
        full = caught.value
    path = tmp_path / "a.nc"
    path.write_bytes(b"old")
    with pytest.raises(ResourceError, match=f"{path}: writing failed.*disk holding {tmp_path} is full.*unchanged"):
        with dataset.atomic_path(path) as tmp:
            Path(tmp).write_bytes(b"partial")
            raise full
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["a.nc"]
    monkeypatch.setattr(checkpoint.np, "savez", lambda *args, **kwargs: (_ for _ in ()).throw(full))
    with pytest.raises(ResourceError, match="checkpoint .*disk holding .* is full.*the 4 units completed"):
        checkpoint.save(tmp_path / "ck", checkpoint.Checkpoint({}, 5, *([np.zeros(1)] * 4), 0.0), {})


# ------------------------------------------------------------ damaged checkpoints


def crashed_run(tmp_path, monkeypatch, units):
    """A sticky run killed after ``units`` completed units; its checkpoint."""
    ck = tmp_path / "ck"
    crash_after(monkeypatch, units)
    with pytest.raises(Exception, match="killed"):
        run(ck)
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    return ck


ADVANCE = plan_module._evolve_chunk
STATE = gj.initial_state(3, N, float(N), R)
SAVEAT = gj.SaveAt(TIMES, "rho2,C_rhorho", state=True)


def run(ck, **kwargs):
    return gj.simulate(gj.StickyGas(), STATE, SAVEAT, realization_chunk=CHUNK,
                       output=gj.Output(checkpoint=ck, resume=True), **kwargs)


def truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def flip_a_byte(path):
    content = bytearray(path.read_bytes())
    content[len(content) // 3] ^= 0x10
    path.write_bytes(bytes(content))


@pytest.fixture(scope="module")
def reference_run():
    return gj.simulate(gj.StickyGas(), STATE, SAVEAT, realization_chunk=CHUNK)


@pytest.mark.parametrize("damage", [truncate, flip_a_byte], ids=["truncated", "flipped byte"])
def test_a_damaged_unit_is_named_and_deleting_it_costs_only_its_chunk(tmp_path, monkeypatch, damage, reference_run):
    ck = crashed_run(tmp_path, monkeypatch, 5)  # units 0-2: chunk 0; 3-4: chunk 1
    damage(ck / "unit-000004.npz")
    before = snapshot(ck)
    with pytest.raises(InputError, match=r"unit-000004.npz: damaged \(.*\); delete it and resume again: the run "
                                         r"goes back to unit 3, the start of its realization chunk, and keeps the "
                                         r"3 units before"):
        run(ck)
    assert snapshot(ck) == before
    (ck / "unit-000004.npz").unlink()
    calls = count_units(monkeypatch)
    assert_same_bits(reference_run, run(ck))
    assert calls == [(CHUNK, t) for t in TIMES]  # chunk 1 again from its start, once


def test_a_unit_rewritten_with_other_values_fails_its_checksum(tmp_path, monkeypatch):
    # a well-formed archive (zip CRCs right) whose numbers changed after granjax wrote it
    ck = crashed_run(tmp_path, monkeypatch, 2)
    path = ck / "unit-000001.npz"
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    arrays["rho2"] = arrays["rho2"] + 1.0
    np.savez(path, **arrays)
    with pytest.raises(InputError, match="unit-000001.npz: damaged .its checksum does not match its contents"):
        run(ck)


def test_a_damaged_progress_file_is_named_and_rebuilt_from_the_units(tmp_path, monkeypatch, reference_run):
    ck = crashed_run(tmp_path, monkeypatch, 4)
    truncate(ck / checkpoint.PROGRESS)
    with pytest.raises(InputError, match=r"progress.npz: damaged .* delete it and resume again: the progress is "
                                         r"rebuilt"):
        run(ck)
    (ck / checkpoint.PROGRESS).unlink()
    calls = count_units(monkeypatch)
    assert_same_bits(reference_run, run(ck))
    assert calls == [(CHUNK, t) for t in TIMES]  # chunk 0 kept; chunk 1 computed from its start, once


def test_a_unit_of_another_run_is_refused(tmp_path, monkeypatch):
    ck = crashed_run(tmp_path, monkeypatch, 2)
    other = tmp_path / "other"
    crash_after(monkeypatch, 2)
    with pytest.raises(Exception, match="killed"):
        gj.simulate(gj.StickyGas(), gj.initial_state(4, N, float(N), R), SAVEAT, realization_chunk=CHUNK,
                    output=gj.Output(checkpoint=other))
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    (ck / "unit-000001.npz").write_bytes((other / "unit-000001.npz").read_bytes())
    with pytest.raises(InputError, match="unit-000001.npz: damaged .it is the unit file of another unit or run"):
        run(ck)


def test_a_checkpoint_without_checksums_still_resumes(tmp_path, monkeypatch, reference_run):
    """Checkpoints written before checksums (format 2: no meta in the unit files)."""
    ck = crashed_run(tmp_path, monkeypatch, 4)
    for path in sorted(ck.glob("unit-*.npz")):
        with np.load(path) as data:
            arrays = {key: data[key] for key in data.files if key != "meta"}
        np.savez(path, **arrays)
    with np.load(ck / checkpoint.PROGRESS) as data:
        arrays = {key: data[key] for key in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta.update(format=2)
    del meta["sha256"]
    np.savez(ck / checkpoint.PROGRESS, meta=np.array(json.dumps(meta)), **arrays)
    assert_same_bits(reference_run, run(ck))


def test_a_damaged_checkpoint_on_the_command_line_is_one_line(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out.nc"
    args = simulate_args(out)
    crash_after(monkeypatch, 4, KeyboardInterrupt)
    assert main(args) == 130
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    truncate(tmp_path / "out.nc.checkpoint" / "unit-000001.npz")
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unit-000001.npz: damaged" in err and "delete it and resume again" in err and "\n" not in err


# ------------------------------------------------------------ one writer per output


HOLDER = """
import sys, time
from granjax import locks
with locks.hold(*sys.argv[1:]):
    print("held", flush=True)
    time.sleep(120)
"""


def hold_in_another_process(*paths):
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, *map(str, paths)], stdout=subprocess.PIPE, text=True,
                              cwd=ROOT)
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_second_run_on_a_live_output_or_checkpoint_refuses(tmp_path, capsys):
    out = tmp_path / "out.nc"
    for held in (out, Path(str(out) + ".checkpoint")):
        holder = hold_in_another_process(held)
        try:
            assert main(simulate_args(out)) == 2
            err = capsys.readouterr().err.strip()
            assert f"{held}: in use by another granjax run (pid {holder.pid} on host " in err and "\n" not in err
            assert sorted(os.listdir(tmp_path)) == [held.name + ".lock"]
        finally:
            holder.kill()
            holder.wait()
        os.remove(str(held) + ".lock")


def test_a_stale_lock_of_a_killed_run_is_taken_over_and_removed(tmp_path, expected, capsys):
    out = tmp_path / "out.nc"
    holder = hold_in_another_process(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert (tmp_path / "out.nc.lock").exists()
    assert main(simulate_args(out)) == 0
    err = capsys.readouterr().err
    assert f"granjax: warning: {out}.lock: taking over the stale lock of a run that no longer runs (pid " \
           f"{holder.pid}" in err
    assert sorted(os.listdir(tmp_path)) == ["out.nc"]
    assert_same_bits(expected, gj.open_dataset(out))


def test_a_lock_from_another_host_says_how_to_clear_it(tmp_path):
    out = tmp_path / "out.nc"
    lock = tmp_path / "out.nc.lock"
    lock.write_text(json.dumps(dict(pid=1, host="another-host", started="2026-01-01T00:00:00Z", command="granjax")))
    with pytest.raises(InputError, match=f"locked by pid 1 on host another-host.*delete {lock} and run again"):
        with locks.hold(out):
            pass
    assert lock.exists()
    lock.unlink()
    with locks.hold(out):
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert not lock.exists()


def test_locks_are_released_when_a_run_fails(tmp_path, monkeypatch):
    ck = crashed_run(tmp_path, monkeypatch, 1)
    assert sorted(os.listdir(tmp_path)) == ["ck"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no stale lock to take over
        run(ck)


SLOW_RUN = """
import importlib, sys, time
from granjax.cli import main
plan_module = importlib.import_module("granjax._plan")
advance = plan_module._evolve_chunk
def slow(*args):
    time.sleep(1.0)
    return advance(*args)
plan_module._evolve_chunk = slow
sys.exit(main(sys.argv[1:]))
"""


def test_two_processes_on_one_output_one_refuses(tmp_path, expected):
    """A second real run on the output of a live one refuses with one line; the
    first writes its file, and no lock is left behind."""
    out = tmp_path / "out.nc"
    first = subprocess.Popen([sys.executable, "-c", SLOW_RUN, *simulate_args(out)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "out.nc.lock").exists() and time.monotonic() < deadline:
        assert first.poll() is None, first.communicate()
        time.sleep(0.01)
    second = granjax_command(*simulate_args(out))
    one_line_error(second, f"{out}.checkpoint: in use by another granjax run (pid {first.pid} on host")
    assert first.wait(timeout=300) == 0, first.communicate()
    assert sorted(os.listdir(tmp_path)) == ["out.nc"]
    assert_same_bits(expected, gj.open_dataset(out))


# ------------------------------------------------------------ input files


def input_files(tmp_path):
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 10, (2, 10)), axis=1)
    v = rng.normal(size=(2, 10))

    def npz(name, **arrays):
        path = tmp_path / name
        np.savez(path, **arrays)
        return path

    def changed(array, index, value):
        array = array.copy()
        array[index] = value
        return array

    text = tmp_path / "notes.txt"
    text.write_text("x v length")
    single = tmp_path / "x.npy"
    np.save(single, x)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(npz("whole.npz", x=x, v=v, length=10.0).read_bytes()[:300])
    return {
        "NaN in v": (npz("nan.npz", x=x, v=changed(v, (0, 4), np.nan), length=10.0), "v contains NaN"),
        "inf in x": (npz("inf.npz", x=changed(x, (1, 9), np.inf), v=v, length=10.0), "x contains NaN or infinite"),
        "unsorted rows": (npz("unsorted.npz", x=x[:, ::-1], v=v, length=10.0), "sorted along each row (row 0"),
        "x = L": (npz("outside.npz", x=changed(x, (0, 9), 10.0), v=v, length=10.0), "[0, length)"),
        "x < 0": (npz("negative.npz", x=changed(x, (1, 0), -1e-9), v=v, length=10.0), "[0, length)"),
        "shapes differ": (npz("shapes.npz", x=x, v=v[:, :5], length=10.0), "same shape"),
        "N = 1": (npz("one.npz", x=x[:, :1], v=v[:, :1], length=10.0), "N = 2"),
        "one-dimensional": (npz("flat.npz", x=x[0], v=v[0], length=10.0), "(R, N)"),
        "missing key": (npz("missing.npz", x=x, v=v), "missing key(s) length (it has x, v"),
        "length NaN": (npz("length.npz", x=x, v=v, length=np.nan), "length must be positive and finite"),
        "length array": (npz("lengths.npz", x=x, v=v, length=[10.0, 10.0]), "length must be a scalar"),
        "complex x": (npz("complex.npz", x=x + 0j, v=v, length=10.0), "x must hold real numbers"),
        "text file": (text, "not an .npz file (not a zip archive)"),
        "an .npy file": (single, "holds a single array (.npy)"),
        "truncated": (truncated, "not a readable .npz file"),
        "directory": (tmp_path, "is a directory"),
        "no file": (tmp_path / "absent.npz", "no such file"),
    }


CASES = ["NaN in v", "inf in x", "unsorted rows", "x = L", "x < 0", "shapes differ", "N = 1", "one-dimensional",
         "missing key", "length NaN", "length array", "complex x", "text file", "an .npy file", "truncated",
         "directory", "no file"]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_file_is_one_line_naming_it_and_writes_nothing(tmp_path, capsys, case):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    path, message = input_files(inputs)[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = ["simulate", "--model", "granular", "--times", "1", "--input", str(path), "--output",
            str(out_dir / "out.nc")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"granjax: error: {path}") and "\n" not in err and message in err, err
    assert not os.listdir(out_dir)
