"""The signature-matched test: one statistic per fault along the direction that fault gives
the whitened residual vector, its exponentially weighted mean, with thresholds scheduled on
the flight mode (:mod:`mexfdi.detection.schedule`); the decision is the alarming fault whose
direction
is nearest (Gertler's directional residuals).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.calibration import Calibration
from mexfdi.detection.evaluation import Arr, EvaluationError, fault_free_samples
from mexfdi.detection.schedule import ModeSchedule
from mexfdi.detection.setting import FaultTest, Inputs, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.residuals.observer import ResidualBank
from mexfdi.residuals.whitening import whitening
from mexfdi.spacecraft.faults import Fault


def _project(m: Arr, directions: ArrayLike, two_sided: ArrayLike) -> Arr:
    # vᵀm is the weighted mean of vᵀz; its magnitude for a fault that pushes either way.
    s = m @ np.asarray(directions, float).T
    return np.where(np.asarray(two_sided, dtype=bool), np.abs(s), s)


def weighted_mean(z: ArrayLike, lam: float, clip: float = np.inf) -> Arr:
    """``m(t) = λ m(t−1) + (1 − λ) z(t)`` along axis 1 from ``m = 0`` (NaN counts as 0), of
    ``z`` bounded to ``±clip`` first.

    Parameters
    ----------
    z : array_like, shape (runs, samples, k)
    lam : float
        Forgetting factor in [0, 1).
    clip : float
        Bound on ``|z|`` (> 0; ``inf``: none): the filter of ``np.clip(z, -clip, clip)``,
        without its copy of ``z``.

    Returns
    -------
    ndarray, shape (runs, samples, k)
    """
    return _one_pole(np.asarray(z, dtype=np.float64), float(lam), float(clip))


@njit(cache=True)
def _one_pole(z: Arr, lam: float, clip: float) -> Arr:
    """The one-pole filter b = [1 − λ], a = [1, −λ] run along time. Compiled rather than
    scipy.signal.lfilter: the campaign's jobs would import scipy.signal (≈ 1 s each) for this
    alone. The same two products summed in the same order as lfilter's transposed direct form,
    so the same bits (tested against it). min/max are exact, so the bound gives the bits of
    np.clip. The k components run side by side (component innermost): k independent recursions
    instead of one long chain at a time, in the arrays' order."""
    runs, n, k = z.shape
    out = np.empty_like(z)
    m = np.zeros(k)
    b = 1.0 - lam
    for r in range(runs):
        m[:] = 0.0
        for t in range(n):
            for j in range(k):
                x = z[r, t, j]
                if np.isnan(x):
                    x = 0.0  # no evidence after a stop (residuals are finite before it)
                x = min(max(x, -clip), clip)
                m[j] = b * x + lam * m[j]  # m(t) = (1 − λ) z(t) + λ m(t−1)
                out[r, t, j] = m[j]
    return out


@dataclass(frozen=True)
class Matched(FaultTest):
    """Signature-matched test: one statistic per fault along the direction that fault gives
    the whitened residual vector (:meth:`test`). Any statistic beyond its
    threshold is an alarm; the decision is the alarming fault whose direction is nearest to
    the weighted residual vector (largest cosine: the directional-residual isolation of
    Gertler 1998, §7), so thresholds of different size do not bias it.

    Attributes
    ----------
    faults : tuple of str
        One test each, in the detector's fault order.
    mean : ndarray, shape (k,)
        Of the fault-free tuning residuals.
    W : ndarray, shape (k, k)
        Whitening of their covariance (``L⁻¹``).
    directions : ndarray, shape (faults, k)
        Unit vectors: each fault's mean whitened residual over the first seconds after its
        onset in the faulty tuning runs (its principal axis for a fault that pushes either
        way).
    two_sided : ndarray of bool, shape (faults,)
    window : float
        Time constant of the weighting, samples.
    clip : float
        Bound on each whitened residual component in the isolation (``inf``: none).
    iso_directions : ndarray, shape (faults, k)
        The directions of the isolation: as ``directions``, from the clipped components.
    iso_two_sided : ndarray of bool, shape (faults,)
    schedule : ModeSchedule
        Thresholds by flight mode and time in it: ``margin`` × the fault-free tuning runs'
        envelope of each statistic (:mod:`mexfdi.detection.schedule`).
    margin : float
    isolation : int
        Samples at the start of an alarm episode over which the decision is taken (the fault
        named most often), then latched for the episode (:func:`mexfdi.detection.judging.latch`).
    """

    kind: ClassVar[str] = "matched"
    faults: tuple[str, ...] = json_field("strs")
    mean: Arr = json_field("vec")
    W: Arr = json_field("mat")
    directions: Arr = json_field("fmat")
    two_sided: NDArray[np.bool_] = json_field("fbools")
    window: float = json_field("num")
    clip: float = json_field("optnum")
    iso_directions: Arr = json_field("fmat")
    iso_two_sided: NDArray[np.bool_] = json_field("fbools")
    schedule: ModeSchedule = json_field("schedule")
    margin: float = json_field("num")
    isolation: int = json_field("int", default=10)
    calibration: Calibration | None = json_field("calibration", default=None)

    @property
    def lam(self) -> float:
        """Forgetting factor ``exp(−1/window)``."""
        return float(np.exp(-1.0 / self.window))

    def thresholds(self, mode: ArrayLike | None, shape: tuple[int, int]) -> Arr:
        """Thresholds along runs of flight modes ``mode`` (runs, samples) → (runs, samples,
        faults); without modes, a test fitted on one mode only."""
        return self.schedule.along(mode, shape, "matched test")

    def statistics(self, r: ArrayLike) -> Arr:
        """``g_f`` for residual components ``r`` (runs, samples, k) → (runs, samples, faults)."""
        return self.test(r)[0]

    def test(self, r: ArrayLike) -> tuple[Arr, Arr]:
        """Statistics ``g_f`` and the cosine between the weighted, clipped residual vector and
        each fault's isolation direction (its absolute value for a two-sided fault), both
        (runs, samples, faults).

        With ``z = W (r − mean)``, ``s_f(t) = v_fᵀ z(t)`` and ``m_f(t) = λ m_f(t−1) +
        (1 − λ) s_f(t)``, the statistic is ``m_f`` for a fault that pushes the residual one
        way (a stuck-open valve) and ``|m_f|`` for one that pushes it either way (a frozen
        sensor). The weighting accumulates a fault's evidence over ``≈ Ts/(1 − λ)`` like a
        CUSUM, but forgets: the residuals of an identified model on a scattered plant carry a
        per-run bias that a CUSUM would integrate without bound, while here it shifts the
        statistic by at most the bias. NaN residuals (after a stop) count as no evidence.

        The isolation bounds each whitened component to ``±clip`` before the weighting (a
        bounded-influence estimate, Huber 1981, ch. 1): a fault whose closed loop diverges
        drives one residual far beyond every other, and the nearest direction would follow
        that one residual alone, which several faults share; bounded, the components that
        tell the faults apart keep their say. Detection uses the raw components, whose
        growth is the evidence.
        """
        z = (np.asarray(r, dtype=np.float64) - self.mean) @ self.W.T
        m = weighted_mean(z, self.lam)
        g = _project(m, self.directions, self.two_sided)
        if np.isfinite(self.clip):
            m = weighted_mean(z, self.lam, self.clip)
        gi = _project(m, self.iso_directions, self.iso_two_sided)
        norm = np.linalg.norm(m, axis=2, keepdims=True)
        return g, gi / np.where(norm > 0.0, norm, np.inf)

    def fault_statistics(
        self, bank: ResidualBank, r: Arr, inputs: Inputs, ts: float
    ) -> tuple[Arr, Arr]:
        """:meth:`test`: the statistics, and the cosines that name the fault."""
        return self.test(r)

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, Matched]:
        """Directions from the faulty held-out tuning cells (the first ``symptom_s`` after
        each onset), thresholds from the fault-free one (``tuning.matched`` with the
        detector's overrides)."""
        det, ts = tuning.detector, tuning.ts
        spec = {**tuning.spec["matched"],
                **tuning.spec["matched"].get("detectors", {}).get(det.name, {})}
        k = det.bank.n_components
        free = mode = None
        faulty: dict[str, list[Arr]] = {f: [] for f in det.faults}
        for cell in tuning.held:
            r = cell.channels[..., :k]
            if cell.fault is None:
                free, mode = r, cell.mode
            elif cell.fault in faulty:
                k0 = Fault(cell.fault, float(cell.fault_time)).onset_sample(ts)
                faulty[cell.fault].append(r[:, k0 + 1 :])
        return {"matched": cls.fit(
            det.faults, free, faulty, float(spec["window_s"]) / ts, float(spec["margin"]),
            round(float(spec["symptom_s"]) / ts), burn_in=det.burn_in,
            isolation=round(float(spec["isolation_s"]) / ts), mode_free=mode,
            clip=float(spec.get("clip", "inf")))}

    @classmethod
    def fit(
        cls, faults: Sequence[str], r_free: ArrayLike, r_faulty: Mapping[str, Sequence[Arr]],
        window: float, margin: float, symptom_samples: int, burn_in: int = 0,
        isolation: int = 10, mode_free: ArrayLike | None = None, clip: float = np.inf,
    ) -> Matched:
        """Directions from faulty tuning runs, thresholds from fault-free ones.

        Parameters
        ----------
        faults : sequence of str
        r_free : array_like, shape (runs, samples, k)
            Fault-free tuning residuals (at least 20 runs, so that the largest statistic is
            a fair estimate of the fault-free extreme).
        r_faulty : mapping fault → list of (runs, samples after the onset, k) arrays
            Each fault's residuals from the sample after its onset, one array per fault time.
        window : float
            Time constant of the weighting, samples (> 0).
        margin : float
            Thresholds are ``margin`` × the fault-free envelope.
        symptom_samples : int
            Samples after the onset over which each fault's direction is averaged.
        burn_in : int
            Samples of ``r_free`` ignored at the start (observer transient).
        isolation : int
            Samples of the decision at the start of an alarm episode (see the class).
        mode_free : array_like of int, shape (runs, samples), optional
            Flight mode of the fault-free runs; the thresholds are scheduled on it, with a
            timing tolerance of one ``window`` (:meth:`ModeSchedule.fit`). Without it, one
            threshold per fault: ``margin`` × the largest fault-free statistic.
        clip : float
            Bound on the whitened components in the isolation (> 0; see :meth:`test`).
        """
        if not window > 0.0:
            raise EvaluationError(f"matched test: window must be positive, got {window!r}")
        if not clip > 0.0:
            raise EvaluationError(f"matched test: clip must be positive, got {clip!r}")
        r_free = np.asarray(r_free, dtype=np.float64)
        flat = fault_free_samples(r_free[:, burn_in:])
        mean = flat.mean(axis=0)
        W = whitening(flat)
        z = {f: [(x[:, :symptom_samples] - mean) @ W.T for x in r_faulty[f]] for f in faults}
        dirs, sided = _fault_directions(z, faults)
        iso_dirs, iso_sided = _fault_directions(
            {f: [np.clip(x, -clip, clip) for x in zs] for f, zs in z.items()}, faults
        )
        test = cls(tuple(faults), mean, W, dirs, sided, float(window), float(clip), iso_dirs,
                   iso_sided, ModeSchedule.constant(np.ones(len(faults))), float(margin),
                   max(1, int(isolation)))
        g = test.statistics(r_free)
        if mode_free is None:
            h = margin * np.nanmax(g[:, burn_in:].reshape(-1, len(faults)), axis=0)
            return replace(test, schedule=ModeSchedule.constant(np.maximum(h, 1e-12)))
        sched = ModeSchedule.fit(g, mode_free, float(margin), lag=int(np.ceil(window)),
                                 start=burn_in)
        return replace(test, schedule=sched)

    def describe(self) -> str:
        per_mode = self.schedule.ranges(self.faults)
        clip = (f" on components clipped to ±{self.clip:g} σ" if np.isfinite(self.clip)
                else "")
        return (f"Signature-matched test: weighted mean over {self.window:g} samples, "
                f"thresholds {self.margin:g} × the fault-free envelope by flight mode and "
                f"time in it, σ ({per_mode}); decision over the first {self.isolation} samples "
                f"of each alarm episode{clip}.{self.calibration_note()}")


def _fault_directions(
    z: Mapping[str, Sequence[Arr]], faults: Sequence[str]
) -> tuple[Arr, NDArray[np.bool_]]:
    """Each fault's unit direction and sidedness from its whitened faulty residuals ``z``
    (fault → list of (runs, symptom samples, k)), shapes (faults, k) and (faults,)."""
    dirs, sided = [], []
    for f in faults:
        # One mean per faulty run over the symptom window: the run-to-run spread of a
        # fault's effect, with the sample noise averaged out.
        M = np.concatenate([np.nanmean(x, axis=1) for x in z[f]])
        M = M[np.isfinite(M).all(axis=1)]
        if not M.size:
            raise EvaluationError(f"matched test: no valid residual after the onset of {f}")
        _, _, vt = np.linalg.svd(M, full_matrices=False)
        axis = vt[0] * np.sign(vt[0] @ M.sum(axis=0) or 1.0)
        s = M @ axis
        # A fault that pushes the residual one way does so in (nearly) every run; one
        # that pushes it either way (a sensor frozen at a value of either sign) has runs
        # of both signs: less than three quarters of the weight on one side.
        two = abs(s.sum()) < 0.5 * np.abs(s).sum()
        m = M.mean(axis=0)
        dirs.append(axis if two else m / np.linalg.norm(m))
        sided.append(two)
    return np.array(dirs), np.array(sided, dtype=bool)
