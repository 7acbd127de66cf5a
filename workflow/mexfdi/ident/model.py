"""Innovation-form state-space model shared by every estimator.

The model is

.. math::

    x(t+1) = A x(t) + B u(t) + H e(t), \\qquad y(t) = C x(t) + D u(t) + e(t),

with ``e`` the innovation (one-step prediction error). Its one-step predictor is the
observer of the lecture's "Residual Generation" slides,

.. math::

    \\hat x(t+1) = (A - HC)\\hat x(t) + (B - HD) u(t) + H y(t), \\qquad
    \\hat y(t) = C\\hat x(t) + D u(t).

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice Hall, 1999, ch. 4.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi import blas
from mexfdi.fileio import atomic_open, read_npz

from .errors import IdentificationError, ModelFileError
from .initial_state import free_response

__all__ = ["FILE_FORMAT", "StateSpaceModel", "run_state_recursion", "state_recursion_numpy"]

#: Tag stored in every model file, checked on load.
FILE_FORMAT = "mexfdi.ident.StateSpaceModel/1"

_ARRAY_FIELDS = ("A", "B", "C", "D", "H", "x0")


def run_state_recursion(
    F: NDArray[np.float64], W: NDArray[np.float64], x0: NDArray[np.float64]
) -> NDArray[np.float64]:
    """States of ``x(t+1) = F x(t) + w(t)``.

    Compiled with numpy's own ``dgemv`` (:mod:`mexfdi.blas`), so each step rounds as
    :func:`state_recursion_numpy`'s; that loop runs where the library cannot be bound.

    Parameters
    ----------
    F : ndarray, shape (n, n)
    W : ndarray, shape (N, n)
        Drive term ``w(t)`` for t = 0 .. N-1 (already multiplied by the input matrices).
    x0 : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (N, n)
        ``x(0) .. x(N-1)``.
    """
    g = blas.gemv()
    if g is None or W.shape[1] == 0:
        return state_recursion_numpy(F, W, x0)
    return _state_recursion(g, np.ascontiguousarray(F.T, dtype=np.float64),
                            np.ascontiguousarray(W, dtype=np.float64),
                            np.array(x0, dtype=np.float64))


def state_recursion_numpy(
    F: NDArray[np.float64], W: NDArray[np.float64], x0: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`run_state_recursion` as a numpy loop, one small GEMV per step (the reference
    the compiled loop is tested against)."""
    N, n = W.shape
    X = np.empty((N, n))
    if n == 0:
        return X
    # Row-vector form x^T(t+1) = x^T(t) F^T + w^T(t); the drive term is computed for all
    # samples at once by the caller.
    Ft = np.ascontiguousarray(F.T)
    x = np.array(x0, dtype=np.float64)
    for t in range(N):
        X[t] = x
        x = x @ Ft + W[t]
    return X


@njit(cache=True)
def _state_recursion(gemv, Ft, W, x0):  # pragma: no cover - compiled
    # numpy's loop step for step: y = x @ Ft is numpy's own call (row-major, transposed
    # dgemv, alpha 1, beta 0), then x = y + w(t) elementwise.
    N, n = W.shape
    X = np.empty((N, n))
    x = x0.copy()
    y = np.empty(n)
    for t in range(N):
        X[t] = x
        gemv(blas.ROW_MAJOR, blas.TRANS, n, n, 1.0, Ft.ctypes.data, n, x.ctypes.data, 1, 0.0,
             y.ctypes.data, 1)  # yᵀ = x(t)ᵀ Fᵀ
        for i in range(n):
            x[i] = y[i] + W[t, i]  # x(t+1) = F x(t) + w(t)
    return X


def frozen_array(value: ArrayLike, name: str, ndim: int,
                 error: type[Exception] = IdentificationError, *,
                 finite: bool = False) -> NDArray[np.float64]:
    """A read-only float64 copy of ``value``, the field of a frozen model or observer.

    Raises ``error`` naming ``name`` when ``value`` is not numeric, has other than ``ndim``
    dimensions or (with ``finite``) a NaN or infinite entry.
    """
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: not a numeric array ({exc})") from exc
    if a.ndim != ndim:
        raise error(f"{name}: expected ndim={ndim}, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise error(f"{name}: non-finite entry {float(a[bad])!r} at index {bad}")
    a.setflags(write=False)
    return a


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, tuple | set):
        return list(obj)
    raise TypeError(f"meta value of type {type(obj).__name__} is not JSON serialisable")


class Dimensions:
    """``n_states``, ``n_inputs``, ``n_outputs`` of anything with ``A`` (n, n), ``B`` (n, m)
    and ``C`` (l, n): models and the observers built from them."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.C.shape[0])


@dataclass(frozen=True, eq=False)
class StateSpaceModel(Dimensions):
    """Discrete-time innovation-form model ``(A, B, C, D, H, x0)``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (l, n)
    D : ndarray, shape (l, m)
    H : ndarray, shape (n, l)
        Innovation (Kalman) gain.
    x0 : ndarray, shape (n,)
        Initial state of the record the model was estimated on (not used by default on
        other records: :meth:`predict` and :meth:`simulate` estimate it on the data given).
    ts : float
        Sample time in seconds.
    meta : mapping
        JSON-serialisable provenance (method, order, fallbacks taken, costs ...).

    Notes
    -----
    Arrays are copied and made read-only, and ``meta`` is wrapped in a read-only mapping,
    so a model is immutable once built.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    H: NDArray[np.float64]
    x0: NDArray[np.float64]
    ts: float = 1.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, nd in zip(_ARRAY_FIELDS, (2, 2, 2, 2, 2, 1), strict=True):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name, nd))
        n, m, nl = self.A.shape[0], self.B.shape[1], self.C.shape[0]
        expected = {"A": (n, n), "B": (n, m), "C": (nl, n), "D": (nl, m), "H": (n, nl), "x0": (n,)}
        for name, shp in expected.items():
            if getattr(self, name).shape != shp:
                raise IdentificationError(
                    f"{name}: expected shape {shp}, got {getattr(self, name).shape}"
                )
        ts = float(self.ts)
        if not np.isfinite(ts) or ts <= 0:
            raise IdentificationError(f"ts: must be a positive finite sample time, got {ts!r}")
        object.__setattr__(self, "ts", ts)
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))


    @property
    def n_params(self) -> int:
        """Identifiable parameters for AIC/FPE: ``n(m + 2l)`` (+ ``lm`` if ``D`` is used).

        The full parametrisation has ``n² + n(m + 2l)`` entries in ``A, B, C, H``; ``n²``
        of them only change the state basis (McKelvey et al. 2004). ``x0`` is a nuisance
        parameter of one record and is not counted.
        """
        n, m, nl = self.n_states, self.n_inputs, self.n_outputs
        return n * (m + 2 * nl) + (nl * m if np.any(self.D != 0) else 0)

    def replace(self, **changes: Any) -> StateSpaceModel:
        """Copy with some fields changed (``meta`` is merged, not replaced)."""
        kw: dict[str, Any] = {k: getattr(self, k) for k in (*_ARRAY_FIELDS, "ts")}
        meta = dict(self.meta)
        meta.update(changes.pop("meta", {}))
        kw.update(changes)
        return StateSpaceModel(**kw, meta=meta)

    # ----------------------------------------------------------------- analysis
    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of ``A`` (discrete-time poles), shape (n,)."""
        return np.linalg.eigvals(self.A)

    def predictor_poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of ``A - HC``; inside the unit circle for a stable predictor."""
        return np.linalg.eigvals(self.A - self.H @ self.C)

    def markov(self, k: int) -> NDArray[np.float64]:
        """First ``k`` Markov parameters of the input-output map.

        Returns
        -------
        ndarray, shape (k, l, m)
            ``[D, CB, CAB, ..., C A^{k-2} B]``: the impulse response at lags 0 .. k-1.
        """
        out = np.empty((k, self.n_outputs, self.n_inputs))
        if k == 0:
            return out
        out[0] = self.D
        CA = self.C.copy()
        for i in range(1, k):
            out[i] = CA @ self.B
            CA = CA @ self.A
        return out

    # ----------------------------------------------------------------- responses
    def _check_u(self, u: ArrayLike) -> NDArray[np.float64]:
        ua = np.asarray(u, dtype=np.float64)
        if ua.ndim == 1 and self.n_inputs == 1:
            ua = ua[:, None]
        if ua.ndim != 2 or ua.shape[1] != self.n_inputs:
            raise IdentificationError(
                f"u: expected shape (samples, {self.n_inputs}), got {ua.shape}"
            )
        return ua

    def _check_y(self, y: ArrayLike, n_samples: int) -> NDArray[np.float64]:
        ya = np.asarray(y, dtype=np.float64)
        if ya.ndim == 1 and self.n_outputs == 1:
            ya = ya[:, None]
        if ya.ndim != 2 or ya.shape != (n_samples, self.n_outputs):
            raise IdentificationError(
                f"y: expected shape ({n_samples}, {self.n_outputs}), got {ya.shape}"
            )
        return ya

    def _x0(self, x0: ArrayLike) -> NDArray[np.float64]:
        xa = np.asarray(x0, dtype=np.float64).reshape(-1)
        if xa.shape != (self.n_states,):
            raise IdentificationError(f"x0: expected shape ({self.n_states},), got {xa.shape}")
        return xa

    def simulate(self, u: ArrayLike, x0: ArrayLike | None = None, *,
                 y: ArrayLike | None = None) -> NDArray[np.float64]:
        """Free-run (noise-free) response.

        Parameters
        ----------
        u : array_like, shape (samples, inputs)
        x0 : array_like, shape (n,), optional
            Initial state. Default: the least-squares initial state of the free run on
            ``(u, y)`` if ``y`` is given (:meth:`estimate_initial_state`, ``mode="simulate"``),
            else zero. The model's own ``x0`` belongs to the record it was estimated on;
            pass ``x0=model.x0`` to simulate that record from it.
        y : array_like, shape (samples, outputs), optional
            Measured output of the same record, only to estimate ``x0`` from.

        Returns
        -------
        ndarray, shape (samples, outputs)

        Raises
        ------
        IdentificationError
            Wrong shapes, or both ``x0`` and ``y`` given.
        """
        ua = self._check_u(u)
        if x0 is not None and y is not None:
            raise IdentificationError(
                "x0, y: expected at most one (y is only used to estimate x0), got both"
            )
        if x0 is not None:
            start = self._x0(x0)
        elif y is not None:
            start = self.estimate_initial_state(ua, y, mode="simulate")
        else:
            start = np.zeros(self.n_states)
        X = run_state_recursion(self.A, ua @ self.B.T, start)
        return X @ self.C.T + ua @ self.D.T

    def predict(
        self, u: ArrayLike, y: ArrayLike, x0: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """One-step-ahead prediction ``ŷ(t | t-1)`` from the innovation-form observer.

        Parameters
        ----------
        u : array_like, shape (samples, inputs)
        y : array_like, shape (samples, outputs)
        x0 : array_like, shape (n,), optional
            Initial predictor state. Default: its least-squares estimate on ``(u, y)``
            (:meth:`estimate_initial_state`, ``mode="predict"``), so that validation data are
            not predicted from the estimation record's state; pass ``x0=model.x0`` on the
            estimation record itself.

        Returns
        -------
        ndarray, shape (samples, outputs)
        """
        ua = self._check_u(u)
        ya = self._check_y(y, ua.shape[0])
        start = (self.estimate_initial_state(ua, ya, mode="predict") if x0 is None
                 else self._x0(x0))
        K = self.H
        F = self.A - K @ self.C
        W = ua @ (self.B - K @ self.D).T + ya @ K.T
        X = run_state_recursion(F, W, start)
        return X @ self.C.T + ua @ self.D.T

    def estimate_initial_state(
        self, u: ArrayLike, y: ArrayLike, *, mode: str = "predict"
    ) -> NDArray[np.float64]:
        """Least-squares initial state for a record (e.g. validation data).

        Parameters
        ----------
        u, y : array_like
            Record of shape (samples, inputs) and (samples, outputs).
        mode : {"predict", "simulate"}
            Fit the one-step predictor (dynamics ``A - HC``) or the free run (``A``).

        Returns
        -------
        ndarray, shape (n,)
        """
        ua = self._check_u(u)
        ya = self._check_y(y, ua.shape[0])
        n, nl = self.n_states, self.n_outputs
        zero = np.zeros(n)
        if mode == "predict":
            F = self.A - self.H @ self.C
            base = self.predict(ua, ya, zero)
        elif mode == "simulate":
            F = self.A
            base = self.simulate(ua, zero)
        else:
            raise IdentificationError(f"mode: expected 'predict' or 'simulate', got {mode!r}")
        Phi, _ = free_response(self.C, F, ua.shape[0])
        T = Phi.shape[0] // nl
        # The response to x0 is C F^t x0; for a stable F it dies out, so only the rows up
        # to where it is still finite and not yet negligible carry information.
        x0, *_ = np.linalg.lstsq(Phi, (ya[:T] - base[:T]).reshape(-1), rcond=None)
        return x0

    def to_statespace(self, *, noise_inputs: bool = False) -> Any:
        """python-control ``StateSpace`` with ``dt = ts``.

        Parameters
        ----------
        noise_inputs : bool
            If true, the innovation ``e`` is appended to the inputs (``[B H]``, ``[D I]``);
            otherwise only the deterministic part ``(A, B, C, D)`` is returned.
        """
        import control

        if noise_inputs:
            B = np.hstack([self.B, self.H])
            D = np.hstack([self.D, np.eye(self.n_outputs)])
        else:
            B, D = self.B, self.D
        return control.ss(self.A, B, self.C, D, dt=self.ts)

    # ----------------------------------------------------------------- file I/O
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the model to an ``.npz`` file atomically.

        The file holds the arrays ``A, B, C, D, H, x0``, a 0-d ``ts``, a 0-d string
        ``format`` (:data:`FILE_FORMAT`) and a 0-d string ``meta`` with the metadata as
        JSON, so it loads with ``allow_pickle=False``. The data go to a temporary file in
        the target directory that is then renamed over the target, so a reader never sees
        a half-written model.
        """
        target = Path(path)
        try:
            meta_json = json.dumps(dict(self.meta), default=_json_default, sort_keys=True)
        except TypeError as exc:
            raise ModelFileError(f"meta: cannot be stored as JSON ({exc})") from exc
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAY_FIELDS}
        with atomic_open(target) as fh:
            np.savez(
                fh,
                **arrays,
                ts=np.float64(self.ts),
                format=np.str_(FILE_FORMAT),
                meta=np.str_(meta_json),
            )
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> StateSpaceModel:
        """Read a model written by :meth:`save`.

        Raises
        ------
        ModelFileError
            Unreadable file, wrong format tag, missing array, wrong shape, non-finite entry,
            invalid ``ts`` or metadata that is not a JSON object.
        """
        p = Path(path)
        data = read_npz(p, FILE_FORMAT, ModelFileError, "model")
        for name in (*_ARRAY_FIELDS, "ts", "meta"):
            if name not in data:
                raise ModelFileError(f"{p}: missing field {name!r}")
        arr: dict[str, NDArray[np.float64]] = {}
        for name in _ARRAY_FIELDS:
            a = data[name]
            if a.dtype.kind not in "fiu":
                raise ModelFileError(f"{p}: field {name!r} has non-numeric dtype {a.dtype}")
            a = a.astype(np.float64)
            if not np.all(np.isfinite(a)):
                bad = np.argwhere(~np.isfinite(np.atleast_1d(a)))[0]
                raise ModelFileError(
                    f"{p}: field {name!r} has a non-finite entry "
                    f"{float(np.atleast_1d(a)[tuple(bad)])!r} at index {tuple(int(i) for i in bad)}"
                )
            arr[name] = a
        A = arr["A"]
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ModelFileError(f"{p}: field 'A' must be square, got shape {A.shape}")
        n = A.shape[0]
        B, C = arr["B"], arr["C"]
        if B.ndim != 2 or B.shape[0] != n:
            raise ModelFileError(f"{p}: field 'B' must have shape ({n}, m), got {B.shape}")
        if C.ndim != 2 or C.shape[1] != n:
            raise ModelFileError(f"{p}: field 'C' must have shape (l, {n}), got {C.shape}")
        m, nl = B.shape[1], C.shape[0]
        expected = {"D": (nl, m), "H": (n, nl), "x0": (n,)}
        for name, shp in expected.items():
            if arr[name].shape != shp:
                raise ModelFileError(
                    f"{p}: field {name!r} must have shape {shp}, got {arr[name].shape}"
                )
        ts_arr = data["ts"]
        try:
            ts = float(ts_arr)
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{p}: field 'ts' is not a scalar: {ts_arr!r}") from exc
        if not np.isfinite(ts) or ts <= 0:
            raise ModelFileError(f"{p}: field 'ts' must be positive and finite, got {ts!r}")
        try:
            meta = json.loads(str(data["meta"]))
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"{p}: field 'meta' is not valid JSON ({exc})") from exc
        if not isinstance(meta, dict):
            raise ModelFileError(f"{p}: field 'meta' must be a JSON object, got {meta!r}")
        return cls(**arr, ts=ts, meta=meta)
