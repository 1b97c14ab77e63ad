"""`granjax evolve` contract: the npz round trip and one-line errors for bad input."""

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import granjax as gj
from granjax.cli import build_parser, common, main


def write_ic(path, x, v, length, **extra):
    np.savez(path, x=x, v=v, length=length, **extra)
    return str(path)


@pytest.fixture
def ic(tmp_path):
    state = gj.initial_state(3, 40, 40.0, 2)
    return write_ic(tmp_path / "ic.npz", np.asarray(state.position), np.asarray(state.velocity), 40.0), state


def test_sticky_random_initial_condition_through_the_entry_point(tmp_path):
    out = tmp_path / "out.npz"
    proc = subprocess.run(
        [sys.executable, "-m", "granjax", "evolve", "--model", "sticky", "--t", "50", "--n", "30",
         "--length", "30", "--realizations", "3", "--seed", "5", "--output", str(out)],
        capture_output=True, text=True, env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as data:
        assert data["x"].shape == data["v"].shape == data["x0"].shape == data["v0"].shape == (3, 30)
        assert data["collisions"].shape == (3,) and data["collisions"].dtype == np.int64
        assert np.all((data["x"] >= 0) & (data["x"] < 30))
        expected, merges = gj.evolve(gj.StickyGas(), gj.initial_state(5, 30, 30.0, 3), 50.0)
        initial = gj.initial_state(5, 30, 30.0, 3)
        np.testing.assert_array_equal(data["x0"], np.asarray(initial.position))
        np.testing.assert_array_equal(data["v0"], np.asarray(initial.velocity))
        np.testing.assert_allclose(data["x"], np.asarray(expected.wrapped_position()), atol=1e-12)
        np.testing.assert_allclose(data["v"], np.asarray(expected.velocity), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(data["collisions"], np.asarray(merges))


@pytest.mark.parametrize("model, expected_model", [
    (["--model", "sticky"], lambda: gj.StickyGas()),
    (["--model", "granular", "--r0", "0.3", "--delta", "0.01", "--sigma", "inf"],
     lambda: gj.GranularGas(gj.velocity_dependent(0.3, 0.01, np.inf))),
    # the documented defaults: r0 = 0.5, delta = 0.001
    (["--model", "granular", "--sigma", "3", "--engine", "jax"],
     lambda: gj.GranularGas(gj.velocity_dependent(0.5, 0.001, 3.0), engine=gj.JaxEngine())),
])
def test_input_file_round_trip(tmp_path, ic, model, expected_model):
    path, state = ic
    out = tmp_path / "out.npz"
    assert main(["evolve", *model, "--t", "2", "--input", path, "--output", str(out)]) == 0
    with np.load(out) as data:
        assert set(data.files) >= {"x", "v", "collisions"}
        assert "x0" not in data.files
        assert data["x"].shape == (2, 40) and np.all((data["x"] >= 0) & (data["x"] < 40))
        np.testing.assert_allclose(data["v"].sum(axis=1), np.asarray(state.velocity).sum(axis=1), atol=1e-12)
        # the same run in Python, on the state the file holds: the same bits
        args = build_parser().parse_args(["evolve", *model, "--t", "2", "--input", path,
                                                              "--output", str(out)])
        assert common.model_from_args(args).describe() == expected_model().describe()
        expected, collisions = gj.evolve(expected_model(), state, 2.0)
        np.testing.assert_array_equal(data["x"], np.asarray(expected.wrapped_position()))
        np.testing.assert_array_equal(data["v"], np.asarray(expected.velocity))
        np.testing.assert_array_equal(data["collisions"], np.asarray(collisions))
        assert np.all(data["collisions"] > 0)


def bad_inputs(tmp_path):
    x = np.sort(np.random.default_rng(0).uniform(0, 10, (2, 10)), axis=1)
    v = np.random.default_rng(1).normal(size=(2, 10))
    unsorted = x.copy()
    unsorted[1, [2, 3]] = unsorted[1, [3, 2]]
    nan = v.copy()
    nan[0, 4] = np.nan
    outside = x.copy()
    outside[0, -1] = 10.0
    cases = {
        "shape": (write_ic(tmp_path / "shape.npz", x, v[:, :5], 10.0), "same shape"),
        "unsorted": (write_ic(tmp_path / "unsorted.npz", unsorted, v, 10.0), "sorted"),
        "range": (write_ic(tmp_path / "range.npz", outside, v, 10.0), "[0, length)"),
        "nan": (write_ic(tmp_path / "nan.npz", x, nan, 10.0), "NaN"),
        "missing": (str(np.savez(tmp_path / "missing.npz", x=x, v=v) or tmp_path / "missing.npz"), "missing key"),
        "one particle": (write_ic(tmp_path / "one.npz", x[:, :1], v[:, :1], 10.0), "N = 2"),
        "one-dimensional": (write_ic(tmp_path / "flat.npz", x[0], v[0], 10.0), "(R, N)"),
        "no file": (str(tmp_path / "absent.npz"), "no such file"),
    }
    return cases


@pytest.mark.parametrize("case", ["shape", "unsorted", "range", "nan", "missing", "one particle",
                                  "one-dimensional", "no file"])
@pytest.mark.parametrize("model", ["sticky", "granular"])
def test_bad_input_file_is_one_line_and_writes_nothing(tmp_path, capsys, case, model):
    path, message = bad_inputs(tmp_path)[case]
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", model, "--t", "1", "--input", path, "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("granjax: error:") and "\n" not in err and message in err
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--t", "-1", "--n", "10", "--length", "10"], "t must be finite and >= state.time"),
    (["--t", "nan", "--n", "10", "--length", "10"], "t must be finite and >= state.time"),
    (["--t", "1", "--n", "1", "--length", "10"], "N = 2"),
    (["--t", "1"], "initial condition"),
    (["--t", "1", "--n", "10", "--length", "10", "--realizations", "0"], "realization"),
])
def test_bad_arguments_are_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", "sticky", *args, "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("granjax: error:") and "\n" not in err and message in err
    assert not out.exists()


def test_bad_restitution_is_one_line(tmp_path, capsys, ic):
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", "granular", "--r0", "1.5", "--t", "1", "--input", ic[0],
                 "--output", str(out)]) == 2
    assert "r0 must satisfy" in capsys.readouterr().err


def test_bench_sticky_prints_one_json_line(capsys):
    assert main(["bench", "sticky", "--n", "200", "--realizations", "2", "--t", "10"]) == 0
    record = json.loads(capsys.readouterr().out.strip())
    assert {"wall_seconds", "compile_seconds", "particles_per_second"} <= set(record)
    assert (record["n"], record["realizations"], record["t"], record["seed"]) == (200, 2, 10.0, 0)
    assert record["particles_per_second"] == pytest.approx(200 * 2 / record["wall_seconds"], rel=1e-12)
    # the run timed is the sticky gas from seed 0 (the default) on the ring L = N
    _, merges = gj.evolve(gj.StickyGas(), gj.initial_state(0, 200, 200.0, 2), 10.0)
    assert record["merges_mean"] == pytest.approx(float(np.mean(merges)), rel=1e-15)
    assert record["clusters_mean"] == pytest.approx(200 - float(np.mean(merges)), rel=1e-15)


def test_bench_granular_prints_one_json_line(capsys):
    assert main(["bench", "granular", "--n", "100", "--realizations", "2", "--t", "0.5", "--engine", "jax"]) == 0
    record = json.loads(capsys.readouterr().out.strip())
    assert {"events_per_second", "collisions", "wall_seconds", "compile_seconds"} <= set(record)
    assert record["engine"] == "jax" and (record["r0"], record["delta"], record["sigma"]) == (0.5, 0.001, 3.0)
    # the run timed: the documented defaults, seed 0, L = N, from t = 0 to 0.5
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.001, 3.0), engine=gj.JaxEngine())
    _, collisions = gj.evolve(gas, gj.initial_state(0, 100, 100.0, 2), 0.5)
    assert record["collisions"] == int(np.sum(collisions)) > 0
    assert record["events_per_second"] == pytest.approx(record["collisions"] / record["wall_seconds"], rel=1e-12)


def test_input_file_carries_the_tc_memory(tmp_path):
    """last_collision and t of an input file are the TC model's memory, on the
    file's clock: the run from the file is the run from that state."""
    from granjax.cli.common import load_initial_condition

    state = gj.initial_state(3, 60, 60.0, 2)
    rng = np.random.default_rng(0)
    last = np.where(rng.random((2, 60)) < 0.5, -np.inf, 5.0 - 0.01 * rng.random((2, 60)))
    path = tmp_path / "tc.npz"
    np.savez(path, x=np.asarray(state.position), v=np.asarray(state.velocity), length=60.0, t=5.0,
             last_collision=last)
    loaded = load_initial_condition(str(path))
    np.testing.assert_array_equal(np.asarray(loaded.last_collision), last - 5.0)
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", "granular", "--delta", "0.3", "--tc-time", "0.05", "--t", "3",
                 "--input", str(path), "--output", str(out)]) == 0
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.3, 3.0), tc_time=0.05)
    expected, _ = gas.evolve(loaded, 3.0)
    without, _ = gas.evolve(dataclasses.replace(loaded, last_collision=None), 3.0)
    with np.load(out) as data:
        np.testing.assert_array_equal(data["v"], np.asarray(expected.velocity))
        assert not np.array_equal(data["v"], np.asarray(without.velocity))


@pytest.mark.parametrize("last, message", [
    (np.full((2, 60), np.nan), "NaN or later times"), (np.full((2, 60), 5.5), "NaN or later times"),
    (np.zeros((2, 59)), "shape of x"), (np.full((2, 60), "a"), "real numbers"),
])
def test_bad_tc_memory_in_an_input_file_is_refused(tmp_path, capsys, last, message):
    state = gj.initial_state(3, 60, 60.0, 2)
    path = tmp_path / "tc.npz"
    np.savez(path, x=np.asarray(state.position), v=np.asarray(state.velocity), length=60.0, t=5.0,
             last_collision=last)
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", "granular", "--tc-time", "0.05", "--t", "1", "--input", str(path),
                 "--output", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_guard_flags_reach_the_dataset(tmp_path):
    run = ["simulate", "--model", "granular", "--sigma", "inf", "--delta", "0.01", "--n", "40", "--times", "1"]
    attributes = {}
    for name, flags in (("default", []), ("set", ["--guard-window", "500", "--guard-patience", "7",
                                                  "--guard-stall-patience", "inf"])):
        out = tmp_path / f"{name}.nc"
        assert main([*run, *flags, "--output", str(out)]) == 0
        with gj.open_dataset(out) as data:
            attributes[name] = {key: data.attrs[key] for key in ("guard_window", "guard_patience",
                                                                  "guard_stall_patience")}
    assert attributes["default"] == dict(guard_window=100_000, guard_patience=10_000, guard_stall_patience=1e4)
    assert attributes["set"] == dict(guard_window=500, guard_patience=7, guard_stall_patience=np.inf)


def test_bad_guard_flag_is_one_line(tmp_path, capsys):
    out = tmp_path / "out.npz"
    assert main(["evolve", "--model", "granular", "--n", "20", "--t", "1", "--guard-stall-patience", "1.5",
                 "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--guard-stall-patience" in err and "integer >= 1, or inf" in err and "\n" not in err
    assert not out.exists()
