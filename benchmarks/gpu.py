"""GPU throughput of the pure-JAX granular engine against the single-core C
baseline, and its bit-identity between GPU and CPU, in one run of a few minutes.

Run on the GPU machine from the repository root; it installs nothing and runs
granjax from this source tree (PYTHONPATH), needing python3 with jax and numpy,
cc for the C baseline and c++ for the native engine::

    bash benchmarks/gpu.sh                # GRANJAX_GPU_BUDGET_S=480 by default

It prints one JSON line per step or measurement, in this order (also appended
to $OUT/gpu.jsonl when OUT is set); each step is guarded by the time budget and
by its own try/except, so a failure costs only its own line:

- ``card``: nvidia-smi, jax.devices(), the jax version, and which optional
  modules (xarray, netCDF4, tqdm, matplotlib) are importable.
- ``c_4ary``: the C 4-ary-heap code on one core, through
  benchmarks/bench_granular.py (its ``run_c``, built by its ``build_c``), over
  [100, 110] at N = L = 20000, paper defaults (r0 0.5, delta 0.001, sigma 3).
- ``warm_state``: four realizations evolved to t = 100 on the CPU
  (``granjax evolve --engine native``; the jax engine where native fails): the
  clustered state the GPU runs start from. The jax engine advances each
  realization one event at a time, so warming up on the GPU would take minutes.
- ``gpu_jax``, R = 64, 256, 1024, 4096: the jax engine with its default options
  (portable_math) on the default JAX device, called through granjax's Python
  API (State, GranularGas, evolve), timed over [100, 100 + dt] with the four
  warm rows repeated to fill R (as ``granjax bench granular --warmup-t`` does).
  One subprocess per R; compilation is excluded and reported; dt doubles from
  0.01 until one run takes at least 4 s, and that run is the measurement.
  Fields as the bench's, plus the device's memory_stats() (peak_bytes_in_use,
  bytes_limit).
- ``bit_identity``: ``granjax evolve --engine jax`` on the GPU and in a
  JAX_PLATFORMS=cpu subprocess from the same initial states (N = 2000, R = 8),
  over [0, 2] from the paper's random start and over [100, 101] from a state
  at t = 100 made once on the CPU (rows rotated to start at the smallest
  position, given to both as --input): identical collision counts and bits?
- ``native_cpu``: ``granjax bench granular --engine native`` on every CPU core
  (a JAX_PLATFORMS=cpu subprocess).
- ``gpu_jax``, R = 8192, 16384, ...: doubling until GPU memory runs out (or a
  run would need more than bytes_limit) or the budget is spent.
- ``ratio``: the best GPU rate over the C 4-ary rate (the bar: >= 20x).

The granjax package imports xarray and tqdm at module level although
``bench`` and ``evolve`` never use them; where they (or netCDF4, matplotlib)
are missing, the subprocesses get inert stand-in modules, so jax and numpy
suffice. On a machine without a GPU, a dry run checks every step in about a
minute (CPU only; N = 2000, R = 2, 4, 8, short intervals)::

    python benchmarks/gpu.py --dry-run    # or: bash benchmarks/gpu.sh --dry-run
"""

from __future__ import annotations

import argparse
import importlib.abc
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OPTIONAL = ("xarray", "netCDF4", "tqdm", "matplotlib")
PAPER = dict(r0=0.5, delta=0.001, sigma=3.0)

FULL = dict(
    n=20000, warmup_t=100.0, distinct=4, seed=0,
    sweep=[64, 256, 1024, 4096], max_realizations=1 << 20, target_s=8.0,
    compile_t=1e-3, calibrate_t=0.01, max_t=20.0,
    c_t=10.0, native_t=4.0, native_realizations=None,
    bit_n=2000, bit_realizations=8, bit_t=2.0, bit_late=100.0, bit_late_t=1.0,
    reserve_s=150.0,
)
DRY = dict(
    FULL, n=2000, sweep=[2, 4], max_realizations=8, target_s=1.0, c_t=2.0, native_t=0.5,
    native_realizations=4, bit_realizations=2, reserve_s=60.0,
)


# ----------------------------------------------------------------- stand-ins
class _Absent(type):
    """A stand-in class: attribute access gives another one, calling raises."""

    def __getattr__(cls, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Absent(f"{cls.__name__}.{name}", (), {})

    def __call__(cls, *args, **kwargs):
        raise ImportError(f"{cls.__name__}: the module is not installed here (stand-in)")

    def __getitem__(cls, item):
        return cls


class _StandInModule(types.ModuleType):
    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Absent(f"{self.__name__}.{name}", (), {})


class _StandIns(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self, names):
        self.names = set(names)

    def find_spec(self, fullname, path=None, target=None):
        if fullname.split(".")[0] in self.names:
            return importlib.util.spec_from_loader(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        return _StandInModule(spec.name)

    def exec_module(self, module):
        module.__path__ = []


def optional_modules() -> dict:
    return {name: importlib.util.find_spec(name) is not None for name in OPTIONAL}


def install_stand_ins() -> list:
    """Inert modules for the optional dependencies that are missing; returns their names."""
    missing = [name for name, present in optional_modules().items() if not present]
    # GRANJAX_GPU_STAND_INS=xarray,tqdm forces stand-ins (to test a bare machine's path)
    missing += [name for name in os.environ.get("GRANJAX_GPU_STAND_INS", "").split(",")
                if name and name not in missing]
    if missing:
        sys.meta_path.insert(0, _StandIns(missing))
    return missing


def import_granjax():
    install_stand_ins()
    sys.path.insert(0, str(ROOT))
    import granjax

    granjax.enable_x64()
    return granjax


# ------------------------------------------------------------ child modes
def launch_granjax(argv) -> int:
    """``python -m granjax ARGV`` from this tree, with stand-ins where needed."""
    import runpy

    install_stand_ins()
    sys.path.insert(0, str(ROOT))
    sys.argv = ["granjax", *argv]
    try:
        runpy.run_module("granjax", run_name="__main__", alter_sys=True)
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    return 0


def card() -> int:
    import jax

    devices = jax.devices()
    stats = _memory_stats(devices[0])
    print(json.dumps(dict(
        jax_version=jax.__version__, default_backend=jax.default_backend(),
        devices=[dict(repr=str(d), kind=d.device_kind, platform=d.platform) for d in devices],
        bytes_limit=stats.get("bytes_limit"), optional_modules=optional_modules(),
        python=sys.version.split()[0])))
    return 0


def _memory_stats(device) -> dict:
    try:
        return dict(device.memory_stats() or {})
    except Exception:  # noqa: BLE001 - not every backend has it
        return {}


def sorted_rows(x, v):
    """Rotate each row so positions increase (``evolve`` writes wrapped positions,
    rotated where a particle crossed 0); same ring, labels shifted."""
    import numpy as np

    x, v = np.array(x, np.float64), np.array(v, np.float64)
    for r in range(x.shape[0]):
        drops = np.nonzero(np.diff(x[r]) < 0)[0]
        if drops.size:
            k = int(drops[0]) + 1
            x[r], v[r] = np.roll(x[r], -k), np.roll(v[r], -k)
    return x, v


def jax_engine_model(gj, r0, delta, sigma):
    """The granular gas on the pure-JAX engine with its default options (portable
    math); returns the model and the engine's options (plain fields)."""
    engine = gj.JaxEngine()
    fields = {k: v for k, v in engine.describe().items() if k != "engine"}
    return gj.GranularGas(gj.velocity_dependent(r0, delta, sigma), engine=engine), fields


def measure_jax(args) -> int:
    """Time the jax engine from the warm state on the default device; one JSON line."""
    began_child = time.perf_counter()
    import jax
    import jax.numpy as jnp
    import numpy as np

    gj = import_granjax()
    with np.load(args.warm) as data:
        x4, v4 = sorted_rows(data["x"], data["v"])
        length, t0 = float(data["length"]), float(data["t"])
    r = args.realizations
    distinct = min(r, x4.shape[0])
    device = jax.devices()[0]
    rows = jnp.asarray(np.arange(r) % distinct)
    x = jnp.take(jax.device_put(x4[:distinct], device), rows, axis=0)
    v = jnp.take(jax.device_put(v4[:distinct], device), rows, axis=0)
    state = gj.State(x, v, jnp.full(r, t0, jnp.float64), length)
    model, engine = jax_engine_model(gj, args.r0, args.delta, args.sigma)

    def timed(dt):
        began, cpu = time.perf_counter(), time.process_time()
        _, collisions = gj.evolve(model, state, t0 + dt)
        collisions = np.asarray(collisions)
        return time.perf_counter() - began, time.process_time() - cpu, int(collisions.sum())

    compile_seconds, _, _ = timed(args.compile_t)
    # dt doubles from calibrate_t (always from the same state) until one run takes
    # at least half the target; that run is the measurement. Collisions come in
    # bursts, so a short run does not predict a long one; doubling never
    # overshoots by much and costs at most as much again as the measurement.
    dt, runs = args.calibrate_t, []
    while True:
        wall, cpu, total = timed(dt)
        runs.append(dict(t=dt, seconds=wall, collisions=total))
        left = args.deadline_s - (time.perf_counter() - began_child)
        if wall >= args.target_s / 2 or dt >= args.max_t or 2.5 * wall > left:
            break
        dt = min(2 * dt, args.max_t)
    stats = _memory_stats(device)
    print(json.dumps(dict(
        benchmark="granular", engine="jax", engine_requested="jax", **engine,
        n=int(x4.shape[1]), realizations=r, t=dt, t_start=t0, warmup_t=t0, warmup_distinct=distinct,
        r0=args.r0, delta=args.delta, sigma=args.sigma, seed=args.seed,
        collisions=total, collisions_per_realization=total / r,
        wall_seconds=wall, cpu_seconds=cpu, compile_seconds=compile_seconds,
        doubling_runs=len(runs), doubling_seconds=sum(run["seconds"] for run in runs[:-1]),
        events_per_second=total / wall if wall > 0 else None,
        events_per_cpu_second=total / cpu if cpu > 0 else None,
        device=device.device_kind, platform=device.platform, device_count=jax.local_device_count(),
        peak_bytes_in_use=stats.get("peak_bytes_in_use"), bytes_in_use=stats.get("bytes_in_use"),
        bytes_limit=stats.get("bytes_limit"), child_seconds=time.perf_counter() - began_child,
        jax_version=jax.__version__, load_average=os.getloadavg()[0])))
    return 0


# ----------------------------------------------------------- orchestration
class Run:
    def __init__(self, budget, dry, out):
        self.start = time.monotonic()
        self.budget = budget
        self.dry = dry
        self.out = out
        self.work = Path(tempfile.mkdtemp(prefix="granjax-gpu-"))
        self.results = {}

    def left(self) -> float:
        return self.budget - (time.monotonic() - self.start)

    def emit(self, record: dict) -> None:
        record = dict(record, elapsed_s=round(time.monotonic() - self.start, 1))
        line = json.dumps(record)
        print(line, flush=True)
        if self.out:
            try:
                Path(self.out).mkdir(parents=True, exist_ok=True)
                with open(Path(self.out) / "gpu.jsonl", "a") as sink:
                    sink.write(line + "\n")
            except OSError as error:
                print(f"gpu.py: cannot write {self.out}/gpu.jsonl: {error}", file=sys.stderr)

    def env(self, cpu: bool) -> dict:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
        if cpu or self.dry:
            env["JAX_PLATFORMS"] = "cpu"
        if not cpu:  # the device side: the two bit-identity runs share one compilation
            if os.environ.get("GRANJAX_GPU_JAX_CACHE", "1") != "0":
                env.setdefault("JAX_COMPILATION_CACHE_DIR", str(self.work / "jax-cache"))
                env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
            if not self.dry:
                env.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", "0.92")
        return env

    def child(self, argv, cpu: bool, timeout: float):
        """Run gpu.py in a subprocess; returns (rc, stdout, stderr, seconds)."""
        timeout = max(5.0, min(timeout, self.left()))
        began = time.monotonic()
        try:
            done = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv],
                                  cwd=ROOT, env=self.env(cpu), capture_output=True, text=True,
                                  timeout=timeout)
            return done.returncode, done.stdout, done.stderr, time.monotonic() - began
        except subprocess.TimeoutExpired as expired:
            text = lambda b: b.decode(errors="replace") if isinstance(b, bytes) else (b or "")
            return None, text(expired.stdout), text(expired.stderr) + f"\n[timeout after {timeout:.0f} s]", \
                time.monotonic() - began

    def granjax(self, argv, cpu: bool, timeout: float):
        rc, out, err, seconds = self.child(["--granjax", *argv], cpu, timeout)
        if rc != 0:
            raise ChildFailed(rc, err, seconds)
        return out, seconds

    def step(self, name, fn, *args, need_s: float = 5.0):
        if self.left() < need_s:
            self.emit(dict(step=name, skipped=f"time budget ({self.left():.0f} s left)"))
            return None
        print(f"gpu.py: {name} ({self.left():.0f} s left)", file=sys.stderr, flush=True)
        try:
            return fn(*args)
        except Exception as error:  # noqa: BLE001 - one failed step must not lose the others
            record = dict(step=name, error=f"{type(error).__name__}: {error}"[:2000])
            if isinstance(error, ChildFailed):
                record.update(rc=error.rc, stderr_tail=error.stderr[-1500:], seconds=error.seconds)
            self.emit(record)
            return None


class ChildFailed(RuntimeError):
    def __init__(self, rc, stderr, seconds):
        super().__init__(f"subprocess {'timed out' if rc is None else f'exit status {rc}'}")
        self.rc, self.stderr, self.seconds = rc, stderr, seconds


def last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise ValueError(f"no JSON line in the output: {text[-300:]!r}")


def step_card(run: Run, config: dict) -> None:
    smi = shutil.which("nvidia-smi")
    record = dict(step="card", dry_run=run.dry, budget_s=run.budget, cpu_count=os.cpu_count(),
                  cc=shutil.which("cc"), cxx=shutil.which(os.environ.get("CXX", "c++")), nvidia_smi=None)
    if smi:
        query = subprocess.run([smi, "--query-gpu=name,memory.total,driver_version,compute_cap",
                                "--format=csv,noheader"], capture_output=True, text=True, timeout=30)
        record["nvidia_smi"] = query.stdout.strip() or query.stderr.strip()
        full = subprocess.run([smi], capture_output=True, text=True, timeout=30)
        print(full.stdout, file=sys.stderr, flush=True)
    rc, out, err, seconds = run.child(["--card"], cpu=False, timeout=120)
    if rc != 0:
        raise ChildFailed(rc, err, seconds)
    record.update(last_json(out), card_seconds=seconds)
    if not run.dry and record.get("default_backend") != "gpu":
        record["warning"] = "no GPU backend: the gpu_jax lines measure " + str(record.get("default_backend"))
    run.emit(record)


def step_c(run: Run, config: dict) -> None:
    saved = os.environ.get("XLA_FLAGS")
    sys.path.insert(0, str(HERE))
    try:
        import bench_granular  # noqa: PLC0415 - benchmarks/ is not a package
    finally:  # its import sets XLA_FLAGS for itself; the children must not inherit it
        if saved is None:
            os.environ.pop("XLA_FLAGS", None)
        else:
            os.environ["XLA_FLAGS"] = saved
    args = argparse.Namespace(n=config["n"], seed=config["seed"], c_t=config["c_t"],
                              warmup_t=config["warmup_t"], **PAPER)
    began = time.monotonic()
    line = bench_granular.run_c(4, args)
    run.results["c_4ary"] = line
    run.emit(dict(step="c_4ary", **line, binary=str(bench_granular.BINARY),
                  core=str(bench_granular.CORE), seconds=time.monotonic() - began))


def evolve_on_cpu(run: Run, argv, timeout: float):
    """``granjax evolve`` in a JAX_PLATFORMS=cpu subprocess with the native engine,
    or the jax engine where the native one fails; returns (engine, seconds)."""
    try:
        return "native", run.granjax(["evolve", "--model", "granular", "--engine", "native", *argv],
                                     cpu=True, timeout=timeout)[1]
    except ChildFailed as failed:
        if failed.rc is None:
            raise
        print(f"gpu.py: native engine failed, using jax: {failed.stderr[-300:]}", file=sys.stderr)
        return "jax", run.granjax(["evolve", "--model", "granular", "--engine", "jax", *argv],
                                  cpu=True, timeout=timeout)[1]


def step_warm(run: Run, config: dict) -> None:
    path = run.work / "warm.npz"
    engine, seconds = evolve_on_cpu(
        run, ["--n", str(config["n"]), "--length", str(float(config["n"])),
              "--realizations", str(config["distinct"]), "--seed", str(config["seed"]),
              "--t", str(config["warmup_t"]), "--output", str(path)], timeout=240)
    import numpy as np

    with np.load(path) as data:
        collisions = data["collisions"].tolist()
    run.results["warm"] = path
    run.emit(dict(step="warm_state", engine=engine, n=config["n"], realizations=config["distinct"],
                  t=config["warmup_t"], seed=config["seed"], collisions=collisions, seconds=seconds))


def step_gpu(run: Run, config: dict, realizations: int, reserve: float, first: bool) -> dict | None:
    """One gpu_jax line; returns it, or None (and emits why) when it failed. The
    first R may eat into ``reserve`` (up to 90 s): it is the one number that matters most."""
    deadline = run.left() - reserve
    if first:
        deadline = max(deadline, min(90.0, run.left() - 5.0))
    argv = ["--measure-jax", "--warm", str(run.results["warm"]), "--realizations", str(realizations),
            "--target-s", str(config["target_s"]), "--deadline-s", str(max(deadline, 10.0)),
            "--compile-t", str(config["compile_t"]), "--calibrate-t", str(config["calibrate_t"]),
            "--max-t", str(config["max_t"]), "--seed", str(config["seed"]),
            "--r0", str(PAPER["r0"]), "--delta", str(PAPER["delta"]), "--sigma", str(PAPER["sigma"])]
    rc, out, err, seconds = run.child(argv, cpu=False, timeout=max(deadline, 10.0))
    if rc == 0:
        line = dict(step="gpu_jax", **last_json(out))
        run.emit(line)
        return line
    oom = any(s in err for s in ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory", "OOM"))
    run.emit(dict(step="gpu_jax", realizations=realizations, n=config["n"], error=(
        "out of memory" if oom else "timed out" if rc is None else f"exit status {rc}"),
        out_of_memory=oom, rc=rc, seconds=seconds, stderr_tail=err[-1500:]))
    return None


def sweep(run: Run, config: dict, sizes, reserve: float, grow: bool) -> None:
    """Measure each R in ``sizes``, then (``grow``) keep doubling the last R
    measured, until memory runs out, a run fails or the time is spent. An R
    skipped for time is left in ``gpu_pending`` for a later call."""
    lines = run.results.setdefault("gpu", [])
    if run.results.get("gpu_stopped"):
        return
    queue = list(sizes)
    while True:
        if queue:
            r = queue.pop(0)
        elif grow and lines:
            r = 2 * lines[-1]["realizations"]
        else:
            return
        if r > config["max_realizations"]:
            return
        last = lines[-1] if lines else None
        if last and last.get("peak_bytes_in_use") and last.get("bytes_limit"):
            predicted = last["peak_bytes_in_use"] * r / last["realizations"]
            if predicted > 1.05 * last["bytes_limit"]:
                run.emit(dict(step="gpu_jax", realizations=r, skipped="memory", out_of_memory=True,
                              predicted_peak_bytes=predicted, bytes_limit=last["bytes_limit"]))
                run.results["gpu_stopped"] = True
                return
        need = reserve + 1.3 * last["child_seconds"] if last else 25.0
        if run.left() < need:
            run.results["gpu_pending"] = [r, *queue]
            if grow:
                run.emit(dict(step="gpu_jax", realizations=r,
                              skipped=f"time budget ({run.left():.0f} s left)"))
            return
        print(f"gpu.py: gpu_jax R = {r} ({run.left():.0f} s left)", file=sys.stderr, flush=True)
        line = step_gpu(run, config, r, reserve, first=not lines)
        if line is None:
            run.results["gpu_stopped"] = True
            return
        lines.append(line)


def step_native(run: Run, config: dict) -> None:
    r = config["native_realizations"] or max(16, 4 * (os.cpu_count() or 1))
    out, seconds = run.granjax(
        ["bench", "granular", "--engine", "native", "--n", str(config["n"]), "--realizations", str(r),
         "--t", str(config["native_t"]), "--warmup-t", str(config["warmup_t"]),
         "--seed", str(config["seed"]), "--r0", str(PAPER["r0"]), "--delta", str(PAPER["delta"]),
         "--sigma", str(PAPER["sigma"])], cpu=True, timeout=240)
    line = dict(step="native_cpu", **last_json(out), seconds=seconds)
    run.results["native"] = line
    run.emit(line)


def compare(a: str, b: str) -> dict:
    import numpy as np

    with np.load(a) as p, np.load(b) as q:
        length = float(p["length"])
        x1, x2, v1, v2 = p["x"], q["x"], p["v"], q["v"]
        c1, c2 = p["collisions"].astype(np.int64), q["collisions"].astype(np.int64)
    dx = np.abs(x1 - x2) % length
    dx = np.minimum(dx, length - dx)  # ring distance (wrapped positions)
    same = (np.array_equal(c1, c2) and np.array_equal(x1.view(np.int64), x2.view(np.int64))
            and np.array_equal(v1.view(np.int64), v2.view(np.int64)))
    return dict(identical=bool(same), max_abs_dx=float(dx.max()), max_abs_dv=float(np.abs(v1 - v2).max()),
                collisions_gpu=c1.tolist(), collisions_cpu=c2.tolist(),
                collision_differences=(c1 - c2).tolist())


def step_bits(run: Run, config: dict) -> None:
    import numpy as np

    n, r, w = str(config["bit_n"]), str(config["bit_realizations"]), run.work
    common = ["evolve", "--model", "granular", "--engine", "jax"]
    record = dict(step="bit_identity", n=config["bit_n"], realizations=config["bit_realizations"],
                  seed=config["seed"], portable_math=True, intervals={})
    fresh = ["--n", n, "--length", str(float(config["bit_n"])), "--realizations", r,
             "--seed", str(config["seed"])]
    late = config["bit_late"]
    cases = [(f"[0, {config['bit_t']:g}]", fresh, config["bit_t"]),
             (f"[{late:g}, {late + config['bit_late_t']:g}]", None, config["bit_late_t"])]
    try:
        for name, ic, t in cases:
            if ic is None:  # a state at t = late on the CPU's fastest engine, rows sorted
                raw, ic_path = w / "late_raw.npz", w / "late_ic.npz"
                record["late_state_engine"], _ = evolve_on_cpu(
                    run, [*fresh, "--t", str(late), "--output", str(raw)], timeout=120)
                with np.load(raw) as data:
                    x, v = sorted_rows(data["x"], data["v"])
                    np.savez(ic_path, x=x, v=v, length=data["length"])
                ic = ["--input", str(ic_path)]
            tag = name.strip("[]").replace(", ", "-")
            gpu, cpu = w / f"bits_gpu_{tag}.npz", w / f"bits_cpu_{tag}.npz"
            _, gpu_s = run.granjax([*common, *ic, "--t", str(t), "--output", str(gpu)], cpu=False, timeout=150)
            _, cpu_s = run.granjax([*common, *ic, "--t", str(t), "--output", str(cpu)], cpu=True, timeout=150)
            record["intervals"][name] = dict(compare(gpu, cpu), gpu_seconds=gpu_s, cpu_seconds=cpu_s)
    except Exception as error:  # noqa: BLE001 - report what was compared, and why it stopped
        record["error"] = f"{type(error).__name__}: {error}"[:2000]
        if isinstance(error, ChildFailed):
            record.update(rc=error.rc, stderr_tail=error.stderr[-1500:])
    finally:
        done = list(record["intervals"].values())
        record["identical"] = bool(done) and all(i["identical"] for i in done) and len(done) == len(cases)
        if len(done) < len(cases):
            record["incomplete"] = True
        run.emit(record)


def step_ratio(run: Run, config: dict) -> None:
    gpu = [line for line in run.results.get("gpu", []) if line.get("events_per_second")]
    best = max(gpu, key=lambda line: line["events_per_second"], default=None)
    c = run.results.get("c_4ary", {}).get("collisions_per_second")
    native = run.results.get("native", {}).get("events_per_second")
    record = dict(step="ratio", bar=20.0,
                  gpu_best_events_per_second=best and best["events_per_second"],
                  gpu_best_realizations=best and best["realizations"],
                  gpu_device=best and best["device"], c_4ary_collisions_per_second=c,
                  native_cpu_events_per_second=native,
                  gpu_rates={str(line["realizations"]): line["events_per_second"] for line in gpu})
    record["gpu_over_c_4ary"] = best["events_per_second"] / c if best and c else None
    record["bar_met"] = None if record["gpu_over_c_4ary"] is None else record["gpu_over_c_4ary"] >= 20.0
    record["native_cpu_over_c_4ary"] = native / c if native and c else None
    record["gpu_over_native_cpu"] = best["events_per_second"] / native if best and native else None
    run.emit(record)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--granjax"]:
        return launch_granjax(argv[1:])
    if argv[:1] == ["--card"]:
        return card()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dry-run", action="store_true",
                        default=os.environ.get("GRANJAX_GPU_DRY_RUN", "0") not in ("", "0"),
                        help="CPU only, tiny sizes (also GRANJAX_GPU_DRY_RUN=1)")
    parser.add_argument("--budget", type=float, default=None,
                        help="seconds for everything (GRANJAX_GPU_BUDGET_S; default 480, dry run 240)")
    parser.add_argument("--measure-jax", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--warm", help=argparse.SUPPRESS)
    parser.add_argument("--realizations", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--target-s", type=float, default=8.0, help=argparse.SUPPRESS)
    parser.add_argument("--deadline-s", type=float, default=60.0, help=argparse.SUPPRESS)
    parser.add_argument("--compile-t", type=float, default=1e-3, help=argparse.SUPPRESS)
    parser.add_argument("--calibrate-t", type=float, default=0.01, help=argparse.SUPPRESS)
    parser.add_argument("--max-t", type=float, default=20.0, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--r0", type=float, default=PAPER["r0"], help=argparse.SUPPRESS)
    parser.add_argument("--delta", type=float, default=PAPER["delta"], help=argparse.SUPPRESS)
    parser.add_argument("--sigma", type=float, default=PAPER["sigma"], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.measure_jax:
        return measure_jax(args)

    config = DRY if args.dry_run else FULL
    budget = args.budget or float(os.environ.get("GRANJAX_GPU_BUDGET_S") or (240 if args.dry_run else 480))
    run = Run(budget, args.dry_run, os.environ.get("OUT"))
    try:
        run.step("card", step_card, run, config)
        run.step("c_4ary", step_c, run, config, need_s=15)
        run.step("warm_state", step_warm, run, config, need_s=20)
        if "warm" in run.results:
            run.step("gpu_jax", sweep, run, config, config["sweep"], config["reserve_s"], False, need_s=20)
        run.step("bit_identity", step_bits, run, config, need_s=20)
        run.step("native_cpu", step_native, run, config, need_s=15)
        if "warm" in run.results:
            run.step("gpu_jax", sweep, run, config, run.results.pop("gpu_pending", []), 5.0, True,
                     need_s=20)
    finally:
        try:
            step_ratio(run, config)
        finally:
            shutil.rmtree(run.work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
