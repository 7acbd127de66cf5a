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
* BLAS threads. numpy and scipy each bundle their own OpenBLAS (two thread pools). A
  multi-threaded call in one library while the other's worker threads still spin (they
  busy-wait for a while after each threaded call) costs milliseconds on a small machine;
  alternating numpy products with scipy solves on the same matrices made one N4SID three
  times slower with default threads than with one. The code below therefore does every
  operation large enough to be threaded through numpy (``@``, ``numpy.linalg``; triangular
  systems through ``numpy.linalg.solve``, which does no row exchanges on a triangular
  matrix); scipy is used only on the tiny or rare paths (condition estimates, the
  rank-revealing ``gelsy`` fallbacks, ``solve_discrete_are``).
* Order sweep. Everything order-independent is computed once: the projections, the SVD,
  one QR of ``Γ_max`` (the QR of the leading ``n`` columns is its leading part, so ``A``
  of every order costs one ``n × n`` triangular solve) and the index maps of the block
  Toeplitz matrices. Per order, one QR of the re-computed ``Γ_i(A, C)`` serves both the
  state sequences and the orthogonal complement for ``B, D``.
* Why ``Γ`` is recomputed per order although that work cannot be shared. Keeping the SVD
  basis instead (classic PO-MOESP) makes the bases nested in the order, so the ``B, D``
  normal equations of all orders become suffix sums and the state fits need no QR; but
  the states then miss the shift relation with ``A`` by the shift-invariance misfit,
  which enters ``Q`` and so the Kalman gain. ``benchmarks/ablation_n4sid_gamma.py``
  measures both: on white-noise open-loop data they agree to 0.1 VAF point; on the
  closed-loop DaISy CD-player arm the one-step validation VAF of order 4 falls from 94.5
  to 54.9 %. The nested variant would also only bring the sweep from about 5.4 to 4.0
  times one order: the Riccati equations, the stability checks and ``x0`` are
  per-order work as well (``benchmarks/bench_ident.py`` prints the time by stage).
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


def _solve_triangular(r: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``r⁻¹ b`` for an upper-triangular ``r`` through numpy's BLAS.

    ``numpy.linalg.solve`` factors ``r`` as ``P L U``; on an upper-triangular matrix the
    partial pivoting exchanges no rows and ``L = I``, ``U = r`` exactly, so this is back
    substitution (see the module notes on why scipy's ``solve_triangular`` is avoided).
    """
    return np.linalg.solve(r, b)


def _solve_lower(lo: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``lo⁻¹ b`` for a lower-triangular ``lo`` (forward substitution, index-reversed)."""
    return _solve_triangular(lo[::-1, ::-1], b[::-1])[::-1]


def _lstsq_tall(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least squares with a tall, normally full-column-rank ``a`` (Γ, states)."""
    q, r = np.linalg.qr(a)
    d = np.abs(np.diag(r))
    if d.size and d.min() > 1e-10 * d.max():
        return _solve_triangular(r, q.T @ b)
    return _lstsq(a, b)


def _lstsq(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    # Complete orthogonal factorisation (QR with column pivoting) is rank revealing and
    # several times faster than the SVD-based driver on these small dense problems.
    return sla.lstsq(a, b, cond=_RCOND, lapack_driver="gelsy", check_finite=False)[0]


# Reciprocal condition (1-norm estimate) above which the row-space least squares on the
# factor are done by an unpivoted numpy QR: two decades clear of the gelsy cut-off
# ``_RCOND``, so that on such a basis gelsy would not truncate either and both solve the
# same full-rank problem.
_QR_RCOND = 1e-6
# Reciprocal condition estimate of the Cholesky factor of ΦᵀΦ (i.e. of Φ) above which the
# initial state is fitted through the normal equations (:func:`_initial_state_predict`).
_X0_RCOND = 1e-4


class _RowBasis:
    """Least squares onto the row space of ``basis`` (``k × c``, ``k <= c``).

    A numpy QR of ``basisᵀ`` when it is well conditioned (:data:`_QR_RCOND`), otherwise
    the rank-revealing :func:`_lstsq` (singular factors of noise-free data).
    """

    def __init__(self, basis: NDArray[np.float64]) -> None:
        self.basis = basis
        self.q: NDArray[np.float64] | None = None
        k = basis.shape[0]
        if 0 < k <= basis.shape[1]:
            q, r = np.linalg.qr(basis.T)
            d = np.abs(np.diag(r))
            if d.min() > 0.0:
                rc = sla.lapack.dtrcon(r, norm="1", uplo="U", diag="N")[0]
                if rc > _QR_RCOND:
                    self.q, self.r = q, r

    def coefficients(self, target: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Θ`` minimising ``‖target - Θ basis‖``."""
        if self.q is None:
            return _lstsq_rows(target, self.basis)
        return _solve_triangular(self.r, self.q.T @ target.T).T

    def project(self, target: NDArray[np.float64]) -> NDArray[np.float64]:
        """``target Π_basis`` (the fitted rows ``Θ basis``)."""
        if self.q is None:
            return _lstsq_rows(target, self.basis) @ self.basis
        return (target @ self.q) @ self.q.T


def _oblique(a: Arr, b: Arr, c: Arr, basis: _RowBasis | None = None) -> Arr:
    """Oblique projection ``a /_b c`` of row spaces, in coefficient form."""
    rb = _RowBasis(np.vstack([b, c])) if basis is None else basis
    theta = rb.coefficients(a)
    return theta[:, b.shape[0] :] @ c


def _perp(x: NDArray[np.float64], b: NDArray[np.float64] | _RowBasis) -> NDArray[np.float64]:
    """``x Π_b^⊥``: remove the component of ``x`` in the row space of ``b``."""
    rb = b if isinstance(b, _RowBasis) else _RowBasis(b)
    return x - rb.project(x)


def _spectral_radius(M: NDArray[np.float64]) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def _dare_doubling(A, C, Q, R, S, *, max_iter: int = 60) -> NDArray[np.float64] | None:
    """Filter Riccati solution by the structure-preserving doubling algorithm, or None.

    Solves ``P = A P Aᵀ + Q - (A P Cᵀ + S)(C P Cᵀ + R)⁻¹(A P Cᵀ + S)ᵀ`` after removing the
    cross term (``Ā = A - S R⁻¹ C``, ``Q̄ = Q - S R⁻¹ Sᵀ``); quadratic convergence, one
    n × n LU per iteration (Chu, Fan & Lin, "A structure-preserving doubling algorithm for
    continuous-time algebraic Riccati equations", LAA 396, 2005, discrete-time form). It
    is a fast path for the many small equations of an order sweep: the result is accepted
    only if it is finite, symmetric PSD and satisfies the Riccati equation to ~1e-10
    relative; otherwise the caller uses :func:`scipy.linalg.solve_discrete_are`.
    """
    return _dare_doubling_batch([(A, C, Q, R, S)], max_iter=max_iter)[0]


def _doubling_buckets(sizes: list[int]) -> list[list[int]]:
    """Group problem indices by state dimension for the zero-padded batched doubling:
    within a group the largest size is at most ~1.3 times the smallest (padding flops)."""
    order = sorted(range(len(sizes)), key=lambda k: sizes[k])
    groups: list[list[int]] = []
    for k in order:
        if groups and sizes[k] <= max(sizes[groups[-1][0]] * 1.3, sizes[groups[-1][0]] + 2):
            groups[-1].append(k)
        else:
            groups.append([k])
    return groups


def _dare_doubling_batch(problems: list[tuple[Arr, Arr, Arr, Arr, Arr]], *,
                         max_iter: int = 60) -> list[Arr | None]:
    """:func:`_dare_doubling` of many ``(A, C, Q, R, S)`` (same number of outputs).

    Problems of similar state dimension are iterated together as one stack, zero-padded
    to the largest: the padded transition, ``G`` and ``H`` blocks stay exactly zero and
    ``W = I + G H`` has an identity block there, so every padded iterate is the unpadded
    one bordered by zeros (the LU of the block-diagonal ``W`` does not pivot across the
    blocks). Each problem stops at its own convergence step, with the same tests as the
    single-problem iteration; its result is verified on the unpadded matrices.
    """
    out: list[Arr | None] = [None] * len(problems)
    prep: dict[int, tuple[Arr, Arr, Arr]] = {}
    for k, (A, C, Q, R, S) in enumerate(problems):
        n = A.shape[0]
        try:
            Rc = np.linalg.cholesky(R)
        except np.linalg.LinAlgError:
            continue
        dR = np.diag(Rc)
        if dR.min() < 1e-7 * dR.max():
            continue
        with np.errstate(all="ignore"):
            # R⁻¹ [C, Sᵀ] by the two triangular solves of the Cholesky factor.
            RiCS = _solve_triangular(Rc.T, _solve_lower(Rc, np.hstack([C, S.T])))
            RiC, RiSt = RiCS[:, :n], RiCS[:, n:]
            Ak = (A - S @ RiC).T  # control-form transition of the dual problem
            Gk = C.T @ RiC
            Hk = Q - S @ RiSt
            Hk = 0.5 * (Hk + Hk.T)
        if np.isfinite(Ak).all() and np.isfinite(Gk).all() and np.isfinite(Hk).all():
            prep[k] = (Ak, Gk, Hk)
    sizes = {k: problems[k][0].shape[0] for k in prep}
    keys = list(prep)
    for grp in _doubling_buckets([sizes[k] for k in keys]):
        idx = [keys[g] for g in grp]
        nb = max(sizes[k] for k in idx)
        Ak = np.zeros((len(idx), nb, nb))
        Gk = np.zeros_like(Ak)
        Hk = np.zeros_like(Ak)
        for b, k in enumerate(idx):
            n = sizes[k]
            Ak[b, :n, :n], Gk[b, :n, :n], Hk[b, :n, :n] = prep[k]
        conv = np.zeros(len(idx), dtype=bool)
        act = np.arange(len(idx))
        eye = np.eye(nb)
        with np.errstate(all="ignore"):
            for _ in range(max_iter):
                a, g, h = Ak[act], Gk[act], Hk[act]
                W = eye + g @ h
                try:
                    # The explicit inverse (LU + triangular inversion) and one product
                    # are about twice as fast as an LU solve with the 2n right-hand
                    # sides on these small stacks; W = I + GH has eigenvalues >= 1.
                    Wi = np.linalg.inv(W)
                except np.linalg.LinAlgError:
                    if act.size == 1:
                        act = act[:0]
                        break
                    # A singular W in the stack: iterate those problems one by one.
                    for b in act:
                        out[idx[b]] = _dare_doubling_batch([problems[idx[b]]],
                                                           max_iter=max_iter)[0]
                    act = act[:0]
                    break
                WiA = Wi @ a
                at = a.transpose(0, 2, 1)
                Hn = h + (at @ h) @ WiA
                Gk[act] = g + (a @ (Wi @ g)) @ at
                Ak[act] = a @ WiA
                Hn = 0.5 * (Hn + Hn.transpose(0, 2, 1))
                step = np.abs(Hn - h).max(axis=(1, 2))
                Hk[act] = Hn
                tol = 1e-14 * np.maximum(np.abs(Hn).max(axis=(1, 2)), 1e-300)
                finite = np.isfinite(step)
                done = finite & (step <= tol)
                conv[act[done]] = True
                act = act[finite & ~done]
                if act.size == 0:
                    break
        for b, k in enumerate(idx):
            if conv[b]:
                n = sizes[k]
                out[k] = _dare_verify(problems[k], Hk[b, :n, :n])
    return out


def _dare_verify(problem: tuple[Arr, Arr, Arr, Arr, Arr], P: Arr) -> Arr | None:
    """``P`` if it is finite, PSD and solves the filter Riccati equation to ~1e-10."""
    A, C, Q, R, S = problem
    with np.errstate(all="ignore"):
        AP = A @ P
        M = AP @ C.T + S
        Re = C @ P @ C.T + R
        try:
            res = AP @ A.T + Q - M @ np.linalg.solve(Re, M.T) - P
        except np.linalg.LinAlgError:
            return None
    scale = max(np.abs(P).max(), np.abs(Q).max(), 1e-300)
    if not np.isfinite(res).all() or np.abs(res).max() > 1e-10 * scale:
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
    H, Re, path, _ = _kalman_gain_joint(A, C, np.block([[Q, S], [S.T, R]]))
    return H, Re, path


def _riccati_problem(A: Arr, C: Arr, J: Arr) -> tuple[Arr, Arr, Arr, Arr, Arr]:
    """``(A, C, Q, R, S)`` of :func:`_dare_doubling` from a joint covariance."""
    n = A.shape[0]
    return A, C, J[:n, :n], J[n:, n:], J[:n, n:]


_NOT_GIVEN: Any = object()


def _kalman_gain_joint(
    A: Arr, C: Arr, joint: Arr, doubling: Arr | None = _NOT_GIVEN
) -> tuple[Arr, Arr, str, float]:
    """:func:`kalman_gain` from the joint covariance ``[Q S; Sᵀ R]``; also ``ρ(A - HC)``.

    ``doubling``: the result of :func:`_dare_doubling` for the symmetrised ``joint`` if
    already computed (the sweep solves those of all orders as one batch).
    """
    n, nl = A.shape[0], C.shape[0]
    joint = 0.5 * (joint + joint.T)
    scale = max(float(np.trace(joint)) / (n + nl), np.finfo(float).tiny)

    def attempt(J: Arr, first: bool = False) -> tuple[Arr, Arr, float]:
        Qa, Sa, Ra = J[:n, :n], J[:n, n:], J[n:, n:]
        # Near-singular covariances make the balancing step warn; failures are caught
        # below by the finiteness and stability checks, which decide the path.
        if first and doubling is not _NOT_GIVEN:
            P = doubling
        else:
            P = _dare_doubling(A, C, Qa, Ra, Sa)
        if P is None:
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                P = sla.solve_discrete_are(A.T, C.T, Qa, Ra, s=Sa)
        if not np.isfinite(P).all():
            raise np.linalg.LinAlgError("non-finite Riccati solution")
        PCt = P @ C.T
        Re = C @ PCt + Ra
        H = np.linalg.solve(Re.T, (A @ PCt + Sa).T).T
        if not np.isfinite(H).all():
            raise np.linalg.LinAlgError("predictor not stable")
        rho = _spectral_radius(A - H @ C)
        if rho >= 1.0:
            raise np.linalg.LinAlgError("predictor not stable")
        return H, Re, rho

    try:
        H, Re, rho = attempt(joint, first=True)
        return H, Re, "dare", rho
    except (np.linalg.LinAlgError, ValueError):
        pass
    w, V = np.linalg.eigh(joint)
    for eps in (1e-10, 1e-6, 1e-3):
        Jr = (V * np.maximum(w, eps * scale)) @ V.T
        try:
            H, Re, rho = attempt(0.5 * (Jr + Jr.T))
            return H, Re, "dare-regularised", rho
        except (np.linalg.LinAlgError, ValueError):
            continue
    # Scale-free last resort (exact data have Q, S, R at rounding level): a small process
    # noise against unit measurement noise gives a stabilising gain for any detectable
    # (A, C); the gain itself is irrelevant for noise-free data.
    J = np.block([[1e-6 * np.eye(n), np.zeros((n, nl))], [np.zeros((nl, n)), np.eye(nl)]])
    try:
        H, Re, rho = attempt(J)
        return H, Re * scale, "dare-fallback", rho
    except (np.linalg.LinAlgError, ValueError):
        pass
    rho_a = _spectral_radius(A)
    if rho_a < 1.0:
        return np.zeros((n, nl)), joint[n:, n:], "zero-gain", rho_a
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
    sub = _subspace(F_full, d, i, max(ords), w_name)
    fits = [_fit_order(sub, n, d, i, feedthrough, bd_name,
                       meta={"method": "n4sid", "order": n, "block_rows": i,
                             "weighting": w_name, "factor": factor_path})
            for n in ords]
    # The Riccati equations of all orders are solved together (batched doubling); each
    # order's gain then follows its own checks and fallbacks.
    Ps = _dare_doubling_batch([_riccati_problem(f.A, f.C, f.joint) for f in fits])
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
    zi_basis = _RowBasis(Zi)  # shared by the oblique and the orthogonal projection
    Oi = _oblique(Yf, Uf, Wp, zi_basis)
    # Orthogonal projections used for B, D and for the state sequences: unlike the
    # oblique ones they stay bounded when U_f is nearly predictable from W_p (closed loop,
    # coloured or periodic inputs).
    Zf = zi_basis.project(Yf)
    Zi1 = np.vstack([rows_u(i + 1, 2 * i), rows_u(0, i + 1), rows_y(0, i + 1)])
    Zf1 = _RowBasis(Zi1).project(rows_y(i + 1, 2 * i))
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
        uf_basis = _RowBasis(Uf)
        M = _perp(Oi, uf_basis)
        if w_name == "CVA":
            Yfp = _perp(Yf, uf_basis)
            G = Yfp @ Yfp.T
            gw, gV = np.linalg.eigh(0.5 * (G + G.T))
            gw = np.maximum(gw, _RCOND * gw.max())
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
        return _solve_triangular(sub.r_up[:n, :n], sub.qtg[:n, :n])
    G = sub.gamma[:, :n]
    return _lstsq(G[:-nl], G[nl:])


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
        x = _lstsq(design, (Nm @ bdd.Yq).reshape(-1))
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
    """``Γ^† (Z - T U)`` given the QR ``Γ = q r`` (``_lstsq_tall`` semantics)."""
    d = np.abs(np.diag(r))
    if d.min() > 1e-10 * d.max():
        qt = q.T
        return _solve_triangular(r, qt @ Z - (qt @ T) @ U)
    return _lstsq(Gam, Z - T @ U)


def _free_response_powers(C: Arr, F: Arr, T: int) -> tuple[Arr, list[Arr]]:
    """:func:`mexfdi.ident.model.free_response` (same rows, same cut) and ``F^{2^s}``.

    The response is kept as a 2-D ``(t·l, n)`` array so that each doubling step is one
    matrix product; the powers ``F, F², F⁴, ...`` are returned for :func:`_state_scan`.
    """
    nl = C.shape[0]
    Obs = C.copy()
    Fk = F.copy()
    powers: list[Arr] = []
    mag0 = np.abs(C).max() if C.size else 0.0
    with np.errstate(all="ignore"):
        if not np.isfinite(mag0):
            Obs = Obs[:0]
        while 0 < Obs.shape[0] < T * nl:
            new = Obs @ Fk
            powers.append(Fk)
            Fk = Fk @ Fk
            mag = np.abs(new).reshape(-1, nl * C.shape[1]).max(axis=1)
            ok = np.isfinite(mag)
            Obs = np.vstack([Obs, new])
            if not ok.all():
                Obs = Obs[: (Obs.shape[0] - new.shape[0]) + int(np.argmin(ok)) * nl]
                break
            if mag[-1] < 1e-15 * mag0 and np.all(np.abs(Fk) < 1e-15):
                break
    Obs = Obs[: T * nl]
    if Obs.shape[0] == 0:
        Obs = C.copy()
    return Obs, powers


def _state_scan(W: Arr, T: int, powers: list[Arr]) -> Arr:
    """States ``x(0) = 0``, ``x(t+1) = F x(t) + w(t)`` for ``t < T`` by a doubling scan.

    After the pass with ``F^{d}`` (``d = 1, 2, 4, ...``) row ``t`` holds
    ``Σ_{k < 2d} F^k w(t-1-k)``; ``powers[s] = F^{2^s}`` must cover ``2^s < T``.
    """
    n = W.shape[1]
    X = np.zeros((T, n))
    X[1:] = W[: T - 1]
    for s, P in enumerate(powers):
        d = 1 << s
        if d >= T:
            break
        X[d:] += X[:-d] @ P.T
    return X


def _initial_state_predict(A: Arr, B: Arr, C: Arr, D: Arr, H: Arr, u: Arr, y: Arr) -> Arr:
    """``StateSpaceModel.estimate_initial_state(u, y, mode="predict")`` without the
    per-sample loop: the zero-state predictor response by a doubling scan that reuses
    the powers of ``A - HC`` of the free response."""
    nl = C.shape[0]
    F = A - H @ C
    Phi, powers = _free_response_powers(C, F, u.shape[0])
    T = Phi.shape[0] // nl
    W = u[:T] @ (B - H @ D).T + y[:T] @ H.T
    X = _state_scan(W, T, powers)
    base = X @ C.T + u[:T] @ D.T
    r = (y[:T] - base).reshape(-1)
    # Normal equations (one n × n solve instead of an SVD-based least squares of the
    # (T·l) × n matrix) when Φ is well conditioned: the rounding error of the fitted
    # response Φ x0 is then ~eps·κ(Φ) < 1e-12 relative and that of x0 ~eps·κ(Φ)²; the
    # minimum-norm driver handles everything else (it would not truncate above this
    # conditioning either, so both solve the same problem).
    G = Phi.T @ Phi
    try:
        Lg = np.linalg.cholesky(G)
        dg = np.diag(Lg)
        if dg.min() > 1e-4 * dg.max() and sla.lapack.dtrcon(
                Lg, norm="1", uplo="L", diag="N")[0] > _X0_RCOND:
            return np.linalg.solve(G, Phi.T @ r)
    except np.linalg.LinAlgError:
        pass
    x0, *_ = np.linalg.lstsq(Phi, r, rcond=None)
    return x0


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
    H, Re, kpath, rho = _kalman_gain_joint(A, C, f.joint, doubling)
    meta = dict(f.meta, kalman=kpath, bd=bd, spectral_radius_A=_spectral_radius(A),
                spectral_radius_predictor=rho, innovation_cov=Re.tolist())
    x0 = f.x0
    if not estimate_x0:
        x0 = np.zeros(n)
    elif x0 is None:
        # The predictor forgets x0 at the rate ρ(A - HC): fit it on the samples where the
        # initial-state response is still above 1e-8 of its start.
        decay = int(np.ceil(np.log(1e-8) / np.log(rho))) if 0 < rho < 1 else 2000
        T = min(d.n_samples, max(50, 2 * n, min(decay, 200 + 20 * n)))
        x0 = _initial_state_predict(A, B, C, D, H, d.u[:T], d.y[:T])
    return StateSpaceModel(A, B, C, D, H, x0, ts=ts, meta=meta)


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
