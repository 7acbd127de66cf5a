"""Prediction-error refinement of an innovation-form model (lecture slide "(8)").

Criterion
---------
``J(θ) = det((1/N) Σ_t e(t, θ) e(t, θ)ᵀ)`` with ``e = y - ŷ(t | t-1, θ)`` the output of the
innovation-form predictor ``x̂⁺ = (A-HC) x̂ + (B-HD) u + H y``, ``ŷ = C x̂ + D u``,
``x̂(0) = x0``. The parameters are all entries of ``(A, B, C, H, x0)`` (and ``D`` if asked).

Parametrisation
---------------
Full parametrisation with a data-driven local coordinate chart (DDLC, McKelvey, Helmersson
& Ribarits 2004): at each iterate the search is restricted to the orthogonal complement of
the tangent space of the similarity orbit ``(TAT⁻¹, TB, CT⁻¹, TH, Tx0)``, which removes the
``n²`` non-identifiable directions, keeps the Gauss–Newton matrix well conditioned, and
still reaches every model near the current one. The chart is recomputed at every iterate.

Optimiser
---------
Levenberg–Marquardt on the Gauss–Newton approximation of ``log J`` with the weighting
``Σ̂⁻¹`` of the current iterate (Ljung 1999, sec. 7.2 and 10.2: for fixed ``Σ̂`` the
weighted quadratic criterion has the same stationary points and local Hessian as
``log det``). The Jacobian ``ψ(t) = ∂e(t)/∂θ`` is exact, from the sensitivity recursion of
the predictor,

``∂x̂⁺ = (A-HC) ∂x̂ + ∂A x̂ + ∂B u + ∂H e - H(∂C x̂ + ∂D u)``,
``∂e = -(C ∂x̂ + ∂C x̂ + ∂D u)``, ``∂x̂(0) = ∂x0``,

run for all chart directions at once. A step is accepted only if ``J`` decreases and the
predictor stays stable, ``ρ(A - HC) < 1``; otherwise the damping grows. The result can
therefore never be worse than the start (asserted).

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., 1999, ch. 7 and 10.
T. McKelvey, A. Helmersson and T. Ribarits, "Data driven local coordinates for
multivariable linear systems and their application to system identification",
Automatica 40(9), 2004.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np
import scipy.linalg as sla
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi import blas

from .equation_error import ArxModel
from .errors import IdentificationError, IoData, as_io_data, check_flag, check_order
from .linalg import modal_form, spectral_radius
from .model import StateSpaceModel, run_state_recursion

__all__ = ["pem", "pem_cost"]

log = logging.getLogger(__name__)

#: Samples per update of the normal equations' sums (one ``syrk`` of ``ψ W^{1/2}``).
_CHUNK = 512
#: Samples per block of the sensitivity recursion within a chunk: a block's forcing and
#: ``∂x̂`` (``_BLOCK × K × n``) stay in cache from the product that forms them to ``ψ``.
_BLOCK = 32
Arr = NDArray[np.float64]


class _Layout:
    """Flat parameter vector ``[A, B, C, (D), H, x0]`` (row-major blocks)."""

    def __init__(self, n: int, m: int, nl: int, with_d: bool) -> None:
        self.n, self.m, self.nl, self.with_d = n, m, nl, with_d
        sizes = [("A", n * n), ("B", n * m), ("C", nl * n), ("D", nl * m if with_d else 0),
                 ("H", n * nl), ("x0", n)]
        self.slices: dict[str, slice] = {}
        pos = 0
        for name, size in sizes:
            self.slices[name] = slice(pos, pos + size)
            pos += size
        self.size = pos

    def pack(self, M: StateSpaceModel) -> NDArray[np.float64]:
        parts = [M.A, M.B, M.C] + ([M.D] if self.with_d else []) + [M.H, M.x0]
        return np.concatenate([np.ravel(p) for p in parts])

    def unpack(
        self, p: NDArray[np.float64], D_fixed: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...]:
        n, m, nl = self.n, self.m, self.nl
        s = self.slices
        A = p[s["A"]].reshape(n, n)
        B = p[s["B"]].reshape(n, m)
        C = p[s["C"]].reshape(nl, n)
        D = p[s["D"]].reshape(nl, m) if self.with_d else D_fixed
        H = p[s["H"]].reshape(n, nl)
        return A, B, C, D, H, p[s["x0"]]

    def directions(self, Qb: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Split chart directions (columns of ``Qb``) into stacked matrix perturbations."""
        n, m, nl = self.n, self.m, self.nl
        K = Qb.shape[1]
        s = self.slices
        dA = Qb[s["A"]].T.reshape(K, n, n)
        dB = Qb[s["B"]].T.reshape(K, n, m)
        dC = Qb[s["C"]].T.reshape(K, nl, n)
        dD = Qb[s["D"]].T.reshape(K, nl, m) if self.with_d else np.zeros((K, nl, m))
        dH = Qb[s["H"]].T.reshape(K, n, nl)
        dx0 = Qb[s["x0"]].T
        return dA, dB, dC, dD, dH, dx0


def _ddlc_basis(layout: _Layout, A: Arr, B: Arr, C: Arr, H: Arr, x0: Arr) -> Arr:
    """Orthonormal basis of the complement of the similarity-orbit tangent space.

    The tangent of ``T ↦ (TAT⁻¹, TB, CT⁻¹, TH, Tx0)`` at ``T = I`` in the direction ``X``
    is ``(XA - AX, XB, -CX, XH, Xx0)``; with row-major ``vec``, ``vec(XA) = (I ⊗ Aᵀ) vec X``
    and ``vec(AX) = (A ⊗ I) vec X``, so its matrix over ``vec X`` is a stack of Kronecker
    products (``D`` does not move).
    """
    n = layout.n
    s = layout.slices
    eye = np.eye(n)
    T = np.zeros((layout.size, n * n))
    T[s["A"]] = np.kron(eye, A.T) - np.kron(A, eye)
    T[s["B"]] = np.kron(eye, B.T)
    T[s["C"]] = -np.kron(C, eye)
    T[s["H"]] = np.kron(eye, H.T)
    T[s["x0"]] = np.kron(eye, x0[None, :])
    # Zeros as +0: a zero pivot's sign picks the Householder reflector (LAPACK dlarfg), so the
    # complement's basis, to which the Marquardt damping is not invariant.
    T += 0.0
    # Rank-revealing QR splits range(T) from its complement, cheaper than an SVD; the
    # complement's columns of Q are its reflectors applied to [0; I], not all of Q.
    (qr, tau), R, _ = sla.qr(T, mode="raw", pivoting=True, check_finite=False)
    dr = np.abs(np.diag(R))
    rank = int(np.sum(dr > dr[0] * 1e-10)) if dr.size and dr[0] > 0 else 0
    P = layout.size
    basis = np.zeros((P, P - rank), order="F")
    basis[rank:] = np.eye(P - rank)
    if P - rank == 0 or tau.size == 0:
        return basis
    lwork = int(sla.lapack.dormqr("L", "N", qr, tau, basis, -1)[1][0])
    Q, _, info = sla.lapack.dormqr("L", "N", qr, tau, basis, lwork, overwrite_c=1)
    if info != 0:
        raise IdentificationError(f"DDLC basis: LAPACK dormqr failed (info={info})")
    return np.ascontiguousarray(Q)


def _residuals(
    A: Arr, B: Arr, C: Arr, D: Arr, H: Arr, x0: Arr, u: Arr, y: Arr
) -> tuple[Arr, Arr]:
    F = A - H @ C
    X = run_state_recursion(F, u @ (B - H @ D).T + y @ H.T, x0)
    return y - X @ C.T - u @ D.T, X


def pem_cost(model: StateSpaceModel | ArxModel, u: ArrayLike, y: ArrayLike) -> float:
    """The PEM criterion ``det((1/N) Σ e eᵀ)`` of a model's one-step predictor on data.

    Parameters
    ----------
    model : StateSpaceModel or ArxModel
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    """
    M = model.to_statespace_model() if isinstance(model, ArxModel) else model
    d = as_io_data(u, y, check_constant_input=False)
    e, _ = _residuals(M.A, M.B, M.C, M.D, M.H, M.x0, d.u, d.y)
    return float(np.linalg.det(e.T @ e / e.shape[0]))


def _normal_equations(
    layout: _Layout, Qb: Arr, M: StateSpaceModel, X: Arr, E: Arr, u: Arr, y: Arr, Lw: Arr
) -> tuple[Arr, Arr]:
    """``Σ ψ W ψᵀ`` (K, K) and ``Σ ψ W e`` (K,) over the data, ψ = ∂e/∂(chart coords).

    Parameters
    ----------
    layout : _Layout
    Qb : ndarray, shape (layout.size, K)
        Chart basis (:func:`_ddlc_basis`).
    M : StateSpaceModel
        The iterate; ``B`` and ``x0`` enter only through ``X``.
    X, E : ndarray, shape (N, n) and (N, l)
        Predictor states and residuals of ``M`` on ``u`` (N, m) and ``y`` (N, l).
    u, y : ndarray
    Lw : ndarray, shape (l, l)
        Lower Cholesky factor of the weighting ``W = Lw Lwᵀ`` (``Σ̂⁻¹`` in :func:`pem`).

    Notes
    -----
    The sensitivity recursion is driven by the derivative of the predictor matrices,
    ``∂x̂⁺ = F ∂x̂ + ∂F x̂ + ∂B̄ u + ∂H y`` with ``F = A - HC``, ``B̄ = B - HD`` (so
    ``∂F = ∂A - ∂H C - H ∂C`` and ``∂B̄ = ∂B - ∂H D - H ∂D``): the forcing of every chart
    direction for a block of samples is one matrix product ``[x̂ u y] · [∂F ∂B̄ ∂H]ᵀ``.

    The recursion runs in the modal coordinates ``ξ = V⁻¹ ∂x̂`` of ``F = V Λ V⁻¹``
    (:func:`~mexfdi.ident.linalg.modal_form`), where ``ξ⁺ = Λ ξ + V⁻¹ f`` costs two
    multiply-adds per state instead of ``n``. ``V⁻¹`` is folded into the forcing's product
    and ``V`` into ``Lwᵀ ψ = -Lwᵀ (C V ξ + ∂C x̂ + ∂D u)``, so no sample is transformed back.
    When ``V`` is ill conditioned (``F`` near defective) the recursion runs with ``F``.
    States, sensitivities and ``ψ`` are laid out direction-last, ``(samples, n or l, K)``,
    so every update is a contiguous run over the ``K`` directions and the sums are one
    ``ψᵀ ψ`` of the chunk's ``(samples · l, K)`` rows.
    """
    n, nl = layout.n, layout.nl
    A, C, D, H = M.A, M.C, M.D, M.H
    dA, dB, dC, dD, dH, dx0 = layout.directions(Qb)
    K = Qb.shape[1]
    N, m = u.shape
    F = np.ascontiguousarray(A - H @ C)  # the dense recursion's dgemm reads it row major
    modal = modal_form(F)
    V = np.eye(n) if modal is None else modal.V  # ∂x̂ = V ξ
    V_inv = np.eye(n) if modal is None else modal.V_inv
    # f_k = [∂F_k ∂B̄_k ∂H_k] s with s = [x̂; u; y], and V⁻¹ f_k, as columns (state, k)
    drive = np.concatenate([dA - dH @ C - H @ dC, dB - dH @ D - H @ dD, dH], axis=2)
    drive = (V_inv @ drive).transpose(2, 1, 0).reshape(n + m + nl, n * K)
    # Lwᵀ (∂C_k x̂ + ∂D_k u), as columns (output, k)
    out = Lw.T @ np.concatenate([dC, dD], axis=2)
    out = out.transpose(2, 1, 0).reshape(n + m, nl * K)
    CVw = Lw.T @ C @ V  # (l, n): ξ ↦ Lwᵀ C ∂x̂
    JtJ = np.zeros((K, K))
    Jte = np.zeros(K)
    Ew = E @ Lw
    S = np.hstack([X, u, y])
    # Work arrays reused by every block and chunk: ξ of a block's samples and of the next
    # one (the forcing first, updated in place), and Lwᵀ ψ of a chunk.
    Zb = np.empty((_BLOCK + 1, n, K))
    Zb[0] = (dx0 @ V_inv.T).T
    Y = np.empty((min(_CHUNK, N), nl, K))
    gemm = blas.gemm()
    for t0 in range(0, N, _CHUNK):
        Tc = min(_CHUNK, N - t0)
        for b0 in range(t0, t0 + Tc, _BLOCK):
            Tb = min(_BLOCK, t0 + Tc - b0)
            rows = slice(b0, b0 + Tb)
            np.matmul(S[rows], drive, out=Zb[1 : Tb + 1].reshape(Tb, n * K))
            if modal is not None:
                _modal_block(Zb[: Tb + 1], modal.diag, modal.off, modal.partner)
            elif gemm is None:
                _dense_block_numpy(Zb[: Tb + 1], F)
            else:
                _dense_block(gemm, Zb[: Tb + 1], F)
            Yb = Y[b0 - t0 : b0 - t0 + Tb]
            np.matmul(S[rows, : n + m], out, out=Yb.reshape(Tb, nl * K))
            _weighted_psi(Zb[:Tb], CVw, Yb)
            Zb[0] = Zb[Tb]
        Yc = Y[:Tc].reshape(Tc * nl, K)
        JtJ += Yc.T @ Yc
        Jte += Ew[t0 : t0 + Tc].reshape(-1) @ Yc
    return JtJ, Jte


def _modal_block_numpy(Zb: Arr, diag: Arr, off: Arr, partner: NDArray[np.int64]) -> None:
    """``ξ(t+1) = Λ ξ(t) + f(t)`` over a block, in place: ``Zb[0]`` (n, K) holds the
    block's first ``ξ``, ``Zb[1:]`` the forcing, replaced by the next ``ξ``; ``Λ`` by rows
    as in :class:`~mexfdi.ident.linalg.ModalForm`. The reference of :func:`_modal_block`."""
    for z, z_next in pairwise(Zb):
        z_next += z * diag[:, None] + z[partner] * off[:, None]


@njit(cache=True)
def _modal_block(Zb, diag, off, partner):  # pragma: no cover - compiled
    # _modal_block_numpy element for element, in its order of operations.
    T, n, K = Zb.shape
    for i in range(T - 1):
        for b in range(n):
            d, o, p = diag[b], off[b], partner[b]
            for a in range(K):
                Zb[i + 1, b, a] += Zb[i, b, a] * d + Zb[i, p, a] * o  # ξ⁺ = Λ ξ + f


def _dense_block_numpy(Zb: Arr, F: Arr) -> None:
    """``∂x̂(t+1) = F ∂x̂(t) + f(t)`` over a block, in place, laid out as in
    :func:`_modal_block_numpy`. The reference of :func:`_dense_block`."""
    for z, z_next in pairwise(Zb):
        z_next += F @ z


@njit(cache=True)
def _dense_block(gemm, Zb, F):  # pragma: no cover - compiled
    # _dense_block_numpy step for step: each F @ z is numpy's own dgemm call (row major,
    # neither transposed, alpha 1, beta 0) into a work array, then added to the forcing.
    T, n, K = Zb.shape
    size = n * K * Zb.itemsize
    work = np.empty((n, K))
    for i in range(T - 1):
        gemm(blas.ROW_MAJOR, blas.NO_TRANS, blas.NO_TRANS, n, K, n, 1.0, F.ctypes.data, n,
             Zb.ctypes.data + i * size, K, 0.0, work.ctypes.data, K)
        for b in range(n):
            for a in range(K):
                Zb[i + 1, b, a] += work[b, a]  # ∂x̂⁺ = F ∂x̂ + f


def _weighted_psi_numpy(Zb: Arr, CVw: Arr, Y: Arr) -> None:
    """``Lwᵀ ψ = -(Lwᵀ C V ξ + Y)`` in place for each sample: ``Zb`` (T, n, K), ``CVw``
    (l, n), ``Y`` (T, l, K) holding ``Lwᵀ (∂C x̂ + ∂D u)``. The reference of
    :func:`_weighted_psi`, term by term."""
    for z, yt in zip(Zb, Y, strict=True):
        for j in range(CVw.shape[0]):
            for b in range(CVw.shape[1]):
                yt[j] += z[b] * CVw[j, b]
        np.negative(yt, out=yt)


@njit(cache=True)
def _weighted_psi(Zb, CVw, Y):  # pragma: no cover - compiled
    # _weighted_psi_numpy element for element, in its order of operations.
    T, nl, K = Y.shape
    n = CVw.shape[1]
    for i in range(T):
        for j in range(nl):
            for b in range(n):
                c = CVw[j, b]
                for a in range(K):
                    Y[i, j, a] += Zb[i, b, a] * c
            for a in range(K):
                Y[i, j, a] = -Y[i, j, a]  # ψ = -(C ∂x̂ + ∂C x̂ + ∂D u)


@dataclass(frozen=True, eq=False)
class _Iterate:
    """The criterion at one parameter vector: ``J``, residuals ``E`` (N, l), predictor states
    ``X`` (N, n) and residual covariance ``S`` (l, l)."""

    cost: float
    E: Arr
    X: Arr
    S: Arr


@dataclass(frozen=True, eq=False)
class _Descent:
    """Outcome of :func:`_minimise`: the last accepted parameters and their cost, the cost of
    every accepted iterate, the stop reason and the iterations run."""

    p: Arr
    cost: float
    history: list[float]
    stop: str
    iterations: int


def _start_model(
    init: StateSpaceModel | ArxModel, u: ArrayLike, y: ArrayLike
) -> tuple[StateSpaceModel, IoData]:
    """The starting model in innovation form and the checked data of :func:`pem`."""
    M0 = init.to_statespace_model() if isinstance(init, ArxModel) else init
    if not isinstance(M0, StateSpaceModel):
        raise IdentificationError(
            f"init: expected a StateSpaceModel or ArxModel, got {type(init).__name__}"
        )
    d = as_io_data(u, y, min_samples=max(2, M0.n_states + 1))
    if d.n_inputs != M0.n_inputs or d.n_outputs != M0.n_outputs:
        raise IdentificationError(
            f"init: model has {M0.n_inputs} inputs/{M0.n_outputs} outputs, data have "
            f"{d.n_inputs}/{d.n_outputs}"
        )
    rho0 = spectral_radius(M0.A - M0.H @ M0.C)
    if rho0 >= 1.0:
        raise IdentificationError(
            f"init: predictor is unstable, spectral radius of A - HC is {rho0:.6g} >= 1"
        )
    return M0, d


def _evaluate(layout: _Layout, p: Arr, D_fixed: Arr, d: IoData) -> _Iterate | None:
    """The criterion at ``p``; None if the predictor is unstable or ``J`` is not finite."""
    A, B, C, D, H, x0 = layout.unpack(p, D_fixed)
    if spectral_radius(A - H @ C) >= 1.0:
        return None
    E, X = _residuals(A, B, C, D, H, x0, d.u, d.y)
    S = E.T @ E / d.n_samples
    J = float(np.linalg.det(S))
    if not np.isfinite(J):
        return None
    return _Iterate(J, E, X, S)


def _gauss_newton_system(
    layout: _Layout, p: Arr, D_fixed: Arr, ev: _Iterate, d: IoData
) -> tuple[Arr, Arr, Arr] | None:
    """Chart basis ``Qb`` and the ``Σ̂⁻¹``-weighted normal equations ``JtJ``, ``Jte`` at
    ``p`` (:func:`_normal_equations`); None if the residual covariance is singular."""
    M = StateSpaceModel(*layout.unpack(p, D_fixed))
    Qb = _ddlc_basis(layout, M.A, M.B, M.C, M.H, M.x0)
    try:
        Lw = np.linalg.cholesky(np.linalg.inv(ev.S))
    except np.linalg.LinAlgError:
        return None
    JtJ, Jte = _normal_equations(layout, Qb, M, ev.X, ev.E, d.u, d.y, Lw)
    return Qb, JtJ, Jte


def _damped_step(
    JtJ: Arr, Jte: Arr, Qb: Arr, p: Arr, J: float, lam: float,
    evaluate: Callable[[Arr], _Iterate | None],
) -> tuple[Arr | None, _Iterate | None, float]:
    """Levenberg–Marquardt step: the damping ``lam`` grows tenfold until the step lowers
    ``J`` with a stable predictor, at most 12 tries.

    Returns the new parameters and their criterion (both None if no try succeeded) and
    the damping of the accepted try.
    """
    dg = np.diag(JtJ).copy()
    dg = np.maximum(dg, 1e-12 * max(dg.max(), 1e-300))
    for _ in range(12):
        try:
            cf = sla.cho_factor(JtJ + lam * np.diag(dg), check_finite=False)
            step = sla.cho_solve(cf, -Jte, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            lam *= 10.0
            continue
        p_new = p + Qb @ step
        ev = evaluate(p_new)
        if ev is not None and ev.cost < J:
            return p_new, ev, lam
        lam *= 10.0
    return None, None, lam


def _minimise(
    layout: _Layout, p: Arr, D_fixed: Arr, d: IoData, ev: _Iterate, max_iter: int, tol: float
) -> _Descent:
    """Levenberg–Marquardt iterations from ``p`` (criterion ``ev``) until one of the stops.

    Stops: ``"zero-cost"`` (exact fit), ``"singular-residual-covariance"``,
    ``"no-decrease"`` (no damping gave a lower cost), ``"converged"`` (relative decrease
    below ``tol``) or ``"max_iter"``.
    """
    J = ev.cost
    history = [J]
    lam = 1e-3
    stop = "max_iter"
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - 'it' is reported after the loop
        if J <= 0.0:
            # exact fit (noise-free data): nothing left to minimise
            stop = "zero-cost"
            break
        system = _gauss_newton_system(layout, p, D_fixed, ev, d)
        if system is None:
            stop = "singular-residual-covariance"
            break
        Qb, JtJ, Jte = system
        p_new, ev_new, lam = _damped_step(
            JtJ, Jte, Qb, p, J, lam, lambda pv: _evaluate(layout, pv, D_fixed, d)
        )
        if p_new is None or ev_new is None:
            stop = "no-decrease"
            break
        ev = ev_new
        rel = (J - ev.cost) / J
        p, J = p_new, ev.cost
        history.append(J)
        lam = max(lam / 10.0, 1e-9)
        if rel < tol:
            stop = "converged"
            break
    return _Descent(p, J, history, stop, it)


def pem(
    u: ArrayLike,
    y: ArrayLike,
    init: StateSpaceModel | ArxModel,
    *,
    max_iter: int = 20,
    tol: float = 1e-5,
    estimate_d: bool | None = None,
) -> StateSpaceModel:
    """Refine ``(A, B, C, H, x0)`` by minimising the lecture's PEM cost.

    Parameters
    ----------
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    init : StateSpaceModel or ArxModel
        Starting model (e.g. from :func:`~mexfdi.ident.n4sid` or :func:`~mexfdi.ident.arx`);
        its predictor must be stable.
    max_iter : int
        Maximum Levenberg–Marquardt iterations (each costs one sensitivity pass).
    tol : float
        Stop when an accepted step lowers ``J`` by less than this fraction.
    estimate_d : bool, optional
        Also refine ``D``; default: only if ``init.D`` is non-zero.

    Returns
    -------
    StateSpaceModel
        ``meta`` holds ``initial_cost``, ``cost``, ``iterations``, ``stop`` (reason),
        ``n_params`` (free parameters of the DDLC chart) and ``cost_history``. A stop at
        ``max_iter`` before convergence is also logged as a warning (logger
        ``mexfdi.ident.prediction_error``).

    Raises
    ------
    IdentificationError
        Bad data, mismatched model dimensions or an unstable initial predictor.
    """
    max_iter = check_order("max_iter", max_iter, minimum=0)
    M0, d = _start_model(init, u, y)
    with_d = (bool(np.any(M0.D != 0)) if estimate_d is None
              else check_flag("estimate_d", estimate_d))
    n = M0.n_states
    layout = _Layout(n, M0.n_inputs, M0.n_outputs, with_d)
    D_fixed = np.array(M0.D)
    p = layout.pack(M0)
    start = _evaluate(layout, p, D_fixed, d)
    if start is None:
        raise IdentificationError("init: the prediction-error cost of the start is not finite")
    run = _minimise(layout, p, D_fixed, d, start, max_iter, tol)
    # Steps are only accepted when the cost decreases, so this is an invariant.
    assert run.cost <= start.cost, (run.cost, start.cost)
    if max_iter and run.stop == "max_iter":
        # Not an error (the cost did decrease), but the model is not at the minimum.
        log.warning("pem: stopped at max_iter=%d before converging (last relative decrease "
                    "%.3g >= tol=%.3g, cost %.6g from %.6g, order %d); raise max_iter to "
                    "reach the minimum", max_iter,
                    (run.history[-2] - run.history[-1]) / run.history[-2], tol, run.cost,
                    start.cost, n)
    A, B, C, D, H, x0 = layout.unpack(run.p, D_fixed)
    meta: dict[str, Any] = dict(M0.meta)
    meta.update(
        method="pem", init_method=M0.meta.get("method", "unknown"), initial_cost=start.cost,
        cost=run.cost, iterations=run.iterations if max_iter else 0, stop=run.stop,
        n_params=layout.size - n * n, cost_history=run.history,
        spectral_radius_predictor=spectral_radius(A - H @ C),
    )
    return StateSpaceModel(A, B, C, D, H, x0, ts=M0.ts, meta=meta)
