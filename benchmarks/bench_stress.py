"""Numerical stress benchmark of the exact granular engines.

Pushes the engines where the paper could not go (sigma = 1/5 and 1/4,
delta = 1e-4, N up to 2e6) and reports, per case, what it cost and what
rounding did: collisions, wall time, collisions/s, contact predictions
(gap <= 0) per collision, kinetic energy, momentum drift, ring order, exactly
coincident neighbours in the output, the collapse guard's verdict and message,
and NaN. Each case runs in its own subprocess under a wall-clock timeout (a hang
would show as "timeout"); the guard must end runaway cases before that.

Prints one JSON line per case, then a markdown table (docs/stress.md holds a
measured one).

    python benchmarks/bench_stress.py                 # the 20 default cases, ~3-4 min on 2 cores
    python benchmarks/bench_stress.py --cases s5_d001 n2e5 --timeout 120
    python benchmarks/bench_stress.py --list
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import time

# name: (description, parameters). n = L (density 1); t = end time; chunks:
# the run is split into that many equal calls (outputs), each call re-anchors the
# local origins at floor(x) of the absolute positions; guard: "default" or "off"
# (both signals off: a true runaway would then hit the subprocess timeout) or
# "share2" (max_contact_share = 2). LONG_CASES run only when named.
CASES = {
    "paper": ("paper defaults, reference point", dict(n=20000, sigma=3.0, delta=1e-3, t=100.0)),
    "paper_share2": ("paper defaults, max_contact_share 2", dict(n=20000, sigma=3.0, delta=1e-3, t=100.0, guard="share2")),
    "s5_d001": ("sigma 1/5, delta 0.001", dict(n=20000, sigma=0.2, delta=1e-3, t=30.0)),
    "s4_d001": ("sigma 1/4, delta 0.001", dict(n=20000, sigma=0.25, delta=1e-3, t=30.0)),
    "s5_d01": ("sigma 1/5, delta 0.01", dict(n=20000, sigma=0.2, delta=1e-2, t=30.0)),
    "s4_d01": ("sigma 1/4, delta 0.01", dict(n=20000, sigma=0.25, delta=1e-2, t=30.0)),
    "s5_d001_off": ("sigma 1/5, delta 0.001, guard off", dict(n=20000, sigma=0.2, delta=1e-3, t=30.0, guard="off")),
    "s4_d001_off": ("sigma 1/4, delta 0.001, guard off", dict(n=20000, sigma=0.25, delta=1e-3, t=30.0, guard="off")),
    "s4_d001_off_long": ("sigma 1/4, delta 0.001, guard off, t = 60", dict(n=20000, sigma=0.25, delta=1e-3, t=60.0, guard="off")),
    "s3_d1e-4": ("sigma 3, delta 1e-4", dict(n=20000, sigma=3.0, delta=1e-4, t=30.0)),
    "inf_d1e-4": ("sigma inf, delta 1e-4", dict(n=20000, sigma=math.inf, delta=1e-4, t=30.0)),
    "s3_d1e-4_off": ("sigma 3, delta 1e-4, guard off", dict(n=20000, sigma=3.0, delta=1e-4, t=30.0, guard="off")),
    "n2e4": ("paper defaults N = 2e4, t = 10", dict(n=20000, sigma=3.0, delta=1e-3, t=10.0)),
    "n2e5": ("paper defaults N = 2e5, t = 10", dict(n=200000, sigma=3.0, delta=1e-3, t=10.0)),
    "n2e6": ("paper defaults N = 2e6, t = 10", dict(n=2000000, sigma=3.0, delta=1e-3, t=10.0)),
    "n2e6_chunks": ("N = 2e6, t = 10 in 10 calls", dict(n=2000000, sigma=3.0, delta=1e-3, t=10.0, chunks=10)),
    "n2e5_s5": ("sigma 1/5, N = 2e5, t = 10", dict(n=200000, sigma=0.2, delta=1e-3, t=10.0)),
    "n2e6_s5": ("sigma 1/5, N = 2e6, t = 5", dict(n=2000000, sigma=0.2, delta=1e-3, t=5.0)),
    "paper_long": ("paper defaults, t = 1000", dict(n=20000, sigma=3.0, delta=1e-3, t=1000.0)),
    "jax_s5": ("sigma 1/5, jax engine", dict(n=20000, sigma=0.2, delta=1e-3, t=5.0, engine="jax", compare=True)),
    "jax_paper": ("paper defaults, jax engine", dict(n=20000, sigma=3.0, delta=1e-3, t=5.0, engine="jax", compare=True)),
    "jax_n2e5": ("N = 2e5, jax engine, t = 2", dict(n=200000, sigma=3.0, delta=1e-3, t=2.0, engine="jax", compare=True)),
}
LONG_CASES = ("paper_long", "s4_d001_off_long")
DEFAULT_CASES = [name for name in CASES if name not in LONG_CASES]


def run_case(name: str, seed: int) -> dict:
    """Run one case in this process and return its record."""
    from granjax.x64 import enable_x64

    enable_x64()
    import jax
    import numpy as np

    from granjax import CollapseGuard, GranularGas, Status, granular, sticky
    from granjax.observables import box_fields
    from granjax.restitution import velocity_dependent
    from granjax.state import initial_state, kinetic_energy, momentum, ring_order_preserved

    p = dict(r0=0.5, engine="native", chunks=1, guard="default", compare=False) | CASES[name][1]
    guard = dict(default=CollapseGuard(), off=CollapseGuard(max_contact_share=math.inf, max_collision_rate=math.inf, stall_patience=math.inf),
                 share2=CollapseGuard(max_contact_share=2.0))[p["guard"]]
    gas = GranularGas(velocity_dependent(p["r0"], p["delta"], p["sigma"]), engine=granular.ENGINES[p["engine"]](),
                      guard=guard)
    start = initial_state(seed, p["n"], float(p["n"]))
    jax.block_until_ready(start.position)
    record = dict(case=name, description=CASES[name][0], seed=seed,
                  **{k: p[k] for k in ("n", "sigma", "delta", "r0", "t", "engine", "chunks", "guard")})
    if p["engine"] == "jax":  # compile outside the timing: a tiny run with the same shapes
        tic = time.perf_counter()
        jax.block_until_ready(granular.evolve_result(gas, start, 1e-9).state.position)
        record["compile_s"] = round(time.perf_counter() - tic, 2)
    state, collisions, contacts, wall, status, reached = start, 0, 0, 0.0, Status.OK, 0.0
    message = None
    for k in range(1, p["chunks"] + 1):
        tic = time.perf_counter()
        result = granular.evolve_result(gas, state, p["t"] * k / p["chunks"])
        jax.block_until_ready(result.state.position)
        wall += time.perf_counter() - tic
        collisions += int(result.collisions[0])
        contacts += int(result.contact_predictions[0])
        state, status, reached = result.state, Status(int(result.status[0])), float(result.time_reached[0])
        if status != Status.OK:
            message = (f"inelastic collapse ({status.label}) in realization 0 at "
                       f"t = {reached:.6g} after {int(result.collisions[0])} collisions in this call")
            break
    x, v = np.asarray(state.position[0]), np.asarray(state.velocity[0])
    scale = float(np.sum(np.abs(np.asarray(start.velocity[0]))))
    record.update(
        status=status.label, time_reached=reached, collisions=collisions,
        wall_s=round(wall, 3), collisions_per_s=collisions / wall if wall > 0 else None,
        contact_share=contacts / collisions if collisions else 0.0,
        energy_start=float(kinetic_energy(start)[0]), energy=float(kinetic_energy(state)[0]),
        momentum_drift=abs(float(momentum(state)[0]) - float(momentum(start)[0])) / scale,
        order_preserved=bool(ring_order_preserved(state)[0]),
        coincident_neighbours=int(np.sum(np.diff(x) == 0)),
        finite=bool(np.all(np.isfinite(x)) and np.all(np.isfinite(v))),
        guard_message=message)
    # physics check: at t << 1/delta every granular gas follows the sticky gas
    # (<rho^2> joins the sticky curve after t ~ 30 and leaves it at t ~ 1-7 / delta)
    glued, _ = sticky.evolve(start, reached)
    rho2 = lambda s: float(np.mean(np.asarray(box_fields(s, p["n"])[0][0], np.float64) ** 2))
    record.update(energy_sticky=float(kinetic_energy(glued)[0]), rho2=rho2(state), rho2_sticky=rho2(glued))
    if p["compare"]:  # the native engine on the same start and horizon
        other = granular.evolve_result(dataclasses.replace(gas, engine=granular.NativeEngine()), start, p["t"])
        record.update(
            native_collisions=int(other.collisions[0]), native_status=Status(int(other.status[0])).label,
            max_position_difference=float(np.max(np.abs(np.asarray(other.state.position[0]) - x))),
            max_velocity_difference=float(np.max(np.abs(np.asarray(other.state.velocity[0]) - v))))
    return record


def table(records) -> str:
    head = ("| case | N | sigma | delta | t | engine | status (t reached) | collisions | wall s | coll/s "
            "| contact share | E(t) | E / sticky | rho2 / sticky | momentum drift | order | coincident | guard message |")
    rows = [head, "|" + " --- |" * (head.count("|") - 1)]
    for r in records:
        if "status" not in r:
            rows.append(f"| {r['case']} | | | | | | {r.get('error', 'failed')} | | | | | | | | | | | |")
            continue
        rate = f"{r['collisions_per_s']:.2e}" if r["collisions_per_s"] else "-"
        extra = ""
        if "native_collisions" in r:
            extra = (f" (native: {r['native_collisions']} collisions, max dx {r['max_position_difference']:.1e}, "
                     f"max dv {r['max_velocity_difference']:.1e})")
        chunks = f" in {r['chunks']} calls" if r["chunks"] > 1 else ""
        guard = {"off": " guard off", "share2": " share 2"}.get(r["guard"], "")
        rows.append(
            f"| {r['case']} | {r['n']:.0e} | {r['sigma']:g} | {r['delta']:g} | {r['t']:g}{chunks} "
            f"| {r['engine']}{guard} | {r['status']} ({r['time_reached']:.5g}) | {r['collisions']:.3e} "
            f"| {r['wall_s']:.2f} | {rate} | {r['contact_share']:.3g} | {r['energy']:.4g} "
            f"| {r['energy'] / r['energy_sticky']:.3f} | {r['rho2'] / r['rho2_sticky']:.3f} | {r['momentum_drift']:.1e} | {'yes' if r['order_preserved'] and r['finite'] else 'NO'} "
            f"| {r['coincident_neighbours']} | {(r['guard_message'] or '-') + extra} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=DEFAULT_CASES, choices=list(CASES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=120.0, help="wall-clock limit per case (s)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.list:
        for name, (description, params) in CASES.items():
            print(f"{name:14s} {description}: {params}")
        return 0
    if args.child:
        print(json.dumps(run_case(args.child, args.seed)))
        return 0
    records = []
    for name in args.cases:
        command = [sys.executable, os.path.abspath(__file__), "--child", name, "--seed", str(args.seed)]
        tic = time.perf_counter()
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=args.timeout)
            if done.returncode == 0:
                record = json.loads(done.stdout.strip().splitlines()[-1])
            else:
                record = dict(case=name, error=f"failed (rc {done.returncode}): "
                              + (done.stderr.strip().splitlines() or ["?"])[-1][:200])
        except subprocess.TimeoutExpired:
            record = dict(case=name, error=f"timeout after {args.timeout:g} s (hang or too slow)")
        record["process_s"] = round(time.perf_counter() - tic, 2)
        record["load_average"] = os.getloadavg()[0]
        records.append(record)
        print(json.dumps(record), flush=True)
    print()
    print(table(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
