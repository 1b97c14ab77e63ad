"""Granular gas throughput: sequential C baselines against granjax, in one run.

Builds benchmarks/c/granular_heap.c with the system ``cc -O2`` into
benchmarks/build/, times the C code (binary and 4-ary heap, one core, one
realization) and granjax (each engine, R realizations, every core: the native
engine's threads, or one XLA host device per core for the jax engine) on the
same interval [warmup_t, warmup_t + t] of the paper's defaults (N = 20000,
r0 0.5, delta 0.001, sigma 3), and prints one JSON line per run, then the
ratios against two bars: at least 0.5x the binary-heap C, and at least 1x the
4-ary-heap C on one core, using every core. Wall-clock rates are only fair
on an otherwise idle machine; each line also has CPU-second rates and the load
average.

    python benchmarks/bench_granular.py [--engines native jax] [--realizations 1 16 64 256]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

ROOT = Path(__file__).resolve().parent
SOURCE = ROOT / "c" / "granular_heap.c"
BINARY = ROOT / "build" / "granular_heap"
CORE = ROOT.parent / "granjax" / "granular" / "native" / "granular_core.h"
# Timed interval per R: about 1e7 collisions per realization-set at t ~ 100.
INTERVALS = {1: 10.0, 2: 5.0, 16: 2.0, 64: 1.0, 256: 0.5}


def build_c() -> Path:
    """cc -O2, rebuilt when a source is newer than the binary."""
    newest = max(SOURCE.stat().st_mtime, CORE.stat().st_mtime)
    if not BINARY.exists() or BINARY.stat().st_mtime < newest:
        BINARY.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["cc", "-O2", "-o", str(BINARY), str(SOURCE), "-lm"], check=True)
    return BINARY


def run_c(arity: int, args) -> dict:
    command = [str(build_c()), "--n", str(args.n), "--seed", str(args.seed), "--t", str(args.c_t),
               "--warmup-t", str(args.warmup_t), "--r0", str(args.r0), "--delta", str(args.delta),
               "--sigma", str(args.sigma), "--arity", str(arity)]
    line = json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)
    return dict(line, load_average=os.getloadavg()[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--realizations", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--engines", nargs="+", default=["native", "jax"])
    parser.add_argument("--warmup-t", type=float, default=100.0)
    parser.add_argument("--c-t", type=float, default=10.0, help="timed interval of the C runs")
    parser.add_argument("--interval-scale", type=float, default=1.0,
                        help="multiply the per-R timed intervals (INTERVALS) by this")
    parser.add_argument("--r0", type=float, default=0.5)
    parser.add_argument("--delta", type=float, default=0.001)
    parser.add_argument("--sigma", type=float, default=3.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    sys.path.insert(0, str(ROOT.parent))
    import granjax
    from granjax.bench.granular import benchmark

    granjax.enable_x64()
    c = {arity: run_c(arity, args) for arity in (2, 4)}
    for line in c.values():
        print(json.dumps(line), flush=True)
    binary, quaternary = (c[a]["collisions_per_second"] for a in (2, 4))
    quaternary_cpu = c[4]["collisions_per_cpu_second"]
    summary = dict(c_binary=binary, c_4ary=quaternary, c_4ary_over_binary=quaternary / binary)
    for engine in args.engines:
        for r in args.realizations:
            t = INTERVALS.get(r, 10.0 / r**0.5) * args.interval_scale
            line = benchmark(args.n, r, t, r0=args.r0, delta=args.delta, sigma=args.sigma,
                             seed=args.seed, engine=engine, warmup_t=args.warmup_t)
            rate = line["events_per_second"]
            line.update(over_c_binary=rate / binary, over_c_4ary=rate / quaternary,
                        per_cpu_second_over_c_4ary=line["events_per_cpu_second"] / quaternary_cpu,
                        half_binary_c_bar_met=rate >= 0.5 * binary, single_core_4ary_c_bar_met=rate >= quaternary)
            print(json.dumps(line), flush=True)
            summary[f"{line['engine']}_R{r}"] = rate
    print(json.dumps(dict(summary=summary)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
