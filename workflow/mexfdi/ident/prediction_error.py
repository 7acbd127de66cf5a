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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi import blas

from .equation_error import ArxModel
from .errors import IdentificationError, IoData, as_io_data, check_order
from .linalg import spectral_radius
from .model import StateSpaceModel, run_state_recursion

__all__ = ["pem", "pem_cost"]

#: Samples per product of the sensitivity recursion's forcing and of the normal equations'
#: sums; the sums' rounding depends on it.
_CHUNK = 512
#: Samples per block of the recursion within a chunk (see :func:`_normal_equations`); any
#: value gives the same bits.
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
    """Orthonormal basis of the complement of the similarity-orbit tangent space."""
    n = layout.n
    T = np.zeros((layout.size, n * n))
    s = layout.slices
    for i in range(n):
        for j in range(n):
            E = np.zeros((n, n))
            E[i, j] = 1.0
            col = T[:, i * n + j]
            col[s["A"]] = (E @ A - A @ E).ravel()
            col[s["B"]] = (E @ B).ravel()
            col[s["C"]] = (-C @ E).ravel()
            col[s["H"]] = (E @ H).ravel()
            col[s["x0"]] = E @ x0
    # Rank-revealing QR is enough to split range(T) from its complement and is several
    # times cheaper than a full SVD of this tall matrix.
    Qf, R, _ = sla.qr(T, mode="full", pivoting=True, check_finite=False)
    dr = np.abs(np.diag(R))
    rank = int(np.sum(dr > dr[0] * 1e-10)) if dr.size and dr[0] > 0 else 0
    return Qf[:, rank:]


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


def _sums_buffer(K: int, T: int, nl: int) -> Arr:
    """Room for ``ψ Lw`` of ``T`` samples, shape (K, T, l), laid out so that its
    ``(K, T·l)`` reshape is C-ordered for ``l > 1`` and Fortran-ordered for ``l = 1``: the
    layouts numpy gives the reshape of the transposed ``(T, K, l)`` product. The layout
    selects the BLAS kernels of the sums, hence their rounding."""
    if nl > 1:
        return np.empty((K, T, nl))
    return np.empty((T, K, nl)).transpose(1, 0, 2)


def _normal_equations(
    layout: _Layout, Qb: Arr, A: Arr, B: Arr, C: Arr, D: Arr, H: Arr, x0: Arr, X: Arr,
    E: Arr, u: Arr, y: Arr, Lw: Arr,
) -> tuple[Arr, Arr]:
    """``Σ ψ W ψᵀ`` and ``Σ ψ W e`` over the data, W = Lw Lwᵀ, ψ = ∂e/∂(chart coords).

    The sensitivity recursion is driven by the derivative of the predictor matrices,
    ``∂x̂⁺ = F ∂x̂ + ∂F x̂ + ∂B̄ u + ∂H y`` with ``F = A - HC``, ``B̄ = B - HD`` (so
    ``∂F = ∂A - ∂H C - H ∂C`` and ``∂B̄ = ∂B - ∂H D - H ∂D``): the forcing of every chart
    direction for a chunk of :data:`_CHUNK` samples is one matrix product
    ``[x̂ u y] · [∂F; ∂B̄; ∂H]``, and the chunk's ``ψ W^{1/2}`` enters the sums as one
    product. Within a chunk the recursion and ``ψ`` run over blocks of :data:`_BLOCK`
    samples, so that a block's ``∂x̂`` (``_BLOCK × K × n``) is still in cache when ``ψ`` is
    formed from it; every product is the same as over the whole chunk, sample by sample,
    so the blocking does not change a bit of the result.
    """
    n, nl = layout.n, layout.nl
    dA, dB, dC, dD, dH, dx0 = layout.directions(Qb)
    K = Qb.shape[1]
    N, m = u.shape
    dF = dA - dH @ C - H @ dC  # (K, n, n)
    dBb = dB - dH @ D - H @ dD  # (K, n, m)
    drive = np.vstack([dF.reshape(K * n, n).T, dBb.reshape(K * n, m).T,
                       dH.reshape(K * n, nl).T])  # (n + m + l, K n)
    out = np.vstack([dC.reshape(K * nl, n).T, dD.reshape(K * nl, m).T])  # (n + m, K l)
    Ft = np.ascontiguousarray((A - H @ C).T)
    Ct = C.T
    JtJ = np.zeros((K, K))
    Jte = np.zeros(K)
    Ew = E @ Lw
    S = np.hstack([X, u, y])
    # Work arrays, reused by every chunk (fresh ones of this size would cost a page fault
    # per 4 kB on every chunk): the chunk's forcing and output terms and its ψ Lw, and per
    # block ∂x̂ of its samples and of the next one, and ψ.
    rows = min(_CHUNK, N)
    Fb = np.empty((rows, K * n))
    Gb = np.empty((rows, K * nl))
    Mw3 = _sums_buffer(K, rows, nl)
    Zb = np.empty((_BLOCK + 1, K, n))
    Zb[0] = dx0
    Pb = np.empty((_BLOCK, K, nl))
    gemm = blas.gemm()
    for t0 in range(0, N, _CHUNK):
        Tc = min(_CHUNK, N - t0)
        if Tc < Mw3.shape[1]:
            Mw3 = _sums_buffer(K, Tc, nl)  # the last, shorter chunk
        Fc = np.matmul(S[t0 : t0 + Tc], drive, out=Fb[:Tc]).reshape(Tc, K, n)
        G = np.matmul(S[t0 : t0 + Tc, : n + m], out, out=Gb[:Tc]).reshape(Tc, K, nl)
        for b0 in range(0, Tc, _BLOCK):
            Tb = min(_BLOCK, Tc - b0)
            if gemm is None:
                _sensitivity_block_numpy(Zb, Ft, Fc[b0 : b0 + Tb])
            else:
                _sensitivity_block(gemm, Zb, Ft, Fc[b0 : b0 + Tb])
            psi = np.matmul(Zb[:Tb], Ct, out=Pb[:Tb])  # (Tb, K, l)
            psi += G[b0 : b0 + Tb]
            np.negative(psi, out=psi)
            np.matmul(psi, Lw, out=Mw3[:, b0 : b0 + Tb].transpose(1, 0, 2))
            Zb[0] = Zb[Tb]
        Mw = Mw3.reshape(K, Tc * nl)
        JtJ += Mw @ Mw.T
        Jte += Mw @ Ew[t0 : t0 + Tc].reshape(-1)
    return JtJ, Jte


def _sensitivity_block_numpy(Zb: Arr, Ft: Arr, Fc: Arr) -> None:
    """``∂x̂(t+1) = ∂x̂(t) Fᵀ + f(t)`` over a block, in place: ``Zb[0]`` (K, n) holds the
    block's first ``∂x̂``, ``Zb[1 : T + 1]`` receives the next ones for the forcing ``Fc``
    (T, K, n). The reference of :func:`_sensitivity_block`."""
    for z, z_next, f in zip(Zb[: len(Fc)], Zb[1 : len(Fc) + 1], Fc, strict=True):
        np.matmul(z, Ft, out=z_next)
        z_next += f


@njit(cache=True)
def _sensitivity_block(gemm, Zb, Ft, Fc):  # pragma: no cover - compiled
    # _sensitivity_block_numpy step for step: each z @ Ft is numpy's own dgemm call (row
    # major, neither transposed, alpha 1, beta 0) on the contiguous (K, n) slices of Zb, then
    # the forcing added elementwise; a Python step cost about 5 µs besides its product.
    T, K, n = Fc.shape
    size = K * n * Zb.itemsize
    for i in range(T):
        gemm(blas.ROW_MAJOR, blas.NO_TRANS, blas.NO_TRANS, K, n, n, 1.0,
             Zb.ctypes.data + i * size, n, Ft.ctypes.data, n, 0.0,
             Zb.ctypes.data + (i + 1) * size, n)  # ∂x̂(t+1) = ∂x̂(t) Fᵀ
        for a in range(K):
            for b in range(n):
                Zb[i + 1, a, b] += Fc[i, a, b]  # + f(t)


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
    A, B, C, D, H, x0 = layout.unpack(p, D_fixed)
    Qb = _ddlc_basis(layout, A, B, C, H, x0)
    try:
        Lw = np.linalg.cholesky(np.linalg.inv(ev.S))
    except np.linalg.LinAlgError:
        return None
    JtJ, Jte = _normal_equations(layout, Qb, A, B, C, D, H, x0, ev.X, ev.E, d.u, d.y, Lw)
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
        ``n_params`` (free parameters of the DDLC chart) and ``cost_history``.

    Raises
    ------
    IdentificationError
        Bad data, mismatched model dimensions or an unstable initial predictor.
    """
    max_iter = check_order("max_iter", max_iter, minimum=0)
    M0, d = _start_model(init, u, y)
    with_d = bool(np.any(M0.D != 0)) if estimate_d is None else bool(estimate_d)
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
    A, B, C, D, H, x0 = layout.unpack(run.p, D_fixed)
    meta: dict[str, Any] = dict(M0.meta)
    meta.update(
        method="pem", init_method=M0.meta.get("method", "unknown"), initial_cost=start.cost,
        cost=run.cost, iterations=run.iterations if max_iter else 0, stop=run.stop,
        n_params=layout.size - n * n, cost_history=run.history,
        spectral_radius_predictor=spectral_radius(A - H @ C),
    )
    return StateSpaceModel(A, B, C, D, H, x0, ts=M0.ts, meta=meta)
