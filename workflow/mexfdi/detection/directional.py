"""Directional residuals: each signed residual component ``r_i`` split into ``r_i⁺ = r_i`` and
``r_i⁻ = −r_i``, each with a one-sided threshold. A stuck-open and a stuck-closed thruster push
the residual in opposite directions, so the direction of the excursion is the symptom that
tells them apart; the two-sided band of the lecture is the union of the two.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


def directional(r: Arr) -> Arr:
    """``[r, −r]`` along the last axis: (runs, samples, k) → (runs, samples, 2k)."""
    return np.concatenate((r, -r), axis=-1)


def components(channels: Arr) -> Arr:
    """``r`` of the directional ``[r, −r]``: (runs, samples, 2k) → (runs, samples, k), a view
    (the inverse of :func:`directional`)."""
    return channels[..., : channels.shape[-1] // 2]


def directional_labels(labels: Sequence[str]) -> tuple[str, ...]:
    """``r1 … rk`` → ``r1+ … rk+ r1− … rk−`` (the order of :func:`directional`)."""
    return tuple(f"{x}+" for x in labels) + tuple(f"{x}−" for x in labels)
