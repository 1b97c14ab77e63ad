"""Granular gas throughput: the sequential C baseline against granjax, in one run.

Builds benchmarks/c/granular_heap.c with the system ``cc -O2`` into
benchmarks/build/ and, for each scene, times on one core the plain C event
loop (``--code baseline``, binary and 4-ary heap) and the native engine's own
loop (``--code kernel``), then granjax's native engine (and at sigma = inf the
ghost engine, which the auto engine runs there) on one thread (R = 1: the
per-core figure) and on every core (R = 1 per core), then the auto engine's
choice for each ``--realizations``, all on the same interval [warmup_t, warmup_t + t] of
N = L = 20000, r0 0.5. It prints one JSON line per run, then per scene the
ratios against the single-core 4-ary C baseline of this run (and, in
``over_native_one_thread``, against the native engine on one thread): wall-clock
collisions per second (fair only on an otherwise idle machine; each line has
the load average), collisions per CPU second (per core), and the baseline's
wall time per realization over granjax's. Every C run starts from granjax's
own realizations (``start_state``, passed with ``--state``): the rates come
from realization 0, and the wall time per realization of the run on every
core is compared with the baseline's mean over the same realizations, so
both sides simulate the same collisions (to rounding and chaos).

Scenes: ``paper`` (sigma 3, delta 0.001, clustered: t = 100 -> 110; bar: every
core at least 2.4x the baseline), ``inf-early`` (sigma inf, delta 0.004,
t = 0 -> 100), ``inf-late`` (sigma inf, delta 0.004, t = 2000 -> 2300) and
``inf-long`` (sigma inf, delta 0.004, t = 0 -> 8000, the xt and late-time
scenes; bar: wall time per realization on every core at most 1/3.5 of the
baseline's) and ``small-sigma`` (sigma 1/5, delta 0.004, v_e = delta / 100, the
regularized gas of the small-sigma study: t = 300 -> 310). The ghost (island)
engine runs beside the native one wherever it is exact: sigma = inf and an
elastic velocity.

With ``--statistics R`` every sigma = inf scene also runs R realizations of
the native (ordered) and the ghost engine from the scene's start to its end and
prints <rho^2> (boxes of unit length) at the end with its standard error for
each: the bar's "same <rho^2> within 3 standard errors".

    python benchmarks/bench_granular.py [--scenes paper inf-early inf-late] [--realizations 16]
                                        [--statistics R]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
SOURCE = ROOT / "c" / "granular_heap.c"
BINARY = ROOT / "build" / "granular_heap"
CORE = ROOT.parent / "granjax" / "granular" / "native" / "granular_core.h"


def _scene(sigma, delta, warmup_t, t, bar=None, bar_of=None, elastic_velocity=None) -> dict:
    return dict(sigma=sigma, delta=delta, warmup_t=warmup_t, t=t, bar=bar, bar_of=bar_of,
                elastic_velocity=elastic_velocity)


SCENES = {
    "paper": _scene(3.0, 0.001, 100.0, 10.0, bar=2.4, bar_of="over_c_4ary"),
    "inf-early": _scene(math.inf, 0.004, 0.0, 100.0),
    "inf-late": _scene(math.inf, 0.004, 2000.0, 300.0),
    "inf-long": _scene(math.inf, 0.004, 0.0, 8000.0, bar=3.5, bar_of="c_4ary_wall_over_wall_per_realization"),
    "small-sigma": _scene(0.2, 0.004, 300.0, 10.0, elastic_velocity=0.004 / 100),
}
"""Parameters per scene (sigma, delta, the warm-up time and the timed interval t, the
elastic velocity or None); bar: the all-core speed-up over the 4-ary C baseline asked
for, in the output field bar_of (collision rate, or wall time per realization)."""


def build_c() -> Path:
    """cc -O2, rebuilt when a source is newer than the binary."""
    newest = max(SOURCE.stat().st_mtime, CORE.stat().st_mtime)
    if not BINARY.exists() or BINARY.stat().st_mtime < newest:
        BINARY.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["cc", "-O2", "-o", str(BINARY), str(SOURCE), "-lm"], check=True)
    return BINARY


def run_c(code: str, arity: int, scene: dict, args, realization: int = 0) -> dict:
    """One single-core C run of the scene (``code``: baseline or kernel) on
    granjax's realization ``realization``, from the scene's start."""
    from granjax.bench.granular import start_state

    state, _ = start_state(args.n, realization + 1, args.r0, scene["delta"], scene["sigma"], args.seed,
                           warmup_t=scene["warmup_t"] or None, elastic_velocity=scene["elastic_velocity"])
    binary = build_c()
    file = binary.parent / "state.f64"
    np.concatenate([np.asarray(state.position[realization]), np.asarray(state.velocity[realization])]).tofile(file)
    command = [str(binary), "--n", str(args.n), "--state", str(file), "--t", str(scene["t"]),
               "--r0", str(args.r0), "--delta", str(scene["delta"]), "--sigma", str(scene["sigma"]),
               "--elastic-velocity", repr(scene["elastic_velocity"] or 0.0), "--arity", str(arity), "--code", code]
    line = json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)
    return dict(line, warmup_t=scene["warmup_t"], realization=realization, load_average=os.getloadavg()[0])


def statistics(scene: dict, args, realizations: int) -> dict:
    """<rho^2> at the scene's end over ``realizations``, native against ghost."""
    import granjax
    from granjax.bench.granular import start_state

    start, _ = start_state(args.n, realizations, args.r0, scene["delta"], scene["sigma"], args.seed,
                           warmup_t=scene["warmup_t"] or None)
    line = dict(statistics="rho2", t=scene["warmup_t"] + scene["t"], realizations=realizations)
    for engine in (granjax.NativeEngine(), granjax.GhostEngine()):
        gas = granjax.GranularGas(granjax.velocity_dependent(args.r0, scene["delta"], scene["sigma"]), engine=engine)
        final, _ = gas.evolve(start, line["t"])
        rho2 = np.asarray(granjax.measure(final, ("rho2",), args.n)["rho2"]).ravel()
        line[engine.name] = dict(mean=float(rho2.mean()), standard_error=float(rho2.std(ddof=1) / math.sqrt(len(rho2))))
    line["difference_in_standard_errors"] = abs(line["ghost"]["mean"] - line["native"]["mean"]) / math.hypot(
        line["ghost"]["standard_error"], line["native"]["standard_error"])
    return line


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["paper", "inf-early", "inf-late"], choices=sorted(SCENES))
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--realizations", type=int, nargs="*", default=[],
                        help="more realization counts on every core (timed interval scaled by cores / R)")
    parser.add_argument("--r0", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--statistics", type=int, default=0, metavar="R",
                        help="sigma = inf scenes: <rho^2> at the end over R realizations, native against ghost")
    args = parser.parse_args(argv)

    sys.path.insert(0, str(ROOT.parent))
    import granjax
    from granjax.bench.granular import benchmark
    from granjax.resources import available_cores

    granjax.enable_x64()
    cores = available_cores()
    summary = {}
    for name in args.scenes:
        scene = SCENES[name]
        c = {(code, arity): run_c(code, arity, scene, args) for code, arity in
             (("baseline", 4), ("baseline", 2), ("kernel", 2))}
        for line in c.values():
            print(json.dumps(dict(line, scene=name)), flush=True)
        base = c[("baseline", 4)]
        base_wall, base_cpu = base["collisions_per_second"], base["collisions_per_cpu_second"]
        rows = {f"C {code} {arity}-ary, 1 core": c[(code, arity)]["collisions_per_second"] / base_wall
                for code, arity in c}
        # the baseline on every realization of the all-core run, for wall time per realization
        same = [base] + [run_c("baseline", 4, scene, args, r) for r in range(1, cores)]
        for line in same[1:]:
            print(json.dumps(dict(line, scene=name)), flush=True)
        gas = granjax.GranularGas(granjax.velocity_dependent(args.r0, scene["delta"], scene["sigma"]),
                                  elastic_velocity=scene["elastic_velocity"])
        engines = ["native"] + (["ghost"] if granjax.GhostEngine().unsupported(gas) is None else [])
        best = gas.running_engine.name  # what the auto engine runs for this gas
        runs = [(engine, 1, 1, scene["t"], [base]) for engine in engines]
        runs += [(engine, cores, None, scene["t"], same) for engine in engines]
        runs += [(best, r, None, scene["t"] * cores / r, None) for r in args.realizations]
        for engine, realizations, threads, t, baselines in runs:
            line = benchmark(args.n, realizations, t, r0=args.r0, delta=scene["delta"], sigma=scene["sigma"],
                             seed=args.seed, engine=engine, threads=threads,
                             warmup_t=scene["warmup_t"] or None, elastic_velocity=scene["elastic_velocity"])
            if engine == "native" and threads == 1:
                native_one_thread = line["collisions_per_second"]
            line.update(over_native_one_thread=line["collisions_per_second"] / native_one_thread)
            base_per_realization = None if baselines is None else float(
                np.mean([b["wall_seconds"] for b in baselines]))
            line.update(scene=name, over_c_4ary=line["collisions_per_second"] / base_wall,
                        per_cpu_second_over_c_4ary=line["collisions_per_cpu_second"] / base_cpu,
                        wall_seconds_per_realization=line["wall_seconds"] / realizations,
                        c_4ary_wall_seconds_per_realization=base_per_realization,
                        c_4ary_wall_over_wall_per_realization=None if baselines is None
                        else base_per_realization * realizations / line["wall_seconds"])
            if scene["bar"] is not None and threads is None and engine == best:
                line.update(bar=scene["bar"], bar_of=scene["bar_of"],
                            bar_met=line[scene["bar_of"]] >= scene["bar"])
            print(json.dumps(line), flush=True)
            rows[f"{engine}, {line['threads']} threads, R = {realizations}"] = dict(
                wall=line["over_c_4ary"], per_cpu_second=line["per_cpu_second_over_c_4ary"])
        summary[name] = dict(c_4ary_collisions_per_second=base_wall, over_c_4ary=rows)
        if args.statistics > 1 and math.isinf(scene["sigma"]):
            summary[name]["statistics"] = statistics(scene, args, args.statistics)
            print(json.dumps(dict(summary[name]["statistics"], scene=name)), flush=True)
    print(json.dumps(dict(summary=summary)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
