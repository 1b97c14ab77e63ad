"""Checkpoints and resume: an interrupted run continues to the same bits."""

import dataclasses
import importlib
import json
import math
import pathlib
import shutil
import subprocess
import sys
import textwrap
import time

import jax.numpy as jnp
import numpy as np
import pytest

from granjax._plan import Plan
from granjax import checkpoint
from granjax.cli import main
from granjax.dataset import open_dataset
from granjax.errors import InelasticCollapseError, InputError
from granjax import GhostEngine, GranularGas, Output, SaveAt, StickyGas
from granjax.restitution import velocity_dependent
from granjax.state import initial_state
from test_simulate import assert_same_bits

sim = importlib.import_module("granjax.simulate")
plan_module = importlib.import_module("granjax._plan")

N, R, TIMES, CHUNK = 10, 3, (0.5, 1.0, 3.0), 2
UNITS = 2 * len(TIMES)  # two realization chunks (2 + 1) x three output times


class Crash(Exception):
    pass


def snapshot(path):
    """File names and contents under a checkpoint directory."""
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


ADVANCE = plan_module._evolve_chunk


def crash_after(monkeypatch, calls, error=Crash):
    """Make the engine raise on its (calls + 1)-th call: the run dies inside that unit."""
    count = [0]

    def crashing(plan, state, rows, t):
        count[0] += 1
        if count[0] > calls:
            raise error(f"killed in unit {calls}")
        return ADVANCE(plan, state, rows, t)

    monkeypatch.setattr(plan_module, "_evolve_chunk", crashing)


def count_units(monkeypatch):
    """Let the engine run, counting its calls (one per unit computed)."""
    calls = []

    def counting(plan, state, rows, t):
        calls.append((rows.start, t))
        return ADVANCE(plan, state, rows, t)

    monkeypatch.setattr(plan_module, "_evolve_chunk", counting)
    return calls


def forbid_computing(monkeypatch):
    monkeypatch.setattr(plan_module, "_evolve_chunk", lambda *args: pytest.fail("the engine was called"))


def parameters(state, save_state=True):
    return Plan.build(StickyGas(), state, sim.SaveAt(TIMES, state=save_state), CHUNK).parameters


@pytest.fixture(scope="module")
def state():
    return initial_state(11, N, float(N), R)


@pytest.fixture(scope="module")
def reference(state):
    return sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True), realization_chunk=CHUNK)


@pytest.mark.parametrize("k", [0, 1, len(TIMES) - 1, len(TIMES), UNITS - 1])
def test_resume_after_a_crash_is_bit_identical(tmp_path, monkeypatch, state, reference, k):
    out, ck = tmp_path / "out.nc", tmp_path / "run.checkpoint"
    saveat = SaveAt(TIMES, state=True)
    crash_after(monkeypatch, k)
    with pytest.raises(Crash):
        sim.simulate(StickyGas(), state, saveat, realization_chunk=CHUNK, output=Output(out, checkpoint=ck))
    assert not out.exists() and ck.exists() == (k > 0)
    if k:
        assert checkpoint.load(ck, parameters(state)).done == k
    computed = count_units(monkeypatch)
    resumed = sim.simulate(StickyGas(), state, saveat, realization_chunk=CHUNK,
                           output=Output(out, checkpoint=ck, resume=True))
    # exactly the units the crash left: unit k on, each once (chunk start row, time)
    every = [(start, t) for start in (0, CHUNK) for t in TIMES]
    assert computed == every[k:]
    assert_same_bits(reference, resumed)
    assert_same_bits(reference, open_dataset(out))
    assert resumed.attrs["resumed"] == ("true" if k else "false")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]


@pytest.mark.parametrize("model", [
    GranularGas(velocity_dependent(0.5, 0.1, 3.0)),
    GranularGas(velocity_dependent(0.5, 0.1, 3.0), elastic_velocity=0.3),
    GranularGas(velocity_dependent(0.5, 0.1, 3.0), tc_time=0.4),
    GranularGas(velocity_dependent(0.3, 0.5, math.inf), engine=GhostEngine(switch=False)),
], ids=["exact", "elastic velocity", "tc model", "islands"])
def test_granular_resume_is_bit_identical(tmp_path, monkeypatch, model):
    """Also the regularized models and the island engine; the TC model's memory
    (``last_collision``) travels in the checkpoint and the saved states."""
    state = initial_state(3, 8, 8.0, 3)
    saveat = SaveAt(TIMES, "rho2,C_vv", boxes=4, state=True)
    reference = sim.simulate(model, state, saveat, realization_chunk=CHUNK)
    assert ("last_collision" in reference) == (model.tc_time is not None)
    crash_after(monkeypatch, len(TIMES) + 1)
    with pytest.raises(Crash):
        sim.simulate(model, state, saveat, realization_chunk=CHUNK, output=Output(checkpoint=tmp_path / "ck"))
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    resumed = sim.simulate(model, state, saveat, realization_chunk=CHUNK,
                           output=Output(checkpoint=tmp_path / "ck", resume=True))
    assert_same_bits(reference, resumed)
    assert reference.collisions[:, -1].min() > 0


def test_a_resumed_run_counts_the_wall_time_before_the_interruption(tmp_path, monkeypatch, state):
    """wall_time_s is the whole run's: the checkpoint's time before the crash
    (two units of at least 0.5 s here) plus the resumed part."""
    ck = tmp_path / "ck"

    count = [0]

    def slow_then_crash(*args):
        count[0] += 1
        if count[0] > 2:
            raise Crash("killed in unit 2")
        time.sleep(0.5)
        return ADVANCE(*args)

    monkeypatch.setattr(plan_module, "_evolve_chunk", slow_then_crash)
    with pytest.raises(Crash):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), realization_chunk=CHUNK, output=Output(checkpoint=ck))
    before = checkpoint.load(ck, parameters(state, save_state=False)).wall_time
    assert before >= 1.0
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    resumed = sim.simulate(StickyGas(), state, SaveAt(TIMES), realization_chunk=CHUNK,
                           output=Output(checkpoint=ck, resume=True))
    assert resumed.attrs["wall_time_s"] >= before


def test_two_crashes_then_resume(tmp_path, monkeypatch, state, reference):
    ck = tmp_path / "ck"
    kwargs = dict(realization_chunk=CHUNK, output=Output(checkpoint=ck, resume=True))
    saveat = SaveAt(TIMES, state=True)
    for calls in (2, 1):
        crash_after(monkeypatch, calls)
        with pytest.raises(Crash):
            sim.simulate(StickyGas(), state, saveat, **kwargs)
    assert checkpoint.load(ck, parameters(state)).done == 3
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    assert_same_bits(reference, sim.simulate(StickyGas(), state, saveat, **kwargs))
    # without an output file the complete checkpoint stays, and resuming it computes nothing
    assert checkpoint.load(ck, parameters(state)).done == UNITS
    forbid_computing(monkeypatch)
    assert_same_bits(reference, sim.simulate(StickyGas(), state, saveat, **kwargs))


def test_checkpoint_of_another_run_is_refused(tmp_path, monkeypatch, state):
    ck = tmp_path / "ck"
    crash_after(monkeypatch, 2)
    with pytest.raises(Crash):
        sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True), realization_chunk=CHUNK,
                     output=Output(checkpoint=ck))
    before = snapshot(ck)
    forbid_computing(monkeypatch)
    cases = [
        (dict(saveat=SaveAt((0.5, 1.0, 4.0), state=True)), "times"),
        (dict(saveat=SaveAt(TIMES, boxes=5, state=True)), "boxes"),
        (dict(realization_chunk=1), "realization_chunk"),
        (dict(saveat=SaveAt(TIMES)), "save_state"),
        (dict(state=initial_state(12, N, float(N), R)), "initial_state_sha256"),
        (dict(state=dataclasses.replace(state, velocity=state.velocity.at[R - 1, N - 1].add(2**-40))),
         "initial_state_sha256"),
        (dict(state=dataclasses.replace(state, last_collision=jnp.full(state.position.shape, -jnp.inf))),
         "initial_state_sha256"),
        (dict(state=dataclasses.replace(state, time=state.time.at[R - 1].set(0.25))), "initial_state_sha256"),
    ]
    for change, differs in cases:
        kwargs = dict(saveat=SaveAt(TIMES, state=True), realization_chunk=CHUNK, state=state)
        kwargs.update(change)
        with pytest.raises(InputError, match=f"different run \\(differs in: {differs}\\)"):
            sim.simulate(StickyGas(), output=Output(checkpoint=ck, resume=True), **kwargs)
    with pytest.raises(InputError, match="a checkpoint exists"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True), realization_chunk=CHUNK,
                     output=Output(checkpoint=ck))
    assert snapshot(ck) == before


def test_parameters_are_compared_by_value(tmp_path, state):
    """A checkpoint that spells a number differently (10 for 10.0) is the same run;
    a different value, or a flag written as a number, is not."""
    expected = parameters(state)
    rows = np.zeros((CHUNK, N))
    ck = tmp_path / "ck"

    def written_with(**changes):
        shutil.rmtree(ck, ignore_errors=True)
        stored = dict(json.loads(json.dumps(expected)), **changes)
        checkpoint.save(ck, checkpoint.Checkpoint(stored, 1, rows, rows, np.zeros(CHUNK),
                                                  np.zeros(CHUNK, np.int64), 0.0), dict(rho2=np.zeros(CHUNK)))

    written_with(length=int(expected["length"]))
    assert checkpoint.load(ck, expected).done == 1
    for change, differs in [(dict(length=expected["length"] + 1), "length"), (dict(save_state=1), "save_state")]:
        written_with(**change)
        with pytest.raises(InputError, match=f"different run \\(differs in: {differs}\\)"):
            checkpoint.load(ck, expected)


def test_unreadable_checkpoint(tmp_path, state):
    ck = tmp_path / "ck"
    ck.write_bytes(b"garbage")
    with pytest.raises(InputError, match="not a readable granjax checkpoint"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), output=Output(checkpoint=ck, resume=True))
    assert ck.read_bytes() == b"garbage"


def test_checkpoint_directory_with_foreign_files(tmp_path, state):
    ck = tmp_path / "ck"
    ck.mkdir()
    (ck / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="a checkpoint exists"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), output=Output(checkpoint=ck))
    with pytest.raises(InputError, match="not a granjax checkpoint"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), output=Output(checkpoint=ck, resume=True))
    (ck / "unit-000000.npz").write_bytes(b"x")
    checkpoint.remove(ck)
    assert snapshot(ck) == {"notes.txt": b"mine"}


def test_crash_while_writing_the_first_checkpoint(tmp_path, monkeypatch, state, reference):
    """Killed between the first unit file and progress.npz: resume starts afresh."""
    ck = tmp_path / "ck"
    saveat = SaveAt(TIMES, state=True)
    real_write = checkpoint._write_npz

    def die_on_progress(path, **arrays):
        if path.endswith(checkpoint.PROGRESS):
            with open(path.replace(checkpoint.PROGRESS, ".progress.npz.abc.tmp"), "wb") as handle:
                handle.write(b"partial")
            raise Crash("killed while writing progress.npz")
        real_write(path, **arrays)

    monkeypatch.setattr(checkpoint, "_write_npz", die_on_progress)
    with pytest.raises(Crash):
        sim.simulate(StickyGas(), state, saveat, realization_chunk=CHUNK, output=Output(checkpoint=ck))
    assert sorted(snapshot(ck)) == [".progress.npz.abc.tmp", "unit-000000.npz"]
    monkeypatch.setattr(checkpoint, "_write_npz", real_write)
    resumed = sim.simulate(StickyGas(), state, saveat, realization_chunk=CHUNK,
                           output=Output(tmp_path / "out.nc", checkpoint=ck, resume=True))
    assert_same_bits(reference, resumed)
    assert resumed.attrs["resumed"] == "false" and not ck.exists()


def test_cli_interrupt_and_resume(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out.nc"
    args = ["simulate", "--model", "sticky", "--n", str(N), "--realizations", str(R), "--seed", "11",
            "--times", ",".join(map(str, TIMES)), "--save-state", "--realization-chunk", str(CHUNK),
            "--output", str(out)]
    crash_after(monkeypatch, 4, KeyboardInterrupt)
    assert main(args) == 130
    assert f"progress kept in {out}.checkpoint" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc.checkpoint"]
    assert main(args) == 2 and "--resume" in capsys.readouterr().err
    monkeypatch.setattr(plan_module, "_evolve_chunk", ADVANCE)
    assert main(args + ["--resume"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]
    resumed = open_dataset(out)
    assert main(args[:-1] + [str(tmp_path / "fresh.nc")]) == 0
    assert_same_bits(open_dataset(tmp_path / "fresh.nc"), resumed)


def test_collapse_names_the_global_realization(tmp_path, monkeypatch, state):
    class CollapsingInTheSecondChunk(StickyGas):
        def evolve(self, chunk, t):
            if chunk.realizations == R - CHUNK:
                raise InelasticCollapseError("inelastic collapse in realization 0", 0, 0.25, 99)
            return super().evolve(chunk, t)

    with pytest.raises(InelasticCollapseError, match=f"global realization {CHUNK}") as info:
        sim.simulate(CollapsingInTheSecondChunk(), state, SaveAt(TIMES), realization_chunk=CHUNK,
                     output=Output(checkpoint=tmp_path / "ck"))
    assert info.value.realization == CHUNK and info.value.collisions == 99
    assert checkpoint.load(tmp_path / "ck", parameters(state, save_state=False)).done == len(TIMES)


def test_killed_while_writing_the_output(tmp_path, state, reference):
    """SIGKILL in the middle of the netCDF write: no OUT.nc, the complete checkpoint
    survives, and --resume writes the same bits without recomputing."""
    out, ck = tmp_path / "out.nc", tmp_path / "out.nc.checkpoint"
    script = textwrap.dedent(f"""
        import os, signal
        import xarray as xr
        from granjax.x64 import enable_x64
        enable_x64()
        import importlib
        from granjax import Output, SaveAt, StickyGas
        from granjax.state import initial_state
        sim = importlib.import_module("granjax.simulate")

        def half_then_die(self, path, **kwargs):
            with open(path, "wb") as handle:
                handle.write(b"\\x89HDF half a file")
                handle.flush()
            os.kill(os.getpid(), signal.SIGKILL)

        xr.Dataset.to_netcdf = half_then_die
        sim.simulate(StickyGas(), initial_state(11, {N}, {float(N)}, {R}), SaveAt({TIMES}, state=True),
                     realization_chunk={CHUNK}, output=Output({str(out)!r}, checkpoint={str(ck)!r}))
    """)
    killed = subprocess.run([sys.executable, "-c", script], cwd=pathlib.Path(__file__).parents[1],
                            capture_output=True, timeout=120)
    assert killed.returncode == -9, killed.stderr.decode()
    assert not out.exists() and checkpoint.load(ck, parameters(state)).done == UNITS
    assert [p.name for p in tmp_path.glob(".out.nc.*.tmp")], "the killed write left its temporary"
    resumed = sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True), realization_chunk=CHUNK,
                           output=Output(out, checkpoint=ck, resume=True))
    assert_same_bits(reference, open_dataset(out))
    assert_same_bits(reference, resumed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]
