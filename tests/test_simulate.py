"""granjax.simulate: schema, values, chunking, input checks and the CLI round trip."""

import importlib

import jax
import numpy as np
import pytest
import xarray as xr

from granjax import observables
from granjax import __version__
from granjax.cli import main
from granjax.cli.simulate import parse_times
from granjax.dataset import REFERENCES, open_dataset
from granjax.errors import InputError
from granjax import GranularGas, Output, SaveAt, StickyGas, evolve
from granjax.reference import granular as reference
from granjax.restitution import velocity_dependent
from granjax.state import State, initial_state, state_from_arrays

sim = importlib.import_module("granjax.simulate")
plan_module = importlib.import_module("granjax._plan")

N, R = 12, 3
TIMES = (0.0, 0.5, 2.0)


def assert_same_bits(a: xr.Dataset, b: xr.Dataset) -> None:
    """Same variables, coordinates, dims, dtypes and bytes (NaN payloads included)."""
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        x, y = a[name], b[name]
        assert x.dims == y.dims, name
        assert x.dtype == y.dtype, name
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), name


@pytest.fixture(scope="module")
def state():
    return initial_state(7, N, float(N), R)


@pytest.fixture(scope="module")
def ds(state):
    return sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True))


def test_schema_dims_and_coordinates(ds):
    names = set(observables.ALL) | {"collisions", "position", "velocity"}
    assert set(ds.data_vars) == names
    specs = observables.schema(observables.ALL, N, float(N))
    for name in ds.data_vars:
        extra = specs[name].dims if name in specs else (("particle",) if name in ("position", "velocity") else ())
        assert ds[name].dims == ("realization", "time", *extra), name
        assert ds[name].shape[:2] == (R, len(TIMES))
        assert ds[name].attrs["long_name"] and "units" in ds[name].attrs, name
    for dim in ds.dims:
        assert dim in ds.coords, dim
        assert ds[dim].attrs["long_name"] and ds[dim].attrs["units"], dim
    np.testing.assert_array_equal(ds.realization, np.arange(R))
    np.testing.assert_array_equal(ds.time, TIMES)
    np.testing.assert_array_equal(ds.particle, np.arange(N))
    np.testing.assert_array_equal(ds.x, specs["C_rhorho"].coords["x"])
    assert ds.collisions.dtype == np.int64
    assert np.all(np.diff(ds.collisions, axis=1) >= 0) and np.all(ds.collisions[:, 0] == 0)
    assert np.all((ds.position >= 0) & (ds.position < N))


def test_global_attributes(ds):
    attrs = ds.attrs
    assert attrs["Conventions"] == "CF-1.10"
    assert attrs["title"] and attrs["history"].endswith("granjax.simulate")
    assert f"granjax {__version__} " in attrs["source"] and attrs["granjax_version"] == __version__
    assert attrs["references"] == REFERENCES and "Phys. Rev. E 79, 021303 (2009)" in REFERENCES
    assert attrs["model"] == "sticky"
    assert (attrs["n"], attrs["length"], attrs["realizations"], attrs["boxes"]) == (N, float(N), R, N)
    np.testing.assert_array_equal(attrs["times"], TIMES)
    assert attrs["jax_version"] == jax.__version__ and attrs["jaxlib_version"]
    assert attrs["device"].startswith("cpu") and attrs["x64"] == "true"
    assert attrs["wall_time_s"] > 0 and attrs["save_state"] == "true"
    assert len(attrs["initial_state_sha256"]) == 64 and attrs["first_realization"] == 0


def test_values_are_evolve_then_measure_each_realization(ds, state):
    names = observables.ALL
    current, total = state, 0
    for j, t in enumerate(TIMES):
        current, merges = evolve(StickyGas(), current, t)
        total = total + np.asarray(merges)
        for r in range(R):
            alone = State(current.position[r:r + 1], current.velocity[r:r + 1], current.time[r:r + 1], N)
            for name, value in observables.measure(alone, names).items():
                assert np.asarray(ds[name][r, j]).tobytes() == np.asarray(value[0]).tobytes(), name
        np.testing.assert_array_equal(ds.collisions[:, j], total)
        np.testing.assert_array_equal(ds.position[:, j], current.wrapped_position())
        np.testing.assert_array_equal(ds.velocity[:, j], current.velocity)


def test_realization_chunks_give_the_same_bits(ds, state):
    assert_same_bits(ds, sim.simulate(StickyGas(), state, SaveAt(TIMES, state=True), realization_chunk=2))


def test_a_block_of_realizations_is_the_same_run(ds, state):
    """Rows 1..2 simulated alone, labelled from 1, equal those rows of the whole run."""
    block = state_from_arrays(state.position[1:], state.velocity[1:], state.length)
    part = sim.simulate(StickyGas(), block, SaveAt(TIMES, state=True), first_realization=1)
    assert_same_bits(ds.isel(realization=slice(1, None)), part)
    with pytest.raises(InputError, match="first_realization"):
        sim.simulate(StickyGas(), block, SaveAt(TIMES), first_realization=-1)


def test_granular_chunks_give_the_same_bits():
    model = GranularGas(velocity_dependent(0.5, 0.1, 3.0))
    state = initial_state(3, 8, 8.0, 3)
    saveat = SaveAt((0.5, 1.5), "rho2,kinetic_energy,C_vv", boxes=4)
    whole = sim.simulate(model, state, saveat)
    assert_same_bits(whole, sim.simulate(model, state, saveat, realization_chunk=1))
    assert whole.attrs["model"] == "granular" and whole.attrs["r0"] == 0.5
    assert whole.collisions[:, -1].min() > 0
    # the collisions and rho2 are those of the plain reference loop
    for r in range(3):
        for j, t in enumerate((0.5, 1.5)):
            x, v, collisions = reference.evolve(np.asarray(state.position[r]), np.asarray(state.velocity[r]), 8.0,
                                                t, model.law)
            assert int(whole.collisions[r, j]) == collisions
            rho = np.bincount(np.minimum(np.floor(np.mod(x, 8.0) / 2.0).astype(int), 3), minlength=4)
            np.testing.assert_allclose(whole.rho2[r, j], np.mean(rho**2), rtol=1e-12)
            np.testing.assert_allclose(whole.kinetic_energy[r, j], np.mean(v**2) / 2, rtol=1e-10)


def test_saveat_options_reach_the_dataset(state):
    saveat = SaveAt(TIMES, "rho2,S_rhorho,velocity_histogram", boxes=6, rho_max=4, velocity_max=2.0,
                    velocity_bins=8)
    assert saveat.observables == ("rho2", "S_rhorho", "velocity_histogram") and saveat.times == TIMES
    a = sim.simulate(StickyGas(), state, saveat)
    assert a.sizes["k"] == 4 and a.attrs["rho_max"] == 4
    assert a.sizes["velocity_bin"] == 8 and a.attrs["velocity_max"] == 2.0 and a.attrs["velocity_bins"] == 8
    with pytest.raises(InputError, match="saveat must be"):
        sim.simulate(StickyGas(), state, TIMES)


@pytest.mark.parametrize("saveat, run, message", [
    (dict(times=(1.0, 0.5)), {}, "strictly increasing"),
    (dict(times=(1.0, 1.0)), {}, "strictly increasing"),
    (dict(times=(-1.0, 1.0)), {}, ">= 0"),
    (dict(times=(1.0, np.nan)), {}, "finite"),
    (dict(times=(1.0, np.inf)), {}, "finite"),
    (dict(times=()), {}, "non-empty"),
    (dict(times="abc"), {}, "numbers"),
    (dict(times=(1.0,), boxes=0), {}, "boxes"),
    (dict(times=(1.0,), boxes=2.5), {}, "boxes must be an integer"),
    (dict(times=(1.0,), boxes=16 * N + 1), {}, "16 N"),
    (dict(times=(1.0,), observables="rho2,nope"), {}, "unknown observable"),
    (dict(times=(1.0,), rho_max=-1), {}, "rho_max"),
    (dict(times=(1.0,), velocity_max=0.0), {}, "velocity_max"),
    (dict(times=(1.0,), velocity_bins=0), {}, "velocity_bins"),
    (dict(times=(1.0,)), dict(realization_chunk=0), "realization_chunk"),
    (dict(times=(1.0,)), dict(first_realization=1.5), "first_realization"),
])
def test_bad_input_leaves_files_untouched(tmp_path, state, saveat, run, message):
    out = tmp_path / "out.nc"
    out.write_bytes(b"old")
    with pytest.raises(InputError, match=message):
        sim.simulate(StickyGas(), state, SaveAt(**saveat), **run,
                     output=Output(out, checkpoint=tmp_path / "ck", overwrite=True))
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]


def test_model_and_state_types(state):
    with pytest.raises(InputError, match="model must be"):
        sim.simulate("sticky", state, SaveAt(TIMES))
    with pytest.raises(InputError, match="state must be"):
        sim.simulate(StickyGas(), np.zeros((2, 4)), SaveAt(TIMES))


def test_checkpoint_and_output_must_differ(tmp_path, state):
    with pytest.raises(InputError, match="different paths"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), output=Output(tmp_path / "a.nc", checkpoint=tmp_path / "a.nc"))
    assert list(tmp_path.iterdir()) == []


def test_times_before_the_initial_time():
    later = state_from_arrays(np.arange(4.0), np.zeros(4), 4.0, time=2.0)
    with pytest.raises(InputError, match="initial time 2"):
        sim.simulate(StickyGas(), later, SaveAt((1.0, 3.0)))


def test_existing_output_is_refused_before_computing(tmp_path, state, monkeypatch):
    out = tmp_path / "out.nc"
    out.write_bytes(b"old")
    monkeypatch.setattr(plan_module, "_evolve_chunk", lambda *args: pytest.fail("the engine was called"))
    with pytest.raises(InputError, match="exists"):
        sim.simulate(StickyGas(), state, SaveAt(TIMES), output=Output(out))
    assert out.read_bytes() == b"old"


def test_progress_bar_only_when_asked(state, capsys):
    sim.simulate(StickyGas(), state, SaveAt(TIMES, "rho2"), progress=True, realization_chunk=2)
    err = capsys.readouterr().err
    assert "6/6" in err and "t=2, realizations 2-2" in err
    sim.simulate(StickyGas(), state, SaveAt(TIMES, "rho2"), progress=False)
    sim.simulate(StickyGas(), state, SaveAt(TIMES, "rho2"))  # default: a bar only on a terminal
    assert capsys.readouterr().err == ""


def test_parse_times():
    np.testing.assert_array_equal(parse_times("1,2.5,10"), [1.0, 2.5, 10.0])
    log = parse_times("logspace:1,1000,13")
    assert log.size == 13 and log[0] == 1.0 and log[-1] == 1000.0 and log[3] == pytest.approx(10 ** 0.75)
    np.testing.assert_array_equal(parse_times("linspace:0,2,3"), [0.0, 1.0, 2.0])
    for bad in ("1,x", "geomspace:1,2,3", "logspace:0,10,3", "logspace:1,10", "linspace:1,2,2.5",
                "logspace:1,10,1", "logspace:1,10,inf", "linspace:1,2,1e12", "linspace:0,1,nan", "1,,2"):
        with pytest.raises(InputError, match="--times"):
            parse_times(bad)


def cli(tmp_path, *extra):
    return main(["simulate", "--model", "sticky", "--n", str(N), "--realizations", str(R), "--seed", "7",
                 "--times", "0,0.5,2", "--save-state", "--output", str(tmp_path / "out.nc"), *extra])


def test_cli_round_trip(tmp_path, ds, capsys):
    assert cli(tmp_path, "--realization-chunk", "2", "--no-progress") == 0
    assert "wrote" in capsys.readouterr().out
    back = open_dataset(tmp_path / "out.nc")
    assert_same_bits(ds, back)
    assert back.attrs["seed"] == 7 and back.attrs["times_spec"] == "0,0.5,2"
    assert back.attrs["history"].endswith(
        f"granjax simulate --model sticky --n {N} --realizations {R} --seed 7 --times 0,0.5,2 --observables all "
        f"--save-state --realization-chunk 2 --no-progress --output {tmp_path / 'out.nc'}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]


def test_cli_initial_condition_from_a_file(tmp_path, ds, state):
    ic = tmp_path / "ic.npz"
    np.savez(ic, x=np.asarray(state.position), v=np.asarray(state.velocity), length=float(N))
    out = tmp_path / "file.nc"
    assert main(["simulate", "--model", "sticky", "--input", str(ic), "--times", "0,0.5,2", "--save-state",
                 "--output", str(out)]) == 0
    back = open_dataset(out)
    assert_same_bits(ds, back)
    assert back.attrs["initial_condition"] == f"file {ic}" and "seed" not in back.attrs
    assert "--seed" not in back.attrs["history"] and f"--input {ic}" in back.attrs["history"]


@pytest.mark.parametrize("extra, message", [
    (("--times", "2,1"), "strictly increasing"),
    (("--times", "logspace:1,10"), "--times"),
    (("--boxes", "0"), "boxes"),
    (("--observables", "rho2,bogus"), "unknown observable"),
    ((), "exists"),
])
def test_cli_bad_input_leaves_files_untouched(tmp_path, capsys, monkeypatch, extra, message):
    out = tmp_path / "out.nc"
    out.write_bytes(b"old")
    monkeypatch.setattr(plan_module, "_evolve_chunk", lambda *args: pytest.fail("the engine was called"))
    assert cli(tmp_path, *extra) == 2
    assert message in capsys.readouterr().err
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]
