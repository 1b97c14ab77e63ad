"""The engine abstraction: a new engine is one class and one registration, and
everything that runs an engine (the gas, simulate, the memory check, Dask
workers, the command line, AutoEngine) asks it through the Engine interface."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax import distributed, resources
from granjax.cli import main
from granjax.granular import ENGINES, Engine, EngineResult, Status, engine_named
from granjax.granular.engine import runnable_engines
from granjax.reference import granular as reference

PACKAGE = Path(gj.__file__).resolve().parent
BYTES_PER_PARTICLE = 1000


@dataclasses.dataclass(frozen=True)
class ReferenceEngine(Engine):
    """The plain reference loop as an engine: one realization at a time, on the host."""

    name = "reference"

    def describe(self) -> dict:
        return dict(engine=self.name)

    def work_bytes(self, particles: int, realizations: int) -> int:
        return BYTES_PER_PARTICLE * particles

    def unsupported(self, gas):
        return None if gas is None or not gas.remembers else "it has no collision memory"

    def evolve(self, state, t, gas):
        self.checked(gas)
        rows = [reference.evolve(np.asarray(state.position[r]), np.asarray(state.velocity[r]), state.length,
                                 t - float(state.time[r]), gas.law) for r in range(state.realizations)]
        x, v, collisions = (np.stack(column) for column in zip(*rows))
        time = jnp.full(state.realizations, float(t))
        zeros = jnp.zeros(state.realizations, jnp.int64)
        return EngineResult(gj.State(jnp.asarray(x), jnp.asarray(v), time, state.length), jnp.asarray(collisions),
                            zeros, jnp.full(state.realizations, Status.OK, jnp.int32), time, self.name,
                            jnp.zeros(state.realizations))


@pytest.fixture
def registered(monkeypatch):
    """ReferenceEngine registered for one test."""
    monkeypatch.setitem(ENGINES, ReferenceEngine.name, ReferenceEngine)
    return ReferenceEngine


def test_a_registered_engine_runs_through_simulate_resources_workers_and_the_command_line(registered, tmp_path):
    state = gj.initial_state(2, 60, 60.0, 2)
    law = gj.velocity_dependent(0.5, 0.05, 3.0)
    gas = gj.GranularGas(law, engine=engine_named("reference"))
    ds = gj.simulate(gas, state, gj.SaveAt([1.0, 3.0], "rho2"))
    assert ds.attrs["engine"] == ds.attrs["engine_used"] == "reference"
    for r in range(2):
        for j, t in enumerate((1.0, 3.0)):
            expected = reference.evolve(np.asarray(state.position[r]), np.asarray(state.velocity[r]), 60.0, t, law)
            assert int(ds["collisions"][r, j]) == expected[2] > 0
    run = resources.describe_run(gas, 60, 2, gj.SaveAt([1.0], "rho2"))
    assert resources.estimate(run)["engine work space"] == BYTES_PER_PARTICLE * 60
    assert distributed._on_this_worker(gas, 3) == gas  # no threads of its own: left alone
    assert gas.resolved() == gas and gas.provenance() == dict(engine_used="reference")
    # the command line takes the registered name, and refuses threads for it
    ic = tmp_path / "ic.npz"
    np.savez(ic, x=np.asarray(state.position), v=np.asarray(state.velocity), length=60.0)
    out = tmp_path / "out.npz"
    args = ["evolve", "--model", "granular", "--r0", "0.5", "--delta", "0.05", "--sigma", "3", "--t", "3",
            "--input", str(ic), "--output", str(out)]
    assert main([*args, "--engine", "reference"]) == 0
    with np.load(out) as data:
        np.testing.assert_array_equal(data["collisions"], ds["collisions"][:, 1].values)
    assert main([*args, "--engine", "reference", "--threads", "2"]) == 2


def test_auto_engine_never_picks_an_engine_without_a_preference(registered):
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.05, 3.0))
    assert gas.running_engine.name != "reference" and gas.running_engine.preference > 0
    # it runs this gas (see the test above), yet it is not even a candidate: preference 0 is never chosen
    assert ReferenceEngine.preference == 0 and ReferenceEngine().unsupported(gas) is None
    candidates = runnable_engines(gas)
    assert "reference" not in [engine.name for engine in candidates] and candidates
    assert gas.running_engine.name in [engine.name for engine in candidates]


def test_an_engine_that_cannot_run_a_gas_says_why_and_which_engines_can(registered):
    gas = gj.GranularGas(gj.velocity_dependent(0.5, 0.05, 3.0), tc_time=0.1, engine=ReferenceEngine())
    with pytest.raises(gj.InputError, match=r"reference engine cannot run this gas: it has no collision memory; "
                                            r"use .*(native|jax)"):
        gas.evolve(gj.initial_state(0, 20, 20.0, 1), 1.0)


def test_engine_named_refuses_unknown_names_and_threads_it_cannot_use():
    with pytest.raises(gj.InputError, match="must be one of auto, jax, native, ghost; got 'warp'"):
        engine_named("warp")
    with pytest.raises(gj.InputError, match=r"threads apply to the engines with threads of their own \(native, "
                                            r"ghost\); the jax engine leaves them to XLA"):
        engine_named("jax", 2)
    assert engine_named("ghost", 3) == gj.GhostEngine(threads=3)
    assert engine_named("native") == gj.NativeEngine()


def test_registering_a_second_engine_under_a_taken_name_fails(registered):
    from granjax.granular import register

    @dataclasses.dataclass(frozen=True)
    class Impostor(ReferenceEngine):
        pass

    with pytest.raises(ValueError, match="registered already"):
        register(Impostor)
    with pytest.raises(TypeError, match="only Engine subclasses"):
        register(dict)


def test_no_module_outside_the_engines_names_an_engine():
    """Only the engines' own modules (granjax/granular/) and the public
    re-export (granjax/__init__.py) name an engine class or engine name."""
    names = [kind.__name__ for kind in ENGINES.values()]
    quoted = [name for name in ENGINES if name != "auto"]
    pattern = re.compile(r"\b(" + "|".join(names) + r")\b|[\"'](" + "|".join(quoted) + r")[\"']")
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE)
        if relative.parts[0] == "granular" or relative == Path("__init__.py"):
            continue
        offenders += [f"{relative}:{number}" for number, line in enumerate(path.read_text().splitlines(), 1)
                      if pattern.search(line)]
    assert offenders == []
