"""Structured banks: one observer per subset of telemetry columns, its model identified on
that subset alone (:func:`identify_bank`; Gertler 1998, ch. 7; Chen & Patton 1999, ch. 2):

- dedicated output scheme (DOS, :func:`dedicated_output_bank`): observer ``i`` uses output
  ``i`` only and all inputs; a fault on output ``j ≠ i`` cannot reach it;
- generalised output scheme (GOS, :func:`generalised_output_bank`): observer ``i`` uses every
  output but ``i``; insensitive to a fault on output ``i`` only;
- generalised input scheme (:func:`generalised_input_bank`): observer ``i`` uses every input
  but ``i``; insensitive to an error in the *measurement* of input ``i``. An actuator fault
  (the plant receives an input that differs from the measured one, as for a stuck thruster
  valve) is **not** decoupled by leaving the input out: its physical effect reaches every
  output it drives. See :mod:`mexfdi.detection.signatures` for the exact semantics.

Hardware redundancy needs no identification: :func:`redundancy_observer` is the residual of
two co-aligned sensors as the observer of a known model.

References
----------
J. Chen and R. J. Patton, *Robust Model-Based Fault Diagnosis for Dynamic Systems*, Kluwer,
1999, ch. 2–3.
J. Gertler, *Fault Detection and Diagnosis in Engineering Systems*, Marcel Dekker, 1998, ch. 7
(structured residuals).
S. Simani, C. Fantuzzi and R. J. Patton, *Model-based Fault Diagnosis in Dynamic Systems Using
Identification Techniques*, Springer, 2003, ch. 4–5 (identified observers, DOS/GOS).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.residuals.generation import _as_batch, _prepare
from mexfdi.residuals.observer import Observer, ResidualBank, ResidualError
from mexfdi.residuals.whitening import WEIGHTINGS, whiten_bank

__all__ = [
    "Identify",
    "dedicated_input_bank",
    "dedicated_output_bank",
    "generalised_input_bank",
    "generalised_output_bank",
    "identify_bank",
    "redundancy_observer",
]

#: ``identify(u, y, order) -> model`` with ``u`` (samples, m), ``y`` (samples, l), mean removed.
Identify = Callable[[NDArray[np.float64], NDArray[np.float64], int], Any]


def identify_bank(
    identify: Identify,
    data: Any,
    columns: Sequence[str] | None,
    subsets: Sequence[tuple[Sequence[str], Sequence[str]]],
    order: int | Sequence[int],
    *,
    names: Sequence[str] | None = None,
    n_valid: ArrayLike | None = None,
    run: int = 0,
    weighting: str = "identity",
    burn_in: int = 0,
) -> ResidualBank:
    """Identify one model per (inputs, outputs) subset and build the bank of its observers.

    Parameters
    ----------
    identify : callable
        ``identify(u, y, order)`` returning a model with ``A, B, C, D, H`` in innovation form,
        e.g. ``lambda u, y, order: mexfdi.ident.n4sid(u, y, order, ts=0.1)``. It receives
        mean-removed data; the means are kept as the observer's offsets.
    data, columns, n_valid
        Identification records, as for :func:`~mexfdi.residuals.generation.residuals`.
    subsets : sequence of (inputs, outputs)
        Column names of each observer.
    order : int or sequence of int
        Model order, one for all or one per subset.
    names : sequence of str, optional
        Residual names; default ``r1 … rk``.
    run : int
        Which run of ``data`` to identify on (its valid part).
    weighting : {"identity", "whiten"}
        ``W`` of every observer; ``"whiten"`` uses the identification run itself (after
        ``burn_in`` samples); call
        :func:`~mexfdi.residuals.whitening.whiten_bank` to whiten on other fault-free data.
    burn_in : int
        Samples dropped at the start of the run (observer transient) before whitening.

    Returns
    -------
    ResidualBank
        Of scheme ``"custom"``; :func:`dedicated_output_bank` and the other scheme builders
        relabel theirs as ``ResidualBank(bank.observers, scheme)``.
    """
    if weighting not in WEIGHTINGS:
        raise ResidualError(f"weighting: expected one of {WEIGHTINGS}, got {weighting!r}")
    arr, index, nv, _ = _as_batch(data, columns, n_valid)
    if not 0 <= run < arr.shape[0]:
        raise ResidualError(f"run: {run} outside 0..{arr.shape[0] - 1}")
    orders = [order] * len(subsets) if isinstance(order, int | np.integer) else list(order)
    if len(orders) != len(subsets):
        raise ResidualError(f"order: {len(orders)} orders for {len(subsets)} subsets")
    labels = list(names) if names is not None else [f"r{i + 1}" for i in range(len(subsets))]
    if len(labels) != len(subsets):
        raise ResidualError(f"names: {len(labels)} names for {len(subsets)} subsets")
    used = np.array(sorted({index[c] for ins, outs in subsets for c in (*ins, *outs)
                            if c in index}), dtype=np.int64)
    column = {j: c for c, j in index.items()}
    _, nv = _prepare(arr[run : run + 1], used, np.zeros_like(used),
                     None if nv is None else nv[run : run + 1], [column[j] for j in used])
    rec = arr[run, : nv[0]]
    observers = []
    for (ins, outs), k, nm in zip(subsets, orders, labels, strict=True):
        for kind, cols in (("inputs", ins), ("outputs", outs)):
            missing = [c for c in cols if c not in index]
            if missing:
                raise ResidualError(f"{nm}.{kind}: column {missing[0]!r} not in data columns")
        u = rec[:, [index[c] for c in ins]]
        y = rec[:, [index[c] for c in outs]]
        um, ym = u.mean(axis=0), y.mean(axis=0)
        model = identify(u - um, y - ym, int(k))
        observers.append(Observer.from_model(
            model, name=nm, inputs=tuple(ins), outputs=tuple(outs), u_mean=um, y_mean=ym))
    bank = ResidualBank(tuple(observers))
    if weighting == "whiten":
        bank = whiten_bank(bank, arr[run : run + 1], tuple(index), nv, burn_in=burn_in)
    return bank


def redundancy_observer(primary: str, backup: str, window_s: float, ts: float,
                        name: str) -> Observer:
    """Hardware-redundancy residual of two co-aligned sensors: the exponentially weighted mean
    of their difference, as an innovation-form observer.

    With ``d(t) = y(t) − u(t)`` (``y`` the primary sensor's reading, ``u`` the backup's) and
    ``λ = exp(−Ts/window)``, the residual is ``r(t) = λ x(t) + (1 − λ) d(t)`` and the state
    ``x(t + 1) = r(t)``: the form ``x(t+1) = A x + B u + H (y − C x − D u)``,
    ``r = W (y − C x − D u)`` with ``A = 0``, ``B = 0``, ``C = −λ/(1 − λ)``, ``D = 1``,
    ``H = W = 1 − λ``, so ``A − HC = λ`` (a stable one-pole filter). Both sensors measure the
    same body rate, so the model needs no identification: fault-free, ``d`` holds only the two
    sensors' own errors (for integrating quantisers, the difference of two bounded angle
    errors, whose weighted mean shrinks as the window grows), while a fault of either shows
    in full and is held over the window.

    Parameters
    ----------
    primary, backup : str
        Telemetry columns, e.g. ``"gyro.g1"`` and ``"gyro.g4"``.
    window_s : float
        Time constant of the weighting, s (> 0).
    ts : float
        Sample time, s.
    name : str
        Residual name.
    """
    if not window_s > 0.0:
        raise ResidualError(f"{name}: redundancy window must be positive, got {window_s!r}")
    lam = float(np.exp(-ts / window_s))
    g = 1.0 - lam
    return Observer(
        name=name, A=np.zeros((1, 1)), B=np.zeros((1, 1)), C=np.array([[-lam / g]]),
        D=np.ones((1, 1)), H=np.array([[g]]), W=np.array([[g]]), inputs=(backup,),
        outputs=(primary,), u_mean=np.zeros(1), y_mean=np.zeros(1), ts=ts,
    )


def _leave_one_out(cols: Sequence[str]) -> list[tuple[str, ...]]:
    return [tuple(c for c in cols if c != drop) for drop in cols]


def dedicated_output_bank(identify: Identify, data: Any, columns: Sequence[str] | None,
                          inputs: Sequence[str], outputs: Sequence[str], order: int | Sequence[int],
                          **kw: Any) -> ResidualBank:
    """DOS: observer ``i`` uses output ``i`` only and every input (Clark's scheme).

    Residual ``i`` is structurally insensitive to a fault on any output ``j ≠ i``.
    Keyword arguments go to :func:`identify_bank`; residuals are named ``r1 …`` in output
    order unless ``names`` is given.
    """
    subsets = [(tuple(inputs), (o,)) for o in outputs]
    bank = identify_bank(identify, data, columns, subsets, order, **kw)
    return ResidualBank(bank.observers, "dos")


def generalised_output_bank(identify: Identify, data: Any, columns: Sequence[str] | None,
                            inputs: Sequence[str], outputs: Sequence[str],
                            order: int | Sequence[int], **kw: Any) -> ResidualBank:
    """GOS: observer ``i`` uses every output but ``i`` and every input (Frank's scheme).

    Residual ``i`` is structurally insensitive to a fault on output ``i`` only; needs at least
    two outputs.
    """
    if len(outputs) < 2:
        raise ResidualError(f"outputs: the generalised scheme needs >= 2 outputs, got {outputs}")
    subsets = [(tuple(inputs), o) for o in _leave_one_out(outputs)]
    bank = identify_bank(identify, data, columns, subsets, order, **kw)
    return ResidualBank(bank.observers, "gos")


def generalised_input_bank(identify: Identify, data: Any, columns: Sequence[str] | None,
                           inputs: Sequence[str], outputs: Sequence[str],
                           order: int | Sequence[int], **kw: Any) -> ResidualBank:
    """Observer ``i`` uses every input but ``i`` and every output.

    Insensitive to an error in the *measured* value of input ``i``; an actuator fault on
    input ``i`` still reaches it through the plant (see :mod:`mexfdi.detection.isolation`).
    """
    if len(inputs) < 2:
        raise ResidualError(f"inputs: the generalised scheme needs >= 2 inputs, got {inputs}")
    subsets = [(i, tuple(outputs)) for i in _leave_one_out(inputs)]
    bank = identify_bank(identify, data, columns, subsets, order, **kw)
    return ResidualBank(bank.observers, "gis")


def dedicated_input_bank(identify: Identify, data: Any, columns: Sequence[str] | None,
                         inputs: Sequence[str], outputs: Sequence[str],
                         order: int | Sequence[int], **kw: Any) -> ResidualBank:
    """Observer ``i`` uses input ``i`` only and every output.

    Sensitive to a measured-input error on input ``i`` only; the other inputs act on it as
    unknown inputs.
    """
    subsets = [((i,), tuple(outputs)) for i in inputs]
    bank = identify_bank(identify, data, columns, subsets, order, **kw)
    return ResidualBank(bank.observers, "dis")
