"""r(v_rel) of granjax.restitution: values, edge cases, validation."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from granjax import InputError
from granjax.restitution import constant, elastic, power_steps, raise_to, velocity_dependent


def r_of(model, v_rel):
    return np.asarray(model(jnp.asarray(v_rel, jnp.float64)))


def test_step_model_is_elastic_strictly_below_delta_and_r0_at_delta():
    model = velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf)
    below = np.nextafter(0.004, 0.0)
    assert np.array_equal(r_of(model, [0.0, below, -below, 0.004, -0.004, 1.0]),
                          [1.0, 1.0, 1.0, 0.5, 0.5, 0.5])


def test_finite_sigma_matches_the_formula_and_is_even():
    model = velocity_dependent(r0=0.3, delta=0.002, sigma=3.0)
    v = np.array([0.0, 0.001, 0.002, 0.003, 0.05])
    expected = 0.7 * np.exp(-np.abs(v / 0.002) ** 3) + 0.3
    np.testing.assert_allclose(r_of(model, v), expected, rtol=1e-14)
    np.testing.assert_array_equal(r_of(model, -v), r_of(model, v))
    assert r_of(model, 0.0) == 1.0
    assert abs(r_of(model, 0.002) - (0.7 / math.e + 0.3)) < 1e-15


def test_constant_and_elastic_ignore_the_velocity():
    v = [0.0, 1e-300, 1e-3, -2.0, 1e300]
    np.testing.assert_array_equal(r_of(constant(0.05), v), 0.05)
    np.testing.assert_array_equal(r_of(elastic(), v), 1.0)


@pytest.mark.parametrize("sigma", [0.2, 3.0, 50.0])
def test_huge_ratio_gives_r0_without_nan(sigma):
    model = velocity_dependent(r0=0.5, delta=1e-12, sigma=sigma)
    values = r_of(model, [1e300, -1e300, np.inf, 1e3])
    # (v / delta)^sigma >= 1e3: exp(-that) is 0 in float64, so r is r0 exactly
    np.testing.assert_array_equal(values, 0.5)


def test_tiny_ratio_gives_one_without_nan():
    model = velocity_dependent(r0=0.5, delta=1.0, sigma=0.2)
    np.testing.assert_allclose(r_of(model, 1e-50), 1.0 - 0.5e-10, rtol=1e-15)
    assert r_of(model, 1e-300) == 1.0 and r_of(model, 0.0) == 1.0


@pytest.mark.parametrize("kwargs", [
    dict(r0=-0.1), dict(r0=1.1), dict(r0=math.nan), dict(delta=-1e-3), dict(delta=math.inf),
    dict(delta=math.nan), dict(sigma=0.0), dict(sigma=-1.0), dict(sigma=math.nan), dict(r0="a"),
])
def test_bad_parameters_raise_input_error(kwargs):
    with pytest.raises(InputError):
        velocity_dependent(**kwargs)
    with pytest.raises(InputError):
        constant(1.5)


@pytest.mark.parametrize("sigma, steps", [(1.0, 1), (3.0, 3), (4, 4), (10.0, 10), (64.0, 64), (65.0, 0),
                                          (2.5, 0), (0.5, -2), (0.25, -4), (0.2, 0), (1e-3, 0)])
def test_power_steps_picks_the_fast_path_of_each_sigma(sigma, steps):
    assert power_steps(sigma) == steps
    assert velocity_dependent(sigma=sigma).power == steps
    assert velocity_dependent(sigma=math.inf).power == 0


@pytest.mark.parametrize("sigma", [1, 2, 3, 4, 5, 7, 10, 33, 64, 0.5, 0.25])
def test_raise_to_is_the_power_to_a_few_ulp(sigma):
    s = np.geomspace(1e-6, 30.0, 997)
    steps = power_steps(sigma)
    ours = np.array([raise_to(float(value), sigma, steps, math.sqrt) for value in s])
    exact = np.array([float(value) ** sigma for value in s])
    finite = np.isfinite(exact) & (exact > 1e-290)
    # square and multiply: a squaring doubles the relative error, so it stays below n ulp
    bound = max(sigma, 1) * np.finfo(float).eps
    np.testing.assert_allclose(ours[finite], exact[finite], rtol=bound, atol=0)
    vectorized = np.asarray(raise_to(jnp.asarray(s), sigma, steps, jnp.sqrt))
    np.testing.assert_array_equal(vectorized[finite], ours[finite])  # XLA flushes subnormals


def test_fast_path_changes_r_at_rounding_only():
    v = np.geomspace(1e-5, 1e-1, 400)
    for sigma in (3.0, 4.0, 10.0, 0.5, 0.25):
        model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
        through_pow = (1 - 0.5) * np.exp(-np.abs(v / 0.001) ** sigma) + 0.5
        np.testing.assert_allclose(r_of(model, v), through_pow, rtol=4e-16, atol=0)
