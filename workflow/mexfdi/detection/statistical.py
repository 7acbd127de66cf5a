"""CUSUM and χ² tests of the residuals, each with its threshold from a target in-control
average run length (ARL₀, samples between false alarms on white fault-free residuals).

References
----------
.. [1] M. Basseville, I. V. Nikiforov, *Detection of Abrupt Changes*, Prentice Hall 1993,
       §2.2 (CUSUM), §5.2 (ARL), Siegmund's approximation eq. (5.2.44).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.directional import components
from mexfdi.detection.evaluation import Arr, EvaluationError, fault_free_samples
from mexfdi.detection.setting import ChannelSetting, Inputs, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.residuals.whitening import whitening

# -- CUSUM ----------------------------------------------------------------------------------


def siegmund_arl(h: float, k: float) -> float:
    """Average run length (samples) of a one-sided CUSUM on N(0, 1) data.

    Siegmund's approximation with drift ``k`` and threshold ``h`` (both in σ units):
    ``ARL₀ ≈ (exp(2kb) − 2kb − 1) / (2k²)``, ``b = h + 1.166`` (Basseville & Nikiforov 1993,
    eq. 5.2.44 with μ = −k).
    """
    b = h + 1.166
    return (np.exp(2 * k * b) - 2 * k * b - 1) / (2 * k * k)


#: The largest CUSUM threshold searched, σ.
_H_MAX = 200.0


def cusum_threshold(arl: float, k: float = 0.5) -> float:
    """Threshold ``h`` of a two-sided CUSUM whose in-control ARL is ``arl`` samples.

    The two one-sided tests alarm independently, so ``1/ARL = 2/ARL_one-sided``.
    """
    if not arl > 2.0:
        raise EvaluationError(f"arl: must be > 2 samples, got {arl!r}")
    if not k > 0.0:
        raise EvaluationError(f"k: must be > 0, got {k!r}")
    with np.errstate(over="ignore"):
        lo, hi = siegmund_arl(0.0, k), siegmund_arl(_H_MAX, k)
    if not lo <= 2.0 * arl <= hi:
        advice = "a smaller k or a longer ARL" if 2.0 * arl < lo else "a larger k or a shorter ARL"
        raise EvaluationError(
            f"no threshold h in [0, {_H_MAX:g}] σ gives an in-control ARL of {arl:g} samples with "
            f"k = {k:g} (h = 0 gives {lo / 2:.4g}, h = {_H_MAX:g} gives {hi / 2:.4g}): take "
            f"{advice}")
    from scipy import optimize  # here: only the tuning sets h (a 0.35 s import for every job)

    return float(optimize.brentq(lambda h: siegmund_arl(h, k) - 2.0 * arl, 0.0, _H_MAX))


def cusum_alarms(
    z: ArrayLike, h: float, k: float = 0.5, *, directional: bool = False
) -> NDArray[np.bool_]:
    """Two-sided CUSUM on standardised residuals, reset after each alarm.

    ``g⁺_t = max(0, g⁺_{t−1} + z_t − k)``, ``g⁻_t = max(0, g⁻_{t−1} − z_t − k)``; alarm where
    either exceeds ``h``, after which both restart from 0. With ``directional`` the two sides
    are returned separately, ``[g⁺ alarms, g⁻ alarms]`` along the last axis (the order of
    :func:`mexfdi.detection.directional.directional`).

    Parameters
    ----------
    z : array_like, shape (runs, samples, k)
        Residuals standardised by the fault-free mean and std (NaN after a stop).
    h, k : float
        Threshold and drift, σ units.

    Returns
    -------
    ndarray of bool, shape (runs, samples, k), or (runs, samples, 2k) if ``directional``
    """
    z = np.asarray(z, dtype=np.float64)
    plus, minus = _cusum_sides(z, float(h), float(k))
    if directional:
        return np.concatenate((plus, minus), axis=-1)
    return plus | minus


@njit(cache=True)
def _cusum_sides(z, h, k):  # pragma: no cover - compiled
    # The recursion of cusum_alarms per run and component, compiled: a Python loop over the
    # 10⁴ samples of a run, one numpy call per sample, was most of the campaign's judging.
    runs, n, m = z.shape
    plus = np.zeros(z.shape, dtype=np.bool_)
    minus = np.zeros(z.shape, dtype=np.bool_)
    for r in range(runs):
        for j in range(m):
            gp = 0.0
            gm = 0.0
            for t in range(n):
                zt = z[r, t, j]
                if np.isnan(zt):
                    zt = 0.0  # no evidence after a stop
                gp = max(0.0, gp + zt - k)  # g⁺ = max(0, g⁺ + z − k)
                gm = max(0.0, gm - zt - k)  # g⁻ = max(0, g⁻ − z − k)
                ap, am = gp > h, gm > h
                plus[r, t, j], minus[r, t, j] = ap, am
                if ap or am:
                    gp, gm = 0.0, 0.0
    return plus, minus


@dataclass(frozen=True)
class Cusum(ChannelSetting):
    """A two-sided CUSUM per residual component on ``z = (r − mean)/std``.

    Attributes
    ----------
    mean, std : ndarray, shape (k,)
        Of the fault-free tuning residuals.
    h, k : float
        Threshold and drift (σ units); ``h`` from the target ARL by :func:`cusum_threshold`.
    arl : float
        Target in-control average run length, samples (for white residuals).
    """

    kind: ClassVar[str] = "cusum"
    mean: Arr = json_field("vec")
    std: Arr = json_field("vec")
    h: float = json_field("num")
    k: float = json_field("num")
    arl: float = json_field("num")

    @classmethod
    def fit(cls, r_h: ArrayLike, arl: float, k: float = 0.5) -> Cusum:
        flat = fault_free_samples(r_h)
        return cls(flat.mean(axis=0), flat.std(axis=0, ddof=1), cusum_threshold(arl, k), k, arl)

    def alarms(self, r: Arr, selected: Sequence[int] | None = None) -> NDArray[np.bool_]:
        """Directional alarms ``[up, down]`` for components ``r`` (runs, samples, k), or
        those of the directional residuals ``selected`` alone (indices into ``[up, down]``;
        each component's CUSUM is its own, so the others need not run)."""
        k = r.shape[-1]
        sel = list(range(2 * k)) if selected is None else list(selected)
        comps = sorted({i % k for i in sel})
        z = (r[..., comps] - self.mean[comps]) / self.std[comps]
        both = cusum_alarms(z, self.h, self.k, directional=True)
        at = {c: i for i, c in enumerate(comps)}
        return both[..., [at[i % k] + (0 if i < k else len(comps)) for i in sel]]

    def channel_alarms(
        self, channels: Arr, selected: Sequence[int], inputs: Inputs
    ) -> NDArray[np.bool_]:
        """:meth:`alarms` of the components of ``channels``: a component's two sides are its
        two directions."""
        return self.alarms(components(channels), selected)

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, Cusum]:
        """From the fault-free tuning residuals (``tuning.cusum``)."""
        spec = tuning.spec["cusum"]
        return {"cusum": cls.fit(tuning.free, float(spec["arl_samples"]), float(spec["k"]))}

    def describe(self) -> str:
        return (
            f"CUSUM: drift k = {self.k:g} σ, threshold h = {self.h:.3f} σ "
            f"(ARL₀ {self.arl:g} samples)."
        )


# -- χ² test -----------------------------------------------------------------------------------


def chi2_threshold(dof: int, arl: float) -> float:
    """Threshold of ``zᵀz`` (χ²(dof) when fault-free) giving one false alarm per ``arl`` samples."""
    # The upper quantile is the inverse of the χ² survival function itself, the function
    # scipy.stats.chi2.isf evaluates (tested equal bit for bit), without importing
    # scipy.stats (1.5-2 s, paid by each thresholds job for this one number).
    from scipy.special import chdtri

    if not arl > 1.0:
        raise EvaluationError(f"arl: must be > 1 sample, got {arl!r}")
    return float(chdtri(dof, 1.0 / arl))


def chi2_statistic(r: ArrayLike, mean: ArrayLike, W: ArrayLike) -> Arr:
    """``s_t = ‖W (r_t − mean)‖²`` per sample: χ²(k) for white Gaussian fault-free residuals
    when ``W`` whitens their covariance.

    Parameters
    ----------
    r : array_like, shape (runs, samples, k)
    mean : array_like, shape (k,)
    W : array_like, shape (k, k)

    Returns
    -------
    ndarray, shape (runs, samples, 1)
    """
    return _squared_norm(np.asarray(r, dtype=np.float64) - mean, W)


def _squared_norm(d: Arr, W: ArrayLike) -> Arr:
    # ‖W d_t‖² per sample of centred residuals d (runs, samples, k) → (runs, samples, 1)
    e = d @ np.asarray(W).T
    return np.sum(e * e, axis=2, keepdims=True)


@njit(cache=True)
def _centred(r, mean):  # pragma: no cover - compiled
    # np.nan_to_num(r) - mean (NaN → 0, ±inf → ±max, then the subtraction, the same two
    # roundings) and the samples where any component is NaN, in one pass over a strided r
    # instead of numpy's copy, three masks, three masked writes, a subtraction and an any.
    runs, n, k = r.shape
    big = np.finfo(np.float64).max
    d = np.empty((runs, n, k))
    stopped = np.zeros((runs, n, 1), dtype=np.bool_)
    for i in range(runs):
        for t in range(n):
            for j in range(k):
                v = r[i, t, j]
                if v != v:
                    v = 0.0
                    stopped[i, t, 0] = True
                elif v == np.inf:
                    v = big
                elif v == -np.inf:
                    v = -big
                d[i, t, j] = v - mean[j]
    return d, stopped


@dataclass(frozen=True)
class Chi2(ChannelSetting):
    """χ² test of the whitened residual vector, ``s_t = ‖W(r_t − mean)‖² > threshold``.

    Detection is the χ² test; for isolation the symptom of a directional residual is its
    standardised component beyond ``symptom_sigma`` in its direction while the test alarms
    (which components drive the statistic, and which way).

    Attributes
    ----------
    mean, std : ndarray, shape (k,)
    W : ndarray, shape (k, k)
        Whitening of the fault-free covariance (``L⁻¹`` of its Cholesky factor).
    threshold : float
        From the target ARL, :func:`chi2_threshold` with ``k`` degrees of freedom.
    arl : float
    symptom_sigma : float
    """

    kind: ClassVar[str] = "chi2"
    mean: Arr = json_field("vec")
    std: Arr = json_field("vec")
    W: Arr = json_field("mat")
    threshold: float = json_field("num")
    arl: float = json_field("num")
    symptom_sigma: float = json_field("num", default=1.0)

    @classmethod
    def fit(cls, r_h: ArrayLike, arl: float, symptom_sigma: float = 1.0) -> Chi2:
        flat = fault_free_samples(r_h)
        W = whitening(flat)
        thr = chi2_threshold(flat.shape[1], arl)
        return cls(flat.mean(axis=0), flat.std(axis=0, ddof=1), W, thr, float(arl), symptom_sigma)

    def alarms(self, r: Arr, selected: Sequence[int] | None = None) -> NDArray[np.bool_]:
        """Directional alarms ``[up, down]`` for components ``r`` (runs, samples, k), or
        those of the directional residuals ``selected`` alone (the test reads every
        component; the symptoms only the selected ones)."""
        k = r.shape[-1]
        sel = np.arange(2 * k) if selected is None else np.asarray(selected, dtype=np.int64)
        # The statistic of chi2_statistic on NaN-free residuals, false where one is NaN.
        d, stopped = _centred(np.asarray(r, dtype=np.float64), self.mean)
        test = _squared_norm(d, self.W) > self.threshold
        test &= ~stopped
        c = sel % k
        # a directional residual's sign: + for r, − for −r (directional.directional)
        sign = np.where(sel < k, 1.0, -1.0)
        z = sign * (r[..., c] - self.mean[c]) / self.std[c]
        with np.errstate(invalid="ignore"):
            sym = z > self.symptom_sigma
        return sym & test

    def channel_alarms(
        self, channels: Arr, selected: Sequence[int], inputs: Inputs
    ) -> NDArray[np.bool_]:
        """:meth:`alarms` of the components of ``channels``."""
        return self.alarms(components(channels), selected)

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, Chi2]:
        """From the fault-free tuning residuals (``tuning.chi2``)."""
        spec = tuning.spec["chi2"]
        return {"chi2": cls.fit(tuning.free, float(spec["arl_samples"]),
                                float(spec["symptom_sigma"]))}

    def describe(self) -> str:
        return (
            f"χ² test: ‖W(r − mean)‖² > {self.threshold:.3f} ({self.W.shape[0]} degrees of "
            f"freedom, ARL₀ {self.arl:g} samples)."
        )


