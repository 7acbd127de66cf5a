"""Campaign metrics on hand-made outcome sets, intervals, table formats and the lecture's
table ids, columns and row order."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from mexfdi.campaign import metrics
from mexfdi.files import lecture
from mexfdi.stages import tables as tb


def _o(case, t, run, *, fa=False, det=True, ok=True, dt=1.0, it=2.0, cpu=0.5, setting="s",
       crit="None", ft=math.nan, dormant=False):
    return {"detector": "thruster", "setting": setting, "fault_case": case, "fault_time": t,
            "run": run, "false_alarm": fa, "detected": det, "correct_isolation": ok,
            "detection_time": dt if det else math.nan, "isolation_time": it if ok else math.nan,
            "cpu_time_s": cpu, "decided_fault": case if ok else "Thruster4Open",
            "failure_criterion": crit, "failure_time": ft, "max_disturbance_time": 5.0,
            "max_depointing": 0.1, "max_rate": 0.01, "simulation_time": 99.9,
            "dormant": dormant, "diagnosis": (case if ok else "Thruster4Open") if det else "None",
            "distinguishable": True}


SPEC = lecture.TableSpec("x", "monte_carlo", "thruster", "sigma", 3.0, "", math.nan)


def test_rates_by_hand() -> None:
    nan = math.nan
    outcomes = [
        _o("None", nan, 0, fa=True, det=False, ok=False), _o("None", nan, 1, det=False, ok=False),
        _o("None", nan, 2, det=False, ok=False), _o("None", nan, 3, det=False, ok=False),
        _o("Thruster2Open", 100.0, 0, dt=1.0, it=3.0),
        _o("Thruster2Open", 100.0, 1, dt=3.0, ok=False),  # detected, isolated wrong
        _o("Thruster2Open", 100.0, 2, det=False, ok=False),  # missed
        _o("Thruster2Open", 100.0, 3, dt=2.0, it=5.0, fa=True),  # false alarm before onset
        _o("Thruster2Open", 100.0, 4, setting="other"),  # another setting: ignored
    ]
    (row,) = tb.monte_carlo_rows(outcomes, "thruster", "s", [("Thruster2Open", 100.0)], SPEC)
    assert row["false_alarm_rate"] == 0.25  # one fault-free run of four
    assert row["pre_onset_false_alarm_rate"] == 0.25
    assert row["correct_isolation_rate"] == 0.5
    assert row["wrong_isolation_rate"] == 0.25
    assert row["missed_fault_rate"] == 0.25
    assert row["fault_alarm_probability"] == 0.75
    assert row["mean_detection_time"] == pytest.approx(2.0)  # (1 + 3 + 2) / 3
    assert row["mean_isolation_time"] == pytest.approx(4.0)  # (3 + 5) / 2, correct ones only
    assert row["monte_carlo_runs"] == 4 and row["fault_free_runs"] == 4
    assert row["detection_time_p50"] == 2.0
    assert (row["correct_isolation_rate_lo"], row["correct_isolation_rate_hi"]) == pytest.approx(
        metrics.clopper_pearson(2, 4)
    )
    assert row["detected_before_failure_rate"] == 0.75  # the plant never failed: 3 detected
    assert row["dormant_rate"] == 0.0
    assert row["median_detection_time"] == 2.0


def test_detection_before_failure_and_dormant_runs_by_hand() -> None:
    nan = math.nan
    outcomes = [
        _o("None", nan, 0, det=False, ok=False),
        _o("Thruster4Closed", 100.0, 0, dt=0.5, crit="Torque", ft=130.0),  # before the failure
        _o("Thruster4Closed", 100.0, 1, dt=40.0, crit="Torque", ft=130.0),  # after it? no: at 140
        _o("Thruster4Closed", 100.0, 2, dt=30.0, crit="Torque", ft=130.0),  # at the failure
        _o("Thruster4Closed", 100.0, 3, det=False, ok=False, dormant=True),  # never commanded
    ]
    (row,) = tb.monte_carlo_rows(outcomes, "thruster", "s", [("Thruster4Closed", 100.0)], SPEC)
    # Run 1 detects at 140 s, after the plant failed at 130 s (impossible in a real campaign,
    # whose data stop at the failure, but the rule must not count it); run 2 at the failure
    # sample itself: not before it.
    assert row["detected_before_failure_rate"] == 0.25
    assert row["dormant_rate"] == 0.25
    assert row["missed_fault_rate"] == 0.25  # the dormant run stays a missed one
    assert row["median_detection_time"] == 30.0  # over 0.5, 40, 30 (no dormant run detected)


def test_clopper_pearson_against_definition() -> None:
    lo, hi = metrics.clopper_pearson(3, 20)
    # Exact limits: P(X >= 3 | lo) = 0.025 and P(X <= 3 | hi) = 0.025.
    assert stats.binom.sf(2, 20, lo) == pytest.approx(0.025, rel=1e-6)
    assert stats.binom.cdf(3, 20, hi) == pytest.approx(0.025, rel=1e-6)
    assert metrics.clopper_pearson(0, 10)[0] == 0.0 and metrics.clopper_pearson(10, 10)[1] == 1.0
    assert metrics.clopper_pearson(0, 10)[1] == pytest.approx(1 - 0.025 ** (1 / 10))


@pytest.mark.parametrize("n", [1, 2, 7, 10, 50, 100, 1000])
def test_clopper_pearson_is_scipys_beta_quantile_bit_for_bit(n) -> None:
    # The tables' interval columns were written from scipy.stats.beta.ppf; the inverse
    # incomplete beta function it evaluates must give the same bits, or every table's
    # interval columns change in their last digits.
    a = 1.0 - 0.95  # the tail probabilities as the function forms them
    for k in range(n + 1):
        lo, hi = metrics.clopper_pearson(k, n)
        want_lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
        want_hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
        assert (lo, hi) == (want_lo, want_hi), (k, n)


def test_single_run_row_uses_the_first_run() -> None:
    outcomes = [_o("Thruster2Open", 100.0, 1, ok=False), _o("Thruster2Open", 100.0, 0, ok=False)]
    outcomes[1]["failure_criterion"] = "Attitude"
    (row,) = tb.single_run_rows(outcomes, "thruster", "s", [("Thruster2Open", 100.0)], SPEC)
    assert row["failure_criterion"] == "Attitude"
    assert row["fault_isolation"] == "Not Isolable" and row["not_isolable_from"] == "Thruster4Open"
    outcomes[1]["failure_criterion"] = "None"
    (row,) = tb.single_run_rows(outcomes, "thruster", "s", [("Thruster2Open", 100.0)], SPEC)
    assert row["failure_criterion"] == "NotDetected"  # the lecture's word for no failure


def test_wall_time_sentence() -> None:
    assert tb.wall_time_sentence(7612.02) == (
        "The Monte Carlo simulation took: 0 day(s), 2 hour(s), 6 minute(s) and 52.02 seconds."
    )


def test_manifest_and_lecture_columns() -> None:
    specs = lecture.manifest()
    assert [s.id for s in specs] == ["21", "22", "23", "24", "25", "26", "27", "28",
                                     "21a", "22a", "23a", "24a"]
    for s in specs:
        header = lecture.rows(s)[0].keys()
        # The lecture's CPU-time column is in our CPU-time table, not beside the rates.
        cols = (*tb.MC_COLUMNS, tb.MEAN_CPU) if s.kind == "monte_carlo" else tb.SINGLE_COLUMNS
        assert tuple(header) == cols
    assert specs[0].setting == "sigma2.316" and specs[5].setting == "th0.1"


def test_our_tables_read_their_setting_whatever_the_detector_name() -> None:
    # Detector names may contain "_" (config pattern ^[A-Za-z0-9_-]+$). The setting of our
    # tables used to be parsed back out of the table id "{detector}_{setting}", which for
    # a detector "gyro_1" gave the setting "1_tuned_sigma" and a KeyError in the tables stage.
    specs = lecture.manifest()
    assert all(s.lecture for s in specs)
    assert specs[0].setting == "sigma2.316"
    ours = {s.id: s for s in lecture.our_table_specs(
        {"gyro_1": ["Gyro1Null"], "thruster_a": ["Thruster2Open", "Thruster4Closed"]})}
    # A detector of thruster faults has the actuator-fault CUSUM's table besides.
    gyro = {"tuned_sigma": "sigma", "tuned_th": "th", "cusum": "cusum", "chi2": "chi2",
            "adaptive": "adaptive", "matched": "matched"}
    thruster = {**gyro, "fault_cusum": "fault_cusum"}
    assert len(ours) == len(gyro) + len(thruster)
    for det, settings in (("gyro_1", gyro), ("thruster_a", thruster)):
        for setting, kind in settings.items():
            spec = ours[f"{det}_{setting}"]
            assert (spec.setting, spec.detector, spec.evaluation) == (setting, det, kind)
            assert spec.kind == "monte_carlo" and not spec.lecture


def test_vs_lecture_puts_every_lecture_table_beside_ours() -> None:
    family = [s for s in lecture.manifest() if s.kind == "monte_carlo" and s.detector == "thruster"]
    assert [s.id for s in family] == ["21", "22", "25", "26"]
    row = {"fault_case": "Thruster4Closed", "fault_time": 300.0, "missed_fault_rate": 0.02}
    text = tb.vs_lecture([row], ("fault_case", "fault_time", "missed_fault_rate"), family, "T")
    line = next(x for x in text.splitlines() if x.startswith("| Thruster4Closed"))
    # The lecture's own TSVs, read here without the module's reader.
    theirs = []
    for spec in family:
        with open(lecture.LECTURE_DIR / spec.file) as f:
            hdr, *body = [x.rstrip("\n").split("\t") for x in f]
        r = next(b for b in body if b[0] == "Thruster4Closed" and float(b[1]) == 300.0)
        theirs.append(r[hdr.index("missed_fault_rate")])
    assert line.split(" | ")[2].rstrip(" |") == " / ".join(["0.020", *theirs])
    assert "ours / lecture table 21 / 22 / 25 / 26" in text
    # A table the lecture does not have: dashes, never an error.
    ours = lecture.TableSpec("x", "monte_carlo", "thruster", "sigma", 3.0, "", math.nan)
    assert "0.020 / —" in tb.vs_lecture([row], ("fault_case", "fault_time", "missed_fault_rate"),
                                        [ours], "T")


def test_cpu_time_rows_by_hand() -> None:
    from mexfdi.campaign.outcomes import Timings

    def t(case, ft, run, cpu, setting="s"):
        return {"detector": "thruster", "setting": setting, "fault_case": case,
                "fault_time": ft, "run": run, "cpu_time_s": cpu}

    timings = Timings([t("Thruster2Open", 100.0, 0, 0.2), t("Thruster2Open", 100.0, 1, 0.4),
                       t("Thruster2Open", 100.0, 0, 0.2, "other"),
                       t("Thruster2Open", 300.0, 0, 1.0),
                       {**t("Thruster2Open", 100.0, 0, 9.0), "detector": "gyro"}],
                      {"None": 1.0, "Thruster2Open": 2.0})
    rows = tb.cpu_time_rows(timings, "thruster", [("Thruster2Open", 100.0),
                                                  ("Thruster2Open", 300.0)])
    assert [r["monte_carlo_runs"] for r in rows] == [2, 1]
    assert rows[0][tb.MEAN_CPU] == pytest.approx((0.2 + 0.4 + 0.2) / 3)  # runs and settings
    assert rows[1][tb.MEAN_CPU] == 1.0
