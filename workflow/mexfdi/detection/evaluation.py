"""Residual evaluation: the lecture's fixed threshold bands (``th``, ``σ``), alarms and
detection decisions.

Every threshold is computed from fault-free residuals of the *tuning* data, never from the
run it judges. Residual arrays are ``(runs, samples, k)`` with NaN after a run stops. The
tests that accumulate evidence or adapt their threshold, and share these decisions, have
their own modules: :mod:`mexfdi.detection.statistical` (CUSUM, χ²),
:mod:`mexfdi.detection.adaptive` (the
activity-adaptive threshold) and :mod:`mexfdi.detection.matched` (the signature-matched test).

Definitions (used by the tuning and the Monte-Carlo campaign alike)
-------------------------------------------------------------------
- **Alarm**: the first sample at which a residual has been outside its threshold for
  ``persistence`` consecutive samples (default 1: the first sample outside).
- **False alarm**: an alarm before the fault onset, or any alarm in a fault-free run.
- **Detection time**: first alarm at or after the onset minus the onset, s. A run can have
  both a false alarm (before the onset) and a detection (after it), as in the lecture's
  tables, where false-alarm and missed-fault rates are independent figures.
- **Missed fault**: no alarm from the onset to the end of the run's valid data.
- **Isolation time**: the time from the onset until the decided fault becomes the true one
  and stays so until the end of the run's valid data (see :mod:`mexfdi.detection.isolation`).

The ``th`` band
---------------
The lecture writes ``(1 − th)·min r_h ≤ r_f ≤ (1 + th)·max r_h``. Taken literally this is
*narrower* than the fault-free range whenever ``min r_h < 0`` (the common case for a zero-mean
residual): the lower bound ``(1 − th)·min`` lies above ``min``. We widen by ``th`` on both
sides, ``lower = min − th·|min|``, ``upper = max + th·|max|``, which equals the lecture's formula
wherever ``min > 0`` (and ``max > 0``) and keeps its intent — a margin of ``th`` times the
fault-free extreme — everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.setting import ChannelSetting, Inputs, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.errors import EvaluationError

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Band(ChannelSetting):
    """A fixed band per residual channel.

    Attributes
    ----------
    lower, upper : ndarray, shape (k,)
        Residual units.
    kind : {"th", "sigma", "custom"}
    parameter : float
        ``th`` or ``σ`` (NaN for a custom band).
    """

    #: Its tables are those of the bands the tuning chose (``tuned_sigma``, ``tuned_th``).
    TABLE: ClassVar[bool] = False
    # kind and parameter first in thresholds.json, last in the constructor
    kind: str = json_field("str", default="custom", kw_only=True)
    parameter: float = json_field("num", default=float("nan"), kw_only=True)
    lower: Arr = json_field("vec")
    upper: Arr = json_field("vec")

    def __post_init__(self) -> None:
        lo = np.atleast_1d(np.asarray(self.lower, dtype=np.float64))
        hi = np.atleast_1d(np.asarray(self.upper, dtype=np.float64))
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise EvaluationError(f"band: lower {lo.shape} and upper {hi.shape} must be equal 1-D")
        bad = np.flatnonzero(~(lo <= hi))
        if bad.size:
            i = int(bad[0])
            raise EvaluationError(f"band: residual {i} has lower {lo[i]} > upper {hi[i]} or NaN")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def directional(self) -> Band:
        """One-sided bands of the directional residuals: upper ``[upper, −lower]``, lower −∞."""
        upper = np.concatenate((self.upper, -self.lower))
        return Band(np.full(upper.size, -np.inf), upper, kind=self.kind,
                    parameter=self.parameter)

    def channel_alarms(
        self, channels: Arr, selected: Sequence[int], inputs: Inputs
    ) -> NDArray[np.bool_]:
        sel = list(selected)
        db = self.directional()
        return outside(channels[..., sel] if inputs.picked is None else inputs.picked,
                       db.lower[sel], db.upper[sel])

    def vote_excess(self, r: Arr, alarms: NDArray[np.bool_], selected: Sequence[int]) -> Arr:
        """The excursion beyond the threshold in threshold units, so residuals compare."""
        up = self.directional().upper[list(selected)]
        scale = np.where(np.isfinite(up) & (up != 0), np.abs(up), 1.0)
        return np.maximum(r / scale - 1.0, 0.0)

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, Band]:
        """The fixed bands of ``tuning.fixed`` for the detector, named ``sigma2``, ``th0.5``
        (the lecture's tables of a given ``σ`` or ``th``)."""
        fixed = tuning.spec["fixed"].get(tuning.detector.name, {})
        out: dict[str, Band] = {}
        for kind in ("sigma", "th"):
            values = [float(p) for p in fixed.get(kind, [])]
            out.update({f"{kind}{p:g}": b for p, b in zip(
                values, bands(kind, tuning.free, values), strict=True)})
        return out

    def describe(self) -> str:
        """The lecture's sentence for this band."""
        if self.kind == "th":
            return (
                f"Maximum threshold is {1 + self.parameter:.3f} and minimum threshold is "
                f"{1 - self.parameter:.3f}."
            )
        return (
            "Standard deviation parameter for false alarm rate optimisation is "
            f"{self.parameter:.3f}."
        )


def bands(kind: str, r_h: ArrayLike, values: Sequence[float]) -> list[Band]:
    """``th`` or ``σ`` bands of parameters ``values`` from fault-free residual components
    ``r_h`` (runs, samples, k) (:func:`th_bands`, :func:`sigma_bands`)."""
    if kind == "th":
        return th_bands(r_h, values)
    if kind == "sigma":
        return sigma_bands(r_h, values)
    raise EvaluationError(f"band kind: expected 'th' or 'sigma', got {kind!r}")


def fault_free_samples(r_h: ArrayLike) -> Arr:
    """The valid samples of fault-free residuals, stacked over runs.

    Parameters
    ----------
    r_h : array_like, shape (runs, samples, k) or (samples, k)
        NaN rows (stopped runs) are dropped.

    Returns
    -------
    ndarray, shape (valid samples, k)
        At least two, all finite.
    """
    r = np.asarray(r_h, dtype=np.float64)
    if r.ndim == 2:
        r = r[None]
    if r.ndim != 3:
        raise EvaluationError(f"residuals: expected (runs, samples, k), got shape {r.shape}")
    flat = r.reshape(-1, r.shape[2])
    flat = flat[~np.isnan(flat).any(axis=1)]
    if flat.shape[0] < 2:
        raise EvaluationError("residuals: fewer than two fault-free samples to set a band from")
    if not np.isfinite(flat).all():
        raise EvaluationError("residuals: infinite values in the fault-free residuals")
    return flat


def th_band(r_h: ArrayLike, th: float) -> Band:
    """The ``th`` band around the fault-free min/max (widened on both sides, see module notes).

    Parameters
    ----------
    r_h : array_like, shape (runs, samples, k) or (samples, k)
        Fault-free residuals of the tuning data; NaN rows (stopped runs) are ignored.
    th : float
        Relative margin, ≥ 0.

    Returns
    -------
    Band
    """
    return th_bands(r_h, [th])[0]


def th_bands(r_h: ArrayLike, ths: Sequence[float]) -> list[Band]:
    """:func:`th_band` for each of ``ths``, the fault-free min/max read once (a tuning grid
    scores dozens of candidates from the same residuals)."""
    for th in ths:
        if not (np.isfinite(th) and th >= 0.0):
            raise EvaluationError(f"th: must be a finite number >= 0, got {th!r}")
    if not len(ths):
        return []
    flat = fault_free_samples(r_h)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    return [Band(lo - th * np.abs(lo), hi + th * np.abs(hi), kind="th", parameter=float(th))
            for th in ths]


def sigma_band(r_h: ArrayLike, sigma: float) -> Band:
    """The ``σ`` band ``mean ± σ·std`` of the fault-free residuals.

    Parameters
    ----------
    r_h : array_like, shape (runs, samples, k) or (samples, k)
    sigma : float
        > 0.
    """
    return sigma_bands(r_h, [sigma])[0]


def sigma_bands(r_h: ArrayLike, sigmas: Sequence[float]) -> list[Band]:
    """:func:`sigma_band` for each of ``sigmas``, the fault-free mean and standard deviation
    read once."""
    for sigma in sigmas:
        if not (np.isfinite(sigma) and sigma > 0.0):
            raise EvaluationError(f"sigma: must be a finite number > 0, got {sigma!r}")
    if not len(sigmas):
        return []
    flat = fault_free_samples(r_h)
    m, s = flat.mean(axis=0), flat.std(axis=0, ddof=1)
    return [Band(m - sigma * s, m + sigma * s, kind="sigma", parameter=float(sigma))
            for sigma in sigmas]


def outside(r: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> NDArray[np.bool_]:
    """``r < lower or r > upper``, elementwise; NaN is never outside.

    ``lower``/``upper`` broadcast against ``r`` of shape (runs, samples, k): a band's are
    (k,), the adaptive threshold's time-varying ones (runs, samples, k).
    """
    r = np.asarray(r, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return (r < lower) | (r > upper)


def trailing_count(flags: NDArray[np.bool_], window: int) -> NDArray[np.int64]:
    """Number of True ``flags`` over the last ``window`` samples, the current one included
    (axis 1).

    Persistence (all of them) and the detector's symptom memory (any of them) both read it.

    Parameters
    ----------
    flags : ndarray of bool, shape (runs, samples, k)
    window : int
        ≥ 1 samples.

    Returns
    -------
    ndarray of int64, shape (runs, samples, k)
    """
    f = np.ascontiguousarray(flags, dtype=np.bool_)
    if f.ndim != 3:
        raise EvaluationError(f"flags: expected shape (runs, samples, k), got {f.shape}")
    if not window >= 1:
        raise EvaluationError(f"window: must be >= 1 sample, got {window!r}")
    return _trailing_count(f, int(window))


@njit(cache=True)
def _trailing_count(flags, window):  # pragma: no cover - compiled
    # A running count per (run, residual): + the sample entering the window, − the one
    # leaving it. Integers, so the numbers of a cumulative-sum difference exactly; compiled
    # because the tuning asks for it on every grid point of every cell (a strided cumsum of
    # the whole array each time).
    runs, n, k = flags.shape
    out = np.empty((runs, n, k), dtype=np.int64)
    for r in range(runs):
        for j in range(k):
            c = 0
            for t in range(n):
                c += flags[r, t, j]
                if t >= window:
                    c -= flags[r, t - window, j]
                out[r, t, j] = c
    return out


def persistent(flags: NDArray[np.bool_], persistence: int = 1) -> NDArray[np.bool_]:
    """True where ``flags`` has held for ``persistence`` consecutive samples (axis 1).

    Parameters
    ----------
    flags : ndarray of bool, shape (runs, samples, k)
    persistence : int
        ≥ 1; 1 returns ``flags``.
    """
    if persistence < 1:
        raise EvaluationError(f"persistence: must be >= 1, got {persistence!r}")
    if persistence == 1:
        return flags
    return trailing_count(flags, persistence) >= persistence


def first_true(flags: NDArray[np.bool_], start: int | NDArray[np.int64] = 0) -> NDArray[np.int64]:
    """Index of the first True along axis 1 at or after ``start``, −1 where none.

    Parameters
    ----------
    flags : ndarray of bool, shape (runs, samples)
    start : int or ndarray, shape (runs,)
    """
    runs, n = flags.shape
    start = np.broadcast_to(np.asarray(start, dtype=np.int64), (runs,))
    mask = flags & (np.arange(n)[None, :] >= start[:, None])
    idx = np.argmax(mask, axis=1)
    return np.where(mask[np.arange(runs), idx], idx, -1)


@dataclass(frozen=True)
class Detection:
    """Per-run detection outcome of one fault case.

    Attributes
    ----------
    false_alarm : ndarray of bool, shape (runs,)
        An alarm at or before the onset sample (any alarm in a fault-free run).
    detected : ndarray of bool, shape (runs,)
        An alarm after the onset sample.
    detection_time : ndarray, shape (runs,)
        s after the onset; NaN where not detected.
    first_alarm : ndarray of int, shape (runs,)
        Sample of the first alarm over the whole run, −1 if none.
    """

    false_alarm: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    detection_time: Arr
    first_alarm: NDArray[np.int64]


def detect(alarm: NDArray[np.bool_], onset: int | None, ts: float) -> Detection:
    """Detection decisions from a per-sample alarm (any residual).

    Parameters
    ----------
    alarm : ndarray of bool, shape (runs, samples)
        True where any residual alarms (samples after a run stops must be False).
    onset : int or None
        Onset sample; None for a fault-free run.
    ts : float
        s.

    Returns
    -------
    Detection
    """
    # Row ``onset`` still holds the state before the fault acted (the fault changes the plant
    # over the cycle that starts there), so an alarm at or before it is a false alarm and
    # never a detection: the earliest detection is one sample after the onset.
    after = None if onset is None else first_true(alarm, onset + 1)
    return detection(first_true(alarm, 0), after, onset, ts)


def detection(
    first: NDArray[np.int64], after: NDArray[np.int64] | None, onset: int | None, ts: float
) -> Detection:
    """Detection decisions from each run's first alarm ``first`` and its first alarm after
    the onset sample ``after`` (shape (runs,), −1 where none; None for a fault-free run), as
    :func:`detect` finds them (a compiled judge finds them in its own pass)."""
    runs = first.shape[0]
    if onset is None:
        return Detection(first >= 0, np.zeros(runs, bool), np.full(runs, np.nan), first)
    fa = (first >= 0) & (first <= onset)
    det = after >= 0
    dt = np.where(det, (after - onset) * ts, np.nan)
    return Detection(fa, det, dt, first)
