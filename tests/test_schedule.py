"""Thresholds scheduled on the flight mode: the clock, the envelope's algebra, and what the
schedule buys a matched test on a plant whose residual is loud in one mode and quiet in the
other, with a transient at every mode change."""

import numpy as np
import pytest

from mexfdi.detection.detector import Detector
from mexfdi.detection.directional import directional
from mexfdi.detection.judging import judge
from mexfdi.detection.matched import Matched
from mexfdi.detection.schedule import ModeSchedule, ScheduleError, mode_clock
from mexfdi.detection.setting import Inputs


def test_mode_clock_counts_samples_since_each_change() -> None:
    mode = np.array([[1, 1, 1, 0, 0, 1, 1], [0, 0, 0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(mode_clock(mode), [[0, 1, 2, 0, 1, 0, 1], [0, 1, 2, 3, 4, 5, 6]])
    with pytest.raises(ScheduleError, match="shape"):
        mode_clock(np.zeros(5))


def _plant(runs: int, rng: np.random.Generator, n: int = 3000, switch: int = 2000):
    """Statistic 1 (|noise|) in a loud mode 1 up to ``switch``, 0.1 × in the quiet mode 0
    after it, plus a transient 20·exp(−τ/20) on entering mode 0 that starts up to 5 samples
    late."""
    mode = np.where(np.arange(n) < switch, 1, 0)[None].repeat(runs, axis=0)
    g = np.abs(rng.standard_normal((runs, n, 1)))
    g[:, switch:] *= 0.1
    tau = np.arange(n - switch)
    for r in range(runs):
        d = rng.integers(0, 6)
        g[r, switch + d :, 0] += 20.0 * np.exp(-tau[: n - switch - d] / 20.0)
    return g, mode


def test_schedule_is_an_envelope_that_falls_after_the_transient() -> None:
    rng = np.random.default_rng(3)
    g, mode = _plant(30, rng)
    s = ModeSchedule.fit(g, mode, margin=1.25, lag=5)
    h = s.at(mode)
    # Every fault-free sample lies under the envelope, margin apart.
    assert np.all(1.25 * g <= h + 1e-12)
    for starts, hs in zip(s.starts, s.h, strict=True):
        assert starts[0] == 0 and np.all(np.diff(hs[:, 0]) < 0)  # steps only fall
    quiet = dict(zip(s.modes, s.h, strict=True))[0][:, 0]
    # Settled quiet mode: 1.25 × the largest |noise|·0.1 + what is left of the transient
    # (20·e^(−τ/20) at τ = half the visit ≈ 0), ≈ 0.5; the unscheduled threshold would be
    # 1.25 × the transient's peak ≈ 25, fifty times higher.
    assert quiet[-1] < 0.6 and s.peak[0] > 20.0
    # The lag: a transient 5 samples later than in any tuning run stays under the schedule.
    late = g.copy()
    late[:, 2000:] = 0.1 * np.abs(rng.standard_normal((30, 1000, 1)))
    late[:, 2010:, 0] += 20.0 * np.exp(-np.arange(990) / 20.0)
    assert np.all(late[:, 2000:] <= h[:, 2000:])


def test_schedule_round_trip_unseen_mode_and_bad_input() -> None:
    g, mode = _plant(5, np.random.default_rng(0))
    s = ModeSchedule.fit(g, mode, margin=1.5)
    back = ModeSchedule.from_dict(s.to_dict())
    np.testing.assert_array_equal(back.at(mode), s.at(mode))
    np.testing.assert_array_equal(s.at(np.full((1, 4), 7)), np.broadcast_to(s.peak, (1, 4, 1)))
    with pytest.raises(ScheduleError, match="do not match"):
        ModeSchedule.fit(g, mode[:, :10], margin=1.5)
    with pytest.raises(ScheduleError, match="margin"):
        ModeSchedule.fit(g, mode, margin=0.0)
    with pytest.raises(ScheduleError, match="ascend"):
        ModeSchedule((0,), (np.array([1, 2]),), (np.ones((2, 1)),))


def test_scheduled_matched_test_sees_a_fault_in_the_quiet_mode() -> None:
    # Residuals: loud (σ = 1) in mode 1, quiet (σ = 0.1) in mode 0, with a transient of
    # 10 σ along e0 on entering mode 0. A fault adds 0.5 along e0 in the quiet mode: five
    # quiet σ, but a twentieth of the transient that sets an unscheduled threshold.
    rng = np.random.default_rng(5)
    runs, n, switch = 20, 3000, 1000

    def residual(k: int) -> np.ndarray:
        r = rng.standard_normal((k, n, 2))
        r[:, switch:] *= 0.1
        r[:, switch:, 0] += 10.0 * np.exp(-np.arange(n - switch) / 10.0)
        return r

    mode = np.where(np.arange(n) < switch, 1, 0)[None].repeat(runs, axis=0)
    free = residual(runs)
    faulty = residual(10)
    onset = 2000
    faulty[:, onset + 1 :, 0] += 0.5
    kw = {"window": 10.0, "margin": 1.25, "symptom_samples": 200}
    sched = Matched.fit(("F",), free, {"F": [faulty[:, onset + 1 :]]}, mode_free=mode, **kw)
    flat = Matched.fit(("F",), free, {"F": [faulty[:, onset + 1 :]]}, **kw)
    det = Detector("t", None, ("F",), (0,), np.zeros((1, 1), np.int8), ("d0",), 1, 0)  # type: ignore[arg-type]
    m10 = mode[:10]
    out = judge(det, directional(faulty), sched, onset, 0, 0.1, inputs=Inputs(mode=m10))
    assert out.detected.all() and not out.false_alarm.any()
    assert np.all(out.detection_time < 2.0)
    assert not judge(det, directional(faulty), flat, onset, 0, 0.1).detected.any()
    assert not judge(det, directional(free), sched, None, None, 0.1,
                     inputs=Inputs(mode=mode)).false_alarm.any()
    with pytest.raises(ScheduleError, match=r"matched test: .*flight mode"):
        judge(det, directional(faulty), sched, onset, 0, 0.1)


def _at_by_mask(sched: ModeSchedule, mode: np.ndarray) -> np.ndarray:
    """``at`` as its definition: per mode, the samples in it get the row of the last start
    at or before their time in mode (``searchsorted``); other modes the peak."""
    clock = mode_clock(mode)
    out = np.broadcast_to(sched.peak, (*mode.shape, sched.peak.size)).copy()
    for m, s, h in zip(sched.modes, sched.starts, sched.h, strict=True):
        sel = mode == m
        out[sel] = h[np.searchsorted(s, clock[sel], side="right") - 1]
    return out


def test_thresholds_along_the_runs_are_the_per_mode_lookup() -> None:
    # The compiled lookup copies the rows the masks and searchsorted pick: modes visited and
    # not (the peak), visits shorter and longer than a mode's last step, each mode's steps.
    rng = np.random.default_rng(3)
    sched = ModeSchedule(
        (4, 0, 7),
        (np.array([0, 3, 10]), np.array([0]), np.array([0, 1, 2, 50])),
        (rng.uniform(1, 2, (3, 2)), rng.uniform(1, 2, (1, 2)), rng.uniform(1, 3, (4, 2))))
    mode = np.repeat(rng.choice([0, 4, 7, 9], size=(6, 30)), rng.integers(1, 40, 30), axis=1)
    got = sched.at(mode)
    assert got.shape == (*mode.shape, 2)
    assert got.tobytes() == _at_by_mask(sched, mode).tobytes()
    assert (got[mode == 9] == sched.peak).all()
