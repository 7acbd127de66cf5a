"""Subspace identification (N4SID / MOESP / CVA weightings) from data correlations.

The block Hankel matrix of ``[u y]`` is never formed: its correlation is factored once,
``R = F Fᵀ`` (:mod:`mexfdi.ident.hankel`), and every projection and least-squares fit over the
data columns becomes a small dense problem on ``F``. One SVD of the weighted oblique
projection serves every order of a sweep; per order, ``A, C`` follow from the shift invariance
of ``Γ``, ``B, D`` from the orthogonal complement of ``Γ`` (PO-MOESP) or from the free-run
output, the state sequences and ``Q, S, R`` from the orthogonal projections, the Kalman gain
from :mod:`mexfdi.ident.riccati` and ``x0`` from :mod:`mexfdi.ident.initial_state`; unstable
models from data that do not grow are flagged by :mod:`mexfdi.ident.stability`. The
algorithm step by step and the design choices (with the benchmarks that measure them) are in
``docs/identification.md``.

References
----------
P. Van Overschee and B. De Moor, *Subspace Identification for Linear Systems*, Kluwer, 1996,
ch. 4.
M. Verhaegen, "Identification of the deterministic part of MIMO state space models given in
innovations form from input-output data", Automatica 30(1), 1994.
M. Verhaegen and V. Verdult, *Filtering and System Identification*, Cambridge UP, 2007,
ch. 9.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import (
    IdentificationError,
    IoData,
    as_io_data,
    check_choice,
    check_flag,
    check_order,
    sweep_index,
)
from .hankel import _factor, hankel_correlation
from .initial_state import initial_state_predict
from .linalg import RCOND, RowBasis, lstsq, oblique, perp, solve_triangular, spectral_radius
from .model import StateSpaceModel
from .riccati import dare_doubling_batch, kalman_gain_joint, riccati_problem
from .stability import _UNSTABLE, _WEIGHTINGS, output_grows, stability_guard
from .stability import GROWTH_RATIO as GROWTH_RATIO

__all__ = ["N4sidSweep", "hankel_correlation", "n4sid", "n4sid_sweep", "output_grows",
           "stability_guard"]

Arr = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class N4sidSweep:
    """Result of :func:`n4sid_sweep`.

    Attributes
    ----------
    orders : tuple of int
    models : tuple of StateSpaceModel
    singular_values : ndarray, shape (l·i,)
        Singular values of the weighted oblique projection (order-selection plot).
    """

    orders: tuple[int, ...]
    models: tuple[StateSpaceModel, ...]
    singular_values: NDArray[np.float64]

    def __getitem__(self, order: int) -> StateSpaceModel:
        return self.models[sweep_index(self.orders, order)]


def n4sid_sweep(
    u: ArrayLike,
    y: ArrayLike,
    orders: Iterable[int] | int,
    *,
    block_rows: int = 20,
    weighting: str = "CVA",
    feedthrough: bool = False,
    estimate_x0: bool = True,
    bd: str = "moesp",
    ts: float = 1.0,
    unstable: str = "warn",
) -> N4sidSweep:
    """Subspace models for many orders from one factorisation and one SVD.

    Parameters
    ----------
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    orders : iterable of int or int
        Model orders; an int ``n_max`` means ``1 .. n_max``. Each must be
        ``<= l·(block_rows - 1)``.
    block_rows : int
        Block rows ``i`` of the past/future Hankel matrices (Van Overschee & De Moor ``i``).
    weighting : {"CVA", "MOESP", "N4SID"}
        Weighting of the oblique projection before the SVD (VODM 1996, Theorem 4.4 /
        sec. 4.3.4). CVA by default: on the DaISy records it gave the fewest unstable models
        (or as few as MOESP) on four of five and the best or equal-best median validation
        VAF on all, free run and one step; on the study's closed-loop gyro
        data the unweighted N4SID predicts better, so the models stage pins it
        (``docs/identification.md``, "Default weighting"; ``benchmarks/ident_weighting.py``).
        CVA's singular values are canonical correlations (at most 1).
    feedthrough : bool
        Estimate ``D``; otherwise ``D = 0``. **Set it on real data with a direct term**
        (an output that responds within its sample, e.g. a slowly sampled process): the
        default suits zero-order-hold sampled plants, as the study's, and leaving it off
        on such data costs many validation VAF points. Only ``True`` or ``False``.
    estimate_x0 : bool
        Fit the initial state; otherwise ``x0 = 0``. Only ``True`` or ``False``.
    bd : {"moesp", "data"}
        How ``B`` (and ``D``) are found once ``A, C`` are fixed. ``"moesp"``: least squares
        of ``Γ^⊥ᵀ (Y_f/[U_f; W_p]) = Γ^⊥ᵀ 𝒯(B, D) U_f`` over the data columns (cost
        independent of N, so the sweep stays cheap), then ``x0`` by least squares of the
        predictor output on the first ``max(200, 20n)`` samples. ``"data"``: ``x0, B, D``
        jointly by least squares of the free-run output on the whole record (costs one
        pass over the data per order; most robust for lightly damped plants).
    ts : float
        Sample time, s.
    unstable : {"warn", "raise", "ignore"}
        What to do about models with ``ρ(A) >= 1`` from output data that do not grow
        (:func:`stability_guard`): warn (:class:`~mexfdi.ident.errors.UnstableModelWarning`),
        refuse (:class:`~mexfdi.ident.errors.UnstableModelError`) or nothing (closed-loop
        data of an unstable plant).

    Returns
    -------
    N4sidSweep

    Raises
    ------
    IdentificationError
        Bad data, too few samples for ``block_rows``, an order the Hankel size cannot
        support, an unknown weighting, a flag that is not a bool.
    UnstableModelError
        With ``unstable="raise"``, see above.
    """
    ords = _sweep_orders(orders)
    i = check_order("block_rows", block_rows, minimum=2)
    w_name, bd_name = _method_names(weighting, bd)
    feedthrough = check_flag("feedthrough", feedthrough)
    estimate_x0 = check_flag("estimate_x0", estimate_x0)
    check_choice("unstable", unstable, _UNSTABLE)
    d = as_io_data(u, y)
    _check_sizes(d, i, max(ords))

    F_full, factor_path = _factor(hankel_correlation(np.hstack([d.u, d.y]), 2 * i))
    sweep = _sweep_from_factor(F_full, factor_path, d, i, ords, w_name, feedthrough,
                               estimate_x0, bd_name, ts)
    stability_guard(sweep.models, d.y, unstable)
    return sweep


def _sweep_orders(orders: Iterable[int] | int) -> tuple[int, ...]:
    """The checked orders of a sweep: ``1 .. orders`` for an int, else each of ``orders``."""
    ords = tuple(range(1, orders + 1)) if isinstance(orders, int | np.integer) else tuple(orders)
    if not ords:
        raise IdentificationError("orders: empty")
    return tuple(check_order("order", o) for o in ords)


def _method_names(weighting: str, bd: str) -> tuple[str, str]:
    """The weighting's name (upper case) and the ``B, D`` method's (lower case), checked."""
    w_name = str(weighting).upper()
    if w_name not in _WEIGHTINGS:
        raise IdentificationError(f"weighting: expected one of {_WEIGHTINGS}, got {weighting!r}")
    bd_name = str(bd).lower()
    if bd_name not in ("moesp", "data"):
        raise IdentificationError(f"bd: expected 'moesp' or 'data', got {bd!r}")
    return w_name, bd_name


def _check_sizes(d: IoData, i: int, n_max: int) -> None:
    """Refuse a record too short for ``i`` block rows, or an order above ``l·(i - 1)``."""
    m, nl, N = d.n_inputs, d.n_outputs, d.n_samples
    dim = 2 * i * (m + nl)
    j = N - 2 * i + 1
    if j < dim + 1:
        raise IdentificationError(
            f"block_rows: {i} block rows need N - 2i + 1 > 2i(m+l) = {dim}, i.e. at least "
            f"{dim + 2 * i} samples; got {N}"
        )
    if n_max > nl * (i - 1):
        raise IdentificationError(
            f"order: {n_max} exceeds l·(block_rows-1) = {nl * (i - 1)}; "
            "increase block_rows"
        )


def _sweep_from_factor(F_full: Arr, factor_path: str, d: IoData, i: int,
                       ords: tuple[int, ...], w_name: str, feedthrough: bool,
                       estimate_x0: bool, bd_name: str, ts: float) -> N4sidSweep:
    """Everything after the factorisation ``𝓗/√j = F 𝒬``.

    ``F_full`` rows follow the block Hankel matrix of ``z = [u y]`` ordered by
    (block row, channel); any square factor of the correlation works, including the
    ``L`` of an explicit LQ factorisation (the benchmark's reference uses this).
    """
    sub = _subspace(F_full, d, i, max(ords), w_name)
    fits = [_fit_order(sub, n, d, i, feedthrough, bd_name,
                       meta={"method": "n4sid", "order": n, "block_rows": i,
                             "weighting": w_name, "factor": factor_path})
            for n in ords]
    # The Riccati equations of all orders are solved together (batched doubling); each
    # order's gain then follows its own checks and fallbacks.
    Ps = dare_doubling_batch([riccati_problem(f.A, f.C, f.joint) for f in fits])
    models = [_finish_order(f, P, d, estimate_x0, bd_name, ts)
              for f, P in zip(fits, Ps, strict=True)]
    return N4sidSweep(ords, tuple(models), sub.singular_values)


@dataclass(frozen=True, eq=False)
class _Subspace:
    """Order-independent part of a sweep: projections, the SVD and ``Γ_max``.

    ``Γ`` of order ``n`` is ``gamma[:, :n]``; ``gamma[:-l] = q_up r_up`` (reduced QR),
    whose leading ``n × n`` part is the QR of ``Γ_n[:-l]``, and ``qtg = q_upᵀ gamma[l:]``,
    so the shift invariance of every order is one triangular solve.
    """

    gamma: Arr  # Γ_max = W₁⁻¹ U₁ S₁^{1/2}, shape (l·i, n_max)
    singular_values: Arr
    proj: _Projections
    q_up: Arr
    r_up: Arr
    qtg: Arr


def _subspace(F_full: Arr, d: IoData, i: int, n_max: int, w_name: str) -> _Subspace:
    m, nl = d.n_inputs, d.n_outputs
    dim = 2 * i * (m + nl)
    # Row indices of U_0..U_{2i-1} and Y_0..Y_{2i-1} in the (block row, channel) order.
    idx = np.arange(dim).reshape(2 * i, m + nl)
    u_rows = idx[:, :m]
    y_rows = idx[:, m:]

    def rows_u(a: int, b: int) -> NDArray[np.float64]:
        return F_full[u_rows[a:b].reshape(-1)]

    def rows_y(a: int, b: int) -> NDArray[np.float64]:
        return F_full[y_rows[a:b].reshape(-1)]

    Up, Uf, Yp, Yf = rows_u(0, i), rows_u(i, 2 * i), rows_y(0, i), rows_y(i, 2 * i)
    Wp = np.vstack([Up, Yp])
    Zi = np.vstack([Uf, Wp])
    zi_basis = RowBasis(Zi)  # shared by the oblique and the orthogonal projection
    Oi = oblique(Yf, Uf, Wp, zi_basis)
    # Orthogonal projections used for B, D and for the state sequences: unlike the
    # oblique ones they stay bounded when U_f is nearly predictable from W_p (closed loop,
    # coloured or periodic inputs).
    Zf = zi_basis.project(Yf)
    Zi1 = np.vstack([rows_u(i + 1, 2 * i), rows_u(0, i + 1), rows_y(0, i + 1)])
    Zf1 = RowBasis(Zi1).project(rows_y(i + 1, 2 * i))
    # Block Toeplitz index map: block (r, c) holds Markov parameter r - c, or the zero
    # block (index i) above the diagonal.
    lag = np.subtract.outer(np.arange(i), np.arange(i))
    proj = _Projections(Zf=Zf, Zf1=Zf1, Uf=Uf, Ufm=rows_u(i + 1, 2 * i),
                        Uii=rows_u(i, i + 1), Yii=rows_y(i, i + 1), bd=_bd_prepare(Zf, Uf, i),
                        toeplitz_index=np.where(lag >= 0, lag, i))

    W1inv = None
    if w_name == "N4SID":
        M = Oi
    else:
        uf_basis = RowBasis(Uf)
        M = perp(Oi, uf_basis)
        if w_name == "CVA":
            Yfp = perp(Yf, uf_basis)
            G = Yfp @ Yfp.T
            gw, gV = np.linalg.eigh(0.5 * (G + G.T))
            gw = np.maximum(gw, RCOND * gw.max())
            W1 = (gV / np.sqrt(gw)) @ gV.T
            W1inv = (gV * np.sqrt(gw)) @ gV.T
            M = W1 @ M
    U_svd, sv, _ = np.linalg.svd(M, full_matrices=False)

    # Γ of every order is the leading block of Γ_max = W₁⁻¹ U₁ S₁^{1/2}, and the QR of the
    # leading n columns of Γ_max[:-l] is the leading n × n part of its QR, so one QR gives
    # the shift-invariance least squares Γ_n[:-l] A = Γ_n[l:] of every order.
    G_all = U_svd[:, :n_max] * np.sqrt(sv[:n_max])
    if W1inv is not None:
        G_all = W1inv @ G_all
    q_up, r_up = np.linalg.qr(G_all[:-nl])
    return _Subspace(G_all, sv, proj, q_up, r_up, q_up.T @ G_all[nl:])


def _shift_invariance(sub: _Subspace, n: int, nl: int) -> Arr:
    """``A`` of order ``n`` from ``Γ_n[:-l] A = Γ_n[l:]`` (least squares)."""
    dn = np.abs(np.diag(sub.r_up[:n, :n]))
    if dn.min() > 1e-10 * dn.max():
        return solve_triangular(sub.r_up[:n, :n], sub.qtg[:n, :n])
    G = sub.gamma[:, :n]
    return lstsq(G[:-nl], G[nl:])


def _observability(A: NDArray[np.float64], C: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """``[C; CA; ...; CA^{k-1}]`` by doubling (``Γ_{2j} = [Γ_j; Γ_j A^j]``)."""
    rows = k * C.shape[0]
    out = C
    Ap = A
    while out.shape[0] < rows:
        out = np.vstack([out, out @ Ap])
        if out.shape[0] < rows:
            Ap = Ap @ Ap
    return out[:rows]


@dataclass(frozen=True, eq=False)
class _BdData:
    """Order-independent pieces of the ``B, D`` least-squares problem.

    ``U_f = L_u Vᵀ`` with orthonormal ``V`` (QR of ``U_fᵀ``); only the component of the
    equation in the row space of ``U_f`` depends on ``(B, D)``, so the problem is solved
    in those ``m·i`` coordinates instead of all ``2i(m+l)``.
    """

    Yq: NDArray[np.float64]  # (Y_f / [U_f; W_p]) V, shape (l·i, m·i)
    Lu: NDArray[np.float64]  # (m·i, m·i), block row c = L_c
    GL: NDArray[np.float64]  # L_c L_dᵀ, shape (i, i, m, m)
    YqL: NDArray[np.float64]  # Yq L_uᵀ, shape (l·i, m·i)
    GLt: NDArray[np.float64]  # GL as (m·m, i·i): [(j, k), (c, d)] = (L_c L_dᵀ)[j, k]


def _bd_prepare(Yf_proj: NDArray[np.float64], Uf: NDArray[np.float64], i: int) -> _BdData:
    m = Uf.shape[0] // i
    Qv, Rv = np.linalg.qr(Uf.T)
    Lu = Rv.T
    Lc = Lu.reshape(i, m, -1)
    GL = np.einsum("cjq,dkq->cdjk", Lc, Lc, optimize=True)
    Yq = Yf_proj @ Qv
    GLt = np.ascontiguousarray(GL.reshape(i * i, m * m).T)
    return _BdData(Yq, Lu, GL, Yq @ Lu.T, GLt)


def _shifted_products(N: Arr, G: Arr, nl: int) -> Arr:
    """``K[ρ, c] = N[ρ, (c+1)l:] G[:(k-c-1)l]`` for ``c < k`` (``G`` with ``k`` row blocks of
    ``l``), shape (rows of N, k, columns of G).

    Row ``ρ`` of ``N`` times column block ``c`` of the block Toeplitz matrix whose blocks
    below the diagonal are the row blocks of ``G`` (``C A^{r-c-1}`` for ``G = Γ``): a window
    of the zero-padded row times ``G``, all windows in one product.
    """
    size = G.shape[0]
    k = size // nl
    pad = np.hstack([N, np.zeros((N.shape[0], size))])
    win = np.lib.stride_tricks.sliding_window_view(pad, size, axis=1)[:, nl : (k + 1) * nl : nl]
    return (win.reshape(-1, size) @ G).reshape(N.shape[0], k, G.shape[1])


def _bd_orthogonal_complement(
    A: Arr, C: Arr, bdd: _BdData, i: int, feedthrough: bool,
    Gam: Arr | None = None, Nm: Arr | None = None,
) -> tuple[Arr, Arr]:
    """``B, D`` from ``Γ_i^⊥ᵀ (Y_f / [U_f; W_p]) = Γ_i^⊥ᵀ 𝒯_i(B, D) U_f`` (PO-MOESP).

    ``𝒯_i`` is the block-Toeplitz matrix of Markov parameters (``D`` on the diagonal,
    ``C A^{r-c-1} B`` below) and ``Γ^⊥`` annihilates the state term. The equation reads
    ``P = Σ_c K_c X L_c`` with ``X = [B; D]``, ``K_c = [N_{c+1:} Γ_{i-c-1}, N_c]`` (``N_c``
    the column blocks of ``Γ^⊥ᵀ``) and ``L_c`` the coefficient rows of ``U_{i+c}``; it is
    solved by least squares over the data columns (Verhaegen 1994; Verhaegen & Verdult
    2007, sec. 9.6) through its ``(n+l)m``-sized normal equations, assembled from
    Kronecker sums, with a QR-based fallback if they are ill-conditioned.

    ``Gam`` (``Γ_i`` of ``(A, C)``) and ``Nm`` (rows: an orthonormal basis of its left null
    space) may be passed in; the solution does not depend on which orthonormal basis is
    used. By default ``Nm`` comes from the SVD of ``Γ_i``.
    """
    n, nl = A.shape[0], C.shape[0]
    m = bdd.GL.shape[2]
    if Gam is None:
        Gam = _observability(A, C, i)
    if Nm is None:
        Uo, _, _ = np.linalg.svd(Gam, full_matrices=True)
        Nm = Uo[:, n:].T  # (r, l·i), r = l·i - n
    r = Nm.shape[0]
    nx = n + nl if feedthrough else n
    Kt = np.empty((r, i, nx))
    Kt[:, :, :n] = _shifted_products(Nm, Gam, nl)
    if feedthrough:
        Kt[:, :, n:] = Nm.reshape(r, i, nl)
    Kf = Kt.reshape(r * i, nx)
    PL = Nm @ bdd.YqL  # (Γ^⊥ᵀ Yq) L_uᵀ, shape (r, m·i) = [ρ, (c, j)]
    rhs = (PL.reshape(r * i, m).T @ Kf).reshape(-1)  # [(j, a)]
    Kr = Kt.reshape(r, i * nx)
    G2 = Kr.T @ Kr  # [(c, a), (d, b)] = (K_cᵀ K_d)[a, b]
    G4 = G2.reshape(i, nx, i, nx).transpose(0, 2, 1, 3).reshape(i * i, nx * nx)
    NtN = (bdd.GLt @ G4).reshape(m, m, nx, nx).transpose(0, 2, 1, 3).reshape(m * nx, m * nx)
    x = None
    try:
        Lc = np.linalg.cholesky(NtN)
        dgc = np.abs(np.diag(Lc))
        if dgc.min() > 1e-6 * dgc.max():
            # One LU solve of the (checked, well-conditioned) normal equations is cheaper
            # through numpy than the two triangular solves of the Cholesky factor.
            x = np.linalg.solve(NtN, rhs)
    except np.linalg.LinAlgError:
        pass
    if x is None:
        Lc = bdd.Lu.reshape(i, m, -1)
        K = Kt.transpose(1, 0, 2)
        design = np.einsum("cjq,cra->rqja", Lc, K, optimize=True).reshape(-1, m * nx)
        x = lstsq(design, (Nm @ bdd.Yq).reshape(-1))
    X = x.reshape(m, nx).T
    B = X[:n]
    D = X[n:] if feedthrough else np.zeros((nl, m))
    return B, D


def _bd_data(A: Arr, C: Arr, u: Arr, y: Arr, feedthrough: bool) -> tuple[Arr, Arr, Arr]:
    """``x0, B, D`` by least squares of the free-run output on the data."""
    N, m = u.shape
    n, nl = A.shape[0], C.shape[0]
    # Columns of W(t): response of the state to x0 (first n) and to each B entry (j, a).
    W = np.zeros((n, n + n * m))
    W[:, :n] = np.eye(n)
    Phi = np.empty((N, nl, n + n * m))
    eye = np.eye(n)
    for t in range(N):
        Phi[t] = C @ W
        W = A @ W
        W[:, n:] += np.kron(u[t], eye)
    P = Phi.reshape(N * nl, -1)
    if feedthrough:
        P = np.hstack([P, np.einsum("tj,ab->tajb", u, np.eye(nl)).reshape(N * nl, nl * m)])
    x = lstsq(P, y.reshape(-1))
    x0 = x[:n]
    B = x[n : n + n * m].reshape(m, n).T
    D = x[n + n * m :].reshape(nl, m) if feedthrough else np.zeros((nl, m))
    return x0, B, D


@dataclass(frozen=True, eq=False)
class _Projections:
    """Order-independent coefficient matrices shared by every order of a sweep."""

    Zf: NDArray[np.float64]  # Y_f / [U_f; W_p]
    Zf1: NDArray[np.float64]  # Y_f⁻ / [U_f⁻; W_p⁺]
    Uf: NDArray[np.float64]  # U_{i|2i-1}
    Ufm: NDArray[np.float64]  # U_{i+1|2i-1}
    Uii: NDArray[np.float64]  # U_{i|i}
    Yii: NDArray[np.float64]  # Y_{i|i}
    bd: _BdData
    toeplitz_index: NDArray[np.intp]  # (i, i): lag r - c of block (r, c), i above diagonal


def _toeplitz(mk: NDArray[np.float64], k: int,
              index: NDArray[np.intp] | None = None) -> NDArray[np.float64]:
    """Block lower-triangular Toeplitz matrix of Markov parameters, k × k blocks."""
    nl, m = mk.shape[1], mk.shape[2]
    if index is None:
        lag = np.subtract.outer(np.arange(k), np.arange(k))
        index = np.where(lag >= 0, lag, k)
    padded = np.concatenate([mk[:k], np.zeros((1, nl, m))])
    return padded[index].transpose(0, 2, 1, 3).reshape(k * nl, k * m)


def _fit_states(q: Arr, r: Arr, Gam: Arr, Z: Arr, T: Arr, U: Arr) -> Arr:
    """``Γ^† (Z - T U)`` given the QR ``Γ = q r``, or by :func:`lstsq` if ``r`` is near singular."""
    d = np.abs(np.diag(r))
    if d.min() > 1e-10 * d.max():
        qt = q.T
        return solve_triangular(r, qt @ Z - (qt @ T) @ U)
    return lstsq(Gam, Z - T @ U)


@dataclass(eq=False)
class _OrderFit:
    """Per-order quantities up to the state-equation residual covariance."""

    n: int
    A: Arr
    B: Arr
    C: Arr
    D: Arr
    joint: Arr  # symmetrised [Q S; Sᵀ R]
    x0: Arr | None  # from bd="data"
    meta: dict[str, Any]


def _fit_order(sub: _Subspace, n: int, d: IoData, i: int, feedthrough: bool, bd: str,
               meta: dict[str, Any]) -> _OrderFit:
    """``A, C`` by shift invariance, then ``B, D`` and the state-residual covariance."""
    nl, m = d.n_outputs, d.n_inputs
    proj = sub.proj
    A = _shift_invariance(sub, n, nl)
    C = sub.gamma[:nl, :n]
    # State sequences of the robust combined algorithm (VODM 1996, sec. 4.3.3, Fig. 4.8):
    # X_i = Γ_i^† (Z_i - 𝒯_i U_f), X_{i+1} = Γ_{i-1}^† (Z_{i+1} - 𝒯_{i-1} U_f⁻), with Γ
    # recomputed from (A, C) so that states, A and C share one basis. Its complete QR
    # also gives the orthogonal complement Γ^⊥ for B and D.
    Gam = _observability(A, C, i)
    q_g, r_g = np.linalg.qr(Gam, mode="complete")
    r_g = r_g[:n]
    x0 = None
    if bd == "data":
        x0, B, D = _bd_data(A, C, d.u, d.y, feedthrough)
    else:
        dg = np.abs(np.diag(r_g))
        Nm = q_g[:, n:].T if dg.min() > 1e-8 * dg.max() else None
        B, D = _bd_orthogonal_complement(A, C, proj.bd, i, feedthrough, Gam, Nm)
    mk = np.empty((i, nl, m))
    mk[0] = D
    mk[1:] = (Gam[: (i - 1) * nl] @ B).reshape(i - 1, nl, m)
    T = _toeplitz(mk, i, proj.toeplitz_index)
    Xi = _fit_states(q_g[:, :n], r_g, Gam, proj.Zf, T, proj.Uf)
    q1, r1 = np.linalg.qr(Gam[:-nl])
    Xi1 = _fit_states(q1, r1, Gam[:-nl], proj.Zf1, T[: (i - 1) * nl, : (i - 1) * m], proj.Ufm)
    resid = np.vstack([Xi1 - A @ Xi - B @ proj.Uii, proj.Yii - C @ Xi - D @ proj.Uii])
    joint = resid @ resid.T  # [Q S; Sᵀ R]
    return _OrderFit(n, A, B, C, D, 0.5 * (joint + joint.T), x0, meta)


def _finish_order(f: _OrderFit, doubling: Arr | None, d: IoData, estimate_x0: bool,
                  bd: str, ts: float) -> StateSpaceModel:
    A, B, C, D, n = f.A, f.B, f.C, f.D, f.n
    H, Re, kpath, rho = kalman_gain_joint(A, C, f.joint, doubling)
    meta = dict(f.meta, kalman=kpath, bd=bd, spectral_radius_A=spectral_radius(A),
                spectral_radius_predictor=rho, innovation_cov=Re.tolist())
    x0 = f.x0
    if not estimate_x0:
        x0 = np.zeros(n)
    elif x0 is None:
        # The predictor forgets x0 at the rate ρ(A - HC): fit it on the samples where the
        # initial-state response is still above 1e-8 of its start.
        decay = int(np.ceil(np.log(1e-8) / np.log(rho))) if 0 < rho < 1 else 2000
        T = min(d.n_samples, max(50, 2 * n, min(decay, 200 + 20 * n)))
        x0 = initial_state_predict(A, B, C, D, H, d.u[:T], d.y[:T])
    return StateSpaceModel(A, B, C, D, H, x0, ts=ts, meta=meta)


def n4sid(
    u: ArrayLike,
    y: ArrayLike,
    order: int,
    *,
    block_rows: int = 20,
    weighting: str = "CVA",
    feedthrough: bool = False,
    estimate_x0: bool = True,
    bd: str = "moesp",
    ts: float = 1.0,
    unstable: str = "warn",
) -> StateSpaceModel:
    """Innovation-form model of one order by subspace identification.

    Same parameters as :func:`n4sid_sweep` with a single ``order``; the model's ``meta``
    records the weighting, the factorisation path (``"cholesky"`` or ``"eigh"``) and the
    Kalman-gain path (see :func:`~mexfdi.ident.riccati.kalman_gain`).
    """
    order = check_order("order", order)
    return n4sid_sweep(u, y, [order], block_rows=block_rows, weighting=weighting,
                       feedthrough=feedthrough, estimate_x0=estimate_x0, bd=bd,
                       ts=ts, unstable=unstable).models[0]
