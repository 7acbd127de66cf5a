"""Thresholds with a stated per-run false-alarm probability, from the tail of fault-free runs.

A fault test's schedule (:mod:`mexfdi.detection.schedule`) gives its thresholds a *shape*:
by flight mode and time in it, from the envelope of the fault-free tuning runs. Its *scale*
is set here so that a fault-free run of a new plant raises an alarm with probability at most
``α``. For each of ``n`` further fault-free runs (calibration plants, drawn from a stream no
other stage uses), its *level* is the largest scale at which it would still alarm:

    L = max over faults f and samples t ≥ burn-in of  min over the persistence window of
        g_f(τ) / h_f(τ),

so that the run alarms under thresholds ``c·h`` exactly when ``L > c``. The scale is the
``k``-th smallest level, ``k = ⌈(n + 1)(1 − α)⌉``: by the split-conformal argument (Vovk,
Gammerman and Shafer 2005; Angelopoulos and Bates 2023, §1), a new run whose plant is
exchangeable with the calibration plants has ``P(L > c) ≤ α``, whatever the distribution
of ``L``. It needs ``n ≥ 1/α − 1`` runs.

The assumption is exchangeability: the new plant is drawn from the same distribution as the
calibration plants (the config's uncertainty), flies the same scenario and is judged by the
same detector. A spacecraft outside that distribution (a larger misalignment, another
manoeuvre profile, a degraded sensor) breaks it, and its false-alarm rate is then whatever
it is; the campaign's fault-free cell measures the rate on plants of the campaign's own
stream, with its Clopper–Pearson bound.

References
----------
V. Vovk, A. Gammerman, G. Shafer, *Algorithmic Learning in a Random World*, Springer, 2005.
A. N. Angelopoulos, S. Bates, "Conformal prediction: a gentle introduction", Foundations and
Trends in Machine Learning 16(4), 2023.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from mexfdi.errors import EvaluationError

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Calibration:
    """How a fault test's thresholds were scaled (:func:`conformal_scale`).

    Attributes
    ----------
    alpha : float
        The per-run false-alarm probability they are set for.
    runs : int
        Fault-free calibration runs.
    scale : float
        The factor applied to the schedule fitted on the tuning runs.
    """

    alpha: float
    runs: int
    scale: float

    def to_dict(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "runs": self.runs, "scale": self.scale}

    @classmethod
    def from_dict(cls, d: Any) -> Calibration:
        """From :meth:`to_dict`'s object.

        Raises
        ------
        EvaluationError
            Not an object of ``alpha`` in (0, 1), ``runs`` ≥ 1 and ``scale`` > 0.
        """
        ok = (isinstance(d, dict) and set(d) == {"alpha", "runs", "scale"}
              and all(isinstance(d[k], int | float) and not isinstance(d[k], bool) for k in d)
              and 0.0 < d["alpha"] < 1.0 and isinstance(d["runs"], int) and d["runs"] >= 1
              and math.isfinite(d["scale"]) and d["scale"] > 0.0)
        if not ok:
            raise EvaluationError(f"calibration is {str(d)[:80]!r}, expected an object of "
                                  "alpha in (0, 1), runs >= 1 and scale > 0")
        return cls(float(d["alpha"]), int(d["runs"]), float(d["scale"]))

    def describe(self) -> str:
        return (f"scaled × {self.scale:.3f} for a per-run false alarm ≤ {self.alpha:.2%} "
                f"(conformal, {self.runs} fault-free calibration runs)")


def run_levels(g: ArrayLike, h: ArrayLike, persistence: int = 1, start: int = 0) -> Arr:
    """Per run, the largest scale of the thresholds at which the run still alarms.

    Parameters
    ----------
    g : array_like, shape (runs, samples, faults)
        A fault test's statistics (NaN after a run stops: no evidence).
    h : array_like, shape (runs, samples, faults)
        Its thresholds, > 0.
    persistence : int
        Consecutive samples above the threshold before an alarm (≥ 1).
    start : int
        First sample at which an alarm counts (the burn-in).

    Returns
    -------
    ndarray, shape (runs,)
        ``L`` of the module notes; −inf for a run with no sample counted.
    """
    g = np.asarray(g, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    if g.shape != h.shape or g.ndim != 3:
        raise EvaluationError(f"run levels: statistics {g.shape} and thresholds {h.shape} "
                              "must be equal (runs, samples, faults)")
    if persistence < 1:
        raise EvaluationError(f"persistence: must be >= 1, got {persistence!r}")
    with np.errstate(invalid="ignore"):
        ratio = np.where(np.isnan(g), -np.inf, g / h)
    if persistence > 1:
        # min over the window ending at t: a run alarms at t when every sample of it is over
        ratio = sliding_window_view(ratio, persistence, axis=1).min(axis=-1)
        start = max(start - persistence + 1, 0)
    counted = ratio[:, start:]
    if counted.shape[1] == 0:
        return np.full(g.shape[0], -np.inf)
    return counted.max(axis=(1, 2))


def conformal_scale(levels: ArrayLike, alpha: float) -> float:
    """The scale ``c`` at which a new exchangeable run alarms with probability ≤ ``alpha``:
    the ``⌈(n + 1)(1 − alpha)⌉``-th smallest of the ``n`` calibration runs' levels.

    Raises
    ------
    EvaluationError
        Fewer than ``1/alpha − 1`` runs, a level that is not finite, or ``alpha`` not in
        (0, 1).
    """
    lv = np.sort(np.asarray(levels, dtype=np.float64).ravel())
    if not 0.0 < alpha < 1.0:
        raise EvaluationError(f"false alarm: alpha must be in (0, 1), got {alpha!r}")
    n = lv.size
    k = math.ceil((n + 1) * (1.0 - alpha) - 1e-9)  # 999.0000000001 is 999
    if k > n:
        raise EvaluationError(f"false alarm: {n} calibration runs bound a rate of "
                              f"{1.0 / (n + 1):.2g} at best, not {alpha:g}: need at least "
                              f"{math.ceil(1.0 / alpha) - 1}")
    c = float(lv[k - 1])
    if not math.isfinite(c) or c <= 0.0:
        raise EvaluationError(f"false alarm: the calibration level {c!r} is not a positive "
                              "number (no valid fault-free sample after the burn-in?)")
    return c
