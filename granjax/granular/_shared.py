"""What every granular engine shares: the run status, the collapse guard, the
result of an engine call and the end-time check."""

from __future__ import annotations

import dataclasses
import enum
import math

import jax
import jax.numpy as jnp
import numpy as np

from .. import validate
from ..errors import GranjaxError, InelasticCollapseError, InputError, ResourceError
from ..state import State


class Status(enum.IntEnum):
    """Why a realization stopped; the codes are those of ``native/granular_core.h``."""

    OK = 0
    CONTACT_COLLAPSE = 1
    RATE_COLLAPSE = 2
    NO_MEMORY = 3
    FAULT = 4

    @property
    def label(self) -> str:
        """Short name, e.g. "contact collapse"."""
        return self.name.lower().replace("_", " ")

    @property
    def message(self) -> str:
        """One sentence on what the code means."""
        return _MESSAGES[self]


_MESSAGES = {
    Status.OK: "ok: the realization reached the requested time",
    Status.CONTACT_COLLAPSE: "contact collapse: too many neighbour pairs predicted in contact (gap <= 0) per "
                             "collision, at a high collision rate, for `patience` consecutive guard windows",
    Status.RATE_COLLAPSE: "rate collapse: collisions per particle per unit time above max_collision_rate for "
                          "`patience` consecutive guard windows, or `stall_patience` consecutive guard windows "
                          "during which the clock did not advance at all",
    Status.NO_MEMORY: "no memory: the engine could not allocate its work space",
    Status.FAULT: "fault: the island engine's tournament broke its invariant (a bug in granjax); the "
                  "realization stops at the time it had reached, its state intact",
}


COLLAPSE_PATIENCE = 5, 100
"""Default (``stall_patience``, ``patience``) of a gas that can collapse, windows."""
CASCADE_PATIENCE = 10_000, 10_000
"""Default (``stall_patience``, ``patience``) of a gas that cannot collapse, windows."""


@dataclasses.dataclass(frozen=True)
class CollapseGuard:
    """Stops a realization that runs into inelastic collapse, checked at the end
    of every window of ``window`` collisions. A window is flagged

    - "rate" if it ran faster than ``max_collision_rate`` collisions per particle
      per unit time, or
    - "contact" if it had more than ``max_contact_share`` contact predictions (a
      neighbour pair predicted at gap <= 0, in contact to rounding) per collision
      and ran faster than ``contact_rate_floor`` collisions per particle per unit
      time.

    The realization stops at the ``patience``-th consecutive flagged window, or at
    the ``stall_patience``-th consecutive window during which its clock did not
    move at all.

    The two patiences default to ``None``, "by the gas" (:meth:`for_gas`):

    - A gas that can collapse in exact arithmetic, constant r < 1 (delta = 0)
      without a regularization: ``COLLAPSE_PATIENCE``, 5 stalled or 100 flagged
      windows. Its collapse holds the clock for good or lets it creep.
    - Any other gas, r(v_rel) -> 1 as v_rel -> 0 (delta > 0), or an elastic
      velocity or TC time: ``CASCADE_PATIENCE``, 1e4 windows of either kind, 1e9
      collisions at the default window. n particles collapse only while r stays
      below a threshold r_c(n) < 1 as their relative velocities go to 0
      (r_c(3) = 7 - 4 sqrt(3); McNamara & Young 1994), and an r that tends to 1
      exceeds r_c(N) below some v_rel: every cascade of such a gas is finite in
      exact arithmetic. The guard stops only a cascade that does not end within
      that many collisions.

    The cascades and collapses that set these values, and what a stop costs,
    are in docs/physics.md (collapse guard) and docs/reliability.md.

    ``inf`` switches a threshold off (``stall_patience=inf`` the stall rule). The
    guard is data, not structure: it reaches both kernels as values, so a new
    setting does not recompile.
    """

    window: int = 100_000
    patience: int | None = None
    max_contact_share: float = 1.0
    max_collision_rate: float = 1e9
    contact_rate_floor: float = 1e7
    stall_patience: int | float | None = None

    def __post_init__(self):
        validate.integer("window", self.window, 1)
        if self.patience is not None:
            validate.integer("patience", self.patience, 1)
        patience = self.stall_patience
        if patience is not None and patience != math.inf and not (validate.is_integer(patience) and patience >= 1):
            raise InputError(f"stall_patience must be an integer >= 1, or inf to switch the stall rule off; "
                             f"got {self.stall_patience!r}")
        for name in ("max_contact_share", "max_collision_rate"):
            validate.positive_or_inf(name, getattr(self, name))
        validate.finite_non_negative("contact_rate_floor", self.contact_rate_floor)

    def for_gas(self, can_collapse: bool) -> "CollapseGuard":
        """This guard with each ``None`` patience set for a gas that can
        (``can_collapse``) or cannot collapse in exact arithmetic."""
        stall_patience, patience = COLLAPSE_PATIENCE if can_collapse else CASCADE_PATIENCE
        return dataclasses.replace(
            self, patience=patience if self.patience is None else self.patience,
            stall_patience=stall_patience if self.stall_patience is None else self.stall_patience)

    def _settled(self) -> "CollapseGuard":
        if self.patience is None or self.stall_patience is None:
            raise InputError("this CollapseGuard leaves its patiences to the gas: use GranularGas(...).active_guard, "
                             "or guard.for_gas(can_collapse), or give patience and stall_patience")
        return self

    def describe(self) -> dict:
        """Dataset attributes: guard_window, guard_patience, the three thresholds and
        guard_stall_patience."""
        guard = self._settled()
        return dict(guard_window=int(guard.window), guard_patience=int(guard.patience),
                    max_contact_share=float(guard.max_contact_share),
                    max_collision_rate=float(guard.max_collision_rate),
                    contact_rate_floor=float(guard.contact_rate_floor),
                    guard_stall_patience=float(guard.stall_patience))

    def values(self) -> "GuardValues":
        """The guard as a pytree of arrays, the form the kernels take."""
        guard = self._settled()
        return GuardValues(jnp.int64(guard.window), jnp.int64(guard.patience), jnp.float64(guard.max_contact_share),
                           jnp.float64(guard.max_collision_rate), jnp.float64(guard.contact_rate_floor),
                           jnp.float64(guard.stall_patience))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GuardValues:
    """:class:`CollapseGuard` as JAX scalars (int64 counts, float64 thresholds)."""

    window: jax.Array
    patience: jax.Array
    max_contact_share: jax.Array
    max_collision_rate: jax.Array
    contact_rate_floor: jax.Array
    stall_patience: jax.Array


@dataclasses.dataclass(frozen=True)
class EngineResult:
    """What an engine call returns, per realization (R,).

    state: the state at ``time_reached`` (= the requested time where status is OK).
    collisions: collisions during the call (int64).
    contact_predictions: pair predictions that found gap <= 0 (int64).
    status: :class:`Status` codes (int32).
    time_reached: absolute time each realization was advanced to.
    engine: name of the engine that ran ("jax", "native" or "ghost").
    order_correction: the largest distance (length units) the final order clamp
        moved a particle: each particle is streamed to the end time on its own,
        rounding can put neighbours in contact out of order by a few ulp, and
        the clamp (running maximum, then x <= x_0 + L) puts them back onto a tie.
        A few ulp of the positions in a correct run; a missed collision shows
        as a particle moved by O(v t).
    islands_from: absolute time from which the island loop ran (the start time
        where it ran from the start, inf where the ordered loop ran throughout);
        None for an engine without an island loop.
    """

    state: State
    collisions: jax.Array
    contact_predictions: jax.Array
    status: jax.Array
    time_reached: jax.Array
    engine: str
    order_correction: jax.Array
    islands_from: jax.Array | None = None

    @property
    def ok(self) -> bool:
        return bool(np.all(np.asarray(self.status) == Status.OK))

    def raise_for_status(self) -> None:
        """Raise for the first realization that did not reach the requested time:
        :class:`ResourceError` for NO_MEMORY, :class:`InelasticCollapseError`
        (naming the realization, its time and collision count) for a collapse."""
        status = np.asarray(self.status)
        stopped = np.nonzero(status != Status.OK)[0]
        if stopped.size == 0:
            return
        r = int(stopped[0])
        code = Status(int(status[r]))
        if code == Status.FAULT:
            raise GranjaxError(f"the {self.engine} engine stopped in realization {r}: {code.message}; please "
                               "report it with the input state and the command, and run engine='native' meanwhile")
        if code == Status.NO_MEMORY:
            raise ResourceError(f"the {self.engine} engine ran out of memory in realization {r}: {code.message}; "
                                "run fewer realizations at a time (--realization-chunk) or fewer particles")
        time = float(self.time_reached[r])
        collisions = int(self.collisions[r])
        raise InelasticCollapseError(
            f"inelastic collapse ({code.label}) in realization {r} at t = {time:.6g} after {collisions} "
            f"collisions in this call ({int(self.contact_predictions[r])} contact predictions)",
            realization=r, time=time, collisions=collisions)


def checked_end_time(state: State, t) -> float:
    """``t`` as a float, after checking that it is finite and no earlier than any
    realization's time."""
    return validate.end_time(t, state.time)


def last_collision_since(state: State) -> jax.Array:
    """Each particle's last collision time relative to ``state.time`` (-inf: none yet)."""
    if state.last_collision is None:
        return jnp.full(state.position.shape, -jnp.inf)
    return jnp.asarray(state.last_collision, jnp.float64) - state.time[:, None]
