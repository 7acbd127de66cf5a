"""Errors-in-variables ARX by the Frisch scheme.

Setting (lecture, "Dynamic System Identification (i)")
------------------------------------------------------
``u = û + ũ``, ``y = ŷ + ỹ`` with white, mutually uncorrelated noises of unknown variances
``σ_y²`` (per output) and ``σ_uj²`` (per input), and an exact relation between the
noise-free signals, ``ŷ_i(t) = Σ_k a_k ŷ_i(t-k) + Σ_j Σ_k b_jk û_j(t-k)``.

For the extended vector ``φ(t) = [y_i(t), .., y_i(t-n), u_1(t-1), .., u_m(t-n)]`` the
covariance satisfies ``Σ_φ = Σ_φ̂ + Σ̃`` with ``Σ̃ = diag(σ_y² I, σ_u1² I, ..)`` and
``Σ_φ̂`` singular, ``Σ_φ̂ θ = 0``. The Frisch scheme (Beghelli, Guidorzi & Soverini 1990)
describes all noise variances compatible with the data: the admissible locus of points
where ``Σ_φ - Σ̃`` is positive semidefinite and singular. Every locus point gives a
parameter vector (its null vector); the data alone do not single one out.

Implemented here
----------------
- One output at a time (MISO): output ``i`` is regressed on its own past and all inputs,
  *without* cross-output terms (each output equation has its own Frisch problem). For
  several inputs, the input noise variances are searched along a ray
  ``σ_uj² = s·w_j`` with ``w_j = var(u_j)`` by default (equal input noise-to-signal
  ratios), which keeps the locus one-dimensional; pass ``input_noise_ratio`` to change
  the ray. For one input this is the full Frisch locus.
- Locus point selection by covariance matching of the equation residual
  ``ε(t) = θᵀφ(t) = a(q)ỹ(t) - b(q)ũ(t)``: for the true variances it is a moving average
  of order ``n`` whose autocovariance is fixed by ``θ`` and the variances and vanishes
  beyond lag ``n``. The point minimising the mismatch of lags ``0 .. 2n+extra`` is chosen
  (grid then bounded scalar refinement). This is the residual-statistics criterion of
  Diversi, Guidorzi & Soverini (2003), used instead of the original BGS higher-order
  shifted-relation test because it needs no second model order.

References
----------
S. Beghelli, R. Guidorzi and U. Soverini, "The Frisch scheme in dynamic system
identification", Automatica 26(1), 1990.
R. Diversi, R. Guidorzi and U. Soverini, "A new criterion in EIV identification and
filtering applications", Proc. 13th IFAC SYSID, 2003.
T. Söderström, "Errors-in-variables methods in system identification", Automatica 43(6),
2007.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .equation_error import ArxModel
from .errors import IdentificationError, as_io_data, check_order

__all__ = ["FrischResult", "eiv", "frisch", "frisch_locus_point"]

Arr = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FrischResult:
    """Frisch solution for one output equation.

    Attributes
    ----------
    theta : ndarray, shape (1 + n + m·n,)
        Null vector normalised to ``theta[0] = 1`` (coefficients of ``φ``).
    output_noise_var : float
    input_noise_var : ndarray, shape (m,)
    criterion : float
        Covariance-matching mismatch at the selected point.
    """

    theta: NDArray[np.float64]
    output_noise_var: float
    input_noise_var: NDArray[np.float64]
    criterion: float


def _phi(yi: NDArray[np.float64], u: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    N, m = u.shape
    rows = N - n
    P = np.empty((rows, 1 + n + m * n))
    for k in range(n + 1):
        P[:, k] = yi[n - k : N - k]
    for j in range(m):
        for k in range(1, n + 1):
            P[:, 1 + n + j * n + k - 1] = u[n - k : N - k, j]
    return P


def frisch_locus_point(
    Sigma: NDArray[np.float64], n: int, w: NDArray[np.float64], s: float
) -> tuple[NDArray[np.float64], float]:
    """Locus point for input-noise scale ``s``: ``(θ, σ_y²)``.

    ``σ_y²`` is the largest output-noise variance keeping
    ``Σ - diag(σ_y² I_{n+1}, s·w ⊗ I_n)`` positive semidefinite; ``θ`` spans its kernel,
    normalised so that ``θ[0] = 1``.
    """
    ny = n + 1
    Ss = Sigma.copy()
    idx = np.arange(ny, Sigma.shape[0])
    Ss[idx, idx] -= s * np.repeat(w, n)
    Si = np.linalg.inv(Ss)
    Myy = 0.5 * (Si[:ny, :ny] + Si[:ny, :ny].T)
    ev, V = np.linalg.eigh(Myy)
    sy = 1.0 / ev[-1]
    th = Si[:, :ny] @ V[:, -1]
    return th / th[0], float(sy)


def _mismatch(theta: Arr, sy: float, su: Arr, n: int, m: int, eps: Arr, lags: int) -> float:
    a = theta[: n + 1]
    r_model = np.zeros(lags + 1)
    for tau in range(min(n, lags) + 1):
        r_model[tau] = sy * np.dot(a[: n + 1 - tau], a[tau:])
        for j in range(m):
            b = theta[1 + n + j * n : 1 + n + (j + 1) * n]
            r_model[tau] += su[j] * np.dot(b[: n - tau], b[tau:])
    N = eps.shape[0]
    r_hat = np.array([eps[: N - t] @ eps[t:] / N for t in range(lags + 1)])
    return float(np.sum((r_hat - r_model) ** 2) / r_hat[0] ** 2)


def _frisch_miso(
    yi: Arr, u: Arr, n: int, w: Arr, grid: int, extra_lags: int
) -> FrischResult:
    P = _phi(yi, u, n)
    N = P.shape[0]
    Sigma = P.T @ P / N
    m = u.shape[1]
    ny = n + 1
    ev, V = np.linalg.eigh(Sigma)
    if ev[0] <= 1e-12 * ev[-1]:
        # Exactly related (noise-free) data: the locus shrinks to the origin and the
        # relation is the kernel of the data covariance itself.
        th = V[:, 0] / V[0, 0]
        return FrischResult(th, 0.0, np.zeros(m), 0.0)
    Si = np.linalg.inv(Sigma)
    Dw = np.concatenate([np.zeros(ny), np.repeat(np.sqrt(w), n)])
    s_max = 1.0 / np.linalg.eigvalsh(Dw[:, None] * Si * Dw[None, :])[-1]
    lags = 2 * n + extra_lags

    def crit(s: float) -> float:
        try:
            th, sy = frisch_locus_point(Sigma, n, w, s)
        except np.linalg.LinAlgError:
            return np.inf
        if sy < 0:
            return np.inf
        return _mismatch(th, sy, s * w, n, m, P @ th, lags)

    from scipy import optimize  # here: the other estimators' jobs need not import it

    ss = np.linspace(0.0, s_max, grid + 1)[:-1]
    vals = np.array([crit(s) for s in ss])
    k = int(np.argmin(vals))
    lo = ss[max(k - 1, 0)]
    hi = ss[k + 1] if k + 1 < len(ss) else s_max * (1 - 1e-9)
    res = optimize.minimize_scalar(crit, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-10 * max(s_max, 1e-300)})
    s_best, j_best = (float(res.x), float(res.fun)) if res.fun < vals[k] else (ss[k], vals[k])
    th, sy = frisch_locus_point(Sigma, n, w, s_best)
    return FrischResult(th, sy, s_best * w, j_best)


def frisch(
    u: ArrayLike,
    y: ArrayLike,
    order: int,
    *,
    input_noise_ratio: Sequence[float] | None = None,
    grid: int = 60,
    extra_lags: int = 5,
    ts: float = 1.0,
) -> ArxModel:
    """EIV estimate of an ARX model (``nk = 1``, ``na = nb = order``) by the Frisch scheme.

    Parameters
    ----------
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    order : int
        ``n``: output lags 1 .. n and input lags 1 .. n.
    input_noise_ratio : sequence of float, optional
        Direction ``w`` of the input-noise variance ray ``σ_uj² = s·w_j`` (only matters
        for several inputs); default ``var(u_j)``.
    grid : int
        Grid points along the admissible locus before the scalar refinement.
    extra_lags : int
        Residual autocovariance lags beyond ``2n`` used by the selection criterion.
    ts : float
        Sample time, s.

    Returns
    -------
    ArxModel
        ``alpha`` is diagonal across outputs (no cross-output terms, see module notes);
        ``meta`` holds ``output_noise_var`` (l,), ``input_noise_var`` (l, m) (one estimate
        per output equation) and ``criterion`` (l,).
    """
    n = check_order("order", order)
    d = as_io_data(u, y)
    m, nl, N = d.n_inputs, d.n_outputs, d.n_samples
    dim = 1 + n + m * n
    if N - n < 5 * dim:
        raise IdentificationError(
            f"order: {n} needs at least {5 * dim + n} samples for the Frisch covariance, got {N}"
        )
    if input_noise_ratio is None:
        w = np.var(d.u, axis=0)
    else:
        w = np.asarray(input_noise_ratio, dtype=np.float64).reshape(-1)
        if w.shape != (m,) or np.any(w < 0) or not np.any(w > 0):
            raise IdentificationError(
                f"input_noise_ratio: expected {m} non-negative values, not all zero, got {w}"
            )
    alpha = np.zeros((nl, nl, n))
    beta = np.zeros((nl, m, n))
    sy = np.zeros(nl)
    su = np.zeros((nl, m))
    crit = np.zeros(nl)
    resid_var = np.zeros(nl)
    for i in range(nl):
        r = _frisch_miso(d.y[:, i], d.u, n, w, grid, extra_lags)
        alpha[i, i] = -r.theta[1 : n + 1]
        beta[i] = -r.theta[1 + n :].reshape(m, n)
        sy[i], su[i], crit[i] = r.output_noise_var, r.input_noise_var, r.criterion
        resid_var[i] = float(np.var(_phi(d.y[:, i], d.u, n) @ r.theta))
    return ArxModel(
        alpha, beta, nk=1, noise_cov=np.diag(resid_var), ts=ts,
        meta={"method": "frisch", "order": n, "output_noise_var": sy.tolist(),
              "input_noise_var": su.tolist(), "criterion": crit.tolist(),
              "locus": "ray sigma_u^2 = s*w", "w": np.asarray(w).tolist()},
    )


#: Alias: the lecture calls the noisy-input/noisy-output model class "EIV".
eiv = frisch
