"""The activity-adaptive threshold against a known envelope."""

from __future__ import annotations

import numpy as np
import pytest

from mexfdi.detection.adaptive import AdaptiveThreshold, fit_adaptive
from mexfdi.detection.evaluation import outside


def test_adaptive_threshold_recovers_activity_envelope() -> None:
    rng = np.random.default_rng(6)
    a = rng.uniform(0.0, 2.0, (3, 5000))
    r = ((0.1 + 0.5 * a) * rng.uniform(-1.0, 1.0, a.shape))[..., None]
    thr = fit_adaptive(r, a, th=0.0, window=1)
    lo, hi = thr.bounds(a)
    assert not outside(r, lo, hi).any()  # covers every fault-free sample
    # The envelope of |r| is 0.1 + 0.5 a; binning makes the fit conservative by < a bin.
    assert thr.alpha[0] == pytest.approx(0.5, rel=0.05)
    assert thr.c[0] == pytest.approx(0.1, abs=0.02)


def test_adaptive_threshold_round_trip() -> None:
    thr = AdaptiveThreshold(np.zeros(2), np.array([1.0, 0.5]), np.array([2.0, 0.0]), 0.1, 100)
    d = thr.to_dict()
    assert AdaptiveThreshold.from_dict(d).to_dict() == d
    assert d["kind"] == "adaptive" and isinstance(d["window"], int)
