"""What only the native (XLA FFI) granular engine has: agreement with the jax
engine, thread counts, jit, the build, running out of memory, the guard's
window counting, and the C baseline's heap-independence. The hand-computed,
boundary, reference and invariant tests run on it in tests/test_granular.py."""

import json
import math
import os
import re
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
from granjax.resources import available_cores
from granjax.state import kinetic_energy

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
    return granular.evolve_result(gas(restitution, NativeEngine(threads), **options), state, t)


def run_jax(state, t, restitution, **options):
    return granular.evolve_result(gas(restitution, JaxEngine(), **options), state, t)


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
    np.testing.assert_allclose(ours.order_correction, theirs.order_correction, rtol=0, atol=1e-12)


def test_auto_engine_resolves_to_native_on_cpu():
    state = granjax.initial_state(1, 100, 100.0, 2)
    auto = granular.evolve_result(GranularGas(paper(3.0)), state, 3.0)
    direct = run(state, 3.0, paper(3.0), threads=1)
    assert auto.engine == direct.engine == "native"
    np.testing.assert_array_equal(auto.collisions, direct.collisions)
    np.testing.assert_array_equal(auto.state.position, direct.state.position)


def c_enum(name: str) -> list[tuple[str, int | None]]:
    """The members of the C enum ``name`` of granular_ffi.cc in order, each with its explicit value or None."""
    source = (Path(native.__file__).parent / "granular_ffi.cc").read_text()
    body = re.search(rf"enum {name} {{(.*?)}};", source, re.S).group(1)
    members = [item.split("=") for item in re.sub(r"//.*", "", body).split(",") if item.strip()]
    return [(member[0].strip(), int(member[1]) if len(member) > 1 else None) for member in members]


def test_the_law_and_guard_buffers_have_the_layout_the_kernel_reads():
    law = c_enum("gj_law_field")
    assert [member for member, _ in law] == [f"GJ_LAW_{field.upper()}" for field in native.LAW_FIELDS] + [
        "GJ_LAW_FIELDS"]
    guard = c_enum("gj_guard_field")
    assert [member for member, _ in guard] == [f"GJ_GUARD_{field.upper()}" for field in native.GUARD_FIELDS] + [
        "GJ_GUARD_FIELDS"]
    assert all(value is None for _, value in law + guard)  # positions 0, 1, ... in order
    # the Python buffers put each field where its name says
    gas = GranularGas(granjax.velocity_dependent(0.25, 0.125, 2.0), elastic_tolerance=0.5, elastic_velocity=0.75,
                      tc_time=1.5)
    assert dict(zip(native.LAW_FIELDS, np.asarray(native.law_buffer(gas.law)).tolist())) == dict(
        r0=0.25, delta=0.125, sigma=2.0, elastic_tolerance=0.5, elastic_velocity=0.75, tc_time=1.5)
    guard = CollapseGuard(window=7, patience=3, max_contact_share=0.5, max_collision_rate=11.0,
                          contact_rate_floor=13.0, stall_patience=17)
    assert dict(zip(native.GUARD_FIELDS, np.asarray(native.guard_buffer(guard)).tolist())) == dict(
        window=7, patience=3, max_contact_share=0.5, max_collision_rate=11.0, contact_rate_floor=13.0,
        stall_patience=17)
    assert dict(zip(native.LAW_FIELDS, np.asarray(native.law_buffer(GranularGas(granjax.constant(0.5)).law))
                    .tolist()))["elastic_tolerance"] == 0.0  # absent: the neutral value


def test_kernel_modes_agree_with_the_c_enum():
    names = {"ORDERED": "GJ_ORDERED", "ISLANDS": "GJ_ISLANDS", "ORDERED_THEN_ISLANDS": "GJ_ORDERED_THEN_ISLANDS"}
    assert {names[mode.name]: int(mode) for mode in native.KernelMode} == dict(c_enum("gj_mode"))


def test_thread_count_does_not_change_bits():
    state = granjax.initial_state(5, 300, 300.0, 5)
    one = run(state, 30.0, paper(3.0), threads=1)
    three = run(state, 30.0, paper(3.0), threads=3)
    for name in ("collisions", "contact_predictions", "status", "time_reached", "order_correction"):
        np.testing.assert_array_equal(getattr(one, name), getattr(three, name))
    np.testing.assert_array_equal(one.state.position, three.state.position)
    np.testing.assert_array_equal(one.state.velocity, three.state.velocity)


def test_under_jit():
    state = granjax.initial_state(4, 100, 100.0, 2)
    restitution = paper(3.0)
    expected = run(state, 6.0, restitution)
    f = jax.jit(lambda x, v, t0, t1, model, guard, last: native.ffi_evolve(
        x, v, t0, t1, model, guard, last, length=100.0, step=False, threads=2))
    model = np.array([0.5, 0.001, 3.0, 0.0, 0.0, 0.0])
    x, v, time, _, collisions, _, status, correction, islands_from = f(state.position, state.velocity, state.time,
                                                         np.full(2, 6.0), model, native.guard_buffer(CollapseGuard().for_gas(True)),
                                                         np.zeros(1))
    np.testing.assert_array_equal(x, expected.state.position)
    np.testing.assert_array_equal(collisions, expected.collisions)
    np.testing.assert_array_equal(status, Status.OK)
    np.testing.assert_array_equal(correction, expected.order_correction)
    np.testing.assert_array_equal(time, 6.0)
    np.testing.assert_array_equal(islands_from, np.inf)  # the ordered loop throughout


def test_guard_patience_counts_windows_as_the_jax_engine():
    # contact signal only (rate and stall rules off): r = 0.05 stops after 20 windows
    state = granjax.initial_state(1, 50, 50.0, 1)
    options = dict(max_collision_rate=INF, stall_patience=INF, window=10_000, patience=20)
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


C_NO_MEMORY = r"""
#include <stdio.h>
#include "granular_core.h"
int main(void) {
    double x[2] = {0.0, 1.0}, v[2] = {1.0, -1.0};
    gj_law law = {0.5, 0.001, 3.0, 0, 0.0, 0.0, 0.0};
    gj_guard guard = {100000, 100, INFINITY, INFINITY, 0.0, 10};
    /* work space of 2^46 particles (2^52 bytes) exceeds any address space; 2^62 overflows size_t */
    gj_result huge = gj_evolve(4, (int64_t)1 << 46, 10.0, x, v, NULL, 1.0, &law, &guard);
    gj_result overflow = gj_evolve(4, (int64_t)1 << 62, 10.0, x, v, NULL, 1.0, &law, &guard);
    gj_result fine = gj_evolve(4, 2, 10.0, x, v, NULL, 1.0, &law, &guard);
    printf("%d %d %d %lld %.17g %zu %zu %zu\n", huge.status, overflow.status, fine.status,
           (long long)fine.collisions, x[0], gj_work_bytes(1000), gj_work_bytes((int64_t)1 << 62),
           gj_work_bytes(-1));
    return 0;
}
"""


def run_c_program(tmp_path, text: str) -> list[str]:
    """Build the C program ``text`` against the kernel's headers, run it, and
    return the words it prints."""
    source = tmp_path / "program.c"
    source.write_text(text)
    binary = tmp_path / "program"
    subprocess.run(["cc", "-O2", "-ffp-contract=off", "-I", str(Path(native.__file__).parent), "-o", str(binary),
                    str(source), "-lm"], check=True)
    done = subprocess.run([str(binary)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_work_space_that_cannot_be_allocated_is_no_memory_not_a_crash(tmp_path):
    huge, overflow, fine, collisions, x0, per_1000, too_many, negative = run_c_program(tmp_path, C_NO_MEMORY)
    assert int(huge) == int(overflow) == Status.NO_MEMORY and int(fine) == Status.OK
    assert int(collisions) == 1 and float(x0) != 0.0  # the small call ran; the refused ones left x alone
    assert int(per_1000) == 1000 * native.NATIVE_BYTES_PER_PARTICLE + native.THREAD_BYTES
    assert int(too_many) == int(negative) == 0


def test_no_memory_from_the_kernel_ends_a_run_with_a_resource_error(monkeypatch):
    """A realization the kernel reports as NO_MEMORY is a ResourceError of
    evolve, naming the engine and what to change."""
    state = granjax.initial_state(0, 20, 20.0, 2)
    real = native.ffi_evolve

    def out_of_memory(*args, **kwargs):
        *before, status, correction, islands_from = real(*args, **kwargs)
        return *before, status.at[1].set(Status.NO_MEMORY), correction, islands_from

    monkeypatch.setattr(native, "ffi_evolve", out_of_memory)
    with pytest.raises(granjax.ResourceError, match="native engine ran out of memory in realization 1"):
        evolve(state, 1.0, paper(3.0))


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
    runs = {(code, a, s): json.loads(subprocess.run(
        [str(binary), "--n", "500", "--t", "30", "--arity", str(a), "--sigma", s, "--code", code],
        check=True, capture_output=True, text=True).stdout) for code in ("baseline", "kernel") for a in (2, 4)
        for s in ("3", "inf")}
    assert all(run["status"] == 0 and run["collisions"] > 0 for run in runs.values())
    for s in ("3", "inf"):
        for code in ("baseline", "kernel"):
            assert runs[(code, 2, s)]["collisions"] == runs[(code, 4, s)]["collisions"]
    # the kernel's loop (root reuse, row layout) makes the baseline's events: the same
    # count at sigma = inf; at sigma 3 its power path moves r by ~1 ulp
    assert runs[("kernel", 2, "inf")]["collisions"] == runs[("baseline", 2, "inf")]["collisions"]
    assert runs[("kernel", 2, "3")]["collisions"] == pytest.approx(runs[("baseline", 2, "3")]["collisions"], rel=0.02)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_island_probe_follows_the_kernel_and_islands_collide_only_elastically(tmp_path):
    binaries = {}
    for name in ("granular_heap", "island_probe"):
        binaries[name] = tmp_path / name
        subprocess.run(["cc", "-O2", "-o", str(binaries[name]), str(ROOT / f"benchmarks/c/{name}.c"), "-lm"],
                       check=True)
    lines = [json.loads(line) for line in subprocess.run(
        [str(binaries["island_probe"]), "--n", "1000", "--times", "20", "200"],
        check=True, capture_output=True, text=True).stdout.splitlines()]
    kernel = [json.loads(subprocess.run(
        [str(binaries["granular_heap"]), "--n", "1000", "--sigma", "inf", "--delta", "0.004", "--code", "kernel",
         "--warmup-t", str(warmup), "--t", str(t)], check=True, capture_output=True, text=True).stdout)
        for warmup, t in ((0, 20), (20, 180))]
    assert [line["collisions"] for line in lines] == [run["collisions"] for run in kernel]
    for line in lines:
        # a run spanning less than delta keeps its velocity multiset: every collision inside is elastic
        assert line["inside_inelastic"] == 0
        assert line["inside"] + line["boundary"] == line["collisions"]
        assert 0 < line["boundary_inelastic"] <= line["boundary"] and line["islands"] >= 1
    assert lines[1]["inside"] > lines[1]["boundary"] and lines[1]["mean_island_size"] > lines[0]["mean_island_size"]


def test_benchmark_counts_the_timed_interval():
    from granjax.bench.granular import benchmark

    line = benchmark(100, 3, 2.0, engine="native", warmup_t=1.0)
    warm, _ = evolve(granjax.initial_state(0, 100, 100.0, 3), 1.0, paper(3.0))
    _, collisions = evolve(warm, 3.0, paper(3.0))
    assert line["engine"] == "native" and line["t_start"] == 1.0
    assert line["collisions"] == int(np.sum(collisions)) > 0
    assert line["events_per_second"] > 0 and json.dumps(line)
    assert line["collisions_per_second"] == line["events_per_second"]
    assert line["collisions_per_cpu_second"] == line["events_per_cpu_second"] > 0
    assert line["threads"] == available_cores()


def test_benchmark_times_the_regularized_gas_it_is_given():
    """benchmark(elastic_velocity=V) warms and times the gas with r = 1 below V
    (sigma 1/5, delta 0.01, V = delta / 10: most collisions change)."""
    from granjax.bench.granular import benchmark

    law = granjax.velocity_dependent(0.5, 0.01, 0.2)
    line = benchmark(100, 2, 10.0, delta=0.01, sigma=0.2, engine="native", warmup_t=10.0, elastic_velocity=0.001)
    regularized = GranularGas(law, engine=NativeEngine(), elastic_velocity=0.001)
    warm, _ = regularized.evolve(granjax.initial_state(0, 100, 100.0, 2), 10.0)
    _, collisions = regularized.evolve(warm, 20.0)
    _, exact = evolve(warm, 20.0, law)
    assert line["elastic_velocity"] == 0.001 and line["collisions"] == int(np.sum(collisions)) != int(np.sum(exact))


def test_benchmark_reports_the_thread_count_it_ran_with():
    from granjax.bench.granular import benchmark

    one = benchmark(100, 2, 1.0, engine="native", threads=1)
    assert one["engine"] == "native" and one["threads"] == 1 and one["collisions"] > 0
    with pytest.raises(granjax.InputError, match="threads apply to an engine with threads of its own"):
        benchmark(100, 1, 1.0, engine="jax", threads=1)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_benchmark_script_prints_every_ratio_against_its_own_baseline():
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks/bench_granular.py"), "--scenes", "paper", "--n", "300"],
                          capture_output=True, text=True, timeout=600, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    c_lines = [line for line in lines if "program" in line]
    assert {(line["code"], line["heap_arity"]) for line in c_lines} == {("baseline", 4), ("baseline", 2), ("kernel", 2)}
    assert all(line["sample"] == "file" for line in c_lines)
    cores = available_cores()
    assert sorted(line["realization"] for line in c_lines if line["code"] == "baseline" and line["heap_arity"] == 4) \
        == list(range(cores))
    granjax_lines = [line for line in lines if line.get("benchmark") == "granular"]
    assert [line["threads"] for line in granjax_lines] == [1, cores]
    # the C kernel loop on granjax's realization 0 is the native engine's own loop on one thread: same collisions
    kernel = next(line for line in c_lines if line["code"] == "kernel")
    assert kernel["collisions"] == granjax_lines[0]["collisions"]
    assert granjax_lines[1]["bar_of"] == "over_c_4ary" and "bar_met" in granjax_lines[1]
    assert all(line["c_4ary_wall_over_wall_per_realization"] > 0 for line in granjax_lines)
    assert "C baseline 4-ary, 1 core" in lines[-1]["summary"]["paper"]["over_c_4ary"]


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_benchmark_script_runs_the_regularized_gas_in_c_and_in_granjax():
    """The small-sigma scene hands its elastic velocity to the C programs too: the C
    kernel loop on realization 0 makes the native engine's collisions on one thread,
    and the island engine runs beside it (it is exact for this gas)."""
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks/bench_granular.py"), "--scenes", "small-sigma",
                           "--n", "600"], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    c_lines = [line for line in lines if "program" in line]
    assert all(line["elastic_velocity"] == 0.004 / 100 for line in c_lines)
    granjax_lines = [line for line in lines if line.get("benchmark") == "granular"]
    assert [(line["engine"], line["threads"]) for line in granjax_lines][:2] == [("native", 1), ("ghost", 1)]
    kernel = next(line for line in c_lines if line["code"] == "kernel")
    assert kernel["collisions"] == granjax_lines[0]["collisions"] > 0
    # the baseline's own r (libm's exp and pow) applies v_e too: without it the same
    # interval makes ~40x the collisions; its own rounding may part it by chaos, not by 1%
    for line in c_lines:
        if line["code"] == "baseline" and line["realization"] == 0:
            assert abs(line["collisions"] - kernel["collisions"]) <= 0.01 * kernel["collisions"]
    assert granjax_lines[0]["over_native_one_thread"] == 1.0 and granjax_lines[1]["over_native_one_thread"] > 0


C_ELEMENTARY = r"""
#include <stdio.h>
#include "granular_core.h"
int main(void) {
    /* r0, delta, sigma, step, tolerance, v_e, tc: pow's path (sigma 0.2, 1/3), the square roots, squaring */
    const gj_law laws[4] = {{0.5, 0.01, 0.2, 0, 0.0, 0.0, 0.0}, {0.1, 0.004, 1.0 / 3.0, 0, 0.0, 0.0, 0.0},
                            {0.9, 0.01, 0.25, 0, 0.0, 0.0, 0.0}, {0.0, 0.001, 3.0, 0, 0.0, 0.0, 0.0}};
    int i, j;
    for (i = 0; i <= 40000; ++i) {
        const double x = -745.0 + i * (1454.0 / 40000), y = -40.0 * i / 40000;
        printf("e %a %a\ne %a %a\nl %a %a\n", x, gj_exp(x), y, gj_exp(y), exp(x), gj_log(exp(x)));
    }
    for (j = 0; j < 4; ++j)
        for (i = 0; i <= 4000; ++i) {
            const double v = laws[j].delta * 50.0 * i / 4000;
            printf("r%d %a %a\n", j, v, gj_coefficient(&laws[j], gj_saturation(&laws[j]), gj_power_steps(laws[j].sigma), v));
        }
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_kernels_exp_log_and_restitution_are_numpys_bit_for_bit(tmp_path):
    """gj_exp, gj_log and r(v_rel) of the kernel against the same arithmetic in numpy
    (granjax.restitution.elementary_exp / elementary_log on numpy arrays and on Python
    floats, the reference's r): equal bits, so no libm decides a result; exp and log within 1 ulp of a long-double libm."""
    from granjax.reference.granular import coefficient
    from granjax.restitution import PythonFloats, elementary_exp, elementary_log

    words = run_c_program(tmp_path, C_ELEMENTARY)
    rows = {}
    for kind, x, y in zip(words[0::3], words[1::3], words[2::3]):
        rows.setdefault(kind, []).append((float.fromhex(x), float.fromhex(y)))
    for kind, function in (("e", elementary_exp), ("l", elementary_log)):
        x, y = np.array(rows[kind]).T
        np.testing.assert_array_equal(y, function(x, np), err_msg=kind)
        np.testing.assert_array_equal(y, [function(float(a), PythonFloats) for a in x], err_msg=f"{kind} floats")
        if np.finfo(np.longdouble).nmant > 60:
            exact = (np.exp if kind == "e" else np.log)(x.astype(np.longdouble))
            keep = np.isfinite(y) & (y != 0) & (x >= np.finfo(float).tiny)  # log: normal numbers only
            ulps = np.abs((y[keep] - exact[keep]) / np.spacing(y[keep]).astype(np.longdouble))
            assert float(ulps.max()) <= 1.0, (kind, float(ulps.max()))
    for j, (r0, delta, sigma) in enumerate([(0.5, 0.01, 0.2), (0.1, 0.004, 1 / 3), (0.9, 0.01, 0.25),
                                            (0.0, 0.001, 3.0)]):
        v, r = np.array(rows[f"r{j}"]).T
        reference = coefficient(r0, delta, sigma)
        np.testing.assert_array_equal(r, [reference(u) for u in v], err_msg=f"sigma {sigma}")
        assert r[0] == 1.0 and r[-1] < 1.0 and np.all(np.diff(r) <= 0)  # r falls from 1 at v_rel = 0
