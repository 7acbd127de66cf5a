"""MIMO ARX by equation-error least squares, single order and whole order sweeps.

Model (lecture, "Dynamic System Identification (i)"; Ljung 1999 sec. 4.2, 7.3):

.. math:: y(t) = \\sum_{k=1}^{n_a} \\alpha_k\\, y(t-k)
          + \\sum_{k=0}^{n_b-1} \\beta_k\\, u(t-n_k-k) + e(t)

with ``alpha_k`` (l × l, cross-output terms included) and ``beta_k`` (l × m). All outputs
share one regressor, so the multivariable least-squares problem is one QR factorisation
with ``l`` right-hand sides.

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., 1999, sec. 7.3 and 10.1.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from .canonical import arx_observability_form
from .errors import IdentificationError, as_io_data, check_order, sweep_index
from .model import StateSpaceModel

__all__ = ["ArxModel", "ArxSweep", "arx", "arx_sweep"]


@dataclass(frozen=True, eq=False)
class ArxModel:
    """Estimated MIMO ARX model.

    Attributes
    ----------
    alpha : ndarray, shape (l, l, na)
        ``alpha[:, :, k-1]`` multiplies ``y(t-k)``.
    beta : ndarray, shape (l, m, nb)
        ``beta[:, :, k]`` multiplies ``u(t-nk-k)``.
    nk : int
        Input delay in samples (0 means direct feedthrough).
    noise_cov : ndarray, shape (l, l)
        Residual covariance ``(1/N_eff) Σ e eᵀ`` on the estimation data.
    ts : float
        Sample time, s.
    meta : mapping
        Provenance (method, number of samples used ...).

    Notes
    -----
    ``A, B, C, D, H`` and :meth:`to_statespace` refer to the lecture's observability
    canonical form (:func:`mexfdi.ident.canonical.arx_observability_form`), so an
    ``ArxModel`` can be used wherever a state-space model is expected.
    """

    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    nk: int = 1
    noise_cov: NDArray[np.float64] | None = None
    ts: float = 1.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.array(self.alpha, dtype=np.float64)
        b = np.array(self.beta, dtype=np.float64)
        if a.ndim != 3 or a.shape[0] != a.shape[1]:
            raise IdentificationError(f"alpha: expected shape (l, l, na), got {a.shape}")
        if b.ndim != 3 or b.shape[0] != a.shape[0]:
            raise IdentificationError(f"beta: expected shape ({a.shape[0]}, m, nb), got {b.shape}")
        nc = (
            np.zeros((a.shape[0], a.shape[0]))
            if self.noise_cov is None
            else np.array(self.noise_cov, dtype=np.float64)
        )
        for arr in (a, b, nc):
            arr.setflags(write=False)
        object.__setattr__(self, "alpha", a)
        object.__setattr__(self, "beta", b)
        object.__setattr__(self, "noise_cov", nc)
        object.__setattr__(self, "nk", check_order("nk", self.nk, minimum=0))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    @property
    def na(self) -> int:
        return int(self.alpha.shape[2])

    @property
    def nb(self) -> int:
        return int(self.beta.shape[2])

    @property
    def n_inputs(self) -> int:
        return int(self.beta.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.alpha.shape[0])

    @property
    def n_params(self) -> int:
        """Number of estimated coefficients, ``l·(l·na + m·nb)``."""
        return int(self.alpha.size + self.beta.size)

    # ------------------------------------------------------------- state space
    @cached_property
    def _ss(self) -> StateSpaceModel:
        A, B, C, D, H = arx_observability_form(self.alpha, self.beta, self.nk)
        meta = dict(self.meta)
        meta.update(form="observability-canonical", source="arx", na=self.na, nb=self.nb,
                    nk=self.nk)
        return StateSpaceModel(A, B, C, D, H, np.zeros(A.shape[0]), ts=self.ts, meta=meta)

    def to_statespace_model(self) -> StateSpaceModel:
        """Innovation-form :class:`StateSpaceModel` in observability canonical form."""
        return self._ss

    @property
    def A(self) -> NDArray[np.float64]:
        return self._ss.A

    @property
    def B(self) -> NDArray[np.float64]:
        return self._ss.B

    @property
    def C(self) -> NDArray[np.float64]:
        return self._ss.C

    @property
    def D(self) -> NDArray[np.float64]:
        return self._ss.D

    @property
    def H(self) -> NDArray[np.float64]:
        return self._ss.H

    @property
    def x0(self) -> NDArray[np.float64]:
        return self._ss.x0

    def to_statespace(self, *, noise_inputs: bool = False) -> Any:
        """python-control ``StateSpace`` (dt = ts) of the canonical form."""
        return self._ss.to_statespace(noise_inputs=noise_inputs)

    def poles(self) -> NDArray[np.complex128]:
        return self._ss.poles()

    def markov(self, k: int) -> NDArray[np.float64]:
        """Impulse response at lags 0 .. k-1, shape (k, l, m)."""
        return self._ss.markov(k)

    # ------------------------------------------------------------- responses
    def predict(self, u: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """One-step-ahead prediction, pre-sample values taken as zero.

        Parameters
        ----------
        u : array_like, shape (samples, inputs)
        y : array_like, shape (samples, outputs)

        Returns
        -------
        ndarray, shape (samples, outputs)
        """
        d = as_io_data(u, y, min_samples=1, check_constant_input=False)
        if d.n_inputs != self.n_inputs or d.n_outputs != self.n_outputs:
            raise IdentificationError(
                f"u, y: expected {self.n_inputs} inputs and {self.n_outputs} outputs, got "
                f"{d.n_inputs} and {d.n_outputs}"
            )
        N = d.n_samples
        yhat = np.zeros((N, self.n_outputs))
        for k in range(1, self.na + 1):
            if k < N:
                yhat[k:] += d.y[: N - k] @ self.alpha[:, :, k - 1].T
        for k in range(self.nb):
            lag = self.nk + k
            if lag < N:
                yhat[lag:] += d.u[: N - lag] @ self.beta[:, :, k].T
        return yhat

    def simulate(self, u: ArrayLike, x0: ArrayLike | None = None, *,
                 y: ArrayLike | None = None) -> NDArray[np.float64]:
        """Free-run response of the canonical form, shape (N, l): from ``x0``, or from the
        initial state estimated on ``(u, y)`` if ``y`` is given, else from rest
        (:meth:`StateSpaceModel.simulate`)."""
        return self._ss.simulate(u, x0, y=y)


@dataclass(frozen=True, eq=False)
class ArxSweep:
    """Result of :func:`arx_sweep`.

    Attributes
    ----------
    orders : tuple of int
    models : tuple of ArxModel
        ``models[i]`` has ``na = nb = orders[i]``.
    loss : ndarray, shape (len(orders),)
        ``det`` of the residual covariance on the estimation data, per order.
    n_used : int
        Rows of the common regressor (samples ``t >= t0`` with ``t0`` set by the largest
        order).
    """

    orders: tuple[int, ...]
    models: tuple[ArxModel, ...]
    loss: NDArray[np.float64]
    n_used: int

    def __getitem__(self, order: int) -> ArxModel:
        return self.models[sweep_index(self.orders, order)]


def _regressor(
    u: NDArray[np.float64], y: NDArray[np.float64], n_max: int, nk: int, t0: int
) -> NDArray[np.float64]:
    """Lag-major regressor: block k (1-based) is ``[y(t-k), u(t-nk-k+1)]``."""
    N, nl = y.shape
    m = u.shape[1]
    rows = N - t0
    Phi = np.empty((rows, n_max * (nl + m)))
    for k in range(1, n_max + 1):
        c = (k - 1) * (nl + m)
        Phi[:, c : c + nl] = y[t0 - k : N - k]
        lag = nk + k - 1
        Phi[:, c + nl : c + nl + m] = u[t0 - lag : N - lag]
    return Phi


def _solve_triangular_ls(
    R: NDArray[np.float64], rhs: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Solve ``R θ = rhs`` for a (possibly rank-deficient) upper-triangular ``R``."""
    d = np.abs(np.diag(R))
    if d.size and d.min() > 1e-10 * d.max():
        return sla.solve_triangular(R, rhs, lower=False, check_finite=False)
    # Exactly collinear regressors (noise-free data, over-parameterised order): minimum-norm
    # solution of the small triangular system rather than a division by ~0.
    theta, *_ = np.linalg.lstsq(R, rhs, rcond=1e-12)
    return theta


def _unpack(
    theta: NDArray[np.float64], n: int, nl: int, m: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    blocks = theta.T.reshape(nl, n, nl + m)
    alpha = np.moveaxis(blocks[:, :, :nl], 1, 2)  # (l, l, n)
    beta = np.moveaxis(blocks[:, :, nl:], 1, 2)  # (l, m, n)
    return alpha, beta


def arx_sweep(
    u: ArrayLike,
    y: ArrayLike,
    orders: Iterable[int] | int,
    *,
    nk: int = 1,
    ts: float = 1.0,
) -> ArxSweep:
    """ARX models for many orders (``na = nb = n``) from one QR factorisation.

    The regressor of the largest order is ordered by lag, ``[y(t-1) u(t-nk) | y(t-2)
    u(t-nk-1) | ...]``, so the order-``n`` regressor is its leading ``n(l+m)`` columns.
    With ``[Φ Y] = Q R``, the order-``n`` estimate is ``R₁₁⁻¹ R₁y`` for the leading triangle
    ``R₁₁`` and its residual Gram matrix is ``R₂yᵀ R₂y`` (the rows of the ``Y`` columns of
    ``R`` below the leading block): every order costs one small triangular solve.

    Parameters
    ----------
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    orders : iterable of int or int
        Orders to return; an int ``n_max`` means ``1 .. n_max``.
    nk : int
        Input delay (0 = feedthrough). **Set** ``nk=0`` **on real data with a direct
        term**: the default 1 suits zero-order-hold sampled plants, as the study's; compare
        both on validation data.
    ts : float
        Sample time, s.

    Returns
    -------
    ArxSweep

    Notes
    -----
    All orders use the same samples ``t >= max(n_max, nk + n_max - 1)``, so a low order fit
    from the sweep differs from :func:`arx` at that order only by these few dropped initial
    samples.
    """
    ords = tuple(range(1, orders + 1)) if isinstance(orders, int | np.integer) else tuple(orders)
    if not ords:
        raise IdentificationError("orders: empty")
    ords = tuple(check_order("orders", o) for o in ords)
    nk = check_order("nk", nk, minimum=0)
    n_max = max(ords)
    t0 = max(n_max, nk + n_max - 1)
    d = as_io_data(u, y)
    nl, m = d.n_outputs, d.n_inputs
    ncol = n_max * (nl + m)
    if d.n_samples - t0 < ncol + 1:
        raise IdentificationError(
            f"orders: max order {n_max} needs more than {ncol + t0} samples for "
            f"{ncol} regressors, got {d.n_samples}"
        )
    Phi = _regressor(d.u, d.y, n_max, nk, t0)
    Y = d.y[t0:]
    R = sla.qr(np.hstack([Phi, Y]), mode="r", overwrite_a=True, check_finite=False)[0]
    R = R[: ncol + nl]
    models, loss = [], []
    rows = Y.shape[0]
    for n in ords:
        k = n * (nl + m)
        theta = _solve_triangular_ls(R[:k, :k], R[:k, ncol:])
        R2 = R[k:, ncol:]
        cov = R2.T @ R2 / rows
        alpha, beta = _unpack(theta, n, nl, m)
        models.append(
            ArxModel(alpha, beta, nk=nk, noise_cov=cov, ts=ts,
                     meta={"method": "arx", "order": n, "n_used": rows, "sweep": True})
        )
        loss.append(np.linalg.det(cov))
    return ArxSweep(ords, tuple(models), np.array(loss), rows)


def arx(
    u: ArrayLike,
    y: ArrayLike,
    order: int,
    *,
    na: int | None = None,
    nb: int | None = None,
    nk: int = 1,
    ts: float = 1.0,
) -> ArxModel:
    """Full MIMO ARX model by equation-error least squares.

    Parameters
    ----------
    u : array_like, shape (samples, inputs)
    y : array_like, shape (samples, outputs)
    order : int
        Default for ``na`` and ``nb``.
    na, nb : int, optional
        Number of output lags (1 .. na) and input lags (nk .. nk+nb-1).
    nk : int
        Input delay in samples; 0 estimates a direct feedthrough ``D = beta[:, :, 0]``.
        **Set** ``nk=0`` **on real data with a direct term**: the default 1 (no
        feedthrough) suits zero-order-hold sampled plants, as the study's, and costs many
        validation VAF points where the output responds within its sample.
    ts : float
        Sample time, s.

    Returns
    -------
    ArxModel

    Raises
    ------
    IdentificationError
        Bad data, or fewer samples than regressors.
    """
    order = check_order("order", order)
    na = order if na is None else check_order("na", na, minimum=0)
    nb = order if nb is None else check_order("nb", nb, minimum=0)
    nk = check_order("nk", nk, minimum=0)
    d = as_io_data(u, y)
    nl, m = d.n_outputs, d.n_inputs
    t0 = max(na, nk + nb - 1, 0)
    N = d.n_samples
    ncol = nl * na + m * nb
    if ncol == 0:
        raise IdentificationError("na, nb: both zero, nothing to estimate")
    if N - t0 < ncol + 1:
        raise IdentificationError(
            f"order: na={na}, nb={nb}, nk={nk} needs more than {ncol + t0} samples, got {N}"
        )
    rows = N - t0
    Phi = np.empty((rows, ncol))
    for k in range(1, na + 1):
        Phi[:, (k - 1) * nl : k * nl] = d.y[t0 - k : N - k]
    for k in range(nb):
        lag = nk + k
        c = nl * na + k * m
        Phi[:, c : c + m] = d.u[t0 - lag : N - lag]
    Y = d.y[t0:]
    theta, *_ = np.linalg.lstsq(Phi, Y, rcond=None)
    E = Y - Phi @ theta
    alpha = np.moveaxis(theta[: nl * na].T.reshape(nl, na, nl), 1, 2)
    beta = np.moveaxis(theta[nl * na :].T.reshape(nl, nb, m), 1, 2)
    return ArxModel(
        alpha, beta, nk=nk, noise_cov=E.T @ E / rows, ts=ts,
        meta={"method": "arx", "order": order, "na": na, "nb": nb, "nk": nk, "n_used": rows},
    )
