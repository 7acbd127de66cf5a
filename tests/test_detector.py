"""The run-time FDI chain on hand-made residuals: directional bands, decisions, times."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from scipy import signal, stats

from mexfdi.detection import evaluation as ev
from mexfdi.detection import isolation as iso
from mexfdi.detection.adaptive import AdaptiveThreshold
from mexfdi.detection.detector import Detector, DetectorError
from mexfdi.detection.directional import directional
from mexfdi.detection.judging import _best_alarming, _outcome, judge, latch
from mexfdi.detection.matched import Matched, weighted_mean
from mexfdi.detection.schedule import ModeSchedule
from mexfdi.detection.setting import Inputs
from mexfdi.detection.statistical import Chi2, Cusum, chi2_statistic, cusum_alarms


def _detector(signature: list[list[int]], selected: tuple[int, ...], window: int = 1) -> Detector:
    return Detector("t", None, ("A", "B"), selected, np.array(signature, np.int8),  # type: ignore[arg-type]
                    tuple(f"d{i}" for i in selected), window, 0)


def test_directional_band_is_the_two_sided_band_split_by_sign() -> None:
    band = ev.Band(np.array([-1.0, -2.0]), np.array([3.0, 0.5]))
    db = band.directional()
    r = np.random.default_rng(0).uniform(-4, 4, (2, 500, 2))
    two_sided = ev.outside(r, band.lower, band.upper)
    split = ev.outside(directional(r), db.lower, db.upper)
    np.testing.assert_array_equal(two_sided, split[..., :2] | split[..., 2:])
    np.testing.assert_array_equal(split[..., :2], r > band.upper)  # r⁺ above the upper bound
    np.testing.assert_array_equal(split[..., 2:], r < band.lower)  # r⁻ below the lower bound


def test_symptom_memory() -> None:
    a = np.zeros((1, 8, 1), bool)
    a[0, 2, 0] = True
    np.testing.assert_array_equal(ev.trailing_count(a, 3)[0, :, 0] > 0, [0, 0, 1, 1, 1, 0, 0, 0])


def test_judge_decides_and_times_isolation() -> None:
    # Residual 0 (direction +) is fault A's symptom, residual 0 (direction −) fault B's.
    det = _detector([[1, 0], [0, 1]], selected=(0, 1), window=1)
    band = ev.Band(np.array([-1.0]), np.array([1.0]))
    r = np.zeros((3, 40, 1))
    r[0, 12:, 0] = 2.0  # A from sample 12, onset 10: detected 0.2 s, isolated 0.2 s
    r[1, 11:14, 0] = -2.0  # first looks like B ...
    r[1, 20:, 0] = 2.0  # ... then A for good: isolation time from onset to sample 20
    r[2, 5, 0] = 2.0  # false alarm before the onset
    out = judge(det, directional(r), band, onset=10, truth=0, ts=0.1)
    np.testing.assert_array_equal(out.false_alarm, [False, False, True])
    np.testing.assert_array_equal(out.detected, [True, True, False])
    np.testing.assert_allclose(out.detection_time, [0.2, 0.1, np.nan])
    np.testing.assert_array_equal(out.decided, [0, 0, 0])
    np.testing.assert_allclose(out.isolation_time, [0.2, 1.0, np.nan])


def test_judge_wrong_isolation_and_fault_free() -> None:
    det = _detector([[1, 0], [0, 1]], selected=(0, 1))
    band = ev.Band(np.array([-1.0]), np.array([1.0]))
    r = np.zeros((2, 30, 1))
    r[0, 15:, 0] = -2.0  # looks like B when A is true
    out = judge(det, directional(r), band, onset=10, truth=0, ts=0.1)
    assert out.decided[0] == 1 and np.isnan(out.isolation_time[0])
    assert out.detected[0] and not out.detected[1] and out.decided[1] == -1
    free = judge(det, directional(r), band, onset=None, truth=None, ts=0.1)
    np.testing.assert_array_equal(free.false_alarm, [True, False])


def test_judge_with_the_selected_channels_given_is_the_same_judge() -> None:
    # A cell judged under many settings copies channels[..., selected] and reads the valid
    # samples once, and passes them.
    rng = np.random.default_rng(4)
    det = _detector([[1, 0, 1], [0, 1, 1]], selected=(0, 3, 1), window=3)
    ch = directional(rng.standard_normal((4, 200, 2)))
    ch[2, 150:] = np.nan
    act = np.abs(rng.standard_normal((4, 200)))
    settings = [ev.Band(np.array([-1.5, -2.0]), np.array([1.8, 1.2])),
                AdaptiveThreshold(np.array([0.1, -0.1]), np.array([1.5, 2.0]),
                                  np.array([0.5, 0.3]), 0.2, 10)]
    for s in settings:
        a = judge(det, ch, s, 100, 1, 0.1, 2, Inputs({10: act}))
        b = judge(det, ch, s, 100, 1, 0.1, 2, Inputs({10: act}, picked=ch[..., [0, 3, 1]],
                                                     valid=~np.isnan(ch[..., 0])))
        for f in fields(a):
            np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
        # the valid samples are the ones read: a run declared shorter is judged shorter
        c = judge(det, ch[:, :120], s, 100, 1, 0.1, 2, Inputs({10: act[:, :120]}))
        cut = np.ones((4, 200), dtype=bool)
        cut[:, 120:] = False
        d = judge(det, ch, s, 100, 1, 0.1, 2, Inputs({10: act}, valid=cut))
        for f in fields(a):
            np.testing.assert_array_equal(getattr(c, f.name), getattr(d, f.name))


def test_a_run_that_stops_is_judged_as_if_its_array_ended_there() -> None:
    # Fault A has symptoms r1+ and r2+, fault B r2+ alone; the symptom memory is 20 samples.
    # Run 0 stops at sample 60 with both in alarm, r1+ since 40 and r2+ since 45 but r1+ back
    # inside from 50: 20 samples after the stop the memory of r1+ fades first, and a
    # decision read there named B. Run 1 lasts the whole array, which is what an array of
    # run 0 alone does not have. Its outcome must not depend on that (it did: the campaign's
    # tables depended on which runs shared a batch).
    det = _detector([[1, 1], [0, 1]], selected=(0, 1), window=20)
    band = ev.Band(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    r = np.zeros((2, 120, 2))
    r[0, 40:50, 0] = 2.0
    r[0, 45:60, 1] = 2.0
    r[0, 60:] = np.nan
    together = judge(det, directional(r), band, onset=30, truth=0, ts=0.1)
    alone = judge(det, directional(r[:1, :60]), band, onset=30, truth=0, ts=0.1)
    assert alone.decided[0] == 0
    for f in fields(alone):
        np.testing.assert_array_equal(getattr(together, f.name)[:1], getattr(alone, f.name))


def test_voting_names_the_residual_with_the_largest_excursion() -> None:
    # Fault A shows on d0 only, fault B on d0 and d1: d1 winning means B, d0 winning means A.
    det = Detector("t", None, ("A", "B"), (0, 1), np.array([[1, 0], [1, 1]], np.int8),  # type: ignore[arg-type]
                   ("d0", "d1"), 5, 0, "voting")
    np.testing.assert_array_equal(det.voting_map(), [0, 1])
    band = ev.Band(np.array([-1.0, -1.0]), np.array([1.0, 4.0]))
    r = np.zeros((2, 30, 2))
    r[0, 12:, 0] = 3.0  # 2 thresholds beyond on d0
    r[0, 12:, 1] = 6.0  # 0.5 threshold beyond on d1: d0 wins → A
    r[1, 12:, 1] = 20.0  # d1 far beyond → B
    ch = np.concatenate((r, -r), axis=-1)[..., [0, 1, 2, 3]]
    out = judge(det, ch, band, onset=10, truth=0, ts=0.1)
    np.testing.assert_array_equal(out.decided, [0, 1])
    with pytest.raises(DetectorError, match="isolation"):
        Detector("t", None, (), (), np.zeros((0, 0), np.int8), (), 1, 0, "majority")  # type: ignore[arg-type]


def test_bad_detector_file(tmp_path) -> None:
    p = tmp_path / "d.json"
    p.write_text('{"format": "mexfdi.detector/1"}')
    with pytest.raises(DetectorError, match="'name' is missing"):
        Detector.load(p)
    p.write_text("not json")
    with pytest.raises(DetectorError, match="cannot read"):
        Detector.load(p)


def test_cusum_and_adaptive_evaluators_give_directional_alarms() -> None:
    rng = np.random.default_rng(1)
    r = rng.standard_normal((2, 300, 2))
    r[0, 150:, 0] += 3.0  # an upward shift on component 0 of run 0
    cus = Cusum.fit(rng.standard_normal((1, 5000, 2)), arl=1e4)
    a = cus.channel_alarms(directional(r), range(4), Inputs())
    np.testing.assert_array_equal(a, cusum_alarms((r - cus.mean) / cus.std, cus.h, cus.k,
                                                     directional=True))
    assert a[0, 150:, 0].any() and not a[0, 150:, 2].any()  # up, not down
    act = np.zeros((2, 300))
    act[1] = 1.0
    ad = AdaptiveThreshold(np.zeros(2), np.array([1.0, 1.0]), np.array([2.0, 2.0]), 0.0, 1)
    x = np.full((2, 300, 2), 2.0)  # outside c = 1 where inactive, inside c + α = 3 where active
    al = ad.channel_alarms(directional(x), range(4), Inputs({1: act}))
    assert al[0, :, :2].all() and not al[1].any() and not al[0, :, 2:].any()
    with pytest.raises(DetectorError, match="activity"):
        ad.channel_alarms(directional(x), range(4), Inputs())


def test_alarms_of_the_selected_residuals_alone_are_those_of_all_selected() -> None:
    # judge evaluates a per-residual threshold on the selected directional residuals only;
    # every setting kind must give the same alarms as evaluating all and selecting after.
    rng = np.random.default_rng(3)
    r = rng.standard_normal((2, 400, 3)) * np.array([1.0, 2.0, 0.5])
    r[1, 200:, 2] += 2.0
    ch = directional(r)
    act = rng.uniform(0.0, 1.0, (2, 400))
    settings = [ev.sigma_band(r, 1.5), Cusum.fit(rng.standard_normal((1, 5000, 3)), arl=1e3),
                Chi2.fit(rng.standard_normal((1, 5000, 3)), arl=1e3),
                AdaptiveThreshold(np.zeros(3), np.full(3, 1.0), np.full(3, 0.5), 0.1, 1)]
    for sel in ([5, 0, 2], [4], list(range(6))):
        for s in settings:
            every = s.channel_alarms(ch, range(6), Inputs({1: act}))
            np.testing.assert_array_equal(s.channel_alarms(ch, sel, Inputs({1: act})),
                                          every[..., sel])


def test_chi2_evaluator_detects_with_the_test_and_isolates_by_direction() -> None:
    rng = np.random.default_rng(2)
    chi = Chi2.fit(rng.standard_normal((1, 20000, 3)), arl=1e4)
    assert chi.threshold == pytest.approx(stats.chi2.isf(1e-4, 3))
    r = rng.standard_normal((1, 400, 3))
    r[0, 200:, 1] -= 6.0  # component 1 pushed down
    a = chi.channel_alarms(directional(r), range(6), Inputs())
    test = chi2_statistic(r, chi.mean, chi.W)[..., 0] > chi.threshold
    # Symptoms only where the χ² test alarms, and the pushed component shows downwards.
    assert not a[~test].any()
    assert a[0, 200:, 3 + 1].mean() > 0.9 and a[0, 200:, 1].mean() < 0.05


def test_matched_statistics_against_the_recursion() -> None:
    """One-sided and two-sided weighted mean of the projection, written out by hand."""
    rng = np.random.default_rng(11)
    z = rng.standard_normal((2, 60, 2))
    v = np.array([[0.6, 0.8], [1.0, 0.0]])
    one = ModeSchedule.constant(np.ones(2))
    test = Matched(("a", "b"), np.zeros(2), np.eye(2), v, np.array([False, True]),
                      -1.0 / np.log(0.8), np.inf, v, np.array([False, True]), one, 1.0)
    g = test.statistics(z)
    for r in range(2):
        m = np.zeros(2)
        for t in range(60):
            m = 0.8 * m + 0.2 * (v @ z[r, t])
            np.testing.assert_allclose(g[r, t], [m[0], abs(m[1])], atol=1e-12)


def _matched_case() -> tuple[Matched, np.ndarray]:
    # Fault-free: correlated Gaussian residuals. A pushes along +e0, B along −(e0 + e1)/√2,
    # C either way along e2 (the sign differs from run to run, as for a frozen sensor).
    rng = np.random.default_rng(4)
    L = np.array([[1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.2, -0.3, 0.7]])
    free = rng.standard_normal((20, 2000, 3)) @ L.T
    shifts = {"A": np.array([3.0, 0.0, 0.0]), "B": -np.array([2.0, 2.0, 0.0]) / np.sqrt(2)}

    def faulty(f: str, runs: int) -> np.ndarray:
        r = rng.standard_normal((runs, 200, 3)) @ L.T
        if f == "C":
            return r + rng.choice([-2.0, 2.0], size=(runs, 1, 1)) * np.array([0, 0, 1.0])
        return r + shifts[f] @ L.T

    test = Matched.fit(("A", "B", "C"), free, {f: [faulty(f, 10)] for f in "ABC"},
                          window=10.0, margin=1.25, symptom_samples=50)
    return test, L


def test_matched_fit_recovers_directions_sides_and_thresholds() -> None:
    test, L = _matched_case()
    W = np.linalg.inv(L)  # the whitening the fit should find, up to sampling error
    expected = {0: W @ (np.array([3.0, 0, 0]) @ L.T), 1: W @ (-np.array([2.0, 2, 0]) @ L.T)}
    for i, e in expected.items():
        assert test.directions[i] @ (e / np.linalg.norm(e)) > 0.99
    assert abs(test.directions[2] @ (W @ L @ np.array([0, 0, 1.0]))) / np.linalg.norm(
        W @ L @ np.array([0, 0, 1.0])
    ) > 0.99
    np.testing.assert_array_equal(test.two_sided, [False, False, True])
    back = Matched.from_dict(test.to_dict())
    assert back.schedule.to_dict() == test.schedule.to_dict()
    assert back.faults == test.faults


def test_judge_with_matched_cusum_detects_and_isolates() -> None:
    test, L = _matched_case()
    det = Detector("t", None, ("A", "B", "C"), (0,), np.zeros((3, 1), np.int8),  # type: ignore[arg-type]
                   ("d0",), 1, 0)
    rng = np.random.default_rng(9)
    onset = 100
    for truth, shift in enumerate((np.array([3.0, 0, 0]), -np.array([2.0, 2, 0]) / np.sqrt(2),
                                   np.array([0, 0, -2.0]))):
        r = rng.standard_normal((10, 400, 3)) @ L.T
        r[:, onset + 1 :] += shift @ L.T
        out = judge(det, directional(r), test, onset=onset, truth=truth, ts=0.1)
        assert out.detected.all() and not out.false_alarm.any()
        np.testing.assert_array_equal(out.decided, truth)
        assert np.nanmax(out.detection_time) < 3.0  # a 2–3 σ shift: within a few seconds
    with pytest.raises(DetectorError, match="matched test"):
        other = Detector("t", None, ("A", "B"), (0,), np.zeros((2, 1), np.int8),  # type: ignore[arg-type]
                         ("d0",), 1, 0)
        judge(other, directional(r), test, onset=onset, truth=0, ts=0.1)


def test_matched_fit_a_weak_fault_that_pushes_one_way_is_one_sided() -> None:
    # A shift of 0.3 σ along e0 in every faulty run: small against the sample noise (the
    # spread of single samples is ≈ 3 × the shift) but of one sign in every run, as a
    # stuck-closed valve that fires seldom. One-sided, its direction the shift's.
    rng = np.random.default_rng(11)
    free = rng.standard_normal((20, 2000, 2))
    faulty = rng.standard_normal((30, 100, 2)) + np.array([0.3, 0.0])
    test = Matched.fit(("A",), free, {"A": [faulty]}, window=10.0, margin=1.25,
                          symptom_samples=100)
    assert not test.two_sided[0]
    assert test.directions[0] @ np.array([1.0, 0.0]) > 0.95


def test_matched_clipped_isolation_is_not_led_by_one_diverging_component() -> None:
    # Fault A (a dead sensor): +3 σ on e1 at once, and on e0 ±2 σ over the symptom window,
    # growing to 30 σ later (the loop diverges, either way). Fault B (a drift): +10 σ on e0
    # and −1 σ on e1. Unclipped, a run of A whose e0 has grown lies nearest B's direction;
    # with the components clipped to ±3 σ, e1 decides.
    rng = np.random.default_rng(21)
    free = rng.standard_normal((20, 2000, 2))
    shift_a = np.stack([2.0 * rng.choice([-1.0, 1.0], size=20), np.full(20, 3.0)], axis=1)
    faulty = {"A": [rng.standard_normal((20, 200, 2)) + shift_a[:, None, :]],
              "B": [rng.standard_normal((20, 200, 2)) + np.array([10.0, -1.0])]}
    det = Detector("t", None, ("A", "B"), (0,), np.zeros((2, 1), np.int8), ("d0",), 1, 0)  # type: ignore[arg-type]
    onset = 100
    r = rng.standard_normal((10, 400, 2))
    r[:, onset + 1 :] += np.array([30.0, 3.0])
    for clip, decided in ((np.inf, 1), (3.0, 0)):
        # The decision over 5 time constants of the weighting, as the gyro's (the weighted
        # mean forgets the pre-onset samples first).
        test = Matched.fit(("A", "B"), free, faulty, window=10.0, margin=1.25,
                              symptom_samples=200, isolation=50, clip=clip)
        out = judge(det, directional(r), test, onset=onset, truth=0, ts=0.1)
        assert out.detected.all()
        np.testing.assert_array_equal(out.decided, decided)


def test_weighted_mean_is_the_recursion_bit_for_bit() -> None:
    # m(t) = λ m(t−1) + (1 − λ) z(t) from m = 0, NaN counting as 0: the filter form gives the
    # very bits of the loop (the same two products, summed), so no decision can move.
    rng = np.random.default_rng(8)
    z = rng.standard_normal((3, 500, 4))
    z[1, 200:] = np.nan
    lam = float(np.exp(-0.1))
    m, ref = np.zeros((3, 4)), np.empty(z.shape)
    for t in range(500):
        m = lam * m + (1.0 - lam) * np.nan_to_num(z[:, t])
        ref[:, t] = m
    np.testing.assert_array_equal(weighted_mean(z, lam), ref)
    # And scipy's one-pole filter (the compiled loop replaced it in the campaign's jobs).
    zt = np.nan_to_num(z).transpose(0, 2, 1)
    lf = signal.lfilter([1.0 - lam], [1.0, -lam], zt, axis=-1).transpose(0, 2, 1)
    np.testing.assert_array_equal(weighted_mean(z, lam), lf)
    # Bounded first: the bits of the filter of np.clip (values beyond the bound, ±inf, NaN).
    z[0, :50] *= 5.0
    z[2, 7] = np.inf
    z[2, 9] = -np.inf
    for clip in (0.5, 3.0):
        want = weighted_mean(np.clip(z, -clip, clip), lam)
        assert np.array_equal(weighted_mean(z, lam, clip).view(np.uint64), want.view(np.uint64))


def test_latch_holds_an_episode_decision_and_reopens_after_a_quiet_release() -> None:
    d = np.full((2, 60), -1, np.int64)
    # run 0: a false alarm naming fault 1 that clears, then 10 quiet samples (≥ release 5),
    # then the fault, named 0 at first and 2 once the loop has turned the residual away
    d[0, 3:5] = 1
    d[0, 15:18] = 0
    d[0, 18:40] = 2
    # run 1: the same fault's alarm flickers with gaps shorter than the release
    d[1, 10:13] = 0
    d[1, 15:16] = 2
    d[1, 19:30] = 2
    out = latch(d, isolation=3, release=5)
    # the false alarm's episode: its samples as named over the first 3, then its decision held
    np.testing.assert_array_equal(out[0, 3:15], [1, 1, -1] + [1] * 9)
    np.testing.assert_array_equal(out[0, 15:], 0)  # a new episode decides for the fault
    np.testing.assert_array_equal(out[1, 10:], 0)  # one episode: its first decision holds
    np.testing.assert_array_equal(out[:, :3], -1)


def test_trailing_count_is_the_sliding_window_sum() -> None:
    # The compiled running count against a sum over each window, computed independently.
    rng = np.random.default_rng(11)
    flags = rng.random((3, 90, 4)) < 0.3
    for window in (1, 2, 7, 90, 200):
        want = np.stack([flags[:, max(0, t - window + 1) : t + 1].sum(axis=1)
                         for t in range(90)], axis=1)
        np.testing.assert_array_equal(ev.trailing_count(flags, window), want)
    with pytest.raises(ev.EvaluationError, match="window"):
        ev.trailing_count(flags, 0)


def _outcome_numpy(alarms, decisions, valid, onset, truth, ts: float):
    # The outcome read array by array (the masked alarms and decisions, numpy's any and
    # argmax along them): the reference of the compiled pass of detector._outcome.
    alarms = alarms & valid[..., None]
    decisions = np.where(valid, decisions, -1)
    d = ev.detect(alarms.any(axis=2), onset, ts)
    runs, n = decisions.shape
    named = decisions >= 0
    last = np.where(named.any(axis=1), n - 1 - np.argmax(named[:, ::-1], axis=1), -1)
    decided = np.where(last >= 0, decisions[np.arange(runs), np.maximum(last, 0)], -1)
    if onset is None or truth is None:
        iso_time = np.full(runs, np.nan)
    else:
        wrong = (decisions != truth) & valid
        wrong[:, : onset + 1] = False
        last_wrong = np.where(wrong.any(axis=1), n - 1 - np.argmax(wrong[:, ::-1], axis=1),
                              onset)
        iso_time = np.where((decided == truth) & d.detected, (last_wrong + 1 - onset) * ts,
                            np.nan)
    # Without telemetry the diagnosis set is the decided fault alone: bit ``decided``.
    sets = np.array([0 if x < 0 else 2 ** int(x) for x in decided], dtype=np.int64)
    return d.false_alarm, d.detected, d.detection_time, decided, iso_time, d.first_alarm, sets


@pytest.mark.parametrize(("onset", "truth"), [(None, None), (0, 1), (137, 2), (137, None),
                                              (299, 0), (400, 1)])
def test_outcome_pass_is_the_array_reading(onset, truth) -> None:
    # Runs quiet, in alarm from the start, stopping (in alarm and not), deciding the truth
    # late, wrongly, or never; onsets at 0, inside, at the last sample and past the end.
    rng = np.random.default_rng(3 + (onset or 0))
    runs, n, k = 9, 300, 3
    alarms = rng.random((runs, n, k)) < np.array([0.0, 0.002, 0.02, 0.3, 1.0, 0.01, 0.05,
                                                    0.5, 0.1])[:, None, None]
    decisions = np.where(alarms.any(axis=2), rng.integers(0, 3, (runs, n)), -1)
    decisions[6, 200:] = 2
    valid = np.ones((runs, n), bool)
    valid[2, 150:] = False
    valid[3, 10:] = False
    valid[7, 290:] = False
    got = _outcome(alarms, decisions, valid, onset, truth, 0.1)
    want = _outcome_numpy(alarms, decisions, valid, onset, truth, 0.1)
    for f, w in zip(fields(got), want, strict=True):
        np.testing.assert_array_equal(getattr(got, f.name), w, err_msg=f.name)


def test_best_alarming_is_numpys_argmax_of_the_alarming_scores() -> None:
    # Ties (the first wins), NaN scores (the first NaN wins, alarming or quiet), −inf and
    # +inf scores, samples with no alarm (−1).
    rng = np.random.default_rng(11)
    alarms = rng.random((5, 400, 4)) < 0.4
    score = rng.integers(-2, 3, (5, 400, 4)).astype(float)
    pick = rng.random((5, 400, 4))
    score[pick < 0.05] = np.nan
    score[(pick >= 0.05) & (pick < 0.08)] = -np.inf
    score[(pick >= 0.08) & (pick < 0.1)] = np.inf
    want = np.where(alarms.any(axis=2),
                    np.argmax(np.where(alarms, score, -np.inf), axis=2), -1)
    np.testing.assert_array_equal(_best_alarming(alarms, score), want)


def _chain_reference(det: Detector, raw: np.ndarray, valid: np.ndarray, onset, truth,
                     ts: float, persistence: int):
    # judge's outcome under signature isolation array by array: persistence, burn-in,
    # symptom memory, the signature look-up, then the outcome read from valid samples.
    alarms = ev.persistent(raw, persistence)
    alarms[:, : det.burn_in] = False
    decisions = iso.isolate_signature(ev.trailing_count(alarms, det.window) > 0, det.signature)
    return _outcome_numpy(alarms, decisions, valid, onset, truth, ts)


@pytest.mark.parametrize("contiguous", [False, True])
@pytest.mark.parametrize("persistence", [1, 3])
@pytest.mark.parametrize(("onset", "truth"), [(None, None), (120, 1), (120, None), (0, 2)])
def test_compiled_signature_judge_equals_the_array_chain(persistence, onset, truth,
                                                         contiguous) -> None:
    # The pass reads the alarms in their own layout: residual-major as the fancy index on
    # the last axis leaves them (judge_cell's picked residuals), or C-ordered.
    rng = np.random.default_rng(persistence * 7 + (onset or 0))
    det = Detector("t", None, ("A", "B", "C"), (0, 1, 2, 3),  # type: ignore[arg-type]
                   np.array([[1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 0, 1]], np.int8),
                   ("a", "b", "c", "d"), 15, 10)
    r = rng.standard_normal((6, 400, 2)) * 0.8
    r[1:4, 130:] += np.array([1.8, -1.5])  # faults: some runs outside for good
    r[2, 300:] = np.nan  # runs that stop, one of them in alarm
    r[4, 50:] = np.nan
    ch = directional(r)
    band = ev.Band(np.array([-1.6, -1.4]), np.array([1.5, 1.7]))
    picked = ch[..., list(det.selected)]
    assert not picked.flags.c_contiguous
    picked = np.ascontiguousarray(picked) if contiguous else picked
    out = judge(det, ch, band, onset, truth, 0.1, persistence, Inputs(picked=picked))
    raw = ev.outside(ch[..., list(det.selected)], *(
        getattr(band.directional(), b)[list(det.selected)] for b in ("lower", "upper")))
    want = _chain_reference(det, raw, ~np.isnan(ch[..., 0]), onset, truth, 0.1, persistence)
    for f, w in zip(fields(out), want, strict=True):
        np.testing.assert_array_equal(getattr(out, f.name), w, err_msg=f.name)
