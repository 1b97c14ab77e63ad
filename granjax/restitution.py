"""Coefficient of restitution r(v_rel) of the granular gas.

The paper's model (Shinde, Das & Rajesh, eq. (1)):
``r = (1 - r0) exp(-|v_rel / delta|^sigma) + r0``; ``sigma = inf`` is the step
r = 1 for |v_rel| < delta and r = r0 for |v_rel| >= delta. ``delta = 0`` is a
constant r = r0. Continuous parameters are array leaves (a sweep over delta or r0
does not recompile); sigma = inf versus finite is static structure.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from .errors import InputError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class VelocityDependent:
    """The paper's r(v_rel); velocities in units of the initial r.m.s. velocity."""

    r0: jax.Array
    delta: jax.Array
    sigma: jax.Array
    step: bool = dataclasses.field(metadata=dict(static=True))

    def __call__(self, v_rel: jax.Array) -> jax.Array:
        u = jnp.abs(v_rel)
        if self.step:
            return jnp.where(u < self.delta, 1.0, self.r0)
        # delta = 0 (constant r0) and huge (u/delta)^sigma both give exp(-inf) = 0, no NaN.
        scaled = jnp.where(self.delta > 0, u / jnp.where(self.delta > 0, self.delta, 1.0), jnp.inf)
        return (1.0 - self.r0) * jnp.exp(-(scaled**self.sigma)) + self.r0

    def describe(self) -> dict:
        return dict(r0=float(self.r0), delta=float(self.delta),
                    sigma=math.inf if self.step else float(self.sigma))


def velocity_dependent(r0: float = 0.5, delta: float = 0.001, sigma: float = 3.0) -> VelocityDependent:
    """The paper's restitution; validates 0 <= r0 <= 1, delta >= 0, sigma > 0 or inf."""
    r0, delta, sigma = _number("r0", r0), _number("delta", delta), _number("sigma", sigma)
    if not 0.0 <= r0 <= 1.0 or math.isnan(r0):
        raise InputError(f"r0 must satisfy 0 <= r0 <= 1; got {r0}")
    if not delta >= 0.0 or math.isinf(delta):
        raise InputError(f"delta must be finite and >= 0; got {delta}")
    if not sigma > 0.0:
        raise InputError(f"sigma must be > 0 or inf; got {sigma}")
    step = math.isinf(sigma)
    as_leaf = lambda value: jnp.asarray(value, jnp.float64)
    return VelocityDependent(as_leaf(r0), as_leaf(delta), as_leaf(1.0 if step else sigma), step)


def constant(r: float) -> VelocityDependent:
    """Constant restitution r (the paper's delta = 0)."""
    return velocity_dependent(r0=r, delta=0.0, sigma=1.0)


def elastic() -> VelocityDependent:
    """r = 1 for every collision."""
    return velocity_dependent(r0=1.0, delta=0.0, sigma=1.0)


def _number(name, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number; got {value!r}") from None
