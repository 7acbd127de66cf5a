"""The activity-adaptive threshold: bounds around the fault-free residual that widen with
the input activity, ``centre ± (c + α·a(t))·(1 + th)`` (Chen & Patton 1999).

References
----------
.. [1] J. Chen, R. J. Patton, *Robust Model-Based Fault Diagnosis for Dynamic Systems*,
       Kluwer 1999, ch. 7 (adaptive thresholds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.evaluation import Arr, EvaluationError, outside
from mexfdi.detection.setting import ChannelSetting, Inputs, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.errors import DetectorError


def activity(u: ArrayLike, window: int) -> Arr:
    """Input activity ``a(t)``: moving average over ``window`` samples of ``Σ_j |u_j(t)|``.

    Parameters
    ----------
    u : array_like, shape (runs, samples, m)
        Inputs the residual generator is driven by (e.g. thruster on/off).
    window : int

    Returns
    -------
    ndarray, shape (runs, samples)
    """
    s = np.nansum(np.abs(np.asarray(u, dtype=np.float64)), axis=2)
    c = np.cumsum(s, axis=1)
    out = c.copy()
    out[:, window:] = c[:, window:] - c[:, :-window]
    return out / np.minimum(np.arange(1, s.shape[1] + 1), window)


@dataclass(frozen=True)
class AdaptiveThreshold(ChannelSetting):
    """``Ψ(t) = centre ± (c + α·a(t))·(1 + th)`` per residual (Chen & Patton 1999, ch. 7).

    Attributes
    ----------
    centre, c, alpha : ndarray, shape (k,)
    th : float
    window : int
        Samples of the activity average.
    """

    kind: ClassVar[str] = "adaptive"
    centre: Arr = json_field("vec")
    c: Arr = json_field("vec")
    alpha: Arr = json_field("vec")
    th: float = json_field("num")
    window: int = json_field("int")

    def bounds(self, a: Arr, components: Sequence[int] | None = None) -> tuple[Arr, Arr]:
        """Lower and upper bounds, shape (runs, samples, k), for activity ``a`` (runs, samples),
        or those of ``components`` alone (last axis in their order)."""
        i = slice(None) if components is None else list(components)
        half = (self.c[i] + self.alpha[i] * a[..., None]) * (1.0 + self.th)
        return self.centre[i] - half, self.centre[i] + half

    def activity_windows(self) -> tuple[int, ...]:
        return (self.window,)

    @classmethod
    def tuning_windows(cls, spec: Mapping[str, Any], ts: float) -> tuple[int, ...]:
        return (round(float(spec["adaptive"]["window_s"]) / ts),)

    def channel_alarms(
        self, channels: Arr, selected: Sequence[int], inputs: Inputs
    ) -> NDArray[np.bool_]:
        """The bounds of the selected directions only: ``r_i⁺`` above ``hi_i``, ``r_i⁻``
        above ``−lo_i``."""
        a = inputs.activity.get(self.window)
        if a is None:
            raise DetectorError("adaptive band: the input activity is needed")
        k = channels.shape[-1] // 2
        sel = list(selected)
        lo, hi = self.bounds(a, [i % k for i in sel])
        upper = np.where(np.array([i < k for i in sel]), hi, -lo)
        return outside(channels[..., sel] if inputs.picked is None else inputs.picked,
                       -np.inf, upper)

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, AdaptiveThreshold]:
        """From the fault-free tuning residuals and their input activity
        (``tuning.adaptive``)."""
        det, spec = tuning.detector, tuning.spec["adaptive"]
        window = round(float(spec["window_s"]) / tuning.ts)
        act = det.activity(tuning.telemetry, window)[:, det.burn_in :]
        return {"adaptive": fit_adaptive(tuning.free, act, float(spec["th"]), window)}

    def describe(self) -> str:
        # The sentence of thresholds.json and of the tables' notes, worded as it always was.
        return (f"Adaptive band: centre ± (c + α·a(t))·(1 + {self.th:g}), a(t) the input activity "
                f"over {self.window} samples.")


def fit_adaptive(r_h: ArrayLike, a: ArrayLike, th: float, window: int) -> AdaptiveThreshold:
    """The tightest envelope ``c + α·a(t) ≥ |r_h(t) − centre|`` over the fault-free tuning data.

    A linear programme per residual (minimise the mean envelope subject to covering every
    sample, ``c, α ≥ 0``): the threshold widens exactly as much as the model-reality mismatch
    grows with input activity, and no more.

    Parameters
    ----------
    r_h : array_like, shape (runs, samples, k)
    a : array_like, shape (runs, samples)
        From :func:`activity`.
    th : float
        Extra relative margin.
    window : int
        Recorded with the threshold so the same activity is computed when it is applied.
    """
    # Imported here: only the tuning fits the threshold, and scipy.optimize takes about
    # 0.35 s to import in every job.
    from scipy import optimize

    r = np.asarray(r_h, dtype=np.float64)
    av = np.asarray(a, dtype=np.float64).reshape(-1)
    flat = r.reshape(-1, r.shape[2])
    ok = ~np.isnan(flat).any(axis=1) & np.isfinite(av)
    flat, av = flat[ok], av[ok]
    centre = 0.5 * (flat.min(axis=0) + flat.max(axis=0))
    # Constraints thinned to 256 activity bins, each at its smallest activity with its
    # largest deviation: with α ≥ 0 covering that point covers the whole bin (conservative).
    edges = np.quantile(av, np.linspace(0.0, 1.0, 257))
    which = np.clip(np.searchsorted(edges, av, side="right") - 1, 0, 255)
    cs, al = [], []
    for i in range(flat.shape[1]):
        dev = np.abs(flat[:, i] - centre[i])
        a_bin = np.full(256, np.inf)
        d_bin = np.full(256, -np.inf)
        np.minimum.at(a_bin, which, av)
        np.maximum.at(d_bin, which, dev)
        used = np.isfinite(a_bin)
        res = optimize.linprog(
            c=[1.0, float(av.mean())],
            A_ub=-np.column_stack([np.ones(used.sum()), a_bin[used]]),
            b_ub=-d_bin[used],
            bounds=[(0.0, None), (0.0, None)],
        )
        if res.status != 0:
            raise EvaluationError(f"adaptive threshold: linear programme failed ({res.message})")
        cs.append(res.x[0])
        al.append(res.x[1])
    return AdaptiveThreshold(centre, np.array(cs), np.array(al), float(th), int(window))
