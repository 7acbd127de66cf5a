"""Residuals whitened by flight phase: every sample's bin by flight mode and time in it, and
the fault-free mean and whitening of each bin (the minutes after a burn, when the arrays ring
and the loop settles, have a residual covariance several times the settled hold's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.schedule import mode_clock
from mexfdi.errors import FaultCusumError
from mexfdi.residuals.whitening import whitening

Arr = NDArray[np.float64]

#: Samples per residual component below which a bin's covariance is not estimated.
MIN_SAMPLES = 20


def bins(mode: ArrayLike, edges: ArrayLike, modes: Sequence[int]) -> NDArray[np.int64]:
    """Whitening bin of every sample: ``i·B + b`` for mode ``modes[i]`` and time in mode in
    bin ``b`` of ``edges`` (bin starts, samples, ascending from 0); ``len(modes)·B`` for a
    mode not in ``modes``. Shape (runs, samples)."""
    mode = np.asarray(mode)
    e = np.asarray(edges, dtype=np.int64)
    b = np.searchsorted(e, mode_clock(mode), side="right") - 1
    out = np.full(mode.shape, len(modes) * e.size, dtype=np.int64)
    for i, m in enumerate(modes):
        sel = mode == m
        out[sel] = i * e.size + b[sel]
    return out


def whiten_by_bin(r: ArrayLike, binned: ArrayLike, mean: ArrayLike, Ws: ArrayLike) -> Arr:
    """``z = W_b (r − μ_b)`` of every sample with its bin's whitening.

    Parameters
    ----------
    r : array_like, shape (runs, samples, k)
    binned : array_like of int, shape (runs, samples)
        Each sample's bin (:func:`bins`), in ``0 .. len(Ws) − 1``.
    mean : array_like, shape (bins, k)
    Ws : array_like, shape (bins, k, k)

    Returns
    -------
    ndarray, shape (runs, samples, k)
        The numbers of the product of each bin's samples taken through a boolean mask: each
        bin's samples are gathered in flat order, the rows such a mask takes, so every
        bin's product has the same operands (one counting sort instead of a mask of every
        sample per bin).
    """
    r = np.asarray(r, dtype=np.float64)
    Ws = np.asarray(Ws, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    k = r.shape[-1]
    b_flat = np.asarray(binned, dtype=np.int64).reshape(-1)
    if b_flat.size and not (0 <= b_flat.min() and b_flat.max() < Ws.shape[0]):
        raise FaultCusumError(f"fault cusum: bins in 0..{Ws.shape[0] - 1}, got "
                              f"{b_flat.min()}..{b_flat.max()}")  # the sort writes unchecked
    order, starts = _grouped(b_flat, Ws.shape[0])
    rf, zf = r.reshape(-1, k), np.empty((b_flat.size, k))
    for b in np.flatnonzero(np.diff(starts)):
        at = order[starts[b] : starts[b + 1]]
        zf[at] = (rf[at] - mean[b]) @ Ws[b].T  # z = W_b (r − μ_b)
    return zf.reshape(r.shape)


@njit(cache=True)
def _grouped(binned, n_bins):  # pragma: no cover - compiled
    # The indices of binned (values in 0..n_bins-1) grouped by value, ascending within each
    # group, and the groups' starts (n_bins + 1): a counting sort, one pass to count and one
    # to place, instead of a boolean mask of every sample per bin.
    starts = np.zeros(n_bins + 1, dtype=np.int64)
    for i in range(binned.size):
        starts[binned[i] + 1] += 1
    for b in range(n_bins):
        starts[b + 1] += starts[b]
    fill = starts[:-1].copy()
    order = np.empty(binned.size, dtype=np.int64)
    for i in range(binned.size):
        b = binned[i]
        order[fill[b]] = i
        fill[b] += 1
    return order, starts


def fit_bins(
    r: Arr, mode: NDArray[np.int64], use: NDArray[np.bool_], edges: Sequence[int],
    modes: Sequence[int],
) -> tuple[Arr, Arr]:
    """The mean and whitening of every bin (:func:`bins`) from fault-free residuals.

    Parameters
    ----------
    r : ndarray, shape (runs, samples, k)
    mode : ndarray of int, shape (runs, samples)
    use : ndarray of bool, shape (runs, samples)
        The samples to fit on.
    edges, modes : sequence of int
        As :func:`bins`.

    Returns
    -------
    mean : ndarray, shape (len(modes)·len(edges) + 1, k)
        The last row pools every mode (for a mode the fit never saw).
    W : ndarray, shape ((len(modes)·len(edges) + 1)·k, k)
        Each bin's lower-triangular whitening ``L⁻¹``, stacked.
    """
    k = r.shape[-1]
    binned = bins(mode, edges, modes)
    pooled = r[use]
    means, Ws = [], []
    for b in range(len(modes) * len(edges)):
        x = r[use & (binned == b)]
        if x.shape[0] < MIN_SAMPLES * k:
            # Too few samples for a covariance: the mode's pooled one (or every mode's).
            x = r[use & (mode == modes[b // len(edges)])]
            x = x if x.shape[0] >= MIN_SAMPLES * k else pooled
        means.append(x.mean(axis=0))
        Ws.append(whitening(x))
    means.append(pooled.mean(axis=0))
    Ws.append(whitening(pooled))
    return np.array(means), np.concatenate(Ws)
