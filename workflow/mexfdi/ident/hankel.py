"""The block Hankel matrix of subspace identification, never formed: its correlation and
a square-root factor of it.

:func:`hankel_correlation` sums ``𝓗𝓗ᵀ/j`` from the data's lagged products with end
corrections; :func:`_factor` gives ``F`` with ``F Fᵀ = R``, on which
:mod:`mexfdi.ident.subspace` solves every projection and least-squares fit over the data
columns (``docs/identification.md``, "N4SID step by step", steps 1 and 2).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .errors import IdentificationError

__all__ = ["hankel_correlation"]


def hankel_correlation(z: NDArray[np.float64], rows: int) -> NDArray[np.float64]:
    """``𝓗𝓗ᵀ/j`` of the block Hankel matrix of ``z`` without forming it.

    Parameters
    ----------
    z : ndarray, shape (N, d)
    rows : int
        Block rows ``r``; ``j = N - r + 1`` columns.

    Returns
    -------
    ndarray, shape (r·d, r·d)
        Ordered by (block row, channel): entry ``(s·d + a, q·d + b)`` is
        ``(1/j) Σ_{k<j} z_a(s+k) z_b(q+k)``.

    Notes
    -----
    Block ``(s, s+τ)`` is a window ``t = s .. s+j-1`` of the lag-τ product
    ``z(t) z(t+τ)ᵀ``; it equals the full lag-τ sum minus at most ``r`` head and ``r`` tail
    terms, so the cost is ``r`` matrix products of the data plus ``O(r² d²)``.
    """
    N, d = z.shape
    j = N - rows + 1
    if j < 1:
        raise IdentificationError(f"rows: {rows} block rows need at least {rows} samples, got {N}")
    full = np.empty((rows, d, d))
    for tau in range(rows):
        full[tau] = z[: N - tau].T @ z[tau:]
    return _windows(np.ascontiguousarray(z, dtype=np.float64), full, j)


@njit(cache=True)
def _windows(z, full, j):  # pragma: no cover - compiled
    # Block (s, s+τ) of the correlation is (full[τ] − head_τ[s] − tail_τ[r−1−s−τ]) / j and
    # block (s+τ, s) its transpose, for full (r, d, d) the lag sums; head_τ[s] =
    # Σ_{t<s} z(t) z(t+τ)ᵀ and tail_τ[c] the last c terms of the lag-τ sum. Each is summed in
    # np.cumsum's order, so R is the numpy form's (einsum, cumsum, differences) bit for bit.
    rows, d = full.shape[0], full.shape[1]
    N = z.shape[0]
    R = np.empty((rows * d, rows * d))
    head = np.zeros((rows, d, d))
    tail = np.zeros((rows, d, d))
    for tau in range(rows):
        k = rows - 1 - tau  # head/tail terms needed for this lag
        for c in range(1, k + 1):
            th, tt = c - 1, N - tau - c  # the c-th term from the head and from the tail
            for a in range(d):
                for b in range(d):
                    ph = z[th, a] * z[th + tau, b]
                    pt = z[tt, a] * z[tt + tau, b]
                    head[c, a, b] = ph if c == 1 else head[c - 1, a, b] + ph
                    tail[c, a, b] = pt if c == 1 else tail[c - 1, a, b] + pt
        for s in range(k + 1):
            for a in range(d):
                for b in range(d):
                    w = (full[tau, a, b] - head[s, a, b] - tail[k - s, a, b]) / j
                    R[s * d + a, (s + tau) * d + b] = w
                    if tau:
                        R[(s + tau) * d + b, s * d + a] = w
    return R


def _factor(R: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
    """``F`` with ``F Fᵀ = R`` (Cholesky, or an eigen square root for singular ``R``)."""
    dg = np.sqrt(np.maximum(np.diag(R), np.finfo(float).tiny))
    Rs = R / dg[:, None] / dg[None, :]
    try:
        L = np.linalg.cholesky(Rs)
        piv = np.abs(np.diag(L))
        if piv.min() > 1e-6:
            return dg[:, None] * L, "cholesky"
    except np.linalg.LinAlgError:
        pass
    # Singular (noise-free or collinear) data: a symmetric square root is exact where
    # Cholesky breaks down or produces pivots at rounding level.
    w, V = np.linalg.eigh(Rs)
    F = V * np.sqrt(np.clip(w, 0.0, None))
    return dg[:, None] * F, "eigh"
