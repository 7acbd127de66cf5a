"""ARX → innovation-form state space in the lecture's observability canonical form.

What is implemented
-------------------
The MIMO ARX model (lecture, "Dynamic System Identification (i)")

.. math:: y(t) = \\sum_{k=1}^{n} \\alpha_k\\, y(t-k) + \\sum_{k=0}^{n} \\beta_k\\, u(t-k) + e(t),

with ``alpha_k`` (l × l) and ``beta_k`` (l × m, ``beta_0 = D`` only with feedthrough, lags
below the input delay zero) has all observability indices equal, ``ν_i = n``, so it has an
exact realisation of size ``l·n``. Two coordinate systems are built:

1. The *observer* form (Ljung 1999, sec. 4.3, eq. 4.49 for MIMO): state blocks
   ``x_k`` (l each), ``x_k(t+1) = α_k y(t) + x_{k+1}(t) + β_k u(t)``, ``y = x_1 + D u + e``.
   Hence ``A`` has ``α_1 .. α_n`` in its first block column and identities on the block
   superdiagonal, ``C = [I 0 .. 0]``, ``B_k = β_k + α_k D`` and ``H = [α_1; ..; α_n]``.
2. The lecture's *observability* canonical form (slide "(2a) PEM"), reached by the state
   transformation ``z = P Γ_n x`` with ``Γ_n = [C; CA; ..; CA^{n-1}]`` (unit block lower
   triangular, so always invertible) and ``P`` the permutation that groups the states by
   output. The states of output ``i`` are then ``ŷ_i(t), ŷ_i(t+1), .., ŷ_i(t+n-1)`` (free
   predictions), which gives exactly the slide's structure: ``A_ii`` companion blocks with
   the last row ``[α_ii,n .. α_ii,1]`` (the slide numbers the coefficients from the oldest
   lag, ``α_ii1`` = our ``α_ii,n``), ``A_ij`` zero but for a last row of ``α_ij``
   coefficients (no trailing zeros because ``ν_j = ν_i``), ``C`` the selector of the first
   state of each block, and ``B`` the stacked Markov parameters of each output.
   The slide's ``B = M⁻¹ B̄`` with the Hankel matrices ``M_ij`` of the α coefficients is the
   same matrix: ``M`` is the (block) Hankel form of the recursion that turns numerator
   coefficients into Markov parameters, ``h_s = b_s + Σ_{q<s} a_{s-q} h_q``. We compute
   ``B = P Γ_n B_o`` instead, which needs no inversion (tests check the identity on a
   SISO example with the slide's ``M``).

The innovation gain in either coordinate system makes ``A - HC`` nilpotent (all
eigenvalues at 0): the ARX one-step predictor is a finite impulse response filter of the
past ``n`` inputs and outputs, so the predictor is exact after ``n`` samples from any start.

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., 1999, sec. 4.3.
T. Kailath, *Linear Systems*, Prentice Hall, 1980, sec. 6.4 (observability forms).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["arx_observability_form", "arx_observer_form"]

Matrices = tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
]


def _lag_polys(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], nk: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
    """Pad α, β to a common lag range 1 .. ns; return (a, b, D, ns)."""
    nl, m = beta.shape[0], beta.shape[1]
    na, nb = alpha.shape[2], beta.shape[2]
    # beta[:, :, k] multiplies u(t - nk - k).
    max_lag_b = nk + nb - 1 if nb else 0
    ns = max(na, max_lag_b)
    a = np.zeros((ns, nl, nl))
    b = np.zeros((ns, nl, m))
    D = np.zeros((nl, m))
    a[:na] = np.moveaxis(alpha, 2, 0)
    for k in range(nb):
        lag = nk + k
        if lag == 0:
            D = beta[:, :, k].copy()
        else:
            b[lag - 1] = beta[:, :, k]
    return a, b, D, ns


def arx_observer_form(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], nk: int = 1
) -> Matrices:
    """Observer-form realisation ``(A, B, C, D, H)`` of a MIMO ARX model.

    Parameters
    ----------
    alpha : ndarray, shape (l, l, na)
        ``alpha[:, :, k-1]`` multiplies ``y(t-k)``.
    beta : ndarray, shape (l, m, nb)
        ``beta[:, :, k]`` multiplies ``u(t-nk-k)``.
    nk : int
        Input delay (0 = feedthrough).

    Returns
    -------
    A (l·ns, l·ns), B (l·ns, m), C (l, l·ns), D (l, m), H (l·ns, l)
        State blocks ordered by lag (time-major); ``ns = max(na, nk+nb-1)``.
    """
    a, b, D, ns = _lag_polys(alpha, beta, nk)
    nl, m = b.shape[1], b.shape[2]
    n = nl * ns
    A = np.zeros((n, n))
    A[:, :nl] = a.reshape(n, nl)
    if ns > 1:
        A[: n - nl, nl:] = np.eye(n - nl)
    H = a.reshape(n, nl).copy()
    B = b.reshape(n, m) + H @ D
    C = np.zeros((nl, n))
    C[:, :nl] = np.eye(nl)
    return A, B, C, D, H


def arx_observability_form(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], nk: int = 1
) -> Matrices:
    """The lecture's observability canonical form for equal indices ``ν_i = ns``.

    Same parameters as :func:`arx_observer_form`. States are grouped by output: state
    ``i·ns + r`` is the free prediction ``ŷ_i(t + r)``.
    """
    A, B, C, D, H = arx_observer_form(alpha, beta, nk)
    nl = C.shape[0]
    n = A.shape[0]
    ns = n // nl
    if n == 0:
        return A, B, C, D, H
    # Γ_n of the observer form; block k = C A^k. Unit block lower triangular.
    T = np.empty((n, n))
    CA = C.copy()
    for k in range(ns):
        T[k * nl : (k + 1) * nl] = CA
        CA = CA @ A
    # Time-major (lag k, output i) -> output-major (output i, lag k).
    perm = np.arange(n).reshape(ns, nl).T.reshape(-1)
    S = T[perm]
    Ac = np.linalg.solve(S.T, (S @ A).T).T
    Bc = S @ B
    Hc = S @ H
    Cc = np.linalg.solve(S.T, C.T).T
    # Exact structural entries (shift rows, selector C): remove rounding from the solve.
    Cc = np.zeros_like(Cc)
    Cc[np.arange(nl), np.arange(nl) * ns] = 1.0
    for i in range(nl):
        for r in range(ns - 1):
            row = i * ns + r
            Ac[row] = 0.0
            Ac[row, row + 1] = 1.0
    return Ac, Bc, Cc, D, Hc
