"""Error metrics of granjax.accuracy (no simulation: synthetic arrays)."""

import math

import numpy as np
import pytest

from granjax import accuracy
from granjax.ensemble import log_bin_index


def test_output_times():
    assert accuracy.output_times(1000.0) == [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]
    assert accuracy.output_times(250.0) == [1, 2, 5, 10, 20, 50, 100, 200, 250]


def test_rho2_errors_identical_and_shifted():
    rng = np.random.default_rng(0)
    exact = 10 + rng.normal(size=(8, 3))
    same = accuracy.rho2_errors(exact, exact.copy())
    assert same["rel"] == same["over_stderr"] == same["paired_z"] == 0.0
    assert math.isinf(same["r_resolve"])

    shifted = accuracy.rho2_errors(exact, exact + 0.5)
    mean, se = exact.mean(0), exact.std(0, ddof=1) / math.sqrt(8)
    assert shifted["rel"] == pytest.approx(np.max(0.5 / mean))
    assert shifted["over_stderr"] == pytest.approx(np.max(0.5 / se))
    assert math.isinf(shifted["paired_z"])  # a constant shift has no paired noise
    assert shifted["r_resolve"] == pytest.approx(np.min((se * math.sqrt(8) / 0.5) ** 2))


def test_log_bins():
    index = log_bin_index(np.arange(1, 101))
    # edges 10^(j/10): x = 1 alone, 4 and 5 share a bin, 8 and 9 too, 10 opens decade 1
    assert index[0] == 0 and index[3] == index[4] and index[7] == index[8] != index[9]
    assert index[-1] == index.max() and index[-2] < index[-1]  # x = 100 alone
    assert np.all(np.diff(index) >= 0)


def test_distribution_errors():
    m = 50
    exact = np.zeros((4, 2, m))
    exact[:, :, 0] = 1.0  # every run has length 1
    moved = np.zeros_like(exact)
    moved[:, :, 1] = 1.0  # every run has length 2: another bin
    out = accuracy.distribution_errors(exact, moved)
    assert out["l1"] == pytest.approx(2.0)
    assert accuracy.distribution_errors(exact, exact)["l1"] == 0.0


def test_spectrum_errors_relative():
    rng = np.random.default_rng(1)
    k = 33
    exact = 100.0 + rng.normal(size=(6, 2, k))
    out = accuracy.spectrum_errors(exact, exact * 1.01)
    assert out["rel_l2"] == pytest.approx(0.01, rel=1e-3)
    assert out["over_stderr"] > 0 and np.isfinite(out["paired_z"])
    assert accuracy.spectrum_errors(exact, exact)["rel_l2"] == 0.0
