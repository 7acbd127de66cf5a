"""Thresholds scheduled on the flight mode and the time spent in it.

A residual of an identified linear model is small in inertial hold, larger under the main
engine (its torque grows with the centre-of-mass migration), and largest for the few seconds
after a mode change, when the closed loop settles and the model's transient errors add up. A
threshold fixed over the whole run is set by that transient: in the fault-free runs of the
default study it is ≈ 7 × the burn's level and ≈ 50 × the hold's, so a fault that moves the
residual by less than the transient goes unseen everywhere else. A gain-scheduled threshold
(Isermann 2006, §10.2: thresholds adapted to the operating condition) follows the
fault-free statistic instead: for each mode, the largest value any fault-free tuning run
reached at that time in the mode or later, so the threshold falls as the transient
decays and never rises.

The mode is a telemetry signal the flight computer itself commands (``cpse.mode``), not a
truth: the scheduled test needs nothing an on-board FDI function would not have.

References
----------
R. Isermann, *Fault-Diagnosis Systems*, Springer, 2006, §10.2 (adaptive thresholds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.errors import ScheduleError

Arr = NDArray[np.float64]


def mode_clock(mode: ArrayLike) -> NDArray[np.int64]:
    """Samples since the current mode was entered (the run start counts as an entry).

    Parameters
    ----------
    mode : array_like of int, shape (runs, samples)

    Returns
    -------
    ndarray of int64, shape (runs, samples)
        0 on the sample where a mode begins.
    """
    m = np.asarray(mode)
    if m.ndim != 2:
        raise ScheduleError(f"mode: expected shape (runs, samples), got {m.shape}")
    n = m.shape[1]
    change = np.ones(m.shape, dtype=bool)
    change[:, 1:] = m[:, 1:] != m[:, :-1]
    t = np.broadcast_to(np.arange(n, dtype=np.int64), m.shape)
    # The sample index of the last change at or before t, carried forward.
    last = np.maximum.accumulate(np.where(change, t, 0), axis=1)
    return t - last


@njit(cache=True)
def _lookup(mode, clock, modes, bounds, starts, h, peak, out):  # pragma: no cover - compiled
    # Each sample's row of h: its mode's (the last of modes that matches; starts and h of
    # mode i are rows bounds[i]:bounds[i+1]), at the last start at or before its time in
    # mode (searchsorted right, minus one); a mode not in modes gets the peak. Copies only.
    runs, n = mode.shape
    for r in range(runs):
        for t in range(n):
            i = -1
            for q in range(modes.size):
                if modes[q] == mode[r, t]:
                    i = q
            if i < 0:
                out[r, t, :] = peak
                continue
            a, b = bounds[i], bounds[i + 1]
            while a < b:
                mid = (a + b) // 2
                if starts[mid] <= clock[r, t]:
                    a = mid + 1
                else:
                    b = mid
            out[r, t, :] = h[a - 1]


@dataclass(frozen=True)
class ModeSchedule:
    """Per-mode thresholds, piecewise constant and non-increasing in the time in mode.

    Attributes
    ----------
    modes : tuple of int
        The mode values seen in the fault-free tuning runs.
    starts : tuple of ndarray of int64, one per mode, shape (steps,)
        Time in mode (samples) at which each step begins; ascending, the first is 0.
    h : tuple of ndarray, one per mode, shape (steps, k)
        The thresholds of each step, one per statistic.
    """

    modes: tuple[int, ...]
    starts: tuple[NDArray[np.int64], ...]
    h: tuple[Arr, ...]

    def __post_init__(self) -> None:
        if not (len(self.modes) == len(self.starts) == len(self.h)) or not self.modes:
            raise ScheduleError("schedule: modes, starts and h must be non-empty and match")
        for m, s, h in zip(self.modes, self.starts, self.h, strict=True):
            if s.ndim != 1 or s.size == 0 or s[0] != 0 or np.any(np.diff(s) <= 0):
                raise ScheduleError(f"schedule: mode {m}: starts must ascend from 0, got {s}")
            if h.shape != (s.size, self.h[0].shape[1]) or not np.all(np.isfinite(h)):
                raise ScheduleError(f"schedule: mode {m}: h of shape {h.shape} is not valid")
            if np.any(h <= 0.0):
                raise ScheduleError(f"schedule: mode {m}: thresholds must be positive")

    @property
    def peak(self) -> Arr:
        """The largest threshold of each statistic over every mode, shape (k,)."""
        return np.max([h.max(axis=0) for h in self.h], axis=0)

    @classmethod
    def constant(cls, h: ArrayLike) -> ModeSchedule:
        """One threshold per statistic, whatever the mode, shape (k,)."""
        return cls((0,), (np.zeros(1, np.int64),), (np.asarray(h, dtype=np.float64)[None],))

    @classmethod
    def fit(
        cls, g: ArrayLike, mode: ArrayLike, margin: float, lag: int = 0, start: int = 0
    ) -> ModeSchedule:
        """The schedule of statistics ``g`` from fault-free runs.

        ``h_m(τ) = margin · max { g(t) : mode(t) = m, τ(t) ≥ min(τ, T_m/2) − lag }`` with ``τ``
        the time in mode (:func:`mode_clock`) and ``T_m`` the longest visit of mode ``m``: the
        envelope of the fault-free runs from that time in the mode on, so it never rises
        with τ, widened by ``lag`` samples so that a transient that decays a little later
        than in any tuning run does not cross it, and flat over the second half of the
        longest visit (where the mode has settled).

        Parameters
        ----------
        g : array_like, shape (runs, samples, k)
            Fault-free statistics (NaN where a run has stopped).
        mode : array_like of int, shape (runs, samples)
        margin : float
            > 0.
        lag : int
            Samples of timing tolerance (≥ 0).
        start : int
            Samples ignored at the start of every run (observer transient).

        Returns
        -------
        ModeSchedule
        """
        g = np.asarray(g, dtype=np.float64)
        mode = np.asarray(mode)
        if g.ndim != 3 or g.shape[:2] != mode.shape:
            raise ScheduleError(
                f"schedule: statistics of shape {g.shape} and modes of shape {mode.shape} "
                "do not match"
            )
        if not margin > 0.0 or lag < 0:
            raise ScheduleError(f"schedule: margin {margin!r} must be > 0 and lag {lag!r} ≥ 0")
        clock = mode_clock(mode)
        use = np.isfinite(g).all(axis=2)
        use[:, :start] = False
        modes, starts, hs = [], [], []
        for m in np.unique(mode[use]):
            sel = use & (mode == m)
            tau, v = clock[sel], g[sel]
            top = np.full((int(tau.max()) + 1, g.shape[2]), -np.inf)
            np.maximum.at(top, tau, v)
            # max over τ' ≥ τ (reverse running maximum), then over τ' ≥ τ − lag. Beyond half
            # the longest visit the envelope stays at its value there: the transient of a mode
            # change has settled by then, and the maximum over the last few samples of a visit
            # is the extreme of a handful of samples, not the fault-free level.
            env = np.maximum.accumulate(top[::-1], axis=0)[::-1]
            env[env.shape[0] // 2 :] = env[env.shape[0] // 2]
            env = np.concatenate([np.repeat(env[:1], lag, axis=0), env])[: env.shape[0]]
            env = margin * np.maximum(env, 1e-12)
            step = np.ones(env.shape[0], dtype=bool)
            step[1:] = (env[1:] != env[:-1]).any(axis=1)
            modes.append(int(m))
            starts.append(np.flatnonzero(step).astype(np.int64))
            hs.append(env[step])
        if not modes:
            raise ScheduleError("schedule: no valid fault-free sample to fit thresholds on")
        return cls(tuple(modes), tuple(starts), tuple(hs))

    def ranges(self, names: Sequence[str], decimals: int = 2) -> str:
        """``mode m: name lo–hi, …; …``: each statistic's lowest and highest threshold per
        mode, for a setting's description."""
        return "; ".join(
            f"mode {m}: " + ", ".join(f"{n} {lo:.{decimals}f}–{hi:.{decimals}f}" for n, lo, hi
                                      in zip(names, h.min(axis=0), h.max(axis=0), strict=True))
            for m, h in zip(self.modes, self.h, strict=True)
        )

    def scaled(self, c: float) -> ModeSchedule:
        """The same schedule with every threshold × ``c`` (> 0)."""
        if not c > 0.0:
            raise ScheduleError(f"schedule: scale {c!r} must be > 0")
        return ModeSchedule(self.modes, self.starts, tuple(h * c for h in self.h))

    def floored(self, floor: float) -> ModeSchedule:
        """The same schedule with every threshold at least ``floor`` (> 0)."""
        return ModeSchedule(self.modes, self.starts, tuple(np.maximum(h, floor) for h in self.h))

    def along(self, mode: ArrayLike | None, shape: tuple[int, int], test: str) -> Arr:
        """Thresholds along runs of flight modes ``mode`` (runs, samples) → (runs, samples,
        k); without modes (``None``), those of a schedule fitted on one mode only.

        Raises
        ------
        ScheduleError
            No modes for a schedule of several (``test`` names the test in the message).
        """
        if mode is None:
            if len(self.modes) > 1:
                raise ScheduleError(
                    f"{test}: thresholds scheduled on modes {list(self.modes)} need the flight "
                    "mode of the runs it judges"
                )
            mode = np.full(shape, self.modes[0])
        return self.at(mode)

    def at(self, mode: ArrayLike) -> Arr:
        """Thresholds along runs of modes ``mode`` (runs, samples) → (runs, samples, k).

        A mode no fault-free tuning run visited gets the largest threshold of every mode.
        """
        mode = np.asarray(mode, dtype=np.int64)
        out = np.empty((*mode.shape, self.peak.size))
        bounds = np.cumsum([0] + [s.size for s in self.starts]).astype(np.int64)
        _lookup(mode, mode_clock(mode), np.array(self.modes, dtype=np.int64), bounds,
                np.concatenate(self.starts), np.concatenate(self.h), self.peak, out)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "modes": list(self.modes),
            "starts": [s.tolist() for s in self.starts],
            "h": [h.tolist() for h in self.h],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ModeSchedule:
        return cls(
            tuple(int(m) for m in d["modes"]),
            tuple(np.asarray(s, dtype=np.int64) for s in d["starts"]),
            tuple(np.asarray(h, dtype=np.float64).reshape(len(s), -1)
                  for s, h in zip(d["starts"], d["h"], strict=True)),
        )
