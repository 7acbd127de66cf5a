"""The false-alarm calibration against its two forms and its guarantee: a run's level is
exactly the scale below which the judging chain alarms on it, and the conformal scale's
exceedance on new exchangeable runs is the order statistic's, at most α."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mexfdi.detection import evaluation as ev
from mexfdi.detection.calibration import Calibration, conformal_scale, run_levels
from mexfdi.errors import EvaluationError


@pytest.mark.parametrize("persistence", [1, 3])
def test_a_runs_level_is_the_scale_at_which_the_judging_stops_alarming(persistence) -> None:
    rng = np.random.default_rng(persistence)
    runs, n, faults, burn_in = 40, 300, 3, 20
    g = np.abs(rng.standard_normal((runs, n, faults))).cumsum(axis=1) / np.arange(1, n + 1)[
        None, :, None]
    g[5, 200:] = np.nan  # a run that stops
    g[7, :, :] = np.nan  # and one that never starts
    h = rng.uniform(0.5, 2.0, (runs, n, faults))
    levels = run_levels(g, h, persistence, burn_in)
    assert levels[7] == -math.inf
    # Between the levels (at a level itself g > c·h and g/h > c may round apart).
    edges = np.unique(np.concatenate([levels[np.isfinite(levels)], [0.05, 5.0]]))
    for c in (edges[1:] + edges[:-1]) / 2:
        # the chain of mexfdi.detection.judging: persistence, then the burn-in
        with np.errstate(invalid="ignore"):
            alarms = ev.persistent(g > c * h, persistence)
        alarms[:, :burn_in] = False
        np.testing.assert_array_equal(alarms.any(axis=(1, 2)), levels > c)


def test_the_conformal_scale_bounds_the_false_alarm_of_new_runs() -> None:
    # For continuous exchangeable levels, P(L_new > L_(k)) = 1 − k/(n + 1) exactly.
    rng = np.random.default_rng(11)
    n, alpha, trials = 99, 0.05, 20000
    k = math.ceil((n + 1) * (1 - alpha))
    want = 1 - k / (n + 1)
    assert want <= alpha + 1e-12
    draws = rng.gumbel(size=(trials, n + 1))
    scales = np.array([conformal_scale(np.exp(d[:n]), alpha) for d in draws])
    exceed = float(np.mean(np.exp(draws[:, n]) > scales))
    sd = math.sqrt(want * (1 - want) / trials)
    assert abs(exceed - want) < 4 * sd


def test_too_few_calibration_runs_for_alpha_is_refused() -> None:
    with pytest.raises(EvaluationError, match="need at least 999"):
        conformal_scale(np.ones(500), 0.001)
    assert conformal_scale(np.arange(1.0, 1000.0), 0.001) == 999.0  # n = 999: the largest
    with pytest.raises(EvaluationError, match="not a positive number"):
        conformal_scale(np.full(100, -np.inf), 0.05)


def test_a_calibration_round_trips_and_bad_objects_are_refused() -> None:
    c = Calibration(0.001, 1000, 0.87)
    assert Calibration.from_dict(c.to_dict()) == c
    for bad in ({"alpha": 0.0, "runs": 10, "scale": 1.0}, {"alpha": 0.1, "runs": 0, "scale": 1},
                {"alpha": 0.1, "runs": 10, "scale": float("nan")}, [0.1, 10, 1.0],
                {"alpha": 0.1, "runs": 10}):
        with pytest.raises(EvaluationError, match="calibration is"):
            Calibration.from_dict(bad)
