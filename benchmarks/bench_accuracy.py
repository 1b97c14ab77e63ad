"""Run time against error: the elastic tolerance and the ensemble size, against the exact engine.

Part 1 (modes). For each parameter set (``paper``: r0 0.5, sigma 3, delta 0.001,
to t = 1000; ``step``: r0 0.5, sigma = inf, delta 0.004, to t = 1/delta = 250;
``sigma3_delta0.004``: r0 0.5, sigma 3, delta 0.004, to t = 1000, where the
tolerance matters most) the same R initial states are evolved by the exact
engine and by every faster mode (``GranularGas(..., elastic_tolerance=eps)``,
eps in 1e-3, 1e-2, 1e-1: a collision with 1 - r < eps is made elastic)
through log-spaced output times, timing ``evolve`` only (wall and CPU seconds of
all threads), and <rho^2>(t), E(x, t) and S_rhorho(k, t) are compared with the
exact run (metrics of :mod:`granjax.accuracy`: ``rho2_errors``,
``distribution_errors``, ``spectrum_errors``; docs/accuracy.md). For sigma = inf every r is 1 or r0, so no
tolerance below 1 - r0 changes anything: the step rows check that the results
are bit-identical.

Part 2 (realizations). Exact engine, paper defaults: the standard error of
<rho^2> at ``--stat-time`` for R = 1, 2, 4, ... against the wall time, the same
at N/2 (to check the 1/sqrt(N) self-averaging of the relative spread), and a
short N = 20000 run that measures collisions per particle to t = 100 and the
events per second of a clustered state; from these, the cost of 1% error bars
on <rho^2>(t = 1000) at the paper's N = 20000 is extrapolated.

Prints one JSON line per run, then markdown tables; writes a PNG (default
benchmarks/results/accuracy.png, not committed) and the JSON lines next to it.

    python benchmarks/bench_accuracy.py                 # N = L = 2000, R = 8: minutes
    python benchmarks/bench_accuracy.py --full          # the paper's N = 20000
    python benchmarks/bench_accuracy.py --n 1000 --realizations 4 --t-max 100 --stat-time 100
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from granjax.accuracy import distribution_errors, output_times, rho2_errors, spectrum_errors, stderr

ROOT = Path(__file__).resolve().parent
TOLERANCES = (None, 1e-3, 1e-2, 1e-1)
PARAMETER_SETS = {
    "paper": dict(r0=0.5, delta=0.001, sigma=3.0, t_max=1000.0),
    "step": dict(r0=0.5, delta=0.004, sigma=math.inf, t_max=250.0),  # t_max = 1 / delta
    # sigma 3, delta 0.004, t = 1000: 36-86% of collisions have 1 - r < 1e-3 .. 0.1, so eps matters here
    "sigma3_delta0.004": dict(r0=0.5, delta=0.004, sigma=3.0, t_max=1000.0),
}


# --------------------------------------------------------------------------- runs

def run_mode(g, n: int, realizations: int, seed: int, params: dict, tolerance, times) -> dict:
    """Evolve R realizations of the paper's initial state through ``times``; time
    evolve only; measure rho2, E, S_rhorho at every time (on the host, numpy)."""
    restitution = g.velocity_dependent(params["r0"], params["delta"], params["sigma"])
    model = g.GranularGas(restitution, elastic_tolerance=tolerance)
    state = g.initial_state(seed, n, float(n), realizations)
    g.evolve(model, state, 1e-3)[1].block_until_ready()  # compile outside the clock
    wall = cpu = 0.0
    collisions = np.zeros(realizations, np.int64)
    out = dict(rho2=[], E=[], S_rhorho=[])
    for t in times:
        began, cpu_began = time.perf_counter(), time.process_time()
        state, counts = g.evolve(model, state, t)
        counts = np.asarray(counts)
        wall += time.perf_counter() - began
        cpu += time.process_time() - cpu_began
        collisions += counts.astype(np.int64)
        measured = g.measure(state, "rho2,E,S_rhorho")
        for name in out:
            out[name].append(np.asarray(measured[name]))
    arrays = {name: np.stack(values, axis=1) for name, values in out.items()}  # (R, T, ...)
    return dict(arrays, wall=wall, cpu=cpu, collisions=collisions)


def mode_name(tolerance) -> str:
    return "exact" if tolerance is None else f"tol {tolerance:g}"


def part_modes(g, args, emit) -> list[dict]:
    rows = []
    for name in args.sets:
        params = dict(PARAMETER_SETS[name])
        if args.t_max is not None:
            params["t_max"] = min(params["t_max"], args.t_max)
        times = output_times(params["t_max"])
        exact = None
        for tolerance in TOLERANCES:
            run = run_mode(g, args.n, args.realizations, args.seed, params, tolerance, times)
            if exact is None:
                exact = run
            line = dict(
                part="modes", set=name, mode=mode_name(tolerance), elastic_tolerance=tolerance,
                n=args.n, realizations=args.realizations, seed=args.seed, r0=params["r0"],
                delta=params["delta"], sigma="inf" if math.isinf(params["sigma"]) else params["sigma"],
                times=times, wall_seconds=run["wall"], cpu_seconds=run["cpu"],
                collisions_per_realization=float(run["collisions"].mean()),
                events_per_cpu_second=float(run["collisions"].sum() / run["cpu"]) if run["cpu"] > 0 else None,
                speedup_wall=exact["wall"] / run["wall"], speedup_cpu=exact["cpu"] / run["cpu"],
                collisions_over_exact=float(run["collisions"].sum() / exact["collisions"].sum()),
                rho2_final_exact=float(exact["rho2"][:, -1].mean()),
                rho2_final=float(run["rho2"][:, -1].mean()),
                rho2_final_stderr=float(stderr(exact["rho2"][:, -1:])[0]),
                bit_identical=all(np.array_equal(run[k], exact[k]) for k in ("rho2", "E", "S_rhorho")),
                rho2=rho2_errors(exact["rho2"], run["rho2"]),
                E=distribution_errors(exact["E"], run["E"]),
                S_rhorho=spectrum_errors(exact["S_rhorho"], run["S_rhorho"]),
                load_average=os.getloadavg()[0],
            )
            emit(line)
            rows.append(line)
    return rows


def _evolve_timed(g, model, state, t):
    began, cpu_began = time.perf_counter(), time.process_time()
    state, counts = g.evolve(model, state, t)
    counts = np.asarray(counts)
    return state, counts, time.perf_counter() - began, time.process_time() - cpu_began


def part_realizations(g, args, emit) -> dict:
    params = PARAMETER_SETS["paper"]
    model = g.GranularGas(g.velocity_dependent(params["r0"], params["delta"], params["sigma"]))
    t = args.stat_time
    rows, spread = [], {}
    for n, counts_r in ((args.n, args.scaling), (args.n // 2, [max(args.scaling)])):
        for r in counts_r:
            state = g.initial_state(args.seed, n, float(n), r)
            g.evolve(model, state, 1e-3)[1].block_until_ready()
            # two calls (to min(100, t), then t): the count at t = 100 corrects the extrapolation
            state, warm, wall, cpu = _evolve_timed(g, model, state, min(100.0, t))
            state, counts, wall2, cpu2 = _evolve_timed(g, model, state, t)
            counts, wall, cpu = counts + warm, wall + wall2, cpu + cpu2
            rho2 = np.asarray(g.measure(state, "rho2")["rho2"])
            mean = float(rho2.mean())
            se = float(stderr(rho2[:, None])[0])
            line = dict(part="realizations", n=n, realizations=r, t=t, seed=args.seed,
                        rho2=mean, rho2_stderr=se if math.isfinite(se) else None,
                        rho2_rel_stderr=se / mean if math.isfinite(se) else None,
                        rho2_rel_std=float(rho2.std(ddof=1) / mean) if r > 1 else None,
                        wall_seconds=wall, cpu_seconds=cpu,
                        collisions_per_realization=float(counts.mean()),
                        collisions_per_particle_at_100=float(warm.mean() / n),
                        events_per_second=float(counts.sum() / wall),
                        events_per_cpu_second=float(counts.sum() / cpu) if cpu > 0 else None,
                        load_average=os.getloadavg()[0])
            emit(line)
            rows.append(line)
        spread[n] = rows[-1]

    # N = 20000: collisions per particle to t = 100 and the clustered-state rate.
    big = args.extrapolate_n
    state = g.initial_state(args.seed, big, float(big), 2)
    g.evolve(model, state, 1e-3)[1].block_until_ready()
    warm_t = min(100.0, t)
    state, warm_counts, warm_wall, warm_cpu = _evolve_timed(g, model, state, warm_t)
    state, counts, wall, cpu = _evolve_timed(g, model, state, warm_t + args.rate_interval)
    probe = dict(part="rate", n=big, realizations=2, t_warm=warm_t,
                 collisions_per_particle_warm=float(warm_counts.mean() / big),
                 warm_wall_seconds=warm_wall, warm_cpu_seconds=warm_cpu,
                 interval=[warm_t, warm_t + args.rate_interval], interval_collisions=int(counts.sum()),
                 events_per_second=float(counts.sum() / wall),
                 events_per_cpu_second=float(counts.sum() / cpu) if cpu > 0 else None,
                 load_average=os.getloadavg()[0])
    emit(probe)

    # Extrapolation to N = big, t = 1000 (or the stat time) at 1% relative stderr.
    small, half = spread[args.n], spread[args.n // 2]
    rel_std_small, rel_std_half = small["rho2_rel_std"], half["rho2_rel_std"]
    # per-particle collisions at t, from N small, corrected by the N = big / N small ratio at warm_t
    small_warm = small["collisions_per_particle_at_100"]
    per_particle = small["collisions_per_realization"] / args.n * probe["collisions_per_particle_warm"] / small_warm
    collisions_big = per_particle * big
    rate_cpu = probe["events_per_cpu_second"]
    cores = os.cpu_count() or 1
    # relative spread ~ N^(-a): a = 1/2 if rho2 self-averages (many clusters per ring),
    # a = 0 if not (the spread at N small carries over); a measured from N and N/2
    # (each std has a relative error ~ 1/sqrt(2 (R - 1)))
    r_max = max(args.scaling)
    measured_a = math.log(rel_std_half / rel_std_small) / math.log(2) if rel_std_half and rel_std_small else None
    a_stderr = math.sqrt(2.0 / (2 * (r_max - 1))) / math.log(2) if r_max > 1 else None
    scenarios = {}
    for label, a in (("self_averaging_a0.5", 0.5), ("measured_a", measured_a), ("no_self_averaging_a0", 0.0)):
        if a is None:
            continue
        a = max(a, 0.0)
        rel_std_big = rel_std_small * (args.n / big) ** a
        needed = max(1, math.ceil((rel_std_big / args.target) ** 2))
        scenarios[label] = dict(
            exponent=a, rho2_rel_std=rel_std_big, realizations=needed,
            cpu_seconds=needed * collisions_big / rate_cpu,
            wall_seconds_idle=needed * collisions_big / rate_cpu / min(cores, needed))
    extrapolation = dict(
        part="extrapolation", n=big, t=t, target_rel_stderr=args.target,
        n_measured=args.n, realizations_measured=r_max,
        rho2_rel_std_at_n=rel_std_small, rho2_rel_std_at_half_n=rel_std_half,
        spread_exponent_measured=measured_a, spread_exponent_stderr=a_stderr,
        collisions_per_particle_small_warm=small_warm,
        collisions_per_realization_extrapolated=collisions_big,
        events_per_cpu_second=rate_cpu, cpu_seconds_per_realization=collisions_big / rate_cpu,
        scenarios=scenarios, cores=cores, device=device(),
    )
    emit(extrapolation)
    return dict(rows=rows, probe=probe, extrapolation=extrapolation)


# --------------------------------------------------------------------------- report

def _fmt(value, digits=2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value == 0:
            return "0"
        if math.isinf(value):
            return "inf"
        return f"{value:.{digits}g}" if abs(value) < 1e-2 or abs(value) >= 1e4 else f"{value:.{digits + 1}g}"
    return str(value)


def modes_table(rows) -> str:
    head = ("| set | mode | wall s | CPU s | speedup (CPU) | collisions/exact | <rho2> rel | "
            "<rho2> /stderr | <rho2> paired z | R to resolve | E L1 | E /stderr | E paired z | "
            "S rel L2 | S /stderr | S paired z | identical |")
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for row in rows:
        lines.append("| " + " | ".join([
            row["set"], row["mode"], _fmt(row["wall_seconds"]), _fmt(row["cpu_seconds"]),
            _fmt(row["speedup_cpu"]), _fmt(row["collisions_over_exact"], 3), _fmt(row["rho2"]["rel"]),
            _fmt(row["rho2"]["over_stderr"]), _fmt(row["rho2"]["paired_z"]), _fmt(row["rho2"]["r_resolve"]),
            _fmt(row["E"]["l1"]), _fmt(row["E"]["over_stderr"]), _fmt(row["E"]["paired_z"]),
            _fmt(row["S_rhorho"]["rel_l2"]), _fmt(row["S_rhorho"]["over_stderr"]),
            _fmt(row["S_rhorho"]["paired_z"]), "yes" if row["bit_identical"] else "no",
        ]) + " |")
    return "\n".join(lines)


def realizations_table(result) -> str:
    lines = ["| N | R | t | <rho2> | stderr | rel stderr | wall s | CPU s | collisions/realization | events/CPU s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in result["rows"]:
        lines.append("| " + " | ".join(str(x) if isinstance(x, int) else _fmt(x) for x in (
            row["n"], row["realizations"], row["t"], row["rho2"], row["rho2_stderr"], row["rho2_rel_stderr"],
            row["wall_seconds"], row["cpu_seconds"], row["collisions_per_realization"],
            row["events_per_cpu_second"])) + " |")
    e, p = result["extrapolation"], result["probe"]
    lines += ["", f"Rate probe: N = {p['n']}, 2 realizations, {p['collisions_per_particle_warm']:.4g} collisions "
              f"per particle to t = {p['t_warm']:g}; interval {p['interval']}: {p['events_per_cpu_second']:.3g} "
              f"events per CPU second ({p['events_per_second']:.3g} per wall second, load {p['load_average']:.1f}).",
              "",
              f"Extrapolation to N = {e['n']}, t = {e['t']:g}, {100 * e['target_rel_stderr']:g}% stderr on <rho2>: "
              f"relative spread of rho2 per realization {e['rho2_rel_std_at_n']:.3g} at N = {e['n_measured']}, "
              f"{e['rho2_rel_std_at_half_n']:.3g} at N/2 (R = {e['realizations_measured']}; spread ~ N^-a with "
              f"a = {_fmt(e['spread_exponent_measured'])} +- {_fmt(e['spread_exponent_stderr'])}); "
              f"{e['collisions_per_realization_extrapolated']:.3g} collisions per realization at "
              f"{e['events_per_cpu_second']:.3g} events per CPU second = {e['cpu_seconds_per_realization']:.3g} CPU s "
              f"each ({e['device']}).", "",
              "| spread exponent a | rel. spread at N = %d | realizations | CPU s | wall s, %d idle cores |" % (
                  e["n"], e["cores"]),
              "| --- | --- | --- | --- | --- |"]
    for label, sc in e["scenarios"].items():
        lines.append(f"| {label}: {sc['exponent']:.2f} | {sc['rho2_rel_std']:.3g} | {sc['realizations']} | "
                     f"{sc['cpu_seconds']:.3g} | {sc['wall_seconds_idle']:.3g} |")
    return "\n".join(lines)


def plot(rows, result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2))
    exact_cpu = {row["set"]: row["cpu_seconds"] for row in rows if row["mode"] == "exact"}
    exact_rel_se = {row["set"]: row["rho2_final_stderr"] / row["rho2_final_exact"]
                    for row in rows if row["mode"] == "exact"}
    metrics = [("rho2", "rel", "max_t |d<rho2>| / <rho2>"), ("E", "l1", "max_t L1 of binned E"),
               ("S_rhorho", "rel_l2", "max_t rel. L2 of binned S")]
    markers = {"exact": "*", "tol 0.001": "o", "tol 0.01": "s", "tol 0.1": "^"}
    colors = {"paper": "C0", "step": "C1", "sigma3_delta0.004": "C2"}
    for ax, (name, key, label) in zip(axes, metrics):
        for row in rows:
            error = row[name][key]
            if row["mode"] == "exact" or error == 0:
                continue
            ax.scatter(error, row["cpu_seconds"] / exact_cpu[row["set"]], marker=markers.get(row["mode"], "x"),
                       color=colors.get(row["set"], "k"), label=f"{row['set']} {row['mode']}")
        ax.axhline(1.0, color="k", ls=":", label="exact engine")
        if name == "rho2":
            for set_name, rel in exact_rel_se.items():
                ax.axvline(rel, color=colors.get(set_name, "k"), ls="--", lw=0.8,
                           label=f"{set_name}: stderr/<rho2> at t_max")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(label)
        ax.set_ylabel("CPU seconds / exact engine's")
    axes[0].legend(fontsize=7)
    if result is not None:
        ax = axes[3]
        own = [r for r in result["rows"] if r["n"] == result["rows"][0]["n"] and r["rho2_rel_stderr"]]
        ax.loglog([r["wall_seconds"] for r in own], [r["rho2_rel_stderr"] for r in own], "o-",
                  label=f"N = {own[0]['n']}, t = {own[0]['t']:g}" if own else None)
        if own:
            first = own[0]
            walls = np.array([r["wall_seconds"] for r in own])
            ax.loglog(walls, first["rho2_rel_stderr"] * np.sqrt(walls / first["wall_seconds"]) ** -1, "k:",
                      label="~ wall^(-1/2)")
        for r in own:
            ax.annotate(f"R={r['realizations']}", (r["wall_seconds"], r["rho2_rel_stderr"]), fontsize=7)
        ax.set_xlabel("wall seconds")
        ax.set_ylabel("relative stderr of <rho2>")
        ax.legend(fontsize=7)
    else:
        axes[3].axis("off")
    fig.suptitle("granjax: run time against error (sigma = inf rows are bit-identical to the exact "
                 "engine and not drawn)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def machine() -> dict:
    import jax

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return dict(part="machine", cpu=cpu, cores=os.cpu_count(), jax=jax.__version__,
                platform=jax.default_backend(), python=platform.python_version(),
                load_average=os.getloadavg()[0], device=device())


def device() -> str:
    """The JAX devices this run used, e.g. "cpu: 2 x cpu"."""
    import jax

    devices = jax.devices()
    return f"{jax.default_backend()}: {len(devices)} x {devices[0].device_kind}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="N = L (default 2000)")
    parser.add_argument("--realizations", type=int, default=8)
    parser.add_argument("--t-max", type=float, default=None,
                        help="cap the output times (default: 1000 for paper, 250 = 1/delta for step)")
    parser.add_argument("--sets", nargs="+", default=list(PARAMETER_SETS), choices=list(PARAMETER_SETS))
    parser.add_argument("--stat-time", type=float, default=1000.0, help="time of the stderr study")
    parser.add_argument("--scaling", type=int, nargs="+", default=[1, 2, 4, 8, 16],
                        help="realization counts of the stderr study (the largest must be >= 2)")
    parser.add_argument("--extrapolate-n", type=int, default=20000)
    parser.add_argument("--rate-interval", type=float, default=5.0)
    parser.add_argument("--target", type=float, default=0.01, help="relative stderr to price")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-modes", action="store_true")
    parser.add_argument("--skip-realizations", action="store_true")
    parser.add_argument("--full", action="store_true", help="the paper's N = L = 20000 (~0.5-1 h on 2 idle cores)")
    parser.add_argument("--output", type=Path, default=ROOT / "results" / "accuracy.png")
    args = parser.parse_args(argv)
    if args.full:
        args.n = 20000
    if not args.skip_realizations and max(args.scaling) < 2:
        parser.error("--scaling needs a realization count >= 2 (the spread needs two realizations)")

    sys.path.insert(0, str(ROOT.parent))
    import granjax as g

    g.enable_x64()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    log = open(args.output.with_suffix(".jsonl"), "w")

    def emit(line):
        text = json.dumps(line)
        print(text, flush=True)
        log.write(text + "\n")
        log.flush()

    began = time.perf_counter()
    emit(dict(machine(), command=" ".join(["python", "benchmarks/bench_accuracy.py", *(argv or sys.argv[1:])])))
    rows = [] if args.skip_modes else part_modes(g, args, emit)
    result = None if args.skip_realizations else part_realizations(g, args, emit)
    emit(dict(part="total", wall_seconds=time.perf_counter() - began))
    if rows:
        print("\n" + modes_table(rows))
    if result is not None:
        print("\n" + realizations_table(result))
    plot(rows, result, args.output)
    print(f"\nplot: {args.output}; JSON lines: {args.output.with_suffix('.jsonl')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
