"""Initial state of a record: the free response ``C F^t`` and the least-squares ``x0``.

The response of ``x(t+1) = F x(t) + w(t)``, ``y = C x`` to ``x0`` is ``C F^t x0``; for a
stable ``F`` it dies out, so ``x0`` is fitted on the rows where it is still finite and not
yet negligible. The free response is built by doubling (``log₂ T`` matrix products with the
powers ``F, F², F⁴, ...`` instead of ``T`` small ones), and the fit of N4SID's initial state
reuses those powers for the zero-state predictor response (a doubling scan).

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice Hall, 1999
(the initial state as a parameter of the predictor).
P. M. Kogge and H. S. Stone, "A parallel algorithm for the efficient solution of a general
class of recurrence equations", IEEE Trans. Computers C-22(8), 1973 (recursive doubling).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

__all__ = ["free_response", "initial_state_predict", "state_scan"]

Arr = NDArray[np.float64]

# Reciprocal condition estimate of the Cholesky factor of ΦᵀΦ (i.e. of Φ) above which the
# initial state is fitted through the normal equations (:func:`initial_state_predict`).
_X0_RCOND = 1e-4


def free_response(C: Arr, F: Arr, T: int) -> tuple[Arr, list[Arr]]:
    """``[C; CF; CF²; ...]`` for t = 0 .. T'-1 (``T' <= T``) and the powers ``F^{2^s}`` used.

    Built by doubling (``O_{2k} = [O_k; O_k F^k]``), the response kept as one 2-D array so
    that each step is one matrix product. Rows are cut where the response has decayed below
    1e-15 of its start or stops being finite (unstable F).

    Parameters
    ----------
    C : ndarray, shape (l, n)
    F : ndarray, shape (n, n)
    T : int
        Samples wanted.

    Returns
    -------
    Phi : ndarray, shape (T'·l, n)
        Row block ``t`` is ``C F^t``.
    powers : list of ndarray, shape (n, n)
        ``F, F², F⁴, ...`` as used by the doubling (for :func:`state_scan`).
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


def state_scan(W: Arr, T: int, powers: list[Arr]) -> Arr:
    """States ``x(0) = 0``, ``x(t+1) = F x(t) + w(t)`` for ``t < T`` by a doubling scan.

    After the pass with ``F^{d}`` (``d = 1, 2, 4, ...``) row ``t`` holds
    ``Σ_{k < 2d} F^k w(t-1-k)``; ``powers[s] = F^{2^s}`` must cover ``2^s < T``.

    Parameters
    ----------
    W : ndarray, shape (>= T-1, n)
        Drive term ``w(t)``.
    T : int
    powers : list of ndarray, shape (n, n)
        From :func:`free_response`.

    Returns
    -------
    ndarray, shape (T, n)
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


def initial_state_predict(A: Arr, B: Arr, C: Arr, D: Arr, H: Arr, u: Arr, y: Arr) -> Arr:
    """``StateSpaceModel.estimate_initial_state(u, y, mode="predict")`` without the
    per-sample loop: the zero-state predictor response by a doubling scan that reuses
    the powers of ``A - HC`` of the free response.

    Parameters
    ----------
    A, B, C, D, H : ndarray
        Innovation-form model, shapes (n, n), (n, m), (l, n), (l, m), (n, l).
    u : ndarray, shape (T, m)
    y : ndarray, shape (T, l)

    Returns
    -------
    ndarray, shape (n,)
    """
    nl = C.shape[0]
    F = A - H @ C
    Phi, powers = free_response(C, F, u.shape[0])
    T = Phi.shape[0] // nl
    W = u[:T] @ (B - H @ D).T + y[:T] @ H.T
    X = state_scan(W, T, powers)
    base = X @ C.T + u[:T] @ D.T
    r = (y[:T] - base).reshape(-1)
    # One n × n solve where Φ is well conditioned (Φ x0 then within ~eps·κ(Φ) < 1e-12, and the
    # minimum-norm driver would not truncate either); that driver takes everything else.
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
