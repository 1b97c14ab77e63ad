"""Coefficient of restitution r(v_rel) of the granular gas, and the collision law.

The paper's model (Shinde, Das & Rajesh, eq. (1)):
``r = (1 - r0) exp(-|v_rel / delta|^sigma) + r0``; ``sigma = inf`` is the step
r = 1 for |v_rel| < delta and r = r0 for |v_rel| >= delta. ``delta = 0`` is a
constant r = r0. Continuous parameters are array leaves (a sweep over delta or r0
does not recompile); sigma = inf versus finite, and how |v_rel/delta|^sigma is
evaluated (:func:`power_steps`), are static structure.

:class:`CollisionLaw` is r(v_rel) with the departures from the exact model
that make a collision elastic (an elastic tolerance, an elastic velocity, the
TC model's memory time): the one description of a collision that every engine
and the reference consume.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import validate
from .errors import InputError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Restitution:
    """A coefficient of restitution r(v_rel) of the paper's family (eq. (1)):
    velocity dependent (:func:`velocity_dependent`), constant (delta = 0,
    :func:`constant`) or elastic (:func:`elastic`); velocities in units of the
    initial r.m.s. velocity."""

    r0: jax.Array
    delta: jax.Array
    sigma: jax.Array
    step: bool = dataclasses.field(metadata=dict(static=True))
    power: int = dataclasses.field(default=0, metadata=dict(static=True))
    """:func:`power_steps` of sigma (0: ``pow``)."""

    def __call__(self, v_rel: jax.Array) -> jax.Array:
        u = jnp.abs(v_rel)
        if self.step:
            return jnp.where(u < self.delta, 1.0, self.r0)
        # delta = 0 (constant r0) and huge (u/delta)^sigma both give exp(-inf) = 0, no NaN.
        scaled = jnp.where(self.delta > 0, u / jnp.where(self.delta > 0, self.delta, 1.0), jnp.inf)
        return (1.0 - self.r0) * jnp.exp(-raise_to(scaled, self.sigma, self.power, jnp.sqrt)) + self.r0

    def describe(self) -> dict:
        return dict(r0=float(self.r0), delta=float(self.delta),
                    sigma=math.inf if self.step else float(self.sigma))


def velocity_dependent(r0: float = 0.5, delta: float = 0.001, sigma: float = 3.0) -> Restitution:
    """The paper's restitution; validates 0 <= r0 <= 1, delta >= 0, sigma > 0 or inf."""
    r0, delta, sigma = validate.number("r0", r0), validate.number("delta", delta), validate.number("sigma", sigma)
    if not 0.0 <= r0 <= 1.0 or math.isnan(r0):
        raise InputError(f"r0 must satisfy 0 <= r0 <= 1; got {r0}")
    if not delta >= 0.0 or math.isinf(delta):
        raise InputError(f"delta must be finite and >= 0; got {delta}")
    if not sigma > 0.0:
        raise InputError(f"sigma must be > 0 or inf; got {sigma}")
    step = math.isinf(sigma)
    as_leaf = lambda value: jnp.asarray(value, jnp.float64)
    return Restitution(as_leaf(r0), as_leaf(delta), as_leaf(1.0 if step else sigma), step, power_steps(sigma))


def power_steps(sigma: float) -> int:
    """How s^sigma is evaluated, the same in every engine and the reference: n
    for integer sigma = n in [1, 64] (square and multiply, :func:`raise_to`), -2
    for sigma = 1/2 (sqrt), -4 for 1/4 (sqrt of sqrt), 0 for ``pow`` (and for
    sigma = inf, the step, which has no power). The fast
    paths agree with ``pow`` to a few ulp (their speed: docs/physics.md)."""
    if 1 <= sigma <= 64 and sigma == math.floor(sigma):
        return int(sigma)
    return {0.5: -2, 0.25: -4}.get(sigma, 0)


def raise_to(s, sigma, steps: int, sqrt):
    """s^sigma by the rule ``steps`` of :func:`power_steps` (``sqrt``: the square
    root for s's type); for n > 0, square and multiply over the bits of n from
    the top: s^3 = (s s) s, s^4 = (s s)(s s), s^5 = ((s s)(s s)) s."""
    if steps > 0:
        result = s
        for bit in bin(steps)[3:]:
            result = result * result
            if bit == "1":
                result = result * s
        return result
    if steps == -2:
        return sqrt(s)
    if steps == -4:
        return sqrt(sqrt(s))
    return s**sigma


def constant(r: float) -> Restitution:
    """Constant restitution r (the paper's delta = 0)."""
    return velocity_dependent(r0=r, delta=0.0, sigma=1.0)


def elastic() -> Restitution:
    """r = 1 for every collision."""
    return velocity_dependent(r0=1.0, delta=0.0, sigma=1.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CollisionLaw:
    """How a colliding pair of unit masses exchanges momentum: the restitution
    r(v_rel) and the departures from the exact model, each None (absent) or a
    float64 scalar. Each makes a collision elastic (r := 1):

    elastic_tolerance eps in (0, 1]: where 1 - r(v_rel) < eps (an approximation);
    elastic_velocity v_e > 0 (units of the initial r.m.s. velocity): where
        |v_rel| < v_e, the "elastic velocity" regularization of inelastic collapse;
    tc_time t_c > 0 (time units): where either particle's previous collision was
        less than t_c ago, the TC model of Luding and McNamara (1998).

    Which departures are present is static structure (None has no leaves);
    their values are array leaves, so a sweep over them does not recompile.
    """

    restitution: Restitution
    elastic_tolerance: jax.Array | None = None
    elastic_velocity: jax.Array | None = None
    tc_time: jax.Array | None = None

    @classmethod
    def of(cls, restitution: Restitution, elastic_tolerance=None, elastic_velocity=None,
           tc_time=None) -> "CollisionLaw":
        """The law with its departures validated and converted to float64 scalars."""
        if not isinstance(restitution, Restitution):
            raise InputError(f"restitution must be a Restitution (granjax.velocity_dependent(...), "
                             f"granjax.constant(r), granjax.elastic()); "
                             f"got {type(restitution).__name__}")
        if elastic_tolerance is not None:
            tolerance = validate.number("elastic_tolerance", elastic_tolerance)
            if not 0 < tolerance <= 1:
                raise InputError(f"elastic_tolerance must be None or a number in (0, 1]; got {tolerance!r}")
        for name, value in (("elastic_velocity", elastic_velocity), ("tc_time", tc_time)):
            if value is not None and not 0 < validate.number(name, value) < math.inf:
                raise InputError(f"{name} must be None or a finite number > 0; got {value!r}")
        as_leaf = lambda value: None if value is None else jnp.asarray(value, jnp.float64)
        return cls(restitution, as_leaf(elastic_tolerance), as_leaf(elastic_velocity), as_leaf(tc_time))

    @property
    def remembers(self) -> bool:
        """Whether collisions depend on each particle's last collision time (the TC model)."""
        return self.tc_time is not None

    @property
    def can_collapse(self) -> bool:
        """Whether a gas under this law can collapse in exact arithmetic: constant
        r < 1 (delta = 0), not made elastic by the tolerance, without an elastic
        velocity or TC time. Every other law has r -> 1 as v_rel -> 0 and only
        finite cascades."""
        r0, delta = float(self.restitution.r0), float(self.restitution.delta)
        elastic = self.elastic_tolerance is not None and 1.0 - r0 < float(self.elastic_tolerance)
        return (r0 < 1.0 and delta == 0.0 and not elastic and self.elastic_velocity is None
                and self.tc_time is None)

    @property
    def elastic_below(self) -> float:
        """The relative speed T below which r is exactly 1 (0: none; inf: every
        collision is elastic): the largest of the elastic velocity, delta of the step
        restitution and, with an elastic tolerance eps, the speed where
        (1 - r0)(1 - exp(-|v_rel/delta|^sigma)) reaches eps. Runs of particles whose
        velocities span less than T collide only elastically (the island engine);
        the native kernel takes the tolerance's speed a part in 1e9 lower, where
        its own arithmetic gives r = 1."""
        restitution = self.restitution
        r0, delta, sigma = float(restitution.r0), float(restitution.delta), float(restitution.sigma)
        below = 0.0 if self.elastic_velocity is None else float(self.elastic_velocity)
        if restitution.step:
            below = max(below, delta)
        if self.elastic_tolerance is not None:
            tolerance = float(self.elastic_tolerance)
            if 1.0 - r0 < tolerance:
                return math.inf
            if not restitution.step and delta > 0:
                below = max(below, delta * (-math.log1p(-tolerance / (1.0 - r0))) ** (1.0 / sigma))
        return below

    def coefficient(self, v_rel, portable: bool = True, recent=None):
        """r of a collision at relative velocity ``v_rel`` under this law;
        ``recent``: where True, a particle collided less than ``tc_time`` ago;
        ``portable``: r(v_rel) by :func:`portable_coefficient` (else XLA's exp and pow)."""
        r = portable_coefficient(self.restitution, v_rel) if portable else self.restitution(v_rel)
        if self.elastic_tolerance is not None:
            r = jnp.where(1.0 - r < self.elastic_tolerance, 1.0, r)
        if self.elastic_velocity is not None:
            r = jnp.where(jnp.abs(v_rel) < self.elastic_velocity, 1.0, r)
        if recent is not None:
            r = jnp.where(recent, 1.0, r)
        return r

    def describe(self) -> dict:
        """Dataset attributes: the restitution's parameters, elastic_tolerance (-1
        where absent), elastic_velocity and tc_time (0 where absent)."""
        value = lambda leaf, absent: absent if leaf is None else float(leaf)
        return dict(**self.restitution.describe(), elastic_tolerance=value(self.elastic_tolerance, -1.0),
                    elastic_velocity=value(self.elastic_velocity, 0.0), tc_time=value(self.tc_time, 0.0))


def portable_coefficient(restitution: Restitution, v_rel):
    """r(v_rel) of ``restitution``, the same formula as its ``__call__``, with exp
    and log written in + - * / so that every realization gets the same bits
    whatever the batch shape (XLA's exp and pow round differently in vector and
    scalar code, and chaos amplifies that into realization-count-dependent
    results). Agrees with ``restitution(v_rel)`` to a few ulp."""
    if restitution.step:
        return restitution(v_rel)
    u = jnp.abs(v_rel)
    delta = restitution.delta
    ratio = u / jnp.where(delta > 0, delta, 1.0)
    if restitution.power:
        power = raise_to(ratio, restitution.sigma, restitution.power, jnp.sqrt)
    else:
        power = elementary_exp(restitution.sigma * elementary_log(ratio))
    power = jnp.where((delta > 0) & (ratio > 0), power, jnp.where(delta > 0, 0.0, jnp.inf))
    return (1.0 - restitution.r0) * elementary_exp(-power) + restitution.r0


_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
EXP_COEFFICIENTS = tuple(1 / math.factorial(n) for n in range(13, 1, -1))
"""1/13!, ..., 1/2!: (e^r - 1 - r) / r^2 on |r| <= ln(2)/2, by Horner."""
LOG_COEFFICIENTS = tuple(2.0 / n for n in range(23, 2, -2))
"""2/23, 2/21, ..., 2/3: (2 atanh(s) - 2 s) / s^3 in s^2, by Horner."""


class PythonFloats:
    """Python floats as the array namespace of :func:`elementary_exp` and
    :func:`elementary_log` (``xp=PythonFloats``): the same IEEE float64 operations
    one number at a time, without numpy's cost per scalar (the reference engine)."""

    float64 = float
    inf = math.inf
    asarray = staticmethod(lambda value, dtype=None: float(value))
    minimum, maximum = staticmethod(min), staticmethod(max)
    round = staticmethod(lambda value: float(round(value)) if math.isfinite(value) else value)  # half to even
    floor = staticmethod(lambda value: float(math.floor(value)))
    full_like = staticmethod(lambda _, value: value)
    zeros_like = staticmethod(lambda _: 0.0)
    where = staticmethod(lambda condition, a, b: a if condition else b)


def _float_bits(x, xp):
    """The int64 bit pattern of float64 ``x``."""
    if xp is jnp:
        return jax.lax.bitcast_convert_type(x, jnp.int64)
    return struct.unpack("<q", struct.pack("<d", x))[0] if xp is PythonFloats else x.view(np.int64)


def _bits_float(bits, xp):
    """The float64 of int64 bit pattern ``bits``."""
    if xp is jnp:
        return jax.lax.bitcast_convert_type(bits, jnp.float64)
    return struct.unpack("<d", struct.pack("<q", bits))[0] if xp is PythonFloats else bits.view(np.float64)


def elementary_exp(x, xp=jnp):
    """e^x for float64 x in + - * / and exact powers of two (0 below -745.2, inf above
    709.78), within 1 ulp (docs/physics.md), for arrays of ``xp`` (jax.numpy, numpy or
    :class:`PythonFloats`):
    x = k ln 2 + r with k = round(x / ln 2) (half to even), r by the two-part ln 2,
    e^r = 1 + (r + r^2 q(r)) with q by Horner, then 2^k in two exact factors. The
    native kernel's ``gj_exp`` is the same arithmetic, operation for operation."""
    x = xp.asarray(x, xp.float64)
    with np.errstate(over="ignore", invalid="ignore") if xp is np else contextlib.nullcontext():
        k = xp.minimum(xp.maximum(xp.round(x * (1 / math.log(2))), -1100.0), 1100.0)
        r = (x - k * _LN2_HI) - k * _LN2_LO
        tail = xp.full_like(r, EXP_COEFFICIENTS[0])
        for coefficient in EXP_COEFFICIENTS[1:]:
            tail = tail * r + coefficient
        total = 1.0 + (r + (r * r) * tail)
        half = xp.floor(k / 2)
        scaled = total * _pow2(half, xp) * _pow2(k - half, xp)
    return xp.where(x < -745.2, 0.0, xp.where(x > 709.78, xp.inf, scaled))  # the far ends overflow above


def _pow2(k, xp):
    """2^k for integer-valued float64 k in [-550, 550], exactly."""
    exponent = int(k) if xp is PythonFloats else k.astype(xp.int64)
    return _bits_float(xp.minimum(xp.maximum((exponent + 1023) << 52, 1), 2046 << 52), xp)


def elementary_log(x, xp=jnp):
    """Natural log for positive normal float64 x in + - * / and bit operations, within
    1 ulp, for arrays of ``xp``: x = 2^k (1 + f) with 1 + f in (sqrt(2)/2, sqrt(2)],
    ln(1 + f) = 2 atanh(s), s = f / (2 + f), written as f minus small corrections, as
    fdlibm does (XLA on CPU treats subnormals as zero; callers mask x <= 0). The native
    kernel's ``gj_log`` is the same arithmetic."""
    x = xp.where(xp.asarray(x, xp.float64) > 0, x, 1.0)
    bits = _float_bits(x, xp)
    exponent = ((bits >> 52) & 0x7FF) - 1023
    mantissa = _bits_float((bits & ((1 << 52) - 1)) | (1023 << 52), xp)
    big = mantissa > math.sqrt(2)
    mantissa = xp.where(big, mantissa / 2, mantissa)
    k = xp.float64(exponent + big)
    f = mantissa - 1
    s = f / (2 + f)
    s2 = s * s
    tail = xp.zeros_like(s)
    for coefficient in LOG_COEFFICIENTS:
        tail = tail * s2 + coefficient
    tail = tail * s2
    half_square = 0.5 * f * f
    return k * _LN2_HI - ((half_square - (s * (half_square + tail) + k * _LN2_LO)) - f)


def __getattr__(name):
    if name == "VelocityDependent":
        warnings.warn("granjax.restitution.VelocityDependent is granjax.restitution.Restitution now; "
                      "VelocityDependent goes in the next release", DeprecationWarning, stacklevel=2)
        return Restitution
    raise AttributeError(f"module 'granjax.restitution' has no attribute {name!r}")
