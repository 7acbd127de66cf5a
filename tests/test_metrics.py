"""The cell metrics have one definition: the tuning's scores (from judged outcomes) and the
tables' rows (from the outcome rows the campaign writes) agree on the same runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mexfdi.campaign import metrics
from mexfdi.detection.diagnosis import names, singletons
from mexfdi.detection.judging import Outcome


def _outcome(fa, det, dt, dec, it) -> Outcome:
    return Outcome(np.array(fa, bool), np.array(det, bool), np.array(dt, float),
                   np.array(dec, np.int64), np.array(it, float),
                   np.zeros(len(fa), np.int64), singletons(np.array(dec, np.int64)))


FAULTS = ("E", "F", "G")


def _rows(o: Outcome, truth: int | None, case: str) -> list[dict]:
    # What cells.outcome_rows keeps of a judged run.
    return [{"false_alarm": bool(o.false_alarm[i]), "detected": bool(o.detected[i]),
             "diagnosis": "|".join(names(FAULTS, int(o.diagnosis[i]))) or "None",
             "distinguishable": True,
             "correct_isolation": bool(o.detected[i]) and truth is not None
             and int(o.decided[i]) == truth,
             "detection_time": float(o.detection_time[i]),
             "isolation_time": float(o.isolation_time[i]), "cpu_time_s": 0.1,
             "failure_criterion": "None", "failure_time": math.nan, "fault_time": 100.0,
             "dormant": False, "fault_case": case}
            for i in range(o.detected.size)]


def test_tuning_score_and_table_row_agree() -> None:
    nan = math.nan
    # Five faulty runs of fault 1: correct, wrong (decided 0), missed, correct with a
    # pre-onset false alarm, and detected with no decision; four fault-free runs, one alarming.
    faulty = _outcome([0, 0, 0, 1, 0], [1, 1, 0, 1, 1], [0.5, 2.0, nan, 1.5, 3.0],
                      [1, 0, -1, 1, -1], [1.0, nan, nan, 4.0, nan])
    free = _outcome([1, 0, 0, 0], [0, 0, 0, 0], [nan] * 4, [-1] * 4, [nan] * 4)
    score = metrics.rates([faulty], [free], [1], pre_onset=False)
    row = metrics.cell_row(_rows(faulty, 1, "F"), _rows(free, None, "None"))
    for name in ("false_alarm_rate", "correct_isolation_rate", "wrong_isolation_rate",
                 "missed_fault_rate", "mean_detection_time", "mean_isolation_time",
                 "fault_alarm_probability"):
        assert getattr(score, name) == row[name], name
    assert score.runs == row["monte_carlo_runs"] == 5
    # By hand: 2 of 5 correct, 2 detected otherwise, 1 missed; 1 of 4 fault-free alarms.
    assert (row["correct_isolation_rate"], row["wrong_isolation_rate"]) == (0.4, 0.4)
    assert (row["missed_fault_rate"], row["false_alarm_rate"]) == (0.2, 0.25)
    assert row["mean_detection_time"] == pytest.approx((0.5 + 2.0 + 1.5 + 3.0) / 4)
    assert row["mean_isolation_time"] == pytest.approx(2.5)
    # The tuning's own score also counts the faulty runs' pre-onset alarms: 2 of 9 runs.
    assert metrics.rates([faulty], [free], [1]).false_alarm_rate == pytest.approx(2 / 9)
    # Sets of the decided fault alone: the true fault is in the set exactly when isolated;
    # sizes 1, 1, 1 and 0 (no decision) over the four detected runs.
    assert row["true_fault_in_set_rate"] == row["correct_isolation_rate"]
    assert row["mean_set_size"] == pytest.approx(3 / 4)
    assert row["isolability_bound"] == 1.0


def test_a_set_holding_the_true_fault_counts_in_the_set_rate_only() -> None:
    nan = math.nan
    # Three runs of fault G decided as E: one with the set {E, G}, two with {E} alone, one
    # of them not distinguishable from E.
    o = _outcome([0, 0, 0], [1, 1, 1], [1.0, 1.0, 1.0], [0, 0, 0], [nan] * 3)
    o = Outcome(**{**o.__dict__, "diagnosis": np.array([0b101, 0b001, 0b001], np.int64)})
    rows = _rows(o, 2, "G")
    rows[2]["distinguishable"] = False
    row = metrics.cell_row(rows, _rows(_outcome([0], [0], [nan], [-1], [nan]), None, "None"))
    assert row["correct_isolation_rate"] == 0.0
    assert row["true_fault_in_set_rate"] == pytest.approx(1 / 3)
    assert row["mean_set_size"] == pytest.approx(4 / 3)
    assert row["isolability_bound"] == pytest.approx(2 / 3)
    lo, hi = metrics.clopper_pearson(1, 3)
    assert (row["true_fault_in_set_rate_lo"], row["true_fault_in_set_rate_hi"]) == (lo, hi)


def test_an_empty_cell_has_no_rates() -> None:
    r = metrics.rates([], [], [])
    assert r.runs == 0 and math.isnan(r.correct_isolation_rate) and math.isnan(r.false_alarm_rate)
