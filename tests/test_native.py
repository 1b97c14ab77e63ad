"""The native (XLA FFI) granular engine against the numpy reference and the jax
engine, its invariants, and the C baseline's heap-independence."""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import granjax
from granjax import CollapseGuard, GranularGas, JaxEngine, NativeEngine, Status, granular
from granjax.granular import native
from granjax.reference import granular as reference
from granjax.state import kinetic_energy, momentum, ring_order_preserved

pytestmark = pytest.mark.skipif(not native.available(),
                                reason=f"native engine unavailable: {native.unavailable_reason()}")

ROOT = Path(__file__).resolve().parent.parent
INF = math.inf


def paper(sigma, delta=0.001):
    return granjax.velocity_dependent(0.5, delta, sigma)


def gas(restitution, engine=NativeEngine(), elastic_tolerance=None, **guard):
    return GranularGas(restitution, elastic_tolerance, engine, CollapseGuard(**guard))


def evolve(state, t, restitution, **options):
    """The granular gas on the native engine (raises on collapse)."""
    return gas(restitution, **options).evolve(state, t)


def run(state, t, restitution, threads=None, **options):
    """The native engine's status per realization."""
    return granular.advance(gas(restitution, NativeEngine(threads), **options), state, t)


def run_jax(state, t, restitution, **options):
    return granular.advance(gas(restitution, JaxEngine(), **options), state, t)


@pytest.mark.parametrize("n", [50, 200, 500])
@pytest.mark.parametrize("sigma", [3.0, INF])
def test_matches_reference(n, sigma):
    state = granjax.initial_state(n, n, float(n), 2)
    restitution = paper(sigma)
    result = run(state, 5.0, restitution)
    assert np.all(np.asarray(result.status) == Status.OK)
    for r in range(2):
        x, v, collisions = reference.evolve(np.asarray(state.position[r]), np.asarray(state.velocity[r]),
                                            float(n), 5.0, restitution)
        assert int(result.collisions[r]) == collisions > 0
        np.testing.assert_allclose(result.state.position[r], x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(result.state.velocity[r], v, rtol=0, atol=1e-9)


@pytest.mark.parametrize("sigma", [3.0, INF])
def test_matches_jax_engine(sigma):
    state = granjax.initial_state(7, 300, 300.0, 3)
    restitution = paper(sigma, delta=0.01)
    ours = run(state, 8.0, restitution)
    theirs = run_jax(state, 8.0, restitution)
    np.testing.assert_array_equal(ours.collisions, theirs.collisions)
    np.testing.assert_array_equal(ours.status, theirs.status)
    np.testing.assert_array_equal(ours.time_reached, theirs.time_reached)
    np.testing.assert_allclose(ours.state.position, theirs.state.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.state.velocity, theirs.state.velocity, rtol=0, atol=1e-9)


def test_auto_engine_resolves_to_native_on_cpu():
    state = granjax.initial_state(1, 100, 100.0, 2)
    auto = granular.advance(GranularGas(paper(3.0)), state, 3.0)
    direct = run(state, 3.0, paper(3.0), threads=1)
    assert auto.engine == direct.engine == "native"
    np.testing.assert_array_equal(auto.collisions, direct.collisions)
    np.testing.assert_array_equal(auto.state.position, direct.state.position)


def test_invariants_over_a_clustering_run():
    state = granjax.initial_state(3, 400, 400.0, 4)
    restitution = paper(3.0)
    p0 = np.asarray(momentum(state))
    energy = np.asarray(kinetic_energy(state))
    for t in (5.0, 20.0, 60.0, 120.0):
        state, collisions = evolve(state, t, restitution)
        assert np.all(np.asarray(state.time) == t)
        assert np.all(np.asarray(ring_order_preserved(state)))
        np.testing.assert_allclose(momentum(state), p0, rtol=0, atol=1e-10)
        now = np.asarray(kinetic_energy(state))
        assert np.all(now <= energy * (1 + 1e-12)) and np.all(collisions > 0)
        energy = now
    assert np.all(energy < 0.2 * np.asarray(kinetic_energy(granjax.initial_state(3, 400, 400.0, 4))))


def test_thread_count_does_not_change_bits():
    state = granjax.initial_state(5, 300, 300.0, 5)
    one = run(state, 30.0, paper(3.0), threads=1)
    three = run(state, 30.0, paper(3.0), threads=3)
    for name in ("collisions", "contact_predictions", "status", "time_reached"):
        np.testing.assert_array_equal(getattr(one, name), getattr(three, name))
    np.testing.assert_array_equal(one.state.position, three.state.position)
    np.testing.assert_array_equal(one.state.velocity, three.state.velocity)


def test_two_particles_across_the_wrap():
    """Elastic pair on a ring of 10: meetings at t = 0.5, then every 5 (across the
    wrap); after an even number of exchanges both are back where they started."""
    state = granjax.state_from_arrays([0.0, 1.0], [1.0, -1.0], 10.0)
    for t, expected in ((0.49, 0), (0.5, 1), (5.49, 1), (5.5, 2), (20.0, 4)):
        end, collisions = evolve(state, t, granjax.elastic())
        assert int(collisions[0]) == expected, t
    np.testing.assert_allclose(end.velocity[0], [1.0, -1.0])
    np.testing.assert_allclose(end.position[0] % 10.0, [0.0, 1.0], atol=1e-12)


def test_stops_exactly_at_t_and_resumes():
    state = granjax.initial_state(2, 200, 200.0, 2)
    half, first = evolve(state, 4.0, paper(INF))
    assert np.all(np.asarray(half.time) == 4.0)
    whole, second = evolve(half, 4.0, paper(INF))
    np.testing.assert_array_equal(second, 0)
    np.testing.assert_array_equal(whole.velocity, half.velocity)


def test_under_jit():
    state = granjax.initial_state(4, 100, 100.0, 2)
    restitution = paper(3.0)
    expected = run(state, 6.0, restitution)
    f = jax.jit(lambda x, v, t0, t1, model, guard: native.ffi_evolve(
        x, v, t0, t1, model, guard, length=100.0, step=False, threads=2))
    model = np.array([0.5, 0.001, 3.0, 0.0])
    x, v, time, collisions, _, status = f(state.position, state.velocity, state.time, np.full(2, 6.0), model,
                                          native.guard_buffer(CollapseGuard()))
    np.testing.assert_array_equal(x, expected.state.position)
    np.testing.assert_array_equal(collisions, expected.collisions)
    np.testing.assert_array_equal(time, 6.0)


def test_collapse_is_reported_not_hung():
    state = granjax.initial_state(0, 50, 50.0, 2)
    with pytest.raises(granjax.InelasticCollapseError) as caught:
        evolve(state, 10.0, granjax.constant(0.05))
    assert caught.value.time < 10.0 and caught.value.collisions > 0
    result = run(state, 10.0, granjax.constant(0.05))
    assert np.all(np.asarray(result.status) != Status.OK)
    assert np.all(np.asarray(result.time_reached) < 10.0)
    assert np.all(np.asarray(ring_order_preserved(result.state)))
    assert np.all(np.isfinite(np.asarray(result.state.position)))


def test_guard_patience_counts_windows_as_the_jax_engine():
    # contact signal only (rate off, so no stall rule): r = 0.05 stops after 20 windows
    state = granjax.initial_state(1, 50, 50.0, 1)
    options = dict(max_collision_rate=INF, window=10_000, patience=20)
    ours = run(state, 10.0, granjax.constant(0.05), **options)
    theirs = run_jax(state, 10.0, granjax.constant(0.05), **options)
    np.testing.assert_array_equal(ours.status, Status.CONTACT_COLLAPSE)
    np.testing.assert_array_equal(ours.collisions, theirs.collisions)
    np.testing.assert_array_equal(ours.time_reached, theirs.time_reached)
    assert int(ours.collisions[0]) >= 20 * 10_000


def test_elastic_tolerance():
    state = granjax.initial_state(6, 200, 200.0, 2)
    end, collisions = evolve(state, 10.0, paper(3.0), elastic_tolerance=1.0)
    assert np.all(collisions > 0)
    np.testing.assert_allclose(kinetic_energy(end), kinetic_energy(state), rtol=1e-12)
    ours = run(state, 5.0, paper(3.0, delta=0.01), elastic_tolerance=1e-2)
    theirs = run_jax(state, 5.0, paper(3.0, delta=0.01), elastic_tolerance=1e-2)
    np.testing.assert_array_equal(ours.collisions, theirs.collisions)
    np.testing.assert_allclose(ours.state.velocity, theirs.state.velocity, rtol=0, atol=1e-9)


def test_bad_input():
    state = granjax.initial_state(0, 20, 20.0, 1)
    with pytest.raises(granjax.InputError):
        evolve(state, -1.0, paper(3.0))
    with pytest.raises(granjax.InputError):
        evolve(state, math.nan, paper(3.0))
    with pytest.raises(granjax.InputError):
        NativeEngine(threads=0)


def _python(code, **env):
    full = dict(os.environ, PYTHONPATH=str(ROOT), **env)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_unavailable_without_compiler(tmp_path):
    code = "from granjax.granular import native; print(native.available(), '|', native.unavailable_reason())"
    out = _python(code, CXX=str(tmp_path / "no-such-compiler"), GRANJAX_CACHE_DIR=str(tmp_path))
    assert out.startswith("False |") and "compiler" in out
    assert _python(code, GRANJAX_NATIVE="0").startswith("False | disabled")


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_c_baseline_heaps_agree(tmp_path):
    binary = tmp_path / "granular_heap"
    subprocess.run(["cc", "-O2", "-o", str(binary), str(ROOT / "benchmarks/c/granular_heap.c"), "-lm"],
                   check=True)
    runs = [json.loads(subprocess.run([str(binary), "--n", "500", "--t", "30", "--arity", str(a),
                                       "--sigma", s], check=True, capture_output=True, text=True).stdout)
            for a in (2, 4) for s in ("3", "inf")]
    assert runs[0]["collisions"] == runs[2]["collisions"] > 0
    assert runs[1]["collisions"] == runs[3]["collisions"] > 0
    assert all(run["status"] == 0 for run in runs)


def test_benchmark_counts_the_timed_interval():
    from granjax.bench.granular import benchmark

    line = benchmark(100, 3, 2.0, engine="native", warmup_t=1.0)
    warm, _ = evolve(granjax.initial_state(0, 100, 100.0, 3), 1.0, paper(3.0))
    _, collisions = evolve(warm, 3.0, paper(3.0))
    assert line["engine"] == "native" and line["t_start"] == 1.0
    assert line["collisions"] == int(np.sum(collisions)) > 0
    assert line["events_per_second"] > 0 and json.dumps(line)

