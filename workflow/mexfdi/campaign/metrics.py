"""The metrics of a Monte-Carlo cell (fault case × fault time, over its runs): the one place
they are defined and computed, for the tuning's scores and for the tables alike.

Per-run decisions (alarm, false alarm, detection and isolation times) come from
:func:`mexfdi.detection.judging.judge`; ``docs/metrics.md`` explains them. From them, over a cell:

- false alarm rate: share of the fault-free runs with any alarm (the lecture's tables: one
  figure per table); the tuning also counts the faulty runs' alarms before their onset
  (``pre_onset``), and the tables give those separately as ``pre_onset_false_alarm_rate``;
- correct isolation rate: share of the cell's runs detected and isolated as the true fault;
  wrong isolation rate: detected and not isolated as the true fault; missed fault rate: no
  alarm from the onset on; fault alarm probability = 1 − missed fault rate;
- mean detection time over the detected runs, mean isolation time over the correctly isolated
  runs (s); detection time median and 90th percentile over the detected runs;
- a 95 % Clopper–Pearson interval of every rate (``*_lo``, ``*_hi``);
- detected before failure rate: share of the runs detected strictly before the plant met a
  failure criterion (any detection of a run that never failed);
- true fault in set rate: share of the cell's runs detected with the true fault in their
  diagnosis set (:mod:`mexfdi.detection.diagnosis`); mean set size over the detected runs;
- isolability bound: share of the cell's runs whose telemetry another fault of the detector
  cannot give (:func:`mexfdi.detection.diagnosis.distinguishable`), the most the correct
  isolation rate can reach;
- dormant rate: share of the runs whose faulty actuator is never commanded from the onset on
  (:func:`mexfdi.campaign.cells.dormant`, from the truth; such runs stay counted as missed);
- median detection time over the detected runs that are not dormant (s);
- mean CPU time per run and setting (s).

References
----------
C. J. Clopper and E. S. Pearson, "The use of confidence or fiducial limits illustrated in the
case of the binomial", Biometrika 26 (1934) 404–413.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi.detection.judging import Outcome

Arr = NDArray[np.float64]
Mask = NDArray[np.bool_]


@dataclass(frozen=True)
class Rates:
    """The lecture's figures of one cell (``runs``: the faulty runs they are shares of)."""

    false_alarm_rate: float
    correct_isolation_rate: float
    wrong_isolation_rate: float
    missed_fault_rate: float
    mean_detection_time: float
    mean_isolation_time: float
    fault_alarm_probability: float
    runs: int


def _mean(x: Arr) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def cell_rates(detected: Mask, correct: Mask, detection_time: Arr, isolation_time: Arr,
               false_alarm: Mask) -> Rates:
    """The lecture's figures of a cell.

    Parameters
    ----------
    detected, correct : ndarray of bool, shape (runs,)
        Per faulty run: an alarm after the onset; detected and isolated as the true fault.
    detection_time, isolation_time : ndarray, shape (runs,)
        s from the onset (NaN where undefined); averaged over the detected / correct runs.
    false_alarm : ndarray of bool, shape (m,)
        The runs the false-alarm rate is a share of.
    """
    n, k_det, k_ok = detected.size, int(detected.sum()), int(correct.sum())
    m, k_fa = false_alarm.size, int(false_alarm.sum())
    nan = float("nan")
    return Rates(
        false_alarm_rate=k_fa / m if m else nan,
        correct_isolation_rate=k_ok / n if n else nan,
        wrong_isolation_rate=(k_det - k_ok) / n if n else nan,
        missed_fault_rate=(n - k_det) / n if n else nan,
        mean_detection_time=_mean(detection_time[detected]),
        mean_isolation_time=_mean(isolation_time[correct]),
        fault_alarm_probability=k_det / n if n else nan,
        runs=n,
    )


def rates(
    faulty: Sequence[Outcome], free: Sequence[Outcome], truth: Sequence[int | None],
    *, pre_onset: bool = True,
) -> Rates:
    """:func:`cell_rates` over judged cells: faulty outcomes (one per cell, with the index of
    its true fault) pooled, and fault-free ones. With ``pre_onset`` the false-alarm rate
    counts the faulty runs' alarms before their onset too (the tuning's score); without it,
    the fault-free runs only (the lecture's tables)."""

    def cat(parts: Sequence[np.ndarray], dtype: type) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    correct = [(o.decided == t) & o.detected for o, t in zip(faulty, truth, strict=True)]
    fa = [o.false_alarm for o in free] + ([o.false_alarm for o in faulty] if pre_onset else [])
    return cell_rates(cat([o.detected for o in faulty], bool), cat(correct, bool),
                      cat([o.detection_time for o in faulty], float),
                      cat([o.isolation_time for o in faulty], float), cat(fa, bool))


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial confidence interval of a rate ``k/n``: the ``(1 ∓ level)/2`` quantiles
    of Beta(k, n − k + 1) and Beta(k + 1, n − k).

    References
    ----------
    C. J. Clopper and E. S. Pearson, "The use of confidence or fiducial limits illustrated in
    the case of the binomial", *Biometrika* 26(4), 1934.
    """
    # The quantile is the inverse regularised incomplete beta function itself, the function
    # scipy.stats.beta.ppf evaluates (tested equal bit for bit) without its argument handling,
    # which cost 150 µs a call, and without importing scipy.stats (about a second), which the
    # tables job paid at the very end of the study.
    from scipy.special import betaincinv

    if n == 0:
        return float("nan"), float("nan")
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    return lo, hi


def _before_failure(o: Mapping[str, Any]) -> bool:
    # Detected strictly before the sample at which the plant met a failure criterion (a run
    # that never failed: any detection).
    return o["failure_criterion"] == "None" or (
        o["fault_time"] + o["detection_time"] < o["failure_time"] - 1e-9
    )


def cell_row(runs: Sequence[Mapping[str, Any]],
             free: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every figure of one table row from the per-run outcome rows of the cell and of the
    fault-free cell (columns of :data:`mexfdi.campaign.cells.OUTCOME_COLUMNS`); keys are the
    table columns (``fault_case`` and ``fault_time`` excepted)."""

    def col(rows: Sequence[Mapping[str, Any]], name: str, dtype: type) -> np.ndarray:
        return np.array([o[name] for o in rows], dtype=dtype)

    det, ok = col(runs, "detected", bool), col(runs, "correct_isolation", bool)
    fa = col(free, "false_alarm", bool)
    dt = col(runs, "detection_time", float)
    r = cell_rates(det, ok, dt, col(runs, "isolation_time", float), fa)
    n, k_det, k_ok, detected = r.runs, int(det.sum()), int(ok.sum()), dt[det]
    asleep = col(runs, "dormant", bool)
    sets = [o["diagnosis"].split("|") if o["diagnosis"] != "None" else [] for o in runs]
    in_set = det & np.array([o["fault_case"] in m for o, m in zip(runs, sets, strict=True)],
                            dtype=bool)
    sizes = np.array([len(m) for m in sets], dtype=float)[det]
    row: dict[str, Any] = {
        "false_alarm_rate": r.false_alarm_rate,
        "correct_isolation_rate": r.correct_isolation_rate,
        "wrong_isolation_rate": r.wrong_isolation_rate,
        "missed_fault_rate": r.missed_fault_rate,
        "mean_detection_time": r.mean_detection_time,
        "mean_isolation_time": r.mean_isolation_time,
        "fault_alarm_probability": r.fault_alarm_probability, "monte_carlo_runs": n,
        "pre_onset_false_alarm_rate": int(col(runs, "false_alarm", bool).sum()) / n,
        "detection_time_p50": float(np.median(detected)) if detected.size else float("nan"),
        "detection_time_p90": float(np.percentile(detected, 90)) if detected.size
        else float("nan"),
        "fault_free_runs": fa.size,
        "detected_before_failure_rate": sum(_before_failure(o) for o in runs
                                            if o["detected"]) / n,
        "dormant_rate": int(asleep.sum()) / n,
        "median_detection_time": _median(dt[det & ~asleep]),
        "isolability_bound": float(col(runs, "distinguishable", bool).mean()) if n
        else float("nan"),
        "true_fault_in_set_rate": int(in_set.sum()) / n if n else float("nan"),
        "mean_set_size": _mean(sizes),
    }
    for name, k, m in (
        ("false_alarm_rate", int(fa.sum()), fa.size),
        ("correct_isolation_rate", k_ok, n),
        ("wrong_isolation_rate", k_det - k_ok, n),
        ("missed_fault_rate", n - k_det, n),
        ("true_fault_in_set_rate", int(in_set.sum()), n),
    ):
        row[f"{name}_lo"], row[f"{name}_hi"] = clopper_pearson(k, m)
    return row


def _median(x: Arr) -> float:
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else float("nan")
