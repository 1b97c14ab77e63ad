"""Scale-out: runs on a Dask cluster and job arrays give the single-process bits.

One LocalCluster of 2 worker processes serves the module (the CLI reaches it
through its scheduler address); the tests that need a cluster of their own
(``--cluster local:2``, a killed client) start and end it themselves.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import psutil
import pytest

import granjax as gj
from granjax import checkpoint, distributed
from granjax.cli import main
from granjax.resources import available_cores
from test_simulate import assert_same_bits

pytest.importorskip("distributed")
from distributed import get_task_stream

GRANULAR = ["--model", "granular", "--r0", "0.5", "--delta", "0.01", "--sigma", "3"]
STICKY = ["--model", "sticky"]
SMALL = ["--n", "2000", "--length", "2000", "--realizations", "4", "--seed", "3",
         "--times", "5,20,50", "--observables", "all"]
# about 2 s of engine time in all: enough units (16) to kill something mid-run
LONGER = ["--n", "3000", "--length", "3000", "--realizations", "4", "--seed", "5", "--times", "50,100,200,400",
          "--observables", "rho2,E,C_vv", "--realization-chunk", "1"]
# what a cluster run records about itself, beside the single-process run's attributes
CLUSTER_ATTRS = {"cluster"}
PROVENANCE_ATTRS = {"history", "wall_time_s", "device", "cluster"}


@pytest.fixture(scope="module")
def cluster():
    with gj.connect("local:2") as connected:
        yield connected
        workers = [psutil.Process(pid) for pid in connected.client.run(os.getpid).values()]
    _, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, "worker processes outlived their cluster"


@pytest.fixture(scope="module")
def address(cluster):
    return cluster.client.scheduler.address


def simulate_cli(tmp_path, name, *args):
    out = tmp_path / name
    assert main(["simulate", *args, "--output", str(out)]) == 0
    return gj.open_dataset(out)


def assert_same_run(single, clustered):
    """Every variable bit for bit; the attributes the same but for provenance."""
    assert_same_bits(single, clustered)
    assert set(clustered.attrs) - set(single.attrs) == CLUSTER_ATTRS
    for key in set(single.attrs) - PROVENANCE_ATTRS:
        assert np.array_equal(np.asarray(single.attrs[key]), np.asarray(clustered.attrs[key])), key


@pytest.mark.parametrize("model", [GRANULAR, STICKY, (*GRANULAR, "--tc-time", "0.3", "--save-state")],
                         ids=["granular", "sticky", "tc model"])
def test_cluster_run_is_the_single_process_run_bit_for_bit(tmp_path, address, model):
    single = simulate_cli(tmp_path, "single.nc", *model, *SMALL, "--realization-chunk", "3")
    clustered = simulate_cli(tmp_path, "cluster.nc", *model, *SMALL, "--realization-chunk", "3",
                             "--cluster", address)
    assert_same_run(single, clustered)
    assert clustered.attrs["cluster"].startswith("dask.distributed scheduler")


@pytest.mark.parametrize("law, engine", [(("--sigma", "inf"), ()),
                                         (("--sigma", "3", "--elastic-velocity", "0.002"), ("--engine", "ghost"))],
                         ids=["sigma inf, default engine", "sigma 3, v_e, ghost"])
def test_cluster_runs_the_island_engine_where_one_process_does(tmp_path, address, law, engine):
    """sigma = inf under the default engine, and a finite sigma with an elastic
    velocity on the island engine by name: one process runs the island engine,
    and so does every worker (with its share of the cores), bit for bit; the
    ordered engine rounds otherwise, so a worker that ran it would differ."""
    args = ("--model", "granular", "--r0", "0.5", "--delta", "0.01", *law, "--n", "2000",
            "--length", "2000", "--realizations", "4", "--seed", "3", "--times", "5,80", "--observables", "rho2,E",
            "--realization-chunk", "2", "--save-state")
    single = simulate_cli(tmp_path, "single.nc", *args, *engine)
    ordered = simulate_cli(tmp_path, "ordered.nc", *args, "--engine", "native")
    clustered = simulate_cli(tmp_path, "cluster.nc", *args, *engine, "--cluster", address)
    assert single.attrs["engine_used"] == "ghost" and ordered.attrs["engine_used"] == "native"
    assert np.asarray(single["position"]).tobytes() != np.asarray(ordered["position"]).tobytes()
    assert_same_run(single, clustered)


def test_a_worker_keeps_the_engine_and_its_options():
    """Only the threads a model leaves to the machine are set on a worker."""
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.01, float("inf")), engine=gj.GhostEngine(switch=False))
    assert distributed._on_this_worker(gas, 3).engine == gj.GhostEngine(threads=3, switch=False)
    pinned = gj.GranularGas(gas.restitution, engine=gj.GhostEngine(threads=1))
    assert distributed._on_this_worker(pinned, 3).engine == gj.GhostEngine(threads=1)
    jax = gj.GranularGas(gas.restitution, engine=gj.JaxEngine(events_per_turn=2))
    assert distributed._on_this_worker(jax, 3).engine == gj.JaxEngine(events_per_turn=2)


def test_local_cluster_from_the_command_line(tmp_path, capsys):
    single = simulate_cli(tmp_path, "single.nc", *GRANULAR, *SMALL)
    capsys.readouterr()
    clustered = simulate_cli(tmp_path, "cluster.nc", *GRANULAR, *SMALL, "--cluster", "local:2", "--progress")
    bar = capsys.readouterr().err
    assert "12/12" in bar  # 4 chunks of one realization x 3 times, counted across the cluster
    assert clustered.attrs["realization_chunk"] == 1
    assert "LocalCluster" in clustered.attrs["cluster"] and "2 workers" in clustered.attrs["cluster"]
    assert_same_bits(single, clustered)


def test_python_api_on_a_connected_cluster(cluster):
    state = gj.initial_state(4, 500, 500.0, 3)
    saveat = gj.SaveAt((2.0, 8.0), observables="rho2,P_rho", state=True)
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.05, float("inf")), engine=gj.JaxEngine())
    single = gj.simulate(gas, state, saveat, first_realization=10)
    clustered, sticky = gj.simulate_many(
        [dict(model=gas, state=state, saveat=saveat, first_realization=10),
         dict(model=gj.StickyGas(), state=state, saveat=saveat)], cluster)
    assert_same_bits(single, clustered)
    assert_same_bits(gj.simulate(gj.StickyGas(), state, saveat), sticky)
    assert list(clustered.realization.values) == [10, 11, 12]
    share = cluster.client.submit(distributed._host_share).result()
    assert share == max(1, available_cores() // 2)  # two worker processes share this host


def test_a_collapse_on_a_worker_stops_the_run_with_the_granjax_error(tmp_path, cluster):
    state = gj.initial_state(1, 50, 50.0, 2)
    with pytest.raises(gj.InelasticCollapseError, match="global realization (7|8)") as caught:
        gj.simulate(gj.GranularGas(gj.constant(0.05)), state, gj.SaveAt((1.0, 10.0)), first_realization=7,
                    output=gj.Output(checkpoint=tmp_path / "ck"), cluster=cluster)
    assert caught.value.realization in (7, 8) and caught.value.collisions > 0


def test_a_complete_cluster_checkpoint_resumes_to_its_dataset(tmp_path, cluster):
    """Without an output file the cluster checkpoint stays when every unit is
    in; resuming it on the cluster returns the same dataset, marked resumed."""
    state = gj.initial_state(2, 40, 40.0, 3)
    saveat = gj.SaveAt((1.0, 2.0), "rho2")
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.05, 3.0), engine=gj.JaxEngine())
    first = gj.simulate(gas, state, saveat, realization_chunk=1, output=gj.Output(checkpoint=tmp_path / "ck"),
                        cluster=cluster)
    assert completed_units(tmp_path / "ck") == 6
    again = gj.simulate(gas, state, saveat, realization_chunk=1,
                        output=gj.Output(checkpoint=tmp_path / "ck", resume=True), cluster=cluster)
    assert again is not None and again.attrs["resumed"] == "true"
    np.testing.assert_array_equal(again["rho2"].values, first["rho2"].values)
    np.testing.assert_array_equal(again["collisions"].values, first["collisions"].values)


def wait_for(condition, what, seconds=120.0):
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def completed_units(path: Path) -> int:
    """Units recorded in a cluster checkpoint."""
    done = 0
    for progress in sorted(path.glob(f"chunk-*/{checkpoint.PROGRESS}")):
        with np.load(progress) as data:
            done += json.loads(str(data["meta"]))["done"]
    return done


def test_a_worker_killed_mid_run_loses_only_its_unit(tmp_path, cluster):
    state = gj.initial_state(5, 3000, 3000.0, 4)
    saveat = gj.SaveAt((50.0, 100.0, 200.0, 400.0), observables="rho2,E,C_vv")
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.01, 3.0))
    reference = gj.simulate(gas, state, saveat)
    ck = tmp_path / "ck"
    outcome = {}

    def run():
        try:
            outcome["ds"] = gj.simulate(gas, state, saveat, realization_chunk=1,
                                        output=gj.Output(checkpoint=ck), cluster=cluster)
        except BaseException as error:  # noqa: BLE001 - reported by the main thread
            outcome["error"] = error

    client = cluster.client
    pids = client.run(os.getpid)
    runner = threading.Thread(target=run)
    with get_task_stream(client) as stream:
        runner.start()
        wait_for(lambda: any(ck.glob("chunk-*/progress.npz")) or not runner.is_alive(), "the first unit")
        busy = [worker for worker, keys in client.processing().items() if any("granjax-" in str(k) for k in keys)]
        assert busy, "no unit was running"
        os.kill(pids[busy[0]], signal.SIGKILL)
        runner.join(timeout=300)
    assert "error" not in outcome, outcome.get("error")
    assert_same_bits(reference, outcome["ds"])
    # every unit completed, and a unit ran twice only where its first run was on the killed worker (the
    # unit it was running, or one it had finished whose result had not reached the client yet)
    runs = {}
    for task in stream.data:
        if str(task["key"]).startswith("granjax-"):
            runs.setdefault(str(task["key"]), []).append(task["worker"])
    assert len(runs) == 4 * len(saveat.times)
    assert all(len(workers) == 1 or (len(workers) == 2 and busy[0] in workers) for workers in runs.values()), runs
    wait_for(lambda: len(client.scheduler_info()["workers"]) == 2, "the nanny to restart the worker")


def test_a_client_killed_mid_run_resumes_with_only_the_missing_units(tmp_path, cluster, address):
    reference = simulate_cli(tmp_path, "single.nc", *GRANULAR, *LONGER)
    out = tmp_path / "out.nc"
    ck = Path(str(out) + ".checkpoint")
    command = [sys.executable, "-m", "granjax", "simulate", *GRANULAR, *LONGER, "--cluster", "local:2",
               "--output", str(out)]
    client_process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: any(ck.glob("chunk-*/progress.npz")) or client_process.poll() is not None,
                 "the first unit of the killed client")
        family = psutil.Process(client_process.pid).children(recursive=True)
        os.killpg(client_process.pid, signal.SIGKILL)
    finally:
        if client_process.poll() is None:
            os.killpg(client_process.pid, signal.SIGKILL)
        client_process.wait()
    psutil.wait_procs(family, timeout=30)
    assert not any(process.is_running() and process.status() != psutil.STATUS_ZOMBIE for process in family)
    assert not out.exists()
    done = completed_units(ck)
    assert 0 < done < 16
    with get_task_stream(cluster.client) as stream:
        assert main(["simulate", *GRANULAR, *LONGER, "--cluster", address, "--resume", "--output", str(out)]) == 0
    units = [task for task in stream.data if str(task["key"]).startswith("granjax-")]
    assert len(units) == 16 - done
    resumed = gj.open_dataset(out)
    assert resumed.attrs["resumed"] == "true" and not ck.exists()
    assert_same_bits(reference, resumed)


def test_checkpoints_of_the_other_kind_are_refused(tmp_path):
    state = gj.initial_state(2, 20, 20.0, 2)
    saveat = gj.SaveAt((1.0,))
    cluster_checkpoint = tmp_path / "cluster.checkpoint"
    (cluster_checkpoint / "chunk-000000").mkdir(parents=True)
    with pytest.raises(gj.InputError, match="checkpoint of a cluster run; resume it on a cluster"):
        gj.simulate(gj.StickyGas(), state, saveat, output=gj.Output(checkpoint=cluster_checkpoint, resume=True))
    single = tmp_path / "single.checkpoint"
    with pytest.raises(ZeroDivisionError):
        gj.simulate(_Failing(), state, gj.SaveAt((1.0, 2.0)), output=gj.Output(checkpoint=single))
    with pytest.raises(gj.InputError, match="checkpoint of a single-process run; resume it without a cluster"):
        gj.simulate(_Failing(), state, gj.SaveAt((1.0, 2.0)), output=gj.Output(checkpoint=single, resume=True),
                    cluster="local:2")


class _Failing(gj.StickyGas):
    """The sticky gas that fails on its way to t = 2."""

    def evolve(self, state, t):
        if t > 1.5:
            raise ZeroDivisionError("stop")
        return super().evolve(state, t)


@pytest.mark.parametrize("spec, message", [
    ("local:0", "integer >= 1"), ("local:two", "whole number of workers"),
    ("no-such-scheduler.json", "must be local, local:W, a scheduler address"), (3, "must be a string"),
])
def test_bad_cluster_specifications(spec, message):
    state = gj.initial_state(2, 20, 20.0, 1)
    with pytest.raises(gj.InputError, match=message):
        gj.simulate(gj.StickyGas(), state, gj.SaveAt((1.0,)), cluster=spec)


@pytest.mark.parametrize("command", [
    ["simulate", *STICKY, "--n", "20", "--times", "1", "--cluster", "local:2", "--output", "OUT"],
    ["run", "S3deltas", "--tiny", "--cluster", "local", "--output", "OUT"],
])
def test_cluster_without_the_extra_says_what_to_install(tmp_path, monkeypatch, capsys, command):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    command = [str(tmp_path / "out") if word == "OUT" else word for word in command]
    assert main(command) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "pip install 'granjax[distributed]'" in err
    assert not any(tmp_path.iterdir())


def test_first_realization_draws_a_block_of_the_seeds_sequence():
    whole = gj.initial_state(9, 30, 30.0, 5)
    block = gj.initial_state(9, 30, 30.0, 2, first_realization=3)
    for name in ("position", "velocity", "time"):
        assert np.asarray(getattr(whole, name))[3:].tobytes() == np.asarray(getattr(block, name)).tobytes()
    with pytest.raises(gj.InputError, match="realization indices must be <="):
        gj.initial_state(9, 30, 30.0, 2, first_realization=2**32 - 1)


MERGE_RUN = [*STICKY, "--n", "200", "--length", "200", "--seed", "4", "--times", "2,20", "--save-state"]


@pytest.fixture
def blocks(tmp_path):
    """The whole run (6 realizations) and its blocks 0-1, 2-3, 4-5."""
    whole = tmp_path / "whole.nc"
    assert main(["simulate", *MERGE_RUN, "--realizations", "6", "--output", str(whole)]) == 0
    paths = []
    for first in (4, 0, 2):
        paths.append(tmp_path / f"block-{first}.nc")
        assert main(["simulate", *MERGE_RUN, "--realizations", "2", "--first-realization", str(first),
                     "--output", str(paths[-1])]) == 0
    return whole, paths


def test_merged_blocks_are_the_whole_run_bit_for_bit(tmp_path, blocks, capsys):
    whole, paths = blocks
    merged = tmp_path / "merged.nc"
    assert main(["merge", *map(str, paths), "--output", str(merged)]) == 0
    assert "realizations 0-5, 6 in all, from 3 files" in capsys.readouterr().out
    merged, whole = gj.open_dataset(merged), gj.open_dataset(whole)
    assert_same_bits(whole, merged)
    assert merged.attrs["realizations"] == 6 and merged.attrs["first_realization"] == 0
    assert "granjax merge" in merged.attrs["history"] and merged.attrs["merged_from"].count("block-") == 3


@pytest.mark.parametrize("model", [GRANULAR, ("--model", "granular", "--r0", "0.3", "--delta", "0.05", "--sigma",
                                               "inf")], ids=["sigma 3", "sigma inf (islands)"])
def test_merged_granular_blocks_are_the_whole_run_bit_for_bit(tmp_path, model):
    """Collision counts, states and observables of the granular gas merge as the
    sticky gas's do; at sigma = inf every block runs the island engine."""
    run = [*model, "--n", "300", "--length", "300", "--seed", "8", "--times", "3,40", "--observables", "rho2,E",
           "--save-state"]
    whole = simulate_cli(tmp_path, "whole.nc", *run, "--realizations", "4")
    paths = [tmp_path / f"block-{first}.nc" for first in (2, 0)]
    for path, first in zip(paths, (2, 0)):
        assert main(["simulate", *run, "--realizations", "2", "--first-realization", str(first),
                     "--output", str(path)]) == 0
    assert main(["merge", *map(str, paths), "--output", str(tmp_path / "merged.nc")]) == 0
    merged = gj.open_dataset(tmp_path / "merged.nc")
    assert_same_bits(whole, merged)
    assert merged.attrs["engine_used"] == whole.attrs["engine_used"] == ("ghost" if "inf" in model else "native")
    assert np.all(merged["collisions"].values[:, -1] > merged["collisions"].values[:, 0])


def test_blocks_that_ran_differently_merge_and_say_so(tmp_path, blocks):
    """How a block ran (its realization chunk, a resume) is not what it computed:
    such blocks merge, and the merged run is resumed if any block was."""
    whole, paths = blocks
    chunked = tmp_path / "block-6.nc"
    assert main(["simulate", *MERGE_RUN, "--realizations", "2", "--first-realization", "6", "--realization-chunk",
                 "1", "--output", str(chunked)]) == 0
    resumed = gj.open_dataset(paths[1])
    resumed.attrs["resumed"] = "true"
    gj.write_netcdf(resumed, tmp_path / "block-0-resumed.nc")
    merged = gj.merge_runs([gj.open_dataset(p) for p in (paths[0], paths[2], chunked, tmp_path / "block-0-resumed.nc")])
    assert list(merged.realization.values) == list(range(8))
    assert merged.attrs["realizations"] == 8 and merged.attrs["resumed"] == "true"


def refused(tmp_path, capsys, *inputs, flags=()):
    assert main(["merge", *map(str, inputs), *flags, "--output", str(tmp_path / "merged.nc")]) == 2
    assert not (tmp_path / "merged.nc").exists()
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    return err


def test_merge_refuses_blocks_of_different_runs(tmp_path, blocks, capsys):
    _, paths = blocks
    for name, change in (("seed", ["--seed", "5"]), ("times", ["--times", "2,30"]), ("boxes", ["--boxes", "100"])):
        other = tmp_path / f"other-{name}.nc"
        run = [word for word in MERGE_RUN]
        for flag, value in zip(change[::2], change[1::2]):
            if flag in run:
                run[run.index(flag) + 1] = value
            else:
                run += [flag, value]
        assert main(["simulate", *run, "--realizations", "2", "--first-realization", "6",
                     "--output", str(other)]) == 0
        err = refused(tmp_path, capsys, *paths, other)
        assert "are not blocks of the same run: they differ in" in err and name in err
    granular = tmp_path / "granular.nc"
    assert main(["simulate", *GRANULAR, *MERGE_RUN[2:], "--realizations", "2", "--first-realization", "6",
                 "--output", str(granular)]) == 0
    assert "model (sticky vs granular)" in refused(tmp_path, capsys, paths[0], granular)


def test_merge_refuses_overlaps_gaps_and_other_files(tmp_path, blocks, capsys):
    whole, paths = blocks
    assert "both hold realizations 0-1" in refused(tmp_path, capsys, paths[1], whole)
    assert "realizations 2-3 are missing" in refused(tmp_path, capsys, paths[0], paths[1])
    assert main(["merge", str(paths[0]), str(paths[1]), "--allow-gaps", "--output", str(tmp_path / "gap.nc")]) == 0
    gap = gj.open_dataset(tmp_path / "gap.nc")
    assert list(gap.realization.values) == [0, 1, 4, 5]
    assert gap.attrs["realizations"] == 4 and gap.attrs["first_realization"] == 0 and gap.attrs["resumed"] == "false"
    mean = tmp_path / "mean.nc"
    gj.write_netcdf(gj.ensemble_mean(gj.open_dataset(whole)), mean)
    assert "not a dataset of granjax simulate" in refused(tmp_path, capsys, paths[0], mean)


def test_a_sweep_runs_every_parameter_set_at_once(tmp_path, address, capsys):
    single, clustered = tmp_path / "single", tmp_path / "cluster"
    assert main(["run", "S3deltas", "--tiny", "--output", str(single)]) == 0
    capsys.readouterr()
    assert main(["run", "S3deltas", "--tiny", "--cluster", address, "--output", str(clustered)]) == 0
    report = capsys.readouterr().out
    pieces = sorted(path.name for path in (single / "pieces").glob("*.nc"))
    assert len(pieces) == 3 and f"simulating {len(pieces)} piece(s) for S3deltas" in report
    assert report.count("simulating") == 1
    for name in pieces:
        assert_same_bits(gj.open_dataset(single / "pieces" / name), gj.open_dataset(clustered / "pieces" / name))
    assert_same_bits(gj.open_dataset(single / "S3deltas.nc"), gj.open_dataset(clustered / "S3deltas.nc"))


def test_dask_is_imported_only_for_a_cluster():
    code = ("import sys, granjax as gj; gj.enable_x64(); "
            "gj.simulate(gj.StickyGas(), gj.initial_state(1, 20, 20.0, 1), gj.SaveAt((1.0,))); "
            "print('distributed' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
    assert distributed.INSTALL_HINT == "pip install 'granjax[distributed]'"


def test_a_worker_shares_only_its_own_host_between_the_task_slots_there(monkeypatch):
    """_host_share divides this host's cores by the task slots of the workers on
    this host (here 3 of the cluster's 3 + 64), never by the whole cluster's."""
    worker = types.SimpleNamespace(ip="10.0.0.1", state=types.SimpleNamespace(nthreads=1))
    workers = {"a": dict(host="10.0.0.1", nthreads=1), "b": dict(host="10.0.0.1", nthreads=2),
               "c": dict(host="10.0.0.2", nthreads=64)}
    client = types.SimpleNamespace(scheduler_info=lambda: dict(workers=workers))
    fake = types.SimpleNamespace(get_worker=lambda: worker, get_client=lambda: client)
    monkeypatch.setattr(distributed, "_dask", lambda: fake)
    monkeypatch.setattr(distributed, "available_cores", lambda: 12)
    assert distributed._host_share() == 4
    worker.state.nthreads = 6  # a worker with more slots than the host's count
    assert distributed._host_share() == 2
