"""The collapse guard across the parameter space: healthy runs must reach t,
true collapses (constant r, delta = 0) must stop within their first flagged windows.

    nice -n 10 .venv/bin/python scripts/guard_sweep.py            # reduced: N = 1e3, 5e3 to t = 300 / 100
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --full     # N = 1e3 .. 2e5 to t = 1e4 (hours)
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --full --sizes 1000  # its N = 1000 part
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --stalled  # the 17 runs one stalled window stopped
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --stalled --guard-off 240  # ... and with the guard off

Every case runs one realization on the native engine (one thread) with the
default guard. A run that reaches t is healthy; for those, a second run with
patience 1 says whether any window was flagged at all, and if one was, the
longest streak of flagged windows is found by bisection over the patience (a
run stops at patience p exactly when some streak reaches p; the stall rule
would stop it at any patience, so a healthy run has no stalled window). For a
run that stops, the same patience-1 run gives its first flagged window, and
the report says how many windows later the default guard stopped it.

With ``--guard-off S`` each case that the default guard stops runs again
with the guard switched off, in a child process that advances in 50 equal
steps of time and reports after each; the child is stopped after S seconds of
wall time, and the report gives the last time it reached.

Prints one JSON line per case, then a markdown table.
"""

from __future__ import annotations

import argparse
import multiprocessing
import itertools
import json
import math
import sys
import time

import numpy as np

import granjax as gj
from granjax import granular

REDUCED = dict(r0=(0.1, 0.5, 0.9), delta=(1e-4, 1e-3, 0.05, 0.0), sigma=(0.2, 1.0, 3.0, math.inf),
               n_t=((1000, 300.0), (5000, 100.0)))
FULL = dict(r0=(0.1, 0.3, 0.5, 0.7, 0.9), delta=(1e-4, 1e-3, 4e-3, 0.05, 0.0),
            sigma=(0.2, 0.25, 0.5, 1.0, 3.0, math.inf), n_t=((1000, 1e4), (20000, 1e4), (200000, 1e3)))
# the 17 reduced-sweep runs that one stalled window stopped (stall_patience 1), as (r0, delta, sigma, n, t)
STALLED = ([(r0, delta, 0.2, n, t) for r0 in (0.1, 0.5) for delta in (1e-4, 1e-3, 0.05)
            for n, t in REDUCED["n_t"]]
           + [(r0, 1e-4, 1.0, n, t) for r0 in (0.1, 0.5) for n, t in REDUCED["n_t"]]
           + [(0.1, 1e-4, 3.0, 1000, 300.0)])


def _model(r0, delta, sigma):
    return gj.constant(r0) if delta == 0 else gj.velocity_dependent(r0, delta, sigma)


def advance(model, state, t, **guard):
    gas = gj.GranularGas(model, engine=gj.NativeEngine(threads=1), guard=gj.CollapseGuard(**guard))
    return granular.advance(gas, state, t)


def longest_streak(model, state, t) -> int:
    """The longest run of consecutive flagged windows (1 .. default patience)."""
    low, high = 1, gj.CollapseGuard().patience - 1
    while low < high:
        middle = (low + high + 1) // 2
        stopped = int(advance(model, state, t, patience=middle).status[0]) != gj.Status.OK
        low, high = (middle, high) if stopped else (low, middle - 1)
    return low


def case(r0, delta, sigma, n, t, seed):
    model = _model(r0, delta, sigma)
    state = gj.initial_state(seed, n, float(n), 1)
    started = time.perf_counter()
    result = advance(model, state, t)
    wall = time.perf_counter() - started
    status = gj.Status(int(result.status[0]))
    collisions = int(result.collisions[0])
    record = dict(r0=r0, delta=delta, sigma=sigma if delta else "-", n=n, t=t, seed=seed, status=status.label,
                  time_reached=float(result.time_reached[0]), collisions=collisions,
                  contact_share=int(result.contact_predictions[0]) / max(collisions, 1), wall_s=round(wall, 2),
                  true_collapse=delta == 0)
    first = advance(model, state, t, patience=1)
    flagged = int(first.status[0]) != gj.Status.OK
    record.update(first_flag_time=float(first.time_reached[0]) if flagged else None)
    if status != gj.Status.OK:
        window = gj.CollapseGuard().window
        record.update(windows_after_first_flag=(collisions - int(first.collisions[0])) // window)
    elif flagged:
        record.update(longest_flagged_streak=longest_streak(model, state, t))
    else:
        record.update(longest_flagged_streak=0)
    return record


def _unguarded(r0, delta, sigma, n, t, seed, progress):
    gj.enable_x64()
    np.seterr(all="ignore")
    model = _model(r0, delta, sigma)
    state = gj.initial_state(seed, n, float(n), 1)
    collisions = 0
    for end in np.linspace(0.0, t, 51)[1:]:
        result = advance(model, state, float(end), max_contact_share=math.inf, max_collision_rate=math.inf)
        state, collisions = result.state, collisions + int(result.collisions[0])
        progress.put((float(end), collisions))


def without_guard(r0, delta, sigma, n, t, seed, limit) -> dict:
    """How far the case gets with the guard off in ``limit`` seconds of wall time."""
    context = multiprocessing.get_context("spawn")
    progress = context.Queue()
    child = context.Process(target=_unguarded, args=(r0, delta, sigma, n, t, seed, progress), daemon=True)
    started = time.perf_counter()
    child.start()
    child.join(limit)
    wall = time.perf_counter() - started
    finished = not child.is_alive()
    if not finished:
        child.terminate()
        child.join()
    reached, collisions = 0.0, 0
    while not progress.empty():
        reached, collisions = progress.get()
    return dict(unguarded_time_reached=reached, unguarded_collisions=collisions,
                unguarded_reached_t=finished and reached == t, unguarded_wall_s=round(wall, 1))


def table(records) -> str:
    rows = ["| r0 | delta | sigma | N | t | status | t reached | collisions | contacts / collision | "
            "first flagged window at t | flagged streak (healthy) / windows after first flag (stopped) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        last = r.get("windows_after_first_flag", r.get("longest_flagged_streak"))
        first = "-" if r["first_flag_time"] is None else f"{r['first_flag_time']:.4g}"
        rows.append(f"| {r['r0']} | {r['delta']:g} | {r['sigma']} | {r['n']} | {r['t']:g} | {r['status']} | "
                    f"{r['time_reached']:.4g} | {r['collisions']:.3g} | {r['contact_share']:.3f} | {first} | {last} |")
    return "\n".join(rows)


def summary(records) -> str:
    healthy = [r for r in records if not r["true_collapse"]]
    collapses = [r for r in records if r["true_collapse"]]
    stopped_healthy = [r for r in healthy if r["status"] != "ok"]
    missed = [r for r in collapses if r["status"] == "ok"]
    late = [r for r in collapses if r.get("windows_after_first_flag", 0) > 0]
    streak = max((r["longest_flagged_streak"] for r in healthy if r["status"] == "ok"), default=0)
    return (f"{len(healthy)} runs with r -> 1 at small v_rel: {len(stopped_healthy)} stopped; longest streak of "
            f"flagged windows {streak} (patience {gj.CollapseGuard().patience}). {len(collapses)} constant-r runs "
            f"(delta = 0): {len(missed)} not stopped, {len(late)} stopped after their first flagged window, "
            f"the others at it.")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true", help="the full sweep (hours)")
    parser.add_argument("--stalled", action="store_true",
                        help="only the 17 reduced-sweep runs that a single stalled window stopped")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sizes", type=int, nargs="+", default=None, metavar="N",
                        help="only the grid's cases with these N")
    parser.add_argument("--guard-off", type=float, default=None, metavar="S",
                        help="rerun each stopped case with the guard off, for at most S seconds of wall time")
    args = parser.parse_args(argv)
    gj.enable_x64()
    grid = FULL if args.full else REDUCED
    cases = STALLED if args.stalled else [
        (r0, delta, sigma, n, t) for (n, t), r0, delta in itertools.product(grid["n_t"], grid["r0"], grid["delta"])
        for sigma in (grid["sigma"] if delta else (None,))]
    if args.sizes is not None:
        cases = [c for c in cases if c[3] in args.sizes]
    records = []
    for r0, delta, sigma, n, t in cases:
        record = case(r0, delta, sigma, n, t, args.seed)
        if args.guard_off is not None and record["status"] != "ok":
            record.update(without_guard(r0, delta, sigma, n, t, args.seed, args.guard_off))
        records.append(record)
        print(json.dumps(record), flush=True)
    print(table(records))
    print(summary(records))
    unguarded = [r for r in records if "unguarded_time_reached" in r]
    if unguarded:
        print("\n| r0 | delta | sigma | N | t | guard stops at t | guard off: t reached | collisions | wall s |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in unguarded:
            print(f"| {r['r0']} | {r['delta']:g} | {r['sigma']} | {r['n']} | {r['t']:g} | {r['time_reached']:.4g} | "
                  f"{r['unguarded_time_reached']:.4g}{'' if r['unguarded_reached_t'] else ' (stopped)'} | "
                  f"{r['unguarded_collisions']:.3g} | {r['unguarded_wall_s']} |")
    return 0 if all((r["status"] == "ok") != r["true_collapse"] for r in records) else 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
