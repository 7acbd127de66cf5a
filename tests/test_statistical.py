"""CUSUM and χ² tests against probability theory; their objects in thresholds.json."""

from __future__ import annotations

import numpy as np
import pytest

from mexfdi.detection.evaluation import first_true
from mexfdi.detection.setting_fields import SettingFieldError
from mexfdi.detection.statistical import (
    Chi2,
    Cusum,
    chi2_statistic,
    chi2_threshold,
    cusum_alarms,
    cusum_threshold,
)


def test_cusum_average_run_length_matches_siegmund() -> None:
    target = 400.0
    h = cusum_threshold(target, k=0.5)
    z = np.random.default_rng(3).standard_normal((200, 10_000, 1))
    alarms = cusum_alarms(z, h, k=0.5).sum()
    arl = z.size / alarms
    # ~5000 alarms: sampling error of the mean run length ≈ 1.4 %; Siegmund's approximation
    # is within a few % for k = 0.5, h > 2 (Basseville & Nikiforov 1993, §5.2).
    assert abs(arl / target - 1.0) < 0.10, (arl, h)


def test_cusum_detects_a_mean_shift_quickly() -> None:
    h = cusum_threshold(1e4, k=0.5)
    z = np.random.default_rng(4).standard_normal((50, 400, 1))
    z[:, 200:] += 1.0
    first = first_true(cusum_alarms(z, h)[..., 0], 200)
    # Out-of-control ARL for a 1σ shift with k = 0.5 and ARL0 = 1e4 is about 15 samples.
    assert (first >= 200).all() and np.median(first - 200) < 30


def test_chi2_false_alarm_rate() -> None:
    rng = np.random.default_rng(5)
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    L = np.linalg.cholesky(cov)
    r = (rng.standard_normal((1, 300_000, 2)) @ L.T) + 1.0
    W = np.linalg.inv(L)
    s = chi2_statistic(r, np.array([1.0, 1.0]), W)
    thr = chi2_threshold(2, 500.0)
    freq = (s > thr).mean()
    sd = np.sqrt(1 / 500 * (1 - 1 / 500) / s.size)
    assert abs(freq - 1 / 500) < 4 * sd


@pytest.mark.parametrize("k", [1, 6, 24])
def test_chi2_alarms_are_the_statistic_of_the_nan_free_residuals_bit_for_bit(k) -> None:
    # The alarms' one-pass centring must give numpy's chain exactly: the statistic of
    # np.nan_to_num(r) (NaN → 0, ±inf → ±max), false on samples with a NaN component, and
    # the symptoms of the standardised selected directions; on a strided view, as the
    # campaign passes the first half of its directional channels.
    rng = np.random.default_rng(8)
    ch = rng.standard_normal((3, 500, 2 * k)) * 2.0
    ch[1, 300:] = np.nan
    ch[0, 10, 0], ch[2, 20, k - 1], ch[0, 30, 0] = np.inf, -np.inf, -0.0
    ch[2, 40, 0] = np.nan  # one component of one sample
    ch[..., k:] = -ch[..., :k]
    r = ch[..., :k]
    test = Chi2.fit(rng.standard_normal((2, 4000, k)) * 1.5 + 0.3, 200.0, 0.8)
    sel = np.array([0, k, k - 1, 2 * k - 1])
    with np.errstate(over="ignore", invalid="ignore"):
        want = chi2_statistic(np.nan_to_num(r), test.mean, test.W) > test.threshold
        want &= ~np.isnan(r).any(axis=2, keepdims=True)
        z = np.where(sel < k, 1.0, -1.0) * (r[..., sel % k] - test.mean[sel % k])
        want = want & (z / test.std[sel % k] > test.symptom_sigma)
        got = test.alarms(r, sel)
    assert got.dtype == bool and got.shape == (3, 500, 4)
    np.testing.assert_array_equal(got, want)
    assert want.any() and not got[1, 300:].any() and not got[2, 40].any()


@pytest.mark.parametrize("dof", [1, 2, 3, 6, 12, 24, 48])
def test_chi2_threshold_is_scipys_chi2_quantile_bit_for_bit(dof) -> None:
    # thresholds.json's χ² thresholds were written from scipy.stats.chi2.isf; the inverse
    # survival function it evaluates must give the same bits, or every χ² alarm could move.
    from scipy import stats

    for arl in (1.5, 10.0, 500.0, 1e4, 1e5, 123456.7, 1e7):
        assert chi2_threshold(dof, arl) == float(stats.chi2.isf(1.0 / arl, dof)), (dof, arl)


def test_cusum_and_chi2_round_trip_and_checked_fields() -> None:
    r = np.random.default_rng(0).standard_normal((1, 500, 3))
    for test in (Cusum.fit(r, 1e3), Chi2.fit(r, 1e3, 1.5)):
        d = test.to_dict()
        assert type(test).from_dict(d).to_dict() == d
    with pytest.raises(SettingFieldError, match=r"field 'h' is '10\.3', expected a finite number"):
        Cusum.from_dict({**Cusum.fit(r, 1e3).to_dict(), "h": "10.3"})
    with pytest.raises(SettingFieldError, match="field 'threshold' is missing"):
        Chi2.from_dict({k: v for k, v in Chi2.fit(r, 1e3).to_dict().items() if k != "threshold"})
