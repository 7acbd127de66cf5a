"""The failure-pattern table (``mexfdi.campaign.failures``): the lecture's single-run tables read
back
against their own TSV values, and the cell rules (fate, criterion, factor-2 time match) on
hand-made cells."""

from __future__ import annotations

import math

import pytest

from mexfdi.campaign import failures as fl


def test_lecture_failures_read_from_single_run_tables() -> None:
    lec = fl.lecture_failures()
    assert len(lec) == 28  # 4 thruster faults and 3 gyro faults × 4 fault times
    # 21a: Thruster2Open at 100 s ends at 141 s by Attitude; 22a: at 145 s.
    t2 = lec[("Thruster2Open", 100.0)]
    assert t2.criteria == ("Attitude", "Attitude") and t2.time_to_failure_s == (41.0, 45.0)
    # Tables 21a and 22a disagree on Thruster2Closed at 750 s: Torque at 866 s, Rate at 770 s.
    assert lec[("Thruster2Closed", 750.0)].time_to_failure_s == (116.0, 20.0)
    assert lec[("Thruster2Closed", 750.0)].criteria == ("Torque", "Rate")
    # A run that reaches 1000 s did not fail (the tables say "NotDetected" there).
    survived = lec[("Gyro1Null", 750.0)]
    assert survived.criteria == ("None", "None") and not survived.fails
    assert all(math.isinf(t) for t in survived.time_to_failure_s)


def _cell(criteria: tuple[str, ...], ttf: tuple[float, ...], t0: float = 100.0) -> fl.CellFailures:
    times = tuple(t0 + x if c != "None" else math.nan for c, x in zip(criteria, ttf, strict=True))
    return fl.CellFailures("Thruster2Open", t0, criteria, times)


def test_cell_fate_criterion_and_percentiles() -> None:
    c = _cell(("Torque", "Attitude", "Torque", "None"), (30.0, 10.0, 50.0, 0.0))
    assert c.failed == 3 and c.failed_share == 0.75 and c.fails
    assert c.criterion == "Torque"
    assert c.time_to_failure(50) == 30.0  # over the failed runs only
    half = _cell(("Torque", "None"), (30.0, 0.0))
    assert not half.fails and half.criterion == "None"  # the median run survives
    tie = _cell(("Rate", "Attitude"), (3.0, 40.0))
    assert tie.criterion == "Attitude"  # a tie goes to the criterion checked first


@pytest.mark.parametrize(
    ("ttf", "time_match"),
    [(21.0, True), (90.0, True), (20.0, False), (91.0, False)],  # lecture 41 / 45 s, ×2
)
def test_time_match_within_factor_two_of_either_lecture_value(ttf: float, time_match: bool) -> None:
    rows = fl.failure_rows([_cell(("Torque",) * 3, (ttf,) * 3)], fl.lecture_failures())
    r = rows[0]
    assert r["fate_match"] is True and r["time_match"] is time_match
    assert r["criterion_match"] is False  # the lecture's runs failed by Attitude
    assert r["lecture_time_to_failure_s"] == "41/45"
    assert fl.score(rows) == fl.CalibrationScore(cells=1, matched=int(time_match),
                                                 criterion_matched=0)


def test_survivor_matches_a_surviving_lecture_cell() -> None:
    c = fl.CellFailures("Gyro1Drift", 300.0, ("None",) * 4, (math.nan,) * 4)
    r = fl.failure_rows([c], fl.lecture_failures())[0]
    assert r["fate_match"] and r["time_match"] and r["criterion_match"]
    assert math.isnan(r["time_to_failure_median_s"])


def test_cells_from_outcomes_count_each_run_once() -> None:
    rows = [
        {"fault_case": "Gyro1Null", "fault_time": 100.0, "run": run, "setting": s,
         "failure_criterion": crit, "failure_time": ft}
        for s in ("tuned_th", "tuned_sigma", "cusum")
        for run, crit, ft in ((0, "Torque", 400.0), (1, "None", math.nan))
    ] + [{"fault_case": "None", "fault_time": math.nan, "run": 0, "setting": "cusum",
          "failure_criterion": "None", "failure_time": math.nan}]
    (cell,) = fl.cells_from_outcomes(rows)
    assert cell.runs == 2 and cell.criteria == ("Torque", "None")
    free = fl.fault_free_failures(rows)
    assert free.runs == 1 and free.failed == 0
