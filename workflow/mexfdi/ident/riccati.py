"""Steady-state Kalman (innovation) gain from the filter discrete algebraic Riccati equation.

The filter Riccati equation of ``x⁺ = Ax + w``, ``y = Cx + v`` with joint covariance
``[Q S; Sᵀ R]`` is solved by the structure-preserving doubling algorithm, many equations of
an order sweep at once (:func:`dare_doubling_batch`), verified, and otherwise by
:func:`scipy.linalg.solve_discrete_are`; :func:`kalman_gain` adds the regularised fallbacks
that always return a stable predictor ``ρ(A - HC) < 1``.

References
----------
B. D. O. Anderson and J. B. Moore, *Optimal Filtering*, Prentice Hall, 1979, ch. 4.
E. K.-W. Chu, H.-Y. Fan and W.-W. Lin, "A structure-preserving doubling algorithm for
continuous-time algebraic Riccati equations", Linear Algebra Appl. 396, 2005 (discrete-time
form).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .errors import IdentificationError
from .linalg import solve_lower, solve_triangular, spectral_radius

__all__ = [
    "dare_doubling",
    "dare_doubling_batch",
    "kalman_gain",
    "kalman_gain_joint",
    "riccati_problem",
]

Arr = NDArray[np.float64]
#: ``(A, C, Q, R, S)`` of one filter Riccati equation.
Problem = tuple[Arr, Arr, Arr, Arr, Arr]


def dare_doubling(A: Arr, C: Arr, Q: Arr, R: Arr, S: Arr, *, max_iter: int = 60) -> Arr | None:
    """Filter Riccati solution by the structure-preserving doubling algorithm, or None.

    Solves ``P = A P Aᵀ + Q - (A P Cᵀ + S)(C P Cᵀ + R)⁻¹(A P Cᵀ + S)ᵀ`` after removing the
    cross term (``Ā = A - S R⁻¹ C``, ``Q̄ = Q - S R⁻¹ Sᵀ``); quadratic convergence, one
    n × n LU per iteration. It is a fast path for the many small equations of an order
    sweep: the result is accepted only if it is finite, symmetric PSD and satisfies the
    Riccati equation to ~1e-10 relative; otherwise the caller uses
    :func:`scipy.linalg.solve_discrete_are`.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    C : ndarray, shape (l, n)
    Q, R, S : ndarray, shapes (n, n), (l, l), (n, l)
        Process, measurement and cross covariance.
    max_iter : int
        Doubling steps before giving up.

    Returns
    -------
    ndarray, shape (n, n), or None
        The predicted-state error covariance ``P``.
    """
    return dare_doubling_batch([(A, C, Q, R, S)], max_iter=max_iter)[0]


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


def _dual_control_form(problem: Problem) -> tuple[Arr, Arr, Arr] | None:
    """Doubling start ``(Āᵀ, Cᵀ R⁻¹ C, Q - S R⁻¹ Sᵀ)`` of one problem, or None.

    None when ``R`` is not numerically positive definite (Cholesky pivots below 1e-7 of the
    largest) or the start is not finite: the doubling declines that problem.
    """
    A, C, Q, R, S = problem
    n = A.shape[0]
    try:
        Rc = np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        return None
    dR = np.diag(Rc)
    if dR.min() < 1e-7 * dR.max():
        return None
    with np.errstate(all="ignore"):
        # R⁻¹ [C, Sᵀ] by the two triangular solves of the Cholesky factor.
        RiCS = solve_triangular(Rc.T, solve_lower(Rc, np.hstack([C, S.T])))
        RiC, RiSt = RiCS[:, :n], RiCS[:, n:]
        Ak = (A - S @ RiC).T  # control-form transition of the dual problem
        Gk = C.T @ RiC
        Hk = Q - S @ RiSt
        Hk = 0.5 * (Hk + Hk.T)
    if np.isfinite(Ak).all() and np.isfinite(Gk).all() and np.isfinite(Hk).all():
        return Ak, Gk, Hk
    return None


def _padded_stack(starts: list[tuple[Arr, Arr, Arr]], nb: int) -> tuple[Arr, Arr, Arr]:
    """Stacks ``(A, G, H)`` of shape (problems, nb, nb), each start bordered by zeros."""
    Ak = np.zeros((len(starts), nb, nb))
    Gk = np.zeros_like(Ak)
    Hk = np.zeros_like(Ak)
    for b, start in enumerate(starts):
        n = start[0].shape[0]
        Ak[b, :n, :n], Gk[b, :n, :n], Hk[b, :n, :n] = start
    return Ak, Gk, Hk


def _doubling_iterations(
    Ak: Arr, Gk: Arr, Hk: Arr, max_iter: int
) -> tuple[NDArray[np.bool_], NDArray[np.intp]]:
    """Doubling steps on the padded stacks, in place, each problem until its own convergence.

    Returns
    -------
    conv : ndarray of bool, shape (problems,)
        Converged: ``Hk[b]`` then holds the (padded) solution.
    retry : ndarray of int
        Problems still iterating when ``W = I + GH`` of the stack was singular, to be
        iterated one by one (empty when a single problem is singular: it fails).
    """
    conv = np.zeros(Ak.shape[0], dtype=bool)
    act = np.arange(Ak.shape[0])
    retry = act[:0]
    eye = np.eye(Ak.shape[1])
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            a, g, h = Ak[act], Gk[act], Hk[act]
            W = eye + g @ h
            try:
                # Explicit inverse: cheaper than an LU solve with 2n right-hand sides on these
                # small stacks, and safe as W = I + GH has eigenvalues >= 1.
                Wi = np.linalg.inv(W)
            except np.linalg.LinAlgError:
                if act.size > 1:
                    retry = act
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
    return conv, retry


def dare_doubling_batch(problems: list[Problem], *, max_iter: int = 60) -> list[Arr | None]:
    """:func:`dare_doubling` of many ``(A, C, Q, R, S)`` (same number of outputs).

    Problems of similar state dimension are iterated together as one stack, zero-padded
    to the largest: the padded transition, ``G`` and ``H`` blocks stay exactly zero and
    ``W = I + G H`` has an identity block there, so every padded iterate is the unpadded
    one bordered by zeros (the LU of the block-diagonal ``W`` does not pivot across the
    blocks). Each problem stops at its own convergence step, with the same tests as the
    single-problem iteration; its result is verified on the unpadded matrices.
    """
    out: list[Arr | None] = [None] * len(problems)
    prep: dict[int, tuple[Arr, Arr, Arr]] = {}
    for k, problem in enumerate(problems):
        start = _dual_control_form(problem)
        if start is not None:
            prep[k] = start
    sizes = {k: problems[k][0].shape[0] for k in prep}
    keys = list(prep)
    for grp in _doubling_buckets([sizes[k] for k in keys]):
        idx = [keys[g] for g in grp]
        Ak, Gk, Hk = _padded_stack([prep[k] for k in idx], max(sizes[k] for k in idx))
        conv, retry = _doubling_iterations(Ak, Gk, Hk, max_iter)
        for b in retry:
            out[idx[b]] = dare_doubling_batch([problems[idx[b]]], max_iter=max_iter)[0]
        for b, k in enumerate(idx):
            if conv[b]:
                n = sizes[k]
                out[k] = _dare_verify(problems[k], Hk[b, :n, :n])
    return out


def _dare_verify(problem: Problem, P: Arr) -> Arr | None:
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


def kalman_gain(A: Arr, C: Arr, Q: Arr, R: Arr, S: Arr) -> tuple[Arr, Arr, str]:
    """Steady-state innovation gain of ``x⁺ = Ax + w``, ``y = Cx + v``, cov ``[Q S; Sᵀ R]``.

    Solves the filter (dual) discrete Riccati equation — by doubling
    (:func:`dare_doubling`, verified) and otherwise with
    :func:`scipy.linalg.solve_discrete_are` on ``(Aᵀ, Cᵀ)`` — and returns
    ``H = (A P Cᵀ + S)(C P Cᵀ + R)⁻¹``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    C : ndarray, shape (l, n)
    Q, R, S : ndarray, shapes (n, n), (l, l), (n, l)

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
    H, Re, path, _ = kalman_gain_joint(A, C, np.block([[Q, S], [S.T, R]]))
    return H, Re, path


def riccati_problem(A: Arr, C: Arr, J: Arr) -> Problem:
    """``(A, C, Q, R, S)`` of :func:`dare_doubling` from a joint covariance ``J``."""
    n = A.shape[0]
    return A, C, J[:n, :n], J[n:, n:], J[:n, n:]


_NOT_GIVEN: Any = object()


def kalman_gain_joint(
    A: Arr, C: Arr, joint: Arr, doubling: Arr | None = _NOT_GIVEN
) -> tuple[Arr, Arr, str, float]:
    """:func:`kalman_gain` from the joint covariance ``[Q S; Sᵀ R]``; also ``ρ(A - HC)``.

    ``doubling``: the result of :func:`dare_doubling` for the symmetrised ``joint`` if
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
            P = dare_doubling(A, C, Qa, Ra, Sa)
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
        rho = spectral_radius(A - H @ C)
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
    # Last resort for exact data (Q, S, R at rounding level): a small process noise against
    # unit measurement noise stabilises any detectable (A, C); the gain is then irrelevant.
    J = np.block([[1e-6 * np.eye(n), np.zeros((n, nl))], [np.zeros((nl, n)), np.eye(nl)]])
    try:
        H, Re, rho = attempt(J)
        return H, Re * scale, "dare-fallback", rho
    except (np.linalg.LinAlgError, ValueError):
        pass
    rho_a = spectral_radius(A)
    if rho_a < 1.0:
        return np.zeros((n, nl)), joint[n:, n:], "zero-gain", rho_a
    raise IdentificationError(
        "order: no stabilising Kalman gain found; (A, C) is not detectable at this order"
    )
