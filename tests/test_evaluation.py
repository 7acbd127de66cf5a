"""The fixed bands and the detection decisions against hand computation and probability
theory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from mexfdi.detection import evaluation as ev
from mexfdi.detection.setting_fields import SettingFieldError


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


def test_a_grid_of_bands_reads_the_residuals_once_and_gives_each_bands_bits() -> None:
    # The tuning builds its dozens of candidates from one pass over the fault-free samples;
    # each must be the band built alone, bit for bit (the trade-off tables are compared
    # byte for byte), and the formula of the module notes on numpy's own statistics.
    rng = np.random.default_rng(11)
    r = rng.standard_normal((3, 400, 4)) * [1.0, 0.1, 3.0, 0.01] + [0.5, -2.0, 0.0, 1e-3]
    r[1, 300:] = np.nan
    flat = r.reshape(-1, 4)[~np.isnan(r.reshape(-1, 4)).any(axis=1)]
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    m, s = flat.mean(axis=0), flat.std(axis=0, ddof=1)
    ths = np.round(np.arange(0.0, 1.0 + 0.025, 0.05), 6)
    for th, b in zip(ths, ev.th_bands(r, ths), strict=True):
        one = ev.th_band(r, float(th))
        for got in (b, one):
            assert got.lower.tobytes() == (lo - th * np.abs(lo)).tobytes()
            assert got.upper.tobytes() == (hi + th * np.abs(hi)).tobytes()
            assert got.parameter == float(th)
    for sigma, b in zip((1.0, 2.5, 6.0), ev.sigma_bands(r, (1.0, 2.5, 6.0)), strict=True):
        assert b.lower.tobytes() == (m - sigma * s).tobytes()
        assert b.upper.tobytes() == (m + sigma * s).tobytes()
        assert b.lower.tobytes() == ev.sigma_band(r, sigma).lower.tobytes()
    # Every parameter is checked before the residuals are read; no parameter, nothing read.
    with pytest.raises(ev.EvaluationError, match=r"th: .*-0\.5"):
        ev.th_bands(np.full((1, 5, 1), np.nan), [0.1, -0.5])
    assert ev.sigma_bands(np.full((1, 5, 1), np.nan), []) == []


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


def test_band_round_trip_and_checked_fields() -> None:
    b = ev.th_band(np.array([[-2.0, 1.0], [1.0, 3.0]]), 0.1)
    back = ev.Band.from_dict(b.to_dict())
    assert back.to_dict() == b.to_dict() and back.kind == "th"
    with pytest.raises(SettingFieldError, match=r"field 'upper' has shape \(1,\), expected \(2,\)"):
        ev.Band.from_dict({**b.to_dict(), "upper": [1.0]})
    with pytest.raises(SettingFieldError, match=r"field 'lower' has shape \(2,\), expected \(3,\)"):
        ev.Band.from_dict(b.to_dict(), k=3)
