"""The collapse guard across the parameter space: no healthy run stopped, every
true collapse (constant r, delta = 0) stopped within its first flagged windows.

    nice -n 10 .venv/bin/python scripts/guard_sweep.py            # reduced: N = 1e3, 5e3 to t = 300 / 100
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --full     # N = 1e3 .. 2e5 to t = 1e4 (days)
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --full --sizes 1000  # its N = 1000 part
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --stalled  # 17 strongly inelastic cases of the reduced grid
    nice -n 10 .venv/bin/python scripts/guard_sweep.py --paper-size --budget 60  # N = 20000 to t = 100

Every case runs one realization on the native engine (one thread) with the
default guard, in a child process that advances in 50 equal steps of time and
reports after each. A case ends in one of three ways: it reaches t ("ok"), the
guard stops it (its status), or it is still advancing when its wall budget
(``--budget S``) runs out ("running"): a cost, not a stop. With r -> 1 at small
v_rel (delta > 0) a run is healthy and must never be stopped; with constant r
it collapses and must be stopped.

For a case the guard stops, a run with patience 1 and stall_patience 1 gives
its first flagged window, and the report says how many windows later the
default guard stopped it. For a healthy case that reaches t with a flagged or
stalled window, a rerun with the short patiences of a gas that can collapse
(5 stalled, 100 flagged windows) says whether those would have stopped it.

Prints one JSON line per case, then a markdown table and a summary.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import multiprocessing
import queue
import sys
import time

import numpy as np

import granjax as gj
from granjax import granular

REDUCED = dict(r0=(0.1, 0.5, 0.9), delta=(1e-4, 1e-3, 0.05, 0.0), sigma=(0.2, 1.0, 3.0, math.inf),
               n_t=((1000, 300.0), (5000, 100.0)))
FULL = dict(r0=(0.1, 0.3, 0.5, 0.7, 0.9), delta=(1e-4, 1e-3, 4e-3, 0.05, 0.0),
            sigma=(0.2, 0.25, 0.5, 1.0, 3.0, math.inf), n_t=((1000, 1e4), (20000, 1e4), (200000, 1e3)))
PAPER_SIZE = dict(REDUCED, delta=(1e-4, 1e-3, 4e-3, 0.05, 0.0), n_t=((20000, 100.0),))
# the reduced-grid cases with the longest cascades (sigma 1/5 at r0 <= 0.5, sigma 1 and 3 at delta 1e-4),
# as (r0, delta, sigma, n, t)
STALLED = ([(r0, delta, 0.2, n, t) for r0 in (0.1, 0.5) for delta in (1e-4, 1e-3, 0.05)
            for n, t in REDUCED["n_t"]]
           + [(r0, 1e-4, 1.0, n, t) for r0 in (0.1, 0.5) for n, t in REDUCED["n_t"]]
           + [(0.1, 1e-4, 3.0, 1000, 300.0)])
STEPS = 50


def _model(r0, delta, sigma):
    return gj.constant(r0) if delta == 0 else gj.velocity_dependent(r0, delta, sigma)


def _gas(r0, delta, sigma, **guard):
    return gj.GranularGas(_model(r0, delta, sigma), engine=gj.NativeEngine(threads=1), guard=gj.CollapseGuard(**guard))


def _in_steps(r0, delta, sigma, n, t, seed, guard, progress):
    gj.enable_x64()
    np.seterr(all="ignore")
    gas = _gas(r0, delta, sigma, **guard)
    state = gj.initial_state(seed, n, float(n), 1)
    collisions = contacts = 0
    for end in np.linspace(0.0, t, STEPS + 1)[1:]:
        result = granular.evolve_result(gas, state, float(end))
        state = result.state
        collisions += int(result.collisions[0])
        contacts += int(result.contact_predictions[0])
        status = int(result.status[0])
        progress.put((float(result.time_reached[0]), collisions, contacts, status))
        if status != gj.Status.OK:
            return


def budgeted(r0, delta, sigma, n, t, seed, budget, **guard) -> dict:
    """The case run in steps in a child process for at most ``budget`` seconds of wall time."""
    context = multiprocessing.get_context("spawn")
    progress = context.Queue()
    child = context.Process(target=_in_steps, args=(r0, delta, sigma, n, t, seed, guard, progress), daemon=True)
    started = time.perf_counter()
    child.start()
    reached, collisions, contacts, status = 0.0, 0, 0, gj.Status.OK
    while child.is_alive() or not progress.empty():
        if time.perf_counter() - started > budget:
            break
        try:
            reached, collisions, contacts, status = progress.get(timeout=0.5)
        except queue.Empty:
            continue
    wall = time.perf_counter() - started
    running = child.is_alive()
    if running:
        child.terminate()
    child.join()
    status = gj.Status(status)
    if status != gj.Status.OK:
        ending = status.label
    else:
        ending = "ok" if reached == t else "running" if running else f"failed (exit code {child.exitcode})"
    return dict(status=ending, time_reached=reached, collisions=collisions,
                contact_share=contacts / max(collisions, 1), wall_s=round(wall, 1))


def _stops(r0, delta, sigma, n, t, seed, **guard) -> tuple[bool, int]:
    result = granular.evolve_result(_gas(r0, delta, sigma, **guard), gj.initial_state(seed, n, float(n), 1), t)
    return int(result.status[0]) != gj.Status.OK, int(result.collisions[0])


def short_patiences_stop(r0, delta, sigma, n, t, seed) -> bool:
    """Whether the patiences of a gas that can collapse (5 stalled, 100 flagged windows) stop the case."""
    stall_patience, patience = gj.granular.COLLAPSE_PATIENCE
    return _stops(r0, delta, sigma, n, t, seed, patience=patience, stall_patience=stall_patience)[0]


def case(r0, delta, sigma, n, t, seed, budget) -> dict:
    record = dict(r0=r0, delta=delta, sigma=sigma if delta else "-", n=n, t=t, seed=seed, true_collapse=delta == 0)
    record.update(budgeted(r0, delta, sigma, n, t, seed, budget))
    if record["status"] == "running":
        return record
    flagged, first = _stops(r0, delta, sigma, n, t, seed, patience=1, stall_patience=1)
    record.update(first_flag_collisions=first if flagged else None)
    if record["status"] != "ok":
        record.update(windows_after_first_flag=(record["collisions"] - first) // gj.CollapseGuard().window)
    else:
        record.update(short_patiences_stop=flagged and short_patiences_stop(r0, delta, sigma, n, t, seed))
    return record


def table(records) -> str:
    rows = ["| r0 | delta | sigma | N | t | ending | t reached | collisions | contacts / collision | wall s | "
            "ok: stopped by the short patiences? / stopped: windows after the first flagged |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        last = r.get("windows_after_first_flag", {True: "yes", False: "no"}.get(r.get("short_patiences_stop"), "-"))
        rows.append(f"| {r['r0']} | {r['delta']:g} | {r['sigma']} | {r['n']} | {r['t']:g} | {r['status']} | "
                    f"{r['time_reached']:.4g} | {r['collisions']:.3g} | {r['contact_share']:.3f} | {r['wall_s']} | "
                    f"{last} |")
    return "\n".join(rows)


def summary(records) -> str:
    healthy = [r for r in records if not r["true_collapse"]]
    collapses = [r for r in records if r["true_collapse"]]
    count = lambda rows, ending: sum(r["status"] == ending for r in rows)
    stopped_healthy = [r for r in healthy if r["status"] not in ("ok", "running")]
    missed = [r for r in collapses if r["status"] in ("ok", "running") or r["status"].startswith("failed")]
    late = [r for r in collapses if r.get("windows_after_first_flag", 0) > 0]
    rescued = sum(bool(r.get("short_patiences_stop")) for r in healthy if r["status"] == "ok")
    return (f"{len(healthy)} runs with r -> 1 at small v_rel: {len(stopped_healthy)} stopped, {count(healthy, 'ok')} "
            f"reached t ({rescued} of them stopped by the short patiences of a gas that can collapse), "
            f"{count(healthy, 'running')} still advancing at their wall budget. "
            f"{len(collapses)} constant-r runs (delta = 0): {len(missed)} not stopped, {len(late)} stopped after "
            f"their first flagged window, the others at it.")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    grids = parser.add_mutually_exclusive_group()
    grids.add_argument("--full", action="store_true", help="the full sweep (days)")
    grids.add_argument("--paper-size", action="store_true", help="the reduced grid with delta 4e-3 at N = 20000, t = 100")
    parser.add_argument("--stalled", action="store_true",
                        help="only the 17 reduced-grid cases with the longest cascades")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sizes", type=int, nargs="+", default=None, metavar="N",
                        help="only the grid's cases with these N")
    parser.add_argument("--budget", type=float, default=120.0, metavar="S",
                        help="wall seconds per case before it is reported as still running (default 120)")
    args = parser.parse_args(argv)
    gj.enable_x64()
    grid = FULL if args.full else PAPER_SIZE if args.paper_size else REDUCED
    cases = STALLED if args.stalled else [
        (r0, delta, sigma, n, t) for (n, t), r0, delta in itertools.product(grid["n_t"], grid["r0"], grid["delta"])
        for sigma in (grid["sigma"] if delta else (None,))]
    if args.sizes is not None:
        cases = [c for c in cases if c[3] in args.sizes]
    records = []
    for r0, delta, sigma, n, t in cases:
        record = case(r0, delta, sigma, n, t, args.seed, args.budget)
        records.append(record)
        print(json.dumps(record), flush=True)
    print(table(records))
    print(summary(records))
    stopped = lambda r: r["status"] in {status.label for status in gj.Status if status != gj.Status.OK}
    decided = lambda r: stopped(r) if r["true_collapse"] else r["status"] in ("ok", "running")
    return 0 if all(decided(r) for r in records) else 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
