"""Observer and bank types: the innovation-form residual generator of one identified model
(:class:`Observer`) and a bank of them, one structured residual each (:class:`ResidualBank`).

Residuals are computed by :mod:`mexfdi.residuals.generation`; banks are built by
:mod:`mexfdi.residuals.structured`, weighted by :mod:`mexfdi.residuals.whitening` and stored
by :mod:`mexfdi.residuals.bankfile`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.errors import ResidualError
from mexfdi.ident.model import Dimensions, frozen_array

__all__ = ["Observer", "ResidualBank", "ResidualError"]

# The array fields of an observer (also the arrays of its bank-file entry).
_MATRICES = ("A", "B", "C", "D", "H", "W")
_VECTORS = ("u_mean", "y_mean", "x0")

Arr = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Observer(Dimensions):
    """Innovation-form residual generator driven by named telemetry columns.

    Parameters
    ----------
    name : str
        Residual name (e.g. ``"r1"``); used in signature tables.
    A, B, C, D, H : ndarray
        Identified innovation model, shapes (n, n), (n, m), (l, n), (l, m), (n, l).
    W : ndarray, shape (l, l)
        Residual weighting, non-singular (identity or whitening ``L⁻¹``).
    inputs : tuple of str, length m
        Telemetry columns the observer is driven by as inputs ``u`` (e.g. ``"thruster.t2"``).
    outputs : tuple of str, length l
        Telemetry columns used as outputs ``y`` (e.g. ``"gyro.g1"``).
    u_mean : ndarray, shape (m,)
        Offsets removed from the inputs before identification, telemetry units.
    y_mean : ndarray, shape (l,)
        Offsets removed from the outputs, telemetry units.
    x0 : ndarray, shape (n,), optional
        Initial observer state; zeros by default (the error then decays as ``(A - HC)^t``).
    ts : float
        Sample time, s.

    Raises
    ------
    ResidualError
        Wrong shapes, non-finite entries, a singular ``W``, repeated or mismatched column
        names; the message names the field.
    """

    name: str
    A: Arr
    B: Arr
    C: Arr
    D: Arr
    H: Arr
    W: Arr
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    u_mean: Arr
    y_mean: Arr
    x0: Arr | None = None
    ts: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ResidualError(f"name: expected a non-empty string, got {self.name!r}")
        for nm in _MATRICES:
            value = frozen_array(getattr(self, nm), f"{self.name}.{nm}", 2, ResidualError,
                                 finite=True)
            object.__setattr__(self, nm, value)
        n, m, nl = self.A.shape[0], self.B.shape[1], self.C.shape[0]
        if self.x0 is None:
            object.__setattr__(self, "x0", np.zeros(n))
        for nm in _VECTORS:
            value = frozen_array(getattr(self, nm), f"{self.name}.{nm}", 1, ResidualError,
                                 finite=True)
            object.__setattr__(self, nm, value)
        expected = {
            "A": (n, n), "B": (n, m), "C": (nl, n), "D": (nl, m), "H": (n, nl), "W": (nl, nl),
            "u_mean": (m,), "y_mean": (nl,), "x0": (n,),
        }
        for nm, shp in expected.items():
            if getattr(self, nm).shape != shp:
                raise ResidualError(
                    f"{self.name}.{nm}: expected shape {shp}, got {getattr(self, nm).shape}"
                )
        if nl == 0:
            raise ResidualError(f"{self.name}.outputs: an observer needs at least one output")
        for nm, cols, size in (("inputs", self.inputs, m), ("outputs", self.outputs, nl)):
            cols = tuple(cols)
            if not all(isinstance(c, str) for c in cols):
                raise ResidualError(f"{self.name}.{nm}: column names must be strings, got {cols}")
            if len(cols) != size:
                raise ResidualError(
                    f"{self.name}.{nm}: {len(cols)} column names for {size} model channels"
                )
            if len(set(cols)) != len(cols):
                raise ResidualError(f"{self.name}.{nm}: repeated column in {cols}")
            object.__setattr__(self, nm, cols)
        # The structural signature relies on W being invertible (a residual that sees a
        # fault direction in ε must show it in r); reject a numerically singular weighting.
        cond = float(np.linalg.cond(self.W))
        if not cond < 1e12:
            raise ResidualError(f"{self.name}.W: singular weighting (cond = {cond:.3g})")
        ts = float(self.ts)
        if not np.isfinite(ts) or ts <= 0:
            raise ResidualError(f"{self.name}.ts: must be positive and finite, got {self.ts!r}")
        object.__setattr__(self, "ts", ts)

    @classmethod
    def from_model(
        cls,
        model: Any,
        *,
        name: str,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        u_mean: ArrayLike | None = None,
        y_mean: ArrayLike | None = None,
        W: ArrayLike | None = None,
        x0: ArrayLike | None = None,
    ) -> Observer:
        """Observer of an identified model (``StateSpaceModel`` or anything with ``A … H``).

        Column names and offsets default to the model's ``meta`` keys ``inputs``,
        ``outputs``, ``u_mean``, ``y_mean`` when present, else offsets default to zero.
        ``W`` defaults to the identity and ``x0`` to zeros (not the model's ``x0``, which
        belongs to the identification record).
        """
        meta: Mapping[str, Any] = getattr(model, "meta", {}) or {}
        ins = tuple(inputs if inputs is not None else meta.get("inputs", ()))
        outs = tuple(outputs if outputs is not None else meta.get("outputs", ()))
        C = np.asarray(model.C, dtype=np.float64)
        B = np.asarray(model.B, dtype=np.float64)
        nl, m = C.shape[0], B.shape[1]
        um = u_mean if u_mean is not None else meta.get("u_mean", np.zeros(m))
        ym = y_mean if y_mean is not None else meta.get("y_mean", np.zeros(nl))
        return cls(
            name=name, A=model.A, B=B, C=C, D=model.D, H=model.H,
            W=np.eye(nl) if W is None else W, inputs=ins, outputs=outs,
            u_mean=um, y_mean=ym, x0=x0, ts=float(getattr(model, "ts", 1.0)),
        )

    def replace(self, **changes: Any) -> Observer:
        """Copy with some fields changed (e.g. ``W``)."""
        kw = {k: getattr(self, k) for k in (
            "name", *_MATRICES, "inputs", "outputs", *_VECTORS, "ts")}
        kw.update(changes)
        return Observer(**kw)


    @property
    def F(self) -> Arr:
        """Error dynamics ``A - HC``, shape (n, n)."""
        return self.A - self.H @ self.C

    def spectral_radius(self) -> float:
        """``ρ(A - HC)``; below 1 for a convergent observer."""
        if self.n_states == 0:
            return 0.0
        return float(np.max(np.abs(np.linalg.eigvals(self.F))))

@dataclass(frozen=True, eq=False)
class ResidualBank:
    """A bank of observers, one structured residual each.

    Parameters
    ----------
    observers : tuple of Observer
    scheme : str
        How the bank was built (``"dos"``, ``"gos"``, ``"gis"``, ``"dis"``, ``"custom"``);
        documentation only.

    Notes
    -----
    :attr:`labels` (one per observer, its ``name``) name the scalar residuals (columns of
    :func:`~mexfdi.residuals.generation.residual_norms` and of the signature matrices);
    :attr:`component_labels` (``"<name>:<output column>"``) name the columns of
    :func:`~mexfdi.residuals.generation.residuals`.
    """

    observers: tuple[Observer, ...]
    scheme: str = "custom"

    def __post_init__(self) -> None:
        obs = tuple(self.observers)
        if not obs:
            raise ResidualError("observers: a bank needs at least one observer")
        for i, o in enumerate(obs):
            if not isinstance(o, Observer):
                raise ResidualError(f"observers[{i}]: expected Observer, got {type(o).__name__}")
        names = [o.name for o in obs]
        if len(set(names)) != len(names):
            raise ResidualError(f"observers: repeated residual name in {names}")
        object.__setattr__(self, "observers", obs)

    def __len__(self) -> int:
        return len(self.observers)

    @property
    def labels(self) -> tuple[str, ...]:
        """Scalar residual names, one per observer."""
        return tuple(o.name for o in self.observers)

    @property
    def component_labels(self) -> tuple[str, ...]:
        """Names of the columns of :func:`~mexfdi.residuals.generation.residuals`:
        ``"<name>:<output column>"``."""
        return tuple(f"{o.name}:{c}" for o in self.observers for c in o.outputs)

    @property
    def slices(self) -> tuple[slice, ...]:
        """Slice of each observer's components on the last axis of
        :func:`~mexfdi.residuals.generation.residuals`."""
        out, k = [], 0
        for o in self.observers:
            out.append(slice(k, k + o.n_outputs))
            k += o.n_outputs
        return tuple(out)

    @property
    def n_components(self) -> int:
        return sum(o.n_outputs for o in self.observers)

    @property
    def columns(self) -> tuple[str, ...]:
        """Every telemetry column the bank reads, in first-use order."""
        return tuple(dict.fromkeys(c for o in self.observers for c in (*o.inputs, *o.outputs)))

    def replace_observers(self, observers: Sequence[Observer]) -> ResidualBank:
        return ResidualBank(tuple(observers), self.scheme)
