"""Box observables of the paper (Shinde, Das & Rajesh, sec. II), batched on device.

Coarse graining: the ring [0, L) is cut into M equal boxes (default M = N, box
length L/M = 1 in the paper's units). Particle at wrapped position x is in box
``min(floor(x / (L/M)), M - 1)``; ``rho_i`` is the particle count of box i and
``v_i`` the mean velocity of its particles (0 for an empty box). Every
observable is per realization: arrays have a leading realization axis (R, ...);
averages over boxes are taken here, averages over realizations by the caller
(:mod:`granjax.ensemble`).

Lengths are in boxes, wavenumbers in radians per box, velocities in units of the
initial r.m.s. velocity, energies in (particle mass) x (that velocity)^2.
docs/observables.md lists every variable with its definition.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Iterable, Union

import jax
import jax.numpy as jnp
import numpy as np

from . import validate
from .errors import InputError
from .state import State, kinetic_energy as _kinetic_energy
from .x64 import require_x64

DEFAULT_RHO_MAX = 2048
"""Default largest density resolved by ``P_rho`` (capped at N); larger ones go to the overflow."""
DEFAULT_VELOCITY_MAX = 5.0
DEFAULT_VELOCITY_BINS = 200


@dataclasses.dataclass(frozen=True)
class VariableSpec:
    """How one observable is stored: its dims (without realization and time), the
    coordinate values of those dims, and CF-style attrs (long_name, units, definition)."""

    dims: tuple[str, ...]
    coords: dict[str, np.ndarray]
    attrs: dict[str, str]


# name -> (dims, long_name, units, definition)
_VARIABLES = {
    "rho2": ((), "second moment of the box density", "1",
             "sum_i rho_i^2 / M, rho_i = number of particles in box i"),
    "kinetic_energy": ((), "kinetic energy per particle", "m v0^2",
                       "mean over particles of v^2 / 2 (unit masses)"),
    "coarsening_length": ((), "coarsening length (default estimator)", "box",
                          "M / number of occupied runs on the ring = mean length of one occupied "
                          "plus one empty run; M for an all-occupied ring"),
    "coarsening_length_empty": ((), "coarsening length from empty runs", "box",
                                "number of empty boxes / number of empty runs = mean empty run "
                                "length; 0 when no box is empty"),
    "coarsening_length_mass": ((), "coarsening length from the density second moment", "box",
                               "rho2 / rho_mean^2 with rho_mean = N/M: the spacing of clusters "
                               "of equal mass each inside one box"),
    "P_rho": (("rho",), "density distribution", "1",
              "fraction of the M boxes holding exactly rho particles, rho = 0..rho_max"),
    "P_rho_overflow": ((), "density distribution overflow", "1",
                       "fraction of the M boxes holding more than rho_max particles"),
    "O": (("run_length",), "occupied run length distribution", "1",
          "number of runs of exactly run_length consecutive occupied boxes (ring wrap joined) "
          "divided by O_runs; all 0 when O_runs = 0"),
    "E": (("run_length",), "empty run length distribution", "1",
          "number of runs of exactly run_length consecutive empty boxes (ring wrap joined) "
          "divided by E_runs; all 0 when E_runs = 0"),
    "O_runs": ((), "number of occupied runs", "1",
               "runs of consecutive occupied boxes on the ring; an all-occupied ring has 1 run of "
               "length M"),
    "E_runs": ((), "number of empty runs", "1",
               "runs of consecutive empty boxes on the ring; an all-occupied ring has 0"),
    "C_rhorho": (("x",), "density-density correlation", "1",
                 "(1/M) sum_i rho_i rho_(i+x mod M), x = 0..M-1 boxes"),
    "C_vv": (("x",), "velocity-velocity correlation", "v0^2",
             "(1/M) sum_i v_i v_(i+x mod M), v_i = mean velocity in box i (0 if empty)"),
    "C_nn": (("x",), "occupation correlation", "1",
             "(1/M) sum_i n_i n_(i+x mod M), n_i = 1 if box i is occupied else 0; "
             "C_nn(x) / C_nn(0) is the probability that box i+x is occupied given box i is"),
    "S_rhorho": (("k",), "density structure function", "box",
                 "sum_(x=0..M-1) [rho_mean^2 - C'(x)] cos(k x), C' = C_rhorho with C'(0) replaced "
                 "by the linear extrapolation 2 C_rhorho(1) - C_rhorho(2); rho_mean = N/M"),
    "S_rhorho_raw": (("k",), "density structure function without the x = 0 replacement", "box",
                     "sum_(x=0..M-1) [rho_mean^2 - C_rhorho(x)] cos(k x)"),
    "S_vv": (("k",), "velocity structure function", "v0^2 box",
             "sum_(x=0..M-1) C_vv(x) cos(k x)"),
    "velocity_histogram": (("velocity_bin",), "particle velocity probability density", "1/v0",
                           "fraction of particles (not clusters) with velocity in the bin divided "
                           "by the bin width; bins split [-velocity_max, velocity_max) evenly"),
    "velocity_histogram_overflow": ((), "fraction of particles outside the velocity grid", "1",
                                    "fraction of particles with v < -velocity_max or "
                                    "v >= velocity_max"),
}

ALL: tuple[str, ...] = tuple(_VARIABLES)
"""Every observable name, in a fixed order; ``"all"`` means these."""

COORDINATE_ATTRS = {
    "rho": dict(long_name="number of particles in a box", units="1"),
    "run_length": dict(long_name="run length", units="box"),
    "x": dict(long_name="box separation", units="box"),
    "k": dict(long_name="wavenumber 2 pi j / M", units="rad/box"),
    "velocity_bin": dict(long_name="velocity bin centre", units="v0"),
}


def resolve_names(names: Union[str, Iterable[str]]) -> tuple[str, ...]:
    """``"all"``, a comma-separated string or a list of names -> a tuple of names in
    :data:`ALL` order, duplicates removed. Raises :class:`InputError` on unknown names."""
    if isinstance(names, str):
        if names.strip() == "all":
            return ALL
        names = [part.strip() for part in names.split(",") if part.strip()]
    else:
        try:
            names = list(names)
        except TypeError:
            raise InputError(f"names must be 'all', a comma-separated string or a list; got {names!r}") from None
    unknown = [name for name in names if name not in _VARIABLES]
    if unknown:
        raise InputError(f"unknown observable(s) {', '.join(map(repr, unknown))}; known: {', '.join(ALL)}")
    if not names:
        raise InputError("no observable requested")
    return tuple(name for name in ALL if name in names)


def _options(names, n, boxes, rho_max, velocity_max, velocity_bins):
    boxes = n if boxes is None else validate.integer("boxes", boxes, 1)
    if rho_max is None:
        rho_max = min(n, DEFAULT_RHO_MAX)
    else:
        rho_max = validate.integer("rho_max", rho_max, 0)
    velocity_bins = validate.integer("velocity_bins", velocity_bins, 1)
    velocity_max = validate.positive_number("velocity_max", velocity_max)
    if boxes < 3 and "S_rhorho" in names:
        raise InputError(f"S_rhorho extrapolates from x = 1, 2 and needs boxes >= 3; got {boxes}")
    return boxes, int(rho_max), velocity_max, velocity_bins


def schema(names, n: int, length: float, boxes=None, rho_max=None,
           velocity_max=DEFAULT_VELOCITY_MAX, velocity_bins=DEFAULT_VELOCITY_BINS) -> dict[str, VariableSpec]:
    """The :class:`VariableSpec` of each requested observable for N = ``n`` particles
    on a ring of length ``length``, with the same options as :func:`measure`."""
    names = resolve_names(names)
    n = validate.integer("n", n, 1)
    length = validate.positive_number("length", length)
    boxes, rho_max, velocity_max, velocity_bins = _options(names, n, boxes, rho_max, velocity_max, velocity_bins)
    width = 2 * velocity_max / velocity_bins
    coordinates = {
        "rho": np.arange(rho_max + 1),
        "run_length": np.arange(1, boxes + 1),
        "x": np.arange(boxes),
        "k": 2 * np.pi * np.arange(boxes // 2 + 1) / boxes,
        "velocity_bin": -velocity_max + width * (np.arange(velocity_bins) + 0.5),
    }
    box_length = length / boxes
    specs = {}
    for name in names:
        dims, long_name, units, definition = _VARIABLES[name]
        attrs = dict(long_name=long_name, units=units, definition=definition,
                     boxes=str(boxes), box_length=f"{box_length:.17g}")
        if name == "P_rho" or name == "P_rho_overflow":
            attrs["rho_max"] = str(rho_max)
        if name.startswith("velocity_histogram"):
            attrs.update(velocity_max=f"{velocity_max:.17g}", velocity_bins=str(velocity_bins))
        specs[name] = VariableSpec(dims, {dim: coordinates[dim] for dim in dims}, attrs)
    return specs


def box_fields(state: State, boxes: int) -> tuple[jax.Array, jax.Array]:
    """Box densities and velocities of ``state`` cut into ``boxes`` boxes.

    Returns ``rho`` (R, M) int (particle counts) and ``v_box`` (R, M) float64 (mean
    velocity of the particles in the box, 0 for an empty box).
    """
    require_x64()
    return _box_fields(state, validate.integer("boxes", boxes, 1))


@functools.partial(jax.jit, static_argnames=("boxes",))
def _box_fields(state: State, boxes: int):
    box = jnp.floor(state.wrapped_position() / (state.length / boxes)).astype(jnp.int64)
    box = jnp.clip(box, 0, boxes - 1)
    rho = _histogram(box, boxes)
    v_sum = _per_row_sum(state.velocity, box, boxes)
    return rho, v_sum / jnp.maximum(rho, 1)


def _per_row_sum(weights: jax.Array, bins: jax.Array, count: int) -> jax.Array:
    """sum of ``weights`` (R, K) into integer ``bins`` (R, K) in 0..count-1 per row -> (R, count)."""
    realizations = bins.shape[0]
    ids = (jnp.arange(realizations)[:, None] * count + bins).ravel()
    return jax.ops.segment_sum(weights.ravel(), ids, realizations * count).reshape(realizations, count)


def _histogram(values: jax.Array, bins: int) -> jax.Array:
    """Counts of integer ``values`` (R, K) in 0..bins-1 per row -> (R, bins) int."""
    return _per_row_sum(jnp.ones(values.shape, jnp.int64), values, bins)


def _run_length_counts(occupied: jax.Array) -> jax.Array:
    """Run-length histogram of a ring occupancy (R, M) bool -> (R, 2, M + 1) int:
    [:, 1, l] occupied and [:, 0, l] empty runs of length l. A run through the wrap
    counts once; a uniform row is one run of length M."""
    realizations, boxes = occupied.shape
    boundary = occupied != jnp.roll(occupied, 1, axis=1)  # a run starts here
    shift = jnp.argmax(boundary, axis=1)  # rotate rows to start on a run start (0 if uniform)
    index = (jnp.arange(boxes)[None, :] + shift[:, None]) % boxes
    occupied = jnp.take_along_axis(occupied, index, axis=1)
    start = jnp.take_along_axis(boundary, index, axis=1).at[:, 0].set(True)
    where = jnp.arange(boxes)
    start_or_end = jnp.where(start, where, boxes)
    following = jnp.concatenate([start_or_end[:, 1:], jnp.full((realizations, 1), boxes)], axis=1)
    length = jax.lax.cummin(following, axis=1, reverse=True) - where
    bins = occupied.astype(jnp.int64) * (boxes + 1) + jnp.where(start, length, 0)
    counts = _per_row_sum(start.astype(jnp.int64), bins, 2 * (boxes + 1))
    return counts.reshape(realizations, 2, boxes + 1)


def _power(field: jax.Array) -> jax.Array:
    """|sum_i f_i e^(-i k i)|^2 per row at k = 2 pi j / M, j = 0..M//2."""
    return jnp.abs(jnp.fft.rfft(field, axis=1)) ** 2


def _correlation(power: jax.Array, boxes: int) -> jax.Array:
    """(1/M) sum_i f_i f_(i+x mod M), x = 0..M-1, from the power spectrum of f."""
    return jnp.fft.irfft(power, n=boxes, axis=1) / boxes


class _Measurement:
    """Intermediates of one measurement, each computed at most once and only when needed."""

    def __init__(self, state, boxes, rho_max, velocity_max, velocity_bins):
        self.state = state
        self.boxes = boxes
        self.rho_max = rho_max
        self.velocity_max = velocity_max
        self.velocity_bins = velocity_bins
        self.rho_mean = state.particles / boxes

    @functools.cached_property
    def fields(self):
        return _box_fields(self.state, self.boxes)

    @functools.cached_property
    def rho(self):
        return self.fields[0].astype(jnp.float64)

    @functools.cached_property
    def runs(self):
        return _run_length_counts(self.fields[0] > 0)

    @functools.cached_property
    def run_counts(self):
        return self.runs.sum(axis=2)  # (R, 2): [empty, occupied]

    @functools.cached_property
    def density_histogram(self):
        counts = _histogram(jnp.minimum(self.fields[0], self.rho_max + 1), self.rho_max + 2)
        return counts / self.boxes

    @functools.cached_property
    def rho_power(self):
        return _power(self.rho)

    @functools.cached_property
    def C_rhorho(self):
        return _correlation(self.rho_power, self.boxes)

    @functools.cached_property
    def S_rhorho_raw(self):
        # sum_x [rho_mean^2 - C(x)] e^{-ikx} = M rho_mean^2 delta_k0 - |rho_k|^2 / M
        s = -self.rho_power / self.boxes
        return s.at[:, 0].add(self.boxes * self.rho_mean**2)

    @functools.cached_property
    def v_power(self):
        return _power(self.fields[1])

    @functools.cached_property
    def velocity_counts(self):
        v = self.state.velocity
        width = 2 * self.velocity_max / self.velocity_bins
        bin_index = jnp.floor((v + self.velocity_max) / width).astype(jnp.int64)
        outside = (bin_index < 0) | (bin_index >= self.velocity_bins)
        return _histogram(jnp.where(outside, self.velocity_bins, bin_index), self.velocity_bins + 1)

    def compute(self, name):
        return getattr(self, "_" + name)()

    def _rho2(self):
        return jnp.mean(self.rho**2, axis=1)

    def _kinetic_energy(self):
        return _kinetic_energy(self.state)

    def _coarsening_length(self):
        return self.boxes / jnp.maximum(self.run_counts[:, 1], 1)

    def _coarsening_length_empty(self):
        empty = jnp.sum(self.fields[0] == 0, axis=1)
        return empty / jnp.maximum(self.run_counts[:, 0], 1)

    def _coarsening_length_mass(self):
        return self._rho2() / self.rho_mean**2

    def _P_rho(self):
        return self.density_histogram[:, : self.rho_max + 1]

    def _P_rho_overflow(self):
        return self.density_histogram[:, self.rho_max + 1]

    def _O(self):
        return self.runs[:, 1, 1:] / jnp.maximum(self.run_counts[:, 1:2], 1)

    def _E(self):
        return self.runs[:, 0, 1:] / jnp.maximum(self.run_counts[:, 0:1], 1)

    def _O_runs(self):
        return self.run_counts[:, 1]

    def _E_runs(self):
        return self.run_counts[:, 0]

    def _C_rhorho(self):
        return self.C_rhorho

    def _C_vv(self):
        return _correlation(self.v_power, self.boxes)

    def _C_nn(self):
        return _correlation(_power((self.fields[0] > 0).astype(jnp.float64)), self.boxes)

    def _S_rhorho(self):
        c = self.C_rhorho
        extrapolated = 2 * c[:, 1] - c[:, 2]
        return self.S_rhorho_raw + (c[:, 0] - extrapolated)[:, None]

    def _S_rhorho_raw(self):
        return self.S_rhorho_raw

    def _S_vv(self):
        return self.v_power / self.boxes

    def _velocity_histogram(self):
        width = 2 * self.velocity_max / self.velocity_bins
        return self.velocity_counts[:, : self.velocity_bins] / (self.state.particles * width)

    def _velocity_histogram_overflow(self):
        return self.velocity_counts[:, self.velocity_bins] / self.state.particles


def measure(state: State, names, boxes=None, rho_max=None, velocity_max=DEFAULT_VELOCITY_MAX,
            velocity_bins=DEFAULT_VELOCITY_BINS) -> dict[str, jax.Array]:
    """Measure the observables ``names`` (see :func:`resolve_names`) on every realization.

    boxes: number of boxes M (default N). rho_max: largest density kept in ``P_rho``
    (default min(N, 2048)); larger ones are counted in ``P_rho_overflow``.
    velocity_max, velocity_bins: the fixed grid of ``velocity_histogram``.
    Returns {name: array (R, *dims)} with exactly the requested names; only those and
    their prerequisites are computed. Shapes and coordinates: :func:`schema`.
    """
    require_x64()
    names = resolve_names(names)
    options = _options(names, state.particles, boxes, rho_max, velocity_max, velocity_bins)
    return _measure(state, names, *options)


@functools.partial(jax.jit, static_argnames=("names", "boxes", "rho_max", "velocity_max", "velocity_bins"))
def _measure(state, names, boxes, rho_max, velocity_max, velocity_bins):
    measurement = _Measurement(state, boxes, rho_max, velocity_max, velocity_bins)
    return {name: measurement.compute(name) for name in names}
