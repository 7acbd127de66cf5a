"""Diagnosis sets: the twin faults they join read the same telemetry bit for bit (the
simulator itself), and the sets follow the evidence of the twins' channel."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from mexfdi import config, signals
from mexfdi.campaign.cells import simulate_cell
from mexfdi.config import Study
from mexfdi.detection.diagnosis import diagnosis_sets, distinguishable, names, singletons
from mexfdi.spacecraft.faults import ReadingTwin, reading_twins

FAULTS = ("Gyro1Null", "Gyro1Drift", "Gyro1Const")
G1 = signals.index("gyro.g1")


def test_a_gyro_frozen_at_zero_reads_bit_for_bit_as_a_null_gyro() -> None:
    """The twins' claim on the simulator: with common random numbers a Gyro1Const run
    whose reading at the onset was exactly 0 gives the Gyro1Null run's telemetry, every
    signal of every sample (the loop reads the same rates, so the plant flies the same);
    a run frozen at another reading differs. ``distinguishable`` marks exactly the
    others."""
    cfg = copy.deepcopy(config.load("config/config.yaml"))
    cfg["n_samples"] = 3000
    st = Study.of(cfg)
    scen = st.scenario("campaign")
    runs, t = range(8), 150.0
    const = simulate_cell(st, scen, "Gyro1Const", t, runs)
    null = simulate_cell(st, scen, "Gyro1Null", t, runs)
    onset = round(t / st.ts)
    same = np.array([np.array_equal(const.sim.data[i], null.sim.data[i], equal_nan=True)
                     for i in range(len(runs))])
    at_zero = const.sim.data[:, onset, G1] == 0.0
    np.testing.assert_array_equal(same, at_zero)
    assert set(at_zero.tolist()) == {True, False}  # both kinds of run occur
    np.testing.assert_array_equal(distinguishable(FAULTS, "Gyro1Const", const.sim.data, onset),
                                  ~at_zero)
    assert distinguishable(FAULTS, "Gyro1Null", null.sim.data, onset).all()
    assert distinguishable(FAULTS, None, null.sim.data, None).all()
    # Without the Null twin among the detector's faults, nothing reads as another fault.
    assert distinguishable(("Gyro1Const",), "Gyro1Const", const.sim.data, onset).all()


def test_twins_are_the_const_and_null_faults_of_one_channel() -> None:
    assert reading_twins(["Gyro1Null", "Gyro1Drift", "Gyro1Const", "Gyro3Const"]) == (
        ReadingTwin("Gyro1Const", "Gyro1Null", "gyro.g1"),)
    assert reading_twins(["Gyro2Const", "Gyro2Null"]) == (
        ReadingTwin("Gyro2Const", "Gyro2Null", "gyro.g2"),)
    assert reading_twins(["Thruster2Open", "Gyro1Null"]) == ()


def _data(reading: np.ndarray) -> np.ndarray:
    d = np.full((*reading.shape, len(signals.COLUMNS)), 0.5)
    d[..., G1] = reading
    return d


def test_a_set_holds_the_channel_faults_whose_exact_reading_holds_after_the_alarm() -> None:
    n = 10
    reading = np.full((7, n), 0.01)
    reading[:, 4:] = 0.0  # from sample 4 on, every run reads 0 …
    reading[1, 7] = 1e-300  # … but run 1, once
    reading[2, 5] = np.nan  # and run 2, at a sample its judging did not read
    reading[6, 4:] = 0.37  # run 6 frozen at another reading
    valid = np.ones((7, n), dtype=bool)
    valid[2, 5] = False
    decided = np.array([0, 0, 0, 2, 1, -1, 1])  # Null, Null, Null, Const, Drift, none, Drift
    start = np.array([4, 4, 4, 6, 4, -1, 4])
    sets = diagnosis_sets(FAULTS, decided, start, _data(reading), valid)
    assert [names(FAULTS, int(m)) for m in sets] == [
        ("Gyro1Null", "Gyro1Const"), ("Gyro1Null",), ("Gyro1Null", "Gyro1Const"),
        ("Gyro1Null", "Gyro1Const"), FAULTS, (), ("Gyro1Drift", "Gyro1Const")]
    # An alarm before the reading went to 0 rests on a reading that was neither 0 nor held.
    early = diagnosis_sets(FAULTS, decided, np.full(7, 3), _data(reading), valid)
    np.testing.assert_array_equal(early, singletons(decided))
    # Too few samples after the alarm say nothing of a reading.
    short = diagnosis_sets(FAULTS, decided, start, _data(reading), valid, min_samples=7)
    np.testing.assert_array_equal(short, singletons(decided))
    # A fault of another channel's decision is left alone; without telemetry, the decided
    # fault alone.
    other = ("Gyro2Null", *FAULTS)
    assert names(other, int(diagnosis_sets(other, np.array([0]), np.array([4]),
                                           _data(reading[:1]), valid[:1])[0])) == ("Gyro2Null",)
    np.testing.assert_array_equal(diagnosis_sets(FAULTS, decided, start, None, valid),
                                  singletons(decided))


@pytest.mark.parametrize(("decided", "mask"), [(0, 1), (2, 4), (-1, 0)])
def test_singletons_are_the_decided_fault_alone(decided: int, mask: int) -> None:
    assert singletons(np.array([decided]))[0] == mask


def test_a_notable_run_says_when_its_set_holds_the_true_fault() -> None:
    from mexfdi.stages.recordings import notable_runs

    base = {"detector": "gyro", "setting": "matched", "fault_case": "Gyro1Const",
            "fault_time": 100.0, "false_alarm": False, "detected": True,
            "correct_isolation": False, "detection_time": 1.5, "decided_fault": "Gyro1Null"}
    rows = [{**base, "run": 0, "diagnosis": "Gyro1Null|Gyro1Const"},
            {**base, "run": 1, "diagnosis": "Gyro1Null"}]
    (twin,), (alone,) = (n.reasons for n in notable_runs(rows, {"gyro": "matched"}))
    assert "cannot tell them apart" in twin and "Gyro1Null|Gyro1Const" in twin
    assert alone.endswith("isolated as Gyro1Null")
