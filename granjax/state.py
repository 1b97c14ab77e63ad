"""Batched particle state on a ring and the paper's initial condition.

Units: lengths in mean initial spacing (density N/L = 1 in the paper), velocities
in units of the initial r.m.s. velocity, times in their ratio.

Layout: realization axis first, shape (R, N). ``position`` is *unwrapped*: along
each row it is non-decreasing and spans less than one period,
``position[:, -1] - position[:, 0] <= length``, so particle labels follow ring
order and the wrap pair is (N-1, 0) with gap ``position[:, 0] + length -
position[:, -1]``. Particle i keeps its label for ever; particles of one sticky
cluster share position and velocity exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import validate
from .errors import InputError
from .x64 import require_x64


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Particles on a ring of length ``length`` at time ``time``.

    position: (R, N) float64, unwrapped ring coordinates (see module docstring).
    velocity: (R, N) float64.
    time: (R,) float64, the time every particle has been streamed to.
    length: ring length L (static: a new L recompiles).
    last_collision: None, or (R, N) float64, the time of each particle's last
        collision (-inf before its first): the memory of the TC model
        (``GranularGas(tc_time=...)``), which needs it across calls.
    """

    position: jax.Array
    velocity: jax.Array
    time: jax.Array
    length: float = dataclasses.field(metadata=dict(static=True))
    last_collision: jax.Array | None = None

    @property
    def realizations(self) -> int:
        return self.position.shape[0]

    @property
    def particles(self) -> int:
        return self.position.shape[1]

    @classmethod
    def of_arrays(cls, position, velocity, time, length: float, last_collision=None) -> "State":
        """Deprecated: :func:`state_from_arrays` builds a state from arrays (with
        checks), the constructor from arrays that already are one."""
        warnings.warn("State.of_arrays goes in the next release: use granjax.state_from_arrays (user arrays, "
                      "checked) or State(...) (arrays that already are a state)", DeprecationWarning, stacklevel=2)
        last = None if last_collision is None else jnp.asarray(last_collision)
        return cls(jnp.asarray(position), jnp.asarray(velocity), jnp.asarray(time), length, last)

    def to_host(self) -> tuple:
        """(position, velocity, time, last_collision) as numpy arrays; last_collision
        is None without collision memory."""
        last = None if self.last_collision is None else np.asarray(self.last_collision)
        return np.asarray(self.position), np.asarray(self.velocity), np.asarray(self.time), last

    def rows(self, index) -> "State":
        """The realizations ``index`` (a slice or an index array) of this state."""
        last = None if self.last_collision is None else self.last_collision[index]
        return State(self.position[index], self.velocity[index], self.time[index], self.length, last)

    def wrapped_position(self) -> jax.Array:
        """Positions folded into [0, L), labels kept (rows are then rotated, not sorted)."""
        return wrap(self.position, self.length)


def wrap(position: jax.Array, length: float) -> jax.Array:
    """Fold positions into [0, length); never returns ``length`` itself."""
    folded = jnp.mod(position, length)
    return jnp.where(folded >= length, 0.0, folded)


MAX_REALIZATION_INDEX = 2**32 - 1
"""Largest realization index r: ``fold_in`` reads r as a 32-bit unsigned integer."""


def initial_state(seed: int, n: int, length: float, realizations: int = 1, first_realization: int = 0) -> State:
    """The paper's initial condition, R realizations at once.

    Positions i.i.d. uniform on [0, L), sorted; velocities i.i.d. standard normal
    with the per-realization mean subtracted (zero total momentum). Realization r
    is drawn from ``fold_in(PRNGKey(seed), r)``, so it does not depend on how many
    realizations are drawn with it (chunks over realizations reproduce a big run).
    The rows are realizations ``first_realization`` .. ``first_realization + R - 1``
    of the seed's sequence (one block of a larger ensemble).
    """
    require_x64()
    _check_sizes(n, length, realizations)
    first_realization = validate.integer("first_realization", first_realization, 0)
    if first_realization + int(realizations) - 1 > MAX_REALIZATION_INDEX:
        raise InputError(f"realization indices must be <= {MAX_REALIZATION_INDEX}; got first_realization "
                         f"{first_realization} with {realizations} realizations")
    keys = jax.vmap(lambda r: jax.random.fold_in(jax.random.PRNGKey(seed), r))(
        first_realization + jnp.arange(realizations)
    )
    return _draw(keys, n, float(length))


@functools.partial(jax.jit, static_argnums=(1, 2))
def _draw(keys, n, length):
    def one(key):
        kx, kv = jax.random.split(key)
        x = jnp.sort(jax.random.uniform(kx, (n,), jnp.float64, 0.0, length))
        v = jax.random.normal(kv, (n,), jnp.float64)
        return x, v - v.mean()

    x, v = jax.vmap(one)(keys)
    return State(x, v, jnp.zeros(keys.shape[0], jnp.float64), length)


def state_from_arrays(x, v, length, time=0.0) -> State:
    """Build a state from user arrays: ``x`` and ``v`` of shape (R, N) (or (N,)),
    rows of ``x`` sorted and inside [0, length). Raises :class:`InputError`."""
    require_x64()
    x = np.asarray(x)
    v = np.asarray(v)
    if x.ndim == 1:
        x = x[None]
    if v.ndim == 1:
        v = v[None]
    if x.ndim != 2 or v.ndim != 2:
        raise InputError(f"x and v must have shape (R, N); got {x.shape} and {v.shape}")
    if x.shape != v.shape:
        raise InputError(f"x and v must have the same shape; got {x.shape} and {v.shape}")
    if not (np.issubdtype(x.dtype, np.number) and np.issubdtype(v.dtype, np.number)):
        raise InputError("x and v must be numeric arrays")
    try:
        length = float(length)
    except (TypeError, ValueError):
        raise InputError(f"length must be a number; got {length!r}") from None
    _check_sizes(x.shape[1], length, x.shape[0])
    x = x.astype(np.float64)
    v = v.astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise InputError("x contains NaN or infinite values")
    if not np.all(np.isfinite(v)):
        raise InputError("v contains NaN or infinite values")
    if np.any(x < 0) or np.any(x >= length):
        raise InputError(f"positions must lie in [0, length) = [0, {length:g})")
    if np.any(np.diff(x, axis=1) < 0):
        row = int(np.nonzero(np.any(np.diff(x, axis=1) < 0, axis=1))[0][0])
        raise InputError(f"positions must be sorted along each row (row {row} is not)")
    time = np.broadcast_to(np.asarray(time, np.float64), (x.shape[0],))
    if not np.all(np.isfinite(time)) or np.any(time < 0):
        raise InputError("time must be finite and non-negative")
    return State(jnp.asarray(x), jnp.asarray(v), jnp.asarray(time), length)


def _check_sizes(n, length, realizations):
    if int(n) < 2:
        raise InputError(f"need at least N = 2 particles; got N = {n}")
    if int(realizations) < 1:
        raise InputError(f"need at least one realization; got {realizations}")
    if not np.isfinite(length) or length <= 0:
        raise InputError(f"length must be positive and finite; got {length}")


def kinetic_energy(state: State) -> jax.Array:
    """Kinetic energy per particle, (R,): mean of v^2 / 2 (unit masses)."""
    return 0.5 * jnp.mean(state.velocity**2, axis=1)


def momentum(state: State) -> jax.Array:
    """Total momentum per realization, (R,)."""
    return jnp.sum(state.velocity, axis=1)


def ring_order_preserved(state: State) -> jax.Array:
    """True per realization when the unwrapped order invariant holds."""
    x = state.position
    ordered = jnp.all(jnp.diff(x, axis=1) >= 0, axis=1)
    return ordered & (x[:, -1] - x[:, 0] <= state.length)
