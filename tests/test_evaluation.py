"""Residual evaluation against hand computation and probability theory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from mexfdi import evaluation as ev


def test_th_band_by_hand_with_negative_minima() -> None:
    r = np.array([[-2.0, 1.0, 2.0], [1.0, 3.0, 4.0], [0.5, -1.0, 3.0]])
    b = ev.th_band(r, 0.1)
    # min = (-2, -1, 2), max = (1, 3, 4): widened by 10 % of |extreme| on both sides.
    np.testing.assert_allclose(b.lower, [-2.2, -1.1, 1.8])
    np.testing.assert_allclose(b.upper, [1.1, 3.3, 4.4])
    # Where min > 0 it is the lecture's (1 − th)·min ≤ r ≤ (1 + th)·max.
    assert b.lower[2] == pytest.approx((1 - 0.1) * 2.0)
    assert b.upper[2] == pytest.approx((1 + 0.1) * 4.0)
    # The literal formula would exclude fault-free data when min < 0; ours never does.
    assert (0.9 * -2.0) > -2.0 and b.lower[0] < -2.0
    assert b.describe() == "Maximum threshold is 1.100 and minimum threshold is 0.900."
    assert ev.th_band(r, 0.254).describe() == (
        "Maximum threshold is 1.254 and minimum threshold is 0.746."
    )


def test_sigma_band_by_hand_and_nan_rows_ignored() -> None:
    r = np.array([[[1.0], [2.0], [3.0], [np.nan]]])
    b = ev.sigma_band(r, 2.0)
    # mean 2, sample std 1
    np.testing.assert_allclose(b.lower, [0.0])
    np.testing.assert_allclose(b.upper, [4.0])
    assert "2.000" in b.describe()


def test_sigma_band_false_alarm_frequency_matches_normal_tail() -> None:
    rng = np.random.default_rng(7)
    sigma = 2.316
    b = ev.sigma_band(rng.standard_normal((1, 1_000_000, 1)), sigma)
    fresh = rng.standard_normal((1, 400_000, 1))
    freq = ev.outside(fresh, b.lower, b.upper).mean()
    p = 2 * stats.norm.sf(sigma)
    # Binomial sd of the frequency (the band's own estimation error, from 1e6 samples, adds
    # about a third of that); 4 sd keeps a false failure below 1e-4.
    sd = np.sqrt(p * (1 - p) / fresh.size)
    assert abs(freq - p) < 4 * sd * 1.1


def test_persistence_and_first_alarm() -> None:
    f = np.array([[0, 1, 0, 1, 1, 1, 0], [1, 1, 0, 0, 0, 0, 0]], dtype=bool)[..., None]
    p2 = ev.persistent(f, 2)[..., 0]
    np.testing.assert_array_equal(p2[0], [0, 0, 0, 0, 1, 1, 0])
    np.testing.assert_array_equal(p2[1], [0, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(ev.first_true(p2), [4, 1])
    np.testing.assert_array_equal(ev.first_true(p2, np.array([5, 2])), [5, -1])


def test_detection_definitions() -> None:
    alarm = np.zeros((4, 20), dtype=bool)
    alarm[0, 12] = True  # detected 2 samples after onset 10
    alarm[1, 5] = True  # false alarm before onset, and a detection after it
    alarm[1, 15] = True
    # run 2: missed
    alarm[3, 10] = True  # an alarm on the onset sample (pre-fault data): a false alarm …
    alarm[3, 11] = True  # … and the detection one sample later
    d = ev.detect(alarm, onset=10, ts=0.1)
    np.testing.assert_array_equal(d.false_alarm, [False, True, False, True])
    np.testing.assert_array_equal(d.detected, [True, True, False, True])
    np.testing.assert_allclose(d.detection_time, [0.2, 0.5, np.nan, 0.1])
    only_onset = np.zeros((1, 20), dtype=bool)
    only_onset[0, 10] = True
    d1 = ev.detect(only_onset, onset=10, ts=0.1)
    assert d1.false_alarm[0] and not d1.detected[0]
    free = ev.detect(alarm, onset=None, ts=0.1)
    np.testing.assert_array_equal(free.false_alarm, [True, True, False, True])
    assert not free.detected.any()


def test_cusum_average_run_length_matches_siegmund() -> None:
    target = 400.0
    h = ev.cusum_threshold(target, k=0.5)
    z = np.random.default_rng(3).standard_normal((200, 10_000, 1))
    alarms = ev.cusum_alarms(z, h, k=0.5).sum()
    arl = z.size / alarms
    # ~5000 alarms: sampling error of the mean run length ≈ 1.4 %; Siegmund's approximation
    # is within a few % for k = 0.5, h > 2 (Basseville & Nikiforov 1993, §5.2).
    assert abs(arl / target - 1.0) < 0.10, (arl, h)


def test_cusum_detects_a_mean_shift_quickly() -> None:
    h = ev.cusum_threshold(1e4, k=0.5)
    z = np.random.default_rng(4).standard_normal((50, 400, 1))
    z[:, 200:] += 1.0
    first = ev.first_true(ev.cusum_alarms(z, h)[..., 0], 200)
    # Out-of-control ARL for a 1σ shift with k = 0.5 and ARL0 = 1e4 is about 15 samples.
    assert (first >= 200).all() and np.median(first - 200) < 30


def test_chi2_false_alarm_rate() -> None:
    rng = np.random.default_rng(5)
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    L = np.linalg.cholesky(cov)
    r = (rng.standard_normal((1, 300_000, 2)) @ L.T) + 1.0
    W = np.linalg.inv(L)
    s = ev.chi2_statistic(r, np.array([1.0, 1.0]), W)
    thr = ev.chi2_threshold(2, 500.0)
    freq = (s > thr).mean()
    sd = np.sqrt(1 / 500 * (1 - 1 / 500) / s.size)
    assert abs(freq - 1 / 500) < 4 * sd


def test_adaptive_band_recovers_activity_envelope() -> None:
    rng = np.random.default_rng(6)
    a = rng.uniform(0.0, 2.0, (3, 5000))
    r = ((0.1 + 0.5 * a) * rng.uniform(-1.0, 1.0, a.shape))[..., None]
    band = ev.fit_adaptive(r, a, th=0.0, window=1)
    lo, hi = band.bounds(a)
    assert not ev.outside(r, lo, hi).any()  # covers every fault-free sample
    # The envelope of |r| is 0.1 + 0.5 a; binning makes the fit conservative by < a bin.
    assert band.alpha[0] == pytest.approx(0.5, rel=0.05)
    assert band.c[0] == pytest.approx(0.1, abs=0.02)


def test_bad_parameters_name_the_field() -> None:
    r = np.zeros((1, 10, 2))
    with pytest.raises(ev.EvaluationError, match="th"):
        ev.th_band(r, -0.1)
    with pytest.raises(ev.EvaluationError, match="sigma"):
        ev.sigma_band(r, 0.0)
    with pytest.raises(ev.EvaluationError, match="persistence"):
        ev.persistent(np.zeros((1, 3, 1), bool), 0)
    with pytest.raises(ev.EvaluationError, match="residual 0 has lower"):
        ev.Band(np.array([1.0]), np.array([0.0]))
    with pytest.raises(ev.EvaluationError, match="residuals"):
        ev.th_band(np.full((1, 5, 1), np.nan), 0.1)
