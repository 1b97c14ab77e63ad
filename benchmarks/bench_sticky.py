"""Sticky gas: a sequential C pool-adjacent-violators pass against granjax, side by side.

Builds benchmarks/c/pav.c with the system ``cc -O2`` into benchmarks/build/ and
times, from the paper's initial condition (L = N) to time t, the C projection of
one realization (one core; for R realizations its time is multiplied by R) and
``granjax.bench.sticky.benchmark`` for the same N and R. Prints one JSON line
per run and one with the ratio granjax / C (bar: <= 2 at N = 1e6, R = 1).
Both take the minimum over repeats; the C code runs before and after granjax
and its better time is used. Wall-clock times are only fair on an idle machine:
each line carries the load average.

    python benchmarks/bench_sticky.py [--cases 1000000x1 20000x64] [--t 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
SOURCE = ROOT / "c" / "pav.c"
BINARY = ROOT / "build" / "pav"


def build_c() -> Path:
    """cc -O2, rebuilt when the source is newer than the binary."""
    if not BINARY.exists() or BINARY.stat().st_mtime < SOURCE.stat().st_mtime:
        BINARY.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["cc", "-O2", "-o", str(BINARY), str(SOURCE), "-lm"], check=True)
    return BINARY


def run_c(n: int, t: float, repeats: int) -> dict:
    command = [str(build_c()), str(n), repr(float(t)), str(repeats)]
    line = json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)
    return dict(line, load_average=os.getloadavg()[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["1000000x1", "20000x64"], metavar="NxR")
    parser.add_argument("--t", type=float, default=100.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    sys.path.insert(0, str(ROOT.parent))
    from granjax.bench.sticky import benchmark
    from granjax.x64 import enable_x64

    enable_x64()
    for case in args.cases:
        n, realizations = (int(part) for part in case.split("x"))
        before = run_c(n, args.t, args.repeats)
        ours = benchmark(n, realizations, args.t, repeats=args.repeats)
        after = run_c(n, args.t, args.repeats)
        c_line = min(before, after, key=lambda line: line["wall_seconds"])
        c_total = c_line["wall_seconds"] * realizations
        print(json.dumps(c_line), flush=True)
        print(json.dumps(dict(ours, engine="granjax")), flush=True)
        print(json.dumps(dict(
            comparison="granjax / c_pav", n=n, realizations=realizations, t=args.t,
            c_wall_seconds=c_total, granjax_wall_seconds=ours["wall_seconds"],
            ratio=ours["wall_seconds"] / c_total,
        )), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
