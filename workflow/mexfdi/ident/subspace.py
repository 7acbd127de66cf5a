"""Subspace identification (N4SID / MOESP / CVA weightings) from data correlations.

Algorithm (Van Overschee & De Moor 1996, ch. 4; lecture slide "(2b) N4SID")
---------------------------------------------------------------------------
1. Block-Hankel matrix ``𝓗 = [U_{0|2i-1}; Y_{0|2i-1}]`` with ``i`` block rows and
   ``j = N - 2i + 1`` columns. It is never formed: its correlation ``R = 𝓗𝓗ᵀ/j`` (size
   ``2i(m+l)``) is computed from ``2i`` lagged products of the data plus end corrections
   (:func:`hankel_correlation`), ``O(N i (m+l)²)`` operations.
2. ONE factorisation ``R = F Fᵀ`` (Cholesky; an eigen-decomposition square root if ``R`` is
   singular, e.g. noise-free data). Any such ``F`` satisfies ``𝓗/√j = F 𝒬`` for some
   ``𝒬`` with orthonormal rows, so every row block of ``𝓗`` is represented by its
   coefficient rows in ``F`` and projections, oblique projections and least-squares fits
   over the ``j`` data columns become small dense problems on ``F`` (exactly the
   ``L``-factor algebra of the LQ algorithm, without the ``j``-column ``Q``).
3. The oblique projection ``O_i = Y_f /_{U_f} W_p`` (for the SVD) and the orthogonal
   projections ``Z_i = Y_f / [U_f; W_p]``, ``Z_{i+1} = Y_f⁻ / [U_f⁻; W_p⁺]`` (for B, D and
   the states).
4. ONE SVD of the weighted ``W₁ O_i W₂`` (``N4SID``: ``W₁ = I, W₂ = I``; ``MOESP``:
   ``W₂ = Π_{U_f}^⊥``; ``CVA``: also ``W₁ = (Y_f Π^⊥ Y_fᵀ)^{-1/2}``), reused by every
   order: ``Γ_i = W₁⁻¹ U₁ S₁^{1/2}``.
5. Per order: ``C`` = first block row of ``Γ_i``, ``A`` from the shift invariance
   ``Γ_i[:-l] A = Γ_i[l:]`` (least squares). ``B`` (and ``D`` if asked) by least squares
   over the data columns of ``Γ^⊥ᵀ Z_i = Γ^⊥ᵀ 𝒯_i(B, D) U_f`` (PO-MOESP; ``bd="moesp"``,
   default) or of the free-run output on the record (``bd="data"``). State sequences of
   the robust combined algorithm, ``X_i = Γ_i^†(Z_i - 𝒯_i U_f)`` and
   ``X_{i+1} = Γ_{i-1}^†(Z_{i+1} - 𝒯_{i-1} U_f⁻)``; ``Q, S, R`` from the residuals of the
   state equations ``X_{i+1} = A X_i + B U_{i|i} + w``, ``Y_{i|i} = C X_i + D U_{i|i} + v``;
   the Kalman gain ``H`` from the dual discrete Riccati equation (checked
   ``ρ(A - HC) < 1``, regularised fallbacks recorded in ``meta["kalman"]``); ``x0`` by
   least squares on the first samples of the record through the predictor.

Design notes
------------
* The oblique-projection states ``Γ^† O_i`` of the textbook combined algorithm are not
  used for B or the covariances: when ``U_f`` is nearly predictable from ``W_p`` (closed
  loop, periodic or coloured inputs) the oblique decomposition is ill conditioned and
  inflates them. On the DaISy CD-player arm (closed loop) it gave innovation variances
  100 times the real residuals and negative validation VAFs; the orthogonal-projection
  states above do not have that failure.
* Working on the correlation squares the data: the singular values of exactly collinear
  directions come out at ~1e-8 relative instead of ~1e-16 (still a clear gap), while
  models of noise-free data are recovered to rounding level (tests).

References
----------
P. Van Overschee and B. De Moor, *Subspace Identification for Linear Systems*, Kluwer, 1996.
M. Verhaegen and V. Verdult, *Filtering and System Identification*, Cambridge UP, 2007,
ch. 9.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError, IoData, as_io_data, check_order
from .model import StateSpaceModel

__all__ = ["N4sidSweep", "hankel_correlation", "kalman_gain", "n4sid", "n4sid_sweep"]

Arr = NDArray[np.float64]
_WEIGHTINGS = ("N4SID", "MOESP", "CVA")
# Relative cut-off for the small least-squares problems on the factor. The factor of a
# correlation matrix carries ~sqrt(eps) relative error in directions where the data are
# exactly collinear (noise-free records); directions below this level are treated as null.
_RCOND = 1e-8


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
    R4 = np.empty((rows, rows, d, d))
    s_all = np.arange(rows)
    for tau in range(rows):
        full = z[: N - tau].T @ z[tau:]
        k = rows - 1 - tau  # head/tail terms needed for this lag
        # head_cum[s] = Σ_{t < s} z(t) z(t+τ)ᵀ for s = 0 .. k.
        head = np.einsum("ta,tb->tab", z[:k], z[tau : tau + k])
        head_cum = np.concatenate([np.zeros((1, d, d)), np.cumsum(head, axis=0)])
        # tail_cum[c] = Σ_{t = N-τ-c}^{N-τ-1} z(t) z(t+τ)ᵀ for c = 0 .. k.
        ts = np.arange(N - tau - 1, N - tau - 1 - k, -1)
        tail = np.einsum("ta,tb->tab", z[ts], z[ts + tau])
        tail_cum = np.concatenate([np.zeros((1, d, d)), np.cumsum(tail, axis=0)])
        s = s_all[: rows - tau]
        win = full[None] - head_cum[s] - tail_cum[rows - 1 - s - tau]
        R4[s, s + tau] = win
        if tau:
            R4[s + tau, s] = np.swapaxes(win, 1, 2)
    return R4.transpose(0, 2, 1, 3).reshape(rows * d, rows * d) / j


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


def _lstsq_rows(target: NDArray[np.float64], basis: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coefficients ``Θ`` minimising ``‖target - Θ basis‖`` (row spaces)."""
    return _lstsq(basis.T, target.T).T


def _lstsq_tall(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least squares with a tall, normally full-column-rank ``a`` (Γ, states)."""
    q, r = np.linalg.qr(a)
    d = np.abs(np.diag(r))
    if d.size and d.min() > 1e-10 * d.max():
        return sla.solve_triangular(r, q.T @ b, check_finite=False)
    return _lstsq(a, b)


def _lstsq(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    # Complete orthogonal factorisation (QR with column pivoting) is rank revealing and
    # several times faster than the SVD-based driver on these small dense problems.
    return sla.lstsq(a, b, cond=_RCOND, lapack_driver="gelsy", check_finite=False)[0]


def _oblique(a: Arr, b: Arr, c: Arr) -> Arr:
    """Oblique projection ``a /_b c`` of row spaces, in coefficient form."""
    theta = _lstsq_rows(a, np.vstack([b, c]))
    return theta[:, b.shape[0] :] @ c


def _perp(x: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x Π_b^⊥``: remove the component of ``x`` in the row space of ``b``."""
    return x - _lstsq_rows(x, b) @ b


def _spectral_radius(M: NDArray[np.float64]) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def _dare_doubling(A, C, Q, R, S, *, max_iter: int = 60) -> NDArray[np.float64] | None:
    """Filter Riccati solution by the structure-preserving doubling algorithm, or None.

    Solves ``P = A P Aᵀ + Q - (A P Cᵀ + S)(C P Cᵀ + R)⁻¹(A P Cᵀ + S)ᵀ`` after removing the
    cross term (``Ā = A - S R⁻¹ C``, ``Q̄ = Q - S R⁻¹ Sᵀ``); quadratic convergence, a
    handful of n × n solves per iteration (Chu, Fan & Lin, "A structure-preserving
    doubling algorithm for continuous-time algebraic Riccati equations", LAA 396, 2005,
    discrete-time form). It is a fast path for the many small equations of an order
    sweep: the result is accepted only if it is finite, symmetric PSD and satisfies the
    Riccati equation to ~1e-10 relative; otherwise the caller uses
    :func:`scipy.linalg.solve_discrete_are`.
    """
    n = A.shape[0]
    try:
        Rc = np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        return None
    dR = np.diag(Rc)
    if dR.min() < 1e-7 * dR.max():
        return None
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        RiC = sla.cho_solve((Rc, True), C, check_finite=False)
        RiSt = sla.cho_solve((Rc, True), S.T, check_finite=False)
        Ak = (A - S @ RiC).T  # control-form transition of the dual problem
        Gk = C.T @ RiC
        Hk = Q - S @ RiSt
        Hk = 0.5 * (Hk + Hk.T)
        if not (np.all(np.isfinite(Ak)) and np.all(np.isfinite(Gk)) and np.all(np.isfinite(Hk))):
            return None
        for _ in range(max_iter):
            W = eye + Gk @ Hk
            try:
                WiA = np.linalg.solve(W, Ak)
                WiG = np.linalg.solve(W, Gk)
            except np.linalg.LinAlgError:
                return None
            Hn = Hk + Ak.T @ Hk @ WiA
            Gk = Gk + Ak @ WiG @ Ak.T
            Ak = Ak @ WiA
            Hn = 0.5 * (Hn + Hn.T)
            done = np.max(np.abs(Hn - Hk)) <= 1e-14 * max(np.max(np.abs(Hn)), 1e-300)
            Hk = Hn
            if not np.all(np.isfinite(Hk)):
                return None
            if done:
                break
        else:
            return None
        P = Hk
        M = A @ P @ C.T + S
        Re = C @ P @ C.T + R
        res = A @ P @ A.T + Q - M @ np.linalg.solve(Re, M.T) - P
    scale = max(np.max(np.abs(P)), np.max(np.abs(Q)), 1e-300)
    if not np.all(np.isfinite(res)) or np.max(np.abs(res)) > 1e-10 * scale:
        return None
    if np.linalg.eigvalsh(P)[0] < -1e-10 * scale:
        return None
    return P


def kalman_gain(
    A: NDArray[np.float64],
    C: NDArray[np.float64],
    Q: NDArray[np.float64],
    R: NDArray[np.float64],
    S: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """Steady-state innovation gain of ``x⁺ = Ax + w``, ``y = Cx + v``, cov ``[Q S; Sᵀ R]``.

    Solves the filter (dual) discrete Riccati equation — by doubling
    (:func:`_dare_doubling`, verified) and otherwise with
    :func:`scipy.linalg.solve_discrete_are` on ``(Aᵀ, Cᵀ)`` — and returns
    ``H = (A P Cᵀ + S)(C P Cᵀ + R)⁻¹``.

    Returns
    -------
    H : ndarray, shape (n, l)
    Re : ndarray, shape (l, l)
        Innovation covariance ``C P Cᵀ + R``.
    path : str
        ``"dare"``; ``"dare-regularised"`` when the covariances had to be made positive
        definite (e.g. exact data, or a joint covariance that is not PSD), or
        ``"dare-fallback"`` (``Q = εI, R = I, S = 0``) when neither gave a stable predictor,
        ``"zero-gain"`` (``H = 0``, only for a stable ``A``) if even that fails. The result
        always satisfies ``ρ(A - HC) < 1``.
    """
    n, nl = A.shape[0], C.shape[0]
    joint = np.block([[Q, S], [S.T, R]])
    joint = 0.5 * (joint + joint.T)
    scale = max(float(np.trace(joint)) / (n + nl), np.finfo(float).tiny)

    def attempt(J: Arr) -> tuple[Arr, Arr]:
        Qa, Sa, Ra = J[:n, :n], J[:n, n:], J[n:, n:]
        # Near-singular covariances make the balancing step warn; failures are caught
        # below by the finiteness and stability checks, which decide the path.
        P = _dare_doubling(A, C, Qa, Ra, Sa)
        if P is None:
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                P = sla.solve_discrete_are(A.T, C.T, Qa, Ra, s=Sa)
        if not np.all(np.isfinite(P)):
            raise np.linalg.LinAlgError("non-finite Riccati solution")
        Re = C @ P @ C.T + Ra
        H = np.linalg.solve(Re.T, (A @ P @ C.T + Sa).T).T
        if not np.all(np.isfinite(H)) or _spectral_radius(A - H @ C) >= 1.0:
            raise np.linalg.LinAlgError("predictor not stable")
        return H, Re

    try:
        H, Re = attempt(joint)
        return H, Re, "dare"
    except (np.linalg.LinAlgError, ValueError):
        pass
    w, V = np.linalg.eigh(joint)
    for eps in (1e-10, 1e-6, 1e-3):
        Jr = (V * np.maximum(w, eps * scale)) @ V.T
        try:
            H, Re = attempt(0.5 * (Jr + Jr.T))
            return H, Re, "dare-regularised"
        except (np.linalg.LinAlgError, ValueError):
            continue
    # Scale-free last resort (exact data have Q, S, R at rounding level): a small process
    # noise against unit measurement noise gives a stabilising gain for any detectable
    # (A, C); the gain itself is irrelevant for noise-free data.
    J = np.block([[1e-6 * np.eye(n), np.zeros((n, nl))], [np.zeros((nl, n)), np.eye(nl)]])
    try:
        H, Re = attempt(J)
        return H, Re * scale, "dare-fallback"
    except (np.linalg.LinAlgError, ValueError):
        pass
    if _spectral_radius(A) < 1.0:
        return np.zeros((n, nl)), R, "zero-gain"
    raise IdentificationError(
        "order: no stabilising Kalman gain found; (A, C) is not detectable at this order"
    )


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
        return self.models[self.orders.index(order)]


def n4sid_sweep(
    u: ArrayLike,
    y: ArrayLike,
    orders: Iterable[int] | int,
    *,
    block_rows: int = 20,
    weighting: str = "N4SID",
    feedthrough: bool = False,
    estimate_x0: bool = True,
    bd: str = "moesp",
    ts: float = 1.0,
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
    weighting : {"N4SID", "MOESP", "CVA"}
        Weighting of the oblique projection before the SVD (VODM 1996, Theorem 4.4 /
        sec. 4.3.4).
    feedthrough : bool
        Estimate ``D``; otherwise ``D = 0``.
    estimate_x0 : bool
        Fit the initial state; otherwise ``x0 = 0``.
    bd : {"moesp", "data"}
        How ``B`` (and ``D``) are found once ``A, C`` are fixed. ``"moesp"``: least squares
        of ``Γ^⊥ᵀ (Y_f/[U_f; W_p]) = Γ^⊥ᵀ 𝒯(B, D) U_f`` over the data columns (cost
        independent of N, so the sweep stays cheap), then ``x0`` by least squares of the
        predictor output on the first ``max(200, 20n)`` samples. ``"data"``: ``x0, B, D``
        jointly by least squares of the free-run output on the whole record (costs one
        pass over the data per order; most robust for lightly damped plants).
    ts : float
        Sample time, s.

    Returns
    -------
    N4sidSweep

    Raises
    ------
    IdentificationError
        Bad data, too few samples for ``block_rows``, an order the Hankel size cannot
        support, or an unknown weighting.
    """
    ords = tuple(range(1, orders + 1)) if isinstance(orders, int | np.integer) else tuple(orders)
    if not ords:
        raise IdentificationError("orders: empty")
    ords = tuple(check_order("order", o) for o in ords)
    i = check_order("block_rows", block_rows, minimum=2)
    w_name = str(weighting).upper()
    if w_name not in _WEIGHTINGS:
        raise IdentificationError(f"weighting: expected one of {_WEIGHTINGS}, got {weighting!r}")
    bd_name = str(bd).lower()
    if bd_name not in ("moesp", "data"):
        raise IdentificationError(f"bd: expected 'moesp' or 'data', got {bd!r}")
    d = as_io_data(u, y)
    m, nl, N = d.n_inputs, d.n_outputs, d.n_samples
    dim = 2 * i * (m + nl)
    j = N - 2 * i + 1
    if j < dim + 1:
        raise IdentificationError(
            f"block_rows: {i} block rows need N - 2i + 1 > 2i(m+l) = {dim}, i.e. at least "
            f"{dim + 2 * i} samples; got {N}"
        )
    if max(ords) > nl * (i - 1):
        raise IdentificationError(
            f"order: {max(ords)} exceeds l·(block_rows-1) = {nl * (i - 1)}; "
            "increase block_rows"
        )

    Rz = hankel_correlation(np.hstack([d.u, d.y]), 2 * i)
    F_full, factor_path = _factor(Rz)
    return _sweep_from_factor(F_full, factor_path, d, i, ords, w_name, feedthrough,
                              estimate_x0, bd_name, ts)


def _sweep_from_factor(F_full: Arr, factor_path: str, d: IoData, i: int,
                       ords: tuple[int, ...], w_name: str, feedthrough: bool,
                       estimate_x0: bool, bd_name: str, ts: float) -> N4sidSweep:
    """Everything after the factorisation ``𝓗/√j = F 𝒬``.

    ``F_full`` rows follow the block Hankel matrix of ``z = [u y]`` ordered by
    (block row, channel); any square factor of the correlation works, including the
    ``L`` of an explicit LQ factorisation (the benchmark's reference uses this).
    """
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
    Oi = _oblique(Yf, Uf, Wp)
    Zi = np.vstack([Uf, Wp])
    # Orthogonal projections used for B, D and for the state sequences: unlike the
    # oblique ones they stay bounded when U_f is nearly predictable from W_p (closed loop,
    # coloured or periodic inputs).
    Zf = _lstsq_rows(Yf, Zi) @ Zi
    Zi1 = np.vstack([rows_u(i + 1, 2 * i), rows_u(0, i + 1), rows_y(0, i + 1)])
    Zf1 = _lstsq_rows(rows_y(i + 1, 2 * i), Zi1) @ Zi1
    proj = _Projections(Zf=Zf, Zf1=Zf1, Uf=Uf, Ufm=rows_u(i + 1, 2 * i),
                        Uii=rows_u(i, i + 1), Yii=rows_y(i, i + 1), bd=_bd_prepare(Zf, Uf, i))

    W1inv = None
    if w_name == "N4SID":
        M = Oi
    else:
        M = _perp(Oi, Uf)
        if w_name == "CVA":
            Yfp = _perp(Yf, Uf)
            G = Yfp @ Yfp.T
            gw, gV = np.linalg.eigh(0.5 * (G + G.T))
            gw = np.maximum(gw, _RCOND * gw.max())
            W1 = (gV / np.sqrt(gw)) @ gV.T
            W1inv = (gV * np.sqrt(gw)) @ gV.T
            M = W1 @ M
    U_svd, sv, _ = np.linalg.svd(M, full_matrices=False)

    models = []
    for n in ords:
        G = U_svd[:, :n] * np.sqrt(sv[:n])
        if W1inv is not None:
            G = W1inv @ G
        models.append(
            _model_from_gamma(G, proj, i, d, n, nl, feedthrough, estimate_x0, bd_name, ts,
                              meta={"method": "n4sid", "order": n, "block_rows": i,
                                    "weighting": w_name, "factor": factor_path})
        )
    return N4sidSweep(ords, tuple(models), sv)


def _observability(A: NDArray[np.float64], C: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    out = np.empty((k * C.shape[0], A.shape[0]))
    CA = C.copy()
    for r in range(k):
        out[r * C.shape[0] : (r + 1) * C.shape[0]] = CA
        CA = CA @ A
    return out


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


def _bd_prepare(Yf_proj: NDArray[np.float64], Uf: NDArray[np.float64], i: int) -> _BdData:
    m = Uf.shape[0] // i
    Qv, Rv = np.linalg.qr(Uf.T)
    Lu = Rv.T
    Lc = Lu.reshape(i, m, -1)
    GL = np.einsum("cjq,dkq->cdjk", Lc, Lc, optimize=True)
    return _BdData(Yf_proj @ Qv, Lu, GL)


def _bd_orthogonal_complement(
    A: Arr, C: Arr, bdd: _BdData, i: int, feedthrough: bool
) -> tuple[Arr, Arr]:
    """``B, D`` from ``Γ_i^⊥ᵀ (Y_f / [U_f; W_p]) = Γ_i^⊥ᵀ 𝒯_i(B, D) U_f`` (PO-MOESP).

    ``𝒯_i`` is the block-Toeplitz matrix of Markov parameters (``D`` on the diagonal,
    ``C A^{r-c-1} B`` below) and ``Γ^⊥`` annihilates the state term. The equation reads
    ``P = Σ_c K_c X L_c`` with ``X = [B; D]``, ``K_c = [N_{c+1:} Γ_{i-c-1}, N_c]`` (``N_c``
    the column blocks of ``Γ^⊥ᵀ``) and ``L_c`` the coefficient rows of ``U_{i+c}``; it is
    solved by least squares over the data columns (Verhaegen 1994; Verhaegen & Verdult
    2007, sec. 9.6) through its ``(n+l)m``-sized normal equations, assembled from
    Kronecker sums, with a QR-based fallback if they are ill-conditioned.
    """
    n, nl = A.shape[0], C.shape[0]
    m = bdd.GL.shape[2]
    Gam = _observability(A, C, i)
    Uo, _, _ = np.linalg.svd(Gam, full_matrices=True)
    Nm = Uo[:, n:].T  # (r, l·i), r = l·i - n
    r = Nm.shape[0]
    nx = n + nl if feedthrough else n
    K = np.zeros((i, r, nx))
    for c in range(i - 1):
        K[c, :, :n] = Nm[:, (c + 1) * nl :] @ Gam[: (i - c - 1) * nl]
    if feedthrough:
        K[:, :, n:] = Nm.reshape(r, i, nl).transpose(1, 0, 2)
    P = Nm @ bdd.Yq  # (r, m·i)
    PL = (P @ bdd.Lu.T).reshape(r, i, m)
    rhs = np.einsum("cra,rcj->ja", K, PL, optimize=True).reshape(-1)
    GK = np.einsum("cra,drb->cdab", K, K, optimize=True)
    NtN = np.einsum("cdjk,cdab->jakb", bdd.GL, GK, optimize=True).reshape(m * nx, m * nx)
    x = None
    try:
        cf = sla.cho_factor(NtN, check_finite=False)
        dgc = np.abs(np.diag(cf[0]))
        if dgc.min() > 1e-6 * dgc.max():
            x = sla.cho_solve(cf, rhs, check_finite=False)
    except np.linalg.LinAlgError:
        pass
    if x is None:
        Lc = bdd.Lu.reshape(i, m, -1)
        design = np.einsum("cjq,cra->rqja", Lc, K, optimize=True).reshape(-1, m * nx)
        x = _lstsq(design, P.reshape(-1))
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
    x = _lstsq(P, y.reshape(-1))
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


def _toeplitz(mk: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """Block lower-triangular Toeplitz matrix of Markov parameters, k × k blocks."""
    nl, m = mk.shape[1], mk.shape[2]
    T = np.zeros((k * nl, k * m))
    for r in range(k):
        for c in range(r + 1):
            T[r * nl : (r + 1) * nl, c * m : (c + 1) * m] = mk[r - c]
    return T


def _model_from_gamma(G: Arr, proj: _Projections, i: int, d: IoData, n: int, nl: int,
                      feedthrough: bool, estimate_x0: bool, bd: str, ts: float,
                      meta: dict[str, Any]) -> StateSpaceModel:
    C = G[:nl]
    A = _lstsq_tall(G[:-nl], G[nl:])
    x0 = None
    if bd == "data":
        x0, B, D = _bd_data(A, C, d.u, d.y, feedthrough)
    else:
        B, D = _bd_orthogonal_complement(A, C, proj.bd, i, feedthrough)
    # State sequences of the robust combined algorithm (VODM 1996, sec. 4.3.3, Fig. 4.8):
    # X_i = Γ_i^† (Z_i - 𝒯_i U_f), X_{i+1} = Γ_{i-1}^† (Z_{i+1} - 𝒯_{i-1} U_f⁻), with Γ
    # recomputed from (A, C) so that states, A and C share one basis.
    Gam = _observability(A, C, i)
    mk = np.empty((i, nl, d.n_inputs))
    mk[0] = D
    CA = C.copy()
    for k in range(1, i):
        mk[k] = CA @ B
        CA = CA @ A
    T = _toeplitz(mk, i)
    Xi = _lstsq_tall(Gam, proj.Zf - T @ proj.Uf)
    Xi1 = _lstsq_tall(Gam[:-nl], proj.Zf1 - T[: (i - 1) * nl, : (i - 1) * d.n_inputs] @ proj.Ufm)
    rw = Xi1 - A @ Xi - B @ proj.Uii
    rv = proj.Yii - C @ Xi - D @ proj.Uii
    Q, S, R = rw @ rw.T, rw @ rv.T, rv @ rv.T
    H, Re, kpath = kalman_gain(A, C, Q, R, S)
    meta = dict(meta, kalman=kpath, bd=bd, spectral_radius_A=_spectral_radius(A),
                spectral_radius_predictor=_spectral_radius(A - H @ C),
                innovation_cov=Re.tolist())
    model = StateSpaceModel(A, B, C, D, H, np.zeros(n), ts=ts, meta=meta)
    if not estimate_x0:
        return model
    if x0 is None:
        # The predictor forgets x0 at the rate ρ(A - HC): fit it on the samples where the
        # initial-state response is still above 1e-8 of its start.
        rho = meta["spectral_radius_predictor"]
        decay = int(np.ceil(np.log(1e-8) / np.log(rho))) if 0 < rho < 1 else 2000
        T = min(d.n_samples, max(50, 2 * n, min(decay, 200 + 20 * n)))
        x0 = model.estimate_initial_state(d.u[:T], d.y[:T], mode="predict")
    return model.replace(x0=x0)


def n4sid(
    u: ArrayLike,
    y: ArrayLike,
    order: int,
    *,
    block_rows: int = 20,
    weighting: str = "N4SID",
    feedthrough: bool = False,
    estimate_x0: bool = True,
    bd: str = "moesp",
    ts: float = 1.0,
) -> StateSpaceModel:
    """Innovation-form model of one order by subspace identification.

    Same parameters as :func:`n4sid_sweep` with a single ``order``; the model's ``meta``
    records the weighting, the factorisation path (``"cholesky"`` or ``"eigh"``) and the
    Kalman-gain path (see :func:`kalman_gain`).
    """
    order = check_order("order", order)
    return n4sid_sweep(u, y, [order], block_rows=block_rows, weighting=weighting,
                       feedthrough=feedthrough, estimate_x0=estimate_x0, bd=bd,
                       ts=ts).models[0]
