"""``granjax bench {sticky,granular}``: one JSON line of throughput numbers."""

from __future__ import annotations

import json

from ..bench.granular import benchmark as granular_benchmark
from ..bench.sticky import benchmark as sticky_benchmark
from ..granular import GranularGas
from ..restitution import velocity_dependent
from ..sticky import StickyGas
from . import common


def register(commands) -> None:
    parser = commands.add_parser("bench", help="measure engine throughput (prints one JSON line)")
    which = parser.add_subparsers(dest="engine_kind", required=True, metavar="MODEL")
    sticky = which.add_parser("sticky", help="exact sticky gas (isotonic regression)")
    granular = which.add_parser("granular", help="exact event-driven granular gas")
    for sub in (sticky, granular):
        sub.add_argument("--n", type=int, default=20000)
        sub.add_argument("--realizations", type=int, default=1)
        sub.add_argument("--t", type=common.positive_float, default=100.0)
        sub.add_argument("--seed", type=int, default=0)
    granular.add_argument("--r0", type=float, default=0.5)
    granular.add_argument("--delta", type=float, default=0.001)
    granular.add_argument("--sigma", type=float, default=3.0)
    granular.add_argument("--engine", default="auto")
    granular.add_argument("--elastic-tolerance", type=float, default=None, metavar="TOL")
    granular.add_argument("--elastic-velocity", type=float, default=None, metavar="V",
                          help="regularization: collisions with |v_rel| < V are elastic (absent: the exact model)")
    granular.add_argument("--warmup-t", type=float, default=None, help="evolve to this time first (clustered state)")
    granular.add_argument("--threads", type=int, default=None, metavar="K",
                          help="threads of an engine with threads of its own (default: every core); 1 gives "
                               "the per-core figure")
    sticky.set_defaults(handler=run_sticky)
    granular.set_defaults(handler=run_granular)


def run_sticky(args) -> int:
    common.check_memory(args, StickyGas())
    print(json.dumps(sticky_benchmark(args.n, args.realizations, args.t, seed=args.seed)))
    return 0


def run_granular(args) -> int:
    engine = common.engine_from_args(args)
    common.check_memory(args, GranularGas(velocity_dependent(args.r0, args.delta, args.sigma), engine=engine,
                                          elastic_velocity=args.elastic_velocity))
    result = granular_benchmark(
        args.n, args.realizations, args.t, r0=args.r0, delta=args.delta, sigma=args.sigma,
        seed=args.seed, engine=args.engine, elastic_tolerance=args.elastic_tolerance,
        warmup_t=args.warmup_t, threads=args.threads, elastic_velocity=args.elastic_velocity,
    )
    print(json.dumps(result))
    return 0
