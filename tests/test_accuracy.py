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
    # every realization is the same: no bin has an error bar, all are left out (not inf)
    assert out["over_stderr"] == out["paired_z"] == 0.0
    assert accuracy.distribution_errors(exact, exact)["l1"] == 0.0


def test_spectrum_errors_relative():
    rng = np.random.default_rng(1)
    k = 33
    exact = 100.0 + rng.normal(size=(6, 2, k))
    out = accuracy.spectrum_errors(exact, exact * 1.01)
    assert out["rel_l2"] == pytest.approx(0.01, rel=1e-9)  # every bin 1% off
    # by hand: k = 0 dropped, j = 1..32 averaged over the bins floor(10 log10 j), per time the rms over
    # bins of |D_b| / stderr_b, max over times; the paired difference 0.01 S has stderr 0.01 stderr_b
    j = np.arange(1, k)
    bins = [j[np.floor(10 * np.log10(j) + 1e-9) == b] for b in np.unique(np.floor(10 * np.log10(j) + 1e-9))]
    over = []
    for t in range(2):
        binned = np.array([[exact[r, t, members].mean() for members in bins] for r in range(6)])  # (R, B)
        z = 0.01 * np.abs(binned.mean(0)) / (binned.std(0, ddof=1) / np.sqrt(6))
        over.append(np.sqrt(np.mean(z**2)))
    assert len(bins) == 13  # j = 1, 2, 3 alone, then 4-5, 6, 7, 8-9, 10-12, 13-15, 16-19, 20-25, 26-31, 32
    assert out["over_stderr"] == pytest.approx(max(over), rel=1e-9)
    assert out["paired_z"] == pytest.approx(100 * max(over), rel=1e-9)
    same = accuracy.spectrum_errors(exact, exact)
    assert same["rel_l2"] == same["over_stderr"] == same["paired_z"] == 0.0
