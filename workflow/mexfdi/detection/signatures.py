"""Fault signatures of a bank of structured residuals: where each fault enters, and which
residuals it makes respond.

A *fault signature matrix* has one row per fault and one column per (scalar) residual: entry
``(f, i)`` is 1 when fault ``f`` makes residual ``i`` respond (the lecture's Tables 3 and 4,
"Analytical Performance Analysis (13)–(14)"). It is built two ways:

- :func:`structural_signature`, from the model structure (which residual can see which
  fault entry point at all, see below);
- :func:`simulated_signature`, from faulty simulated data (which residuals leave their
  fault-free band after the onset).

:func:`read_lecture_signature` reads the lecture's tables (``design/signatures.tsv`` lists
all three, :func:`mexfdi.stages.design.signatures_tsv`). What a signature allows (the isolating
residual set, the isolability report, the decisions) is :mod:`mexfdi.detection.isolation`'s.

Fault entry points and the structural signature
-----------------------------------------------
A fault enters at one telemetry column (:class:`FaultEntryPoint`), in one of three ways:

``"output"``
    The measurement of an output is wrong (gyro faults on ``gyro.g1``): ``y_c ← y_c + f``.
    The residual of an observer that does not read ``y_c`` is *exactly* independent of it.
    One that reads it responds through ``W (I - C (zI - A + HC)⁻¹ H) e_c``, whose direct
    term ``W e_c`` is nonzero because ``W`` is invertible: always sensitive.
``"actuator"``
    The plant receives an input that differs from the measured (commanded) one (thruster
    faults: a stuck valve does not show in the telemetry). The plant's outputs change by
    ``G_{:,c}(z) f``; an observer reading outputs ``O`` responds with
    ``r_f = W (I - C(zI - A + HC)⁻¹ H) G_{O,c}(z) f``. The first factor is invertible (its
    inverse is the noise model ``I + C(zI - A)⁻¹ H``), so ``r_f ≡ 0`` **iff**
    ``G_{O,c} ≡ 0``: the fault reaches the residual iff input ``c`` drives one of the
    observer's outputs. *Leaving input c out of an observer does not decouple it*: the stuck
    thruster's torque is physical. ``G`` is the observer's own model when it reads input
    ``c`` (then ``r_f = W(C(zI - A + HC)⁻¹(B_c - H D_c) + D_c) f``), else the ``plant``
    reference model passed in; without one the entry is 1 (assumed: an unmodelled input is
    an unknown input that nothing decouples).
``"input_sensor"``
    The measurement of an input is wrong, the plant gets the right input. An observer that
    does not read ``u_c`` is exactly independent of it (this is what the generalised input
    scheme isolates); one that does responds iff its own ``G_{O,c} ≢ 0``.

``G_{O,c} ≡ 0`` is decided from its first ``n + 1`` Markov parameters ``D_{O,c}, C_O A^k B_c``
(``k < n``; by Cayley–Hamilton they vanish iff the transfer function does); their root sum
of squares is the entry's ``gain``, and an entry is set to 0 when its gain is at most
``rtol`` times the largest gain of the same fault. Exact structural zeros (a column the
observer does not read) are exactly 0. A structural signature cannot tell two faults at the
same entry point apart (``Thruster2Open`` / ``Thruster2Closed``): only magnitudes and signs in
the simulated signature can.

References
----------
J. Gertler, *Fault Detection and Diagnosis in Engineering Systems*, Marcel Dekker, 1998,
ch. 7–8 (structured residuals, isolability, Hamming-distance decisions).
J. Chen and R. J. Patton, *Robust Model-Based Fault Diagnosis for Dynamic Systems*, Kluwer,
1999, ch. 2 (fault-to-residual transfer, dedicated/generalised observer schemes).
S. Simani, C. Fantuzzi and R. J. Patton, *Model-based Fault Diagnosis in Dynamic Systems Using
Identification Techniques*, Springer, 2003, ch. 5 (fault signature, voting scheme).
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.evaluation import Band, outside
from mexfdi.errors import IsolationError
from mexfdi.residuals import indicators
from mexfdi.residuals.observer import Observer, ResidualBank

__all__ = [
    "FAULT_KINDS",
    "FaultEntryPoint",
    "IsolationError",
    "Signature",
    "fault_entry_point",
    "fault_entry_points",
    "read_lecture_signature",
    "simulated_signature",
    "structural_signature",
]

#: How a fault acts on its column (see the module docstring).
FAULT_KINDS = ("actuator", "input_sensor", "output")


# --------------------------------------------------------------------------------------------
# Fault entry points
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultEntryPoint:
    """A fault's entry point: the telemetry column it enters at, and how (``kind``).

    Attributes
    ----------
    name : str
        Fault name, e.g. ``"Thruster2Open"``.
    kind : {"actuator", "input_sensor", "output"}
    column : str
        Telemetry column the fault acts on, e.g. ``"thruster.t2"`` or ``"gyro.g1"``.
    """

    name: str
    kind: str
    column: str

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise IsolationError(
                f"{self.name}.kind: expected one of {FAULT_KINDS}, got {self.kind!r}"
            )


def fault_entry_point(
    name: str, *, thruster_column: str = "thruster.t{k}", gyro_column: str = "gyro.g{k}"
) -> FaultEntryPoint:
    """Entry point of a simulator fault name (``Thruster<k>(Open|Closed)``, ``Gyro<k>(…)``).

    Parameters
    ----------
    name : str
        Contract fault name (:data:`mexfdi.spacecraft.LECTURE_FAULTS` and the same grammar).
    thruster_column, gyro_column : str
        Column templates; ``{k}`` is the 1-based thruster or gyro number. Set
        ``thruster_column`` to the input column the models use for thruster ``k`` (e.g.
        ``"cpse.duration{k}"``).

    Returns
    -------
    FaultEntryPoint
        Thruster faults are ``"actuator"`` faults (the valve differs from the command, the
        telemetry shows the command); gyro faults are ``"output"`` faults.
    """
    from mexfdi.spacecraft.faults import Fault, FaultError

    try:
        f = Fault(name, 0.0)
    except FaultError as exc:
        raise IsolationError(f"faults: {exc}") from exc
    if f.component == "thruster":
        return FaultEntryPoint(name, "actuator", thruster_column.format(k=f.index + 1))
    return FaultEntryPoint(name, "output", gyro_column.format(k=f.index + 1))


def fault_entry_points(
    faults: Sequence[str | FaultEntryPoint], **kw: str
) -> tuple[FaultEntryPoint, ...]:
    """:func:`fault_entry_point` for every name (entry points pass through unchanged)."""
    return tuple(f if isinstance(f, FaultEntryPoint) else fault_entry_point(f, **kw)
                 for f in faults)


# --------------------------------------------------------------------------------------------
# Signatures
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Signature:
    """A fault signature matrix.

    Attributes
    ----------
    matrix : ndarray of int8, shape (faults, residuals)
        1 where the fault makes the residual respond.
    faults : tuple of str
    residuals : tuple of str
    gain : ndarray, shape (faults, residuals), optional
        Structural: the Markov-parameter gain of the fault → output path (NaN where assumed);
        simulated: the fraction of runs in which the residual left its band.
    why : tuple of tuple of str, optional
        Structural: the reason for each entry (for :func:`isolability_report`).
    columns : tuple of str, optional
        Entry-point column of each fault.
    """

    matrix: NDArray[np.int8]
    faults: tuple[str, ...]
    residuals: tuple[str, ...]
    gain: NDArray[np.float64] | None = None
    why: tuple[tuple[str, ...], ...] | None = None
    columns: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        M = np.asarray(self.matrix)
        if M.ndim != 2:
            raise IsolationError(f"signature: expected a 2-D matrix, got shape {M.shape}")
        if not np.isin(M, (0, 1)).all():
            bad = tuple(int(i) for i in np.argwhere(~np.isin(M, (0, 1)))[0])
            raise IsolationError(f"signature: entry {bad} is {M[bad]!r}, expected 0 or 1")
        M = M.astype(np.int8)
        M.setflags(write=False)
        object.__setattr__(self, "matrix", M)
        object.__setattr__(self, "faults", tuple(self.faults))
        object.__setattr__(self, "residuals", tuple(self.residuals))
        if len(self.faults) != M.shape[0] or len(self.residuals) != M.shape[1]:
            raise IsolationError(
                f"signature: {len(self.faults)} fault and {len(self.residuals)} residual names "
                f"for a matrix of shape {M.shape}"
            )

    def subset(self, indices: Sequence[int]) -> Signature:
        """Signature restricted to some residual columns."""
        ix = list(indices)
        return Signature(
            self.matrix[:, ix], self.faults, tuple(self.residuals[i] for i in ix),
            None if self.gain is None else self.gain[:, ix],
            None if self.why is None else tuple(tuple(w[i] for i in ix) for w in self.why),
            self.columns,
        )


def _markov_gain(A: NDArray[np.float64], b: NDArray[np.float64], C: NDArray[np.float64],
                 d: NDArray[np.float64]) -> float:
    """Root sum of squares of ``d, C b, C A b, …, C A^{n-1} b`` (zero iff the transfer is)."""
    total = float(np.sum(d**2))
    v = b.copy()
    for _ in range(A.shape[0]):
        total += float(np.sum((C @ v) ** 2))
        v = A @ v
    return float(np.sqrt(total))


def structural_signature(
    bank: ResidualBank,
    faults: Sequence[str | FaultEntryPoint],
    *,
    plant: Observer | None = None,
    rtol: float = 1e-9,
    **column_kw: str,
) -> Signature:
    """Fault signature from the model structure of a bank (see the module docstring).

    Parameters
    ----------
    bank : ResidualBank
        One scalar residual per observer.
    faults : sequence of str or FaultEntryPoint
        Fault names (mapped with :func:`fault_entry_point` and ``column_kw``) or entry points.
    plant : Observer, optional
        Reference model of the plant (e.g. the observer of the full model) used for an
        actuator fault on an input an observer does not read; it must read that input and
        all of the observer's outputs.
    rtol : float
        Entries whose gain is at most ``rtol`` × the largest gain of the same fault are 0.

    Returns
    -------
    Signature
        With ``gain`` (NaN where assumed), ``why`` and ``columns``.
    """
    points = fault_entry_points(faults, **column_kw)
    nf, nr = len(points), len(bank)
    gain = np.zeros((nf, nr))
    why = [["" for _ in range(nr)] for _ in range(nf)]
    for f, point in enumerate(points):
        for i, o in enumerate(bank.observers):
            g, reason = _structural_entry(o, point, plant)
            gain[f, i], why[f][i] = g, reason
    matrix = np.zeros((nf, nr), dtype=np.int8)
    for f in range(nf):
        finite = np.isfinite(gain[f])
        top = float(np.max(gain[f][finite])) if finite.any() else 0.0
        for i in range(nr):
            if not finite[i]:
                matrix[f, i] = 1
            elif gain[f, i] > rtol * top and gain[f, i] > 0.0:
                matrix[f, i] = 1
            elif gain[f, i] > 0.0:
                why[f][i] += f" (gain {gain[f, i]:.3g} <= rtol × {top:.3g})"
    return Signature(matrix, tuple(c.name for c in points), bank.labels, gain,
                     tuple(tuple(w) for w in why), tuple(c.column for c in points))


def _structural_entry(o: Observer, point: FaultEntryPoint,
                      plant: Observer | None) -> tuple[float, str]:
    c = point.column
    # An observer of a stuck-reading indicator reads the column it is computed from.
    outputs, inputs = ([p[0] if (p := indicators.parse(y)) else y for y in cols]
                       for cols in (o.outputs, o.inputs))
    if point.kind == "output":
        if c in outputs:
            return float(np.linalg.norm(o.W[:, outputs.index(c)])), f"reads output {c}"
        return 0.0, f"does not read output {c}"
    if c in inputs:
        k = inputs.index(c)
        g = _markov_gain(o.A, o.B[:, k], o.C, o.D[:, k])
        return g, f"own model: {c} → {', '.join(o.outputs)}"
    if point.kind == "input_sensor":
        return 0.0, f"does not read input {c}"
    # Actuator fault on an input this observer does not model: it is an unknown input here,
    # and its effect on the outputs comes from the plant.
    if plant is None:
        return float("nan"), f"assumed: {c} is an unknown input (no plant model given)"
    if c not in plant.inputs:
        raise IsolationError(f"plant.inputs: {c!r} (fault {point.name}) not among {plant.inputs}")
    missing = [y for y in o.outputs if y not in plant.outputs]
    if missing:
        raise IsolationError(f"plant.outputs: {missing[0]!r} (observer {o.name}) not among "
                             f"{plant.outputs}")
    rows = [plant.outputs.index(y) for y in o.outputs]
    k = plant.inputs.index(c)
    g = _markov_gain(plant.A, plant.B[:, k], plant.C[rows], plant.D[rows, k])
    return g, f"plant: unknown input {c} → {', '.join(o.outputs)}"


# --------------------------------------------------------------------------------------------
# Bands and the simulated signature
# --------------------------------------------------------------------------------------------


def simulated_signature(
    residuals_faulty: Mapping[str, ArrayLike],
    bands: Band,
    onset: int | Mapping[str, int],
    *,
    residual_names: Sequence[str] | None = None,
    min_fraction: float = 0.5,
) -> Signature:
    """Fault signature from faulty residuals: which residuals leave their band after onset.

    Parameters
    ----------
    residuals_faulty : mapping of fault name to array, shape (runs, samples, k) or (samples, k)
        Scalar residuals of the faulty records (e.g.
        :func:`mexfdi.residuals.generation.residual_norms`, or the signed residuals of
        single-output observers).
    bands : Band
        Fault-free band per residual (:func:`mexfdi.detection.evaluation.th_band`,
        :func:`mexfdi.detection.evaluation.sigma_band`).
    onset : int or mapping of fault name to int
        First faulty sample index (one for all faults or one per fault).
    residual_names : sequence of str, optional
        Default ``r1 … rk``.
    min_fraction : float
        Entry is 1 when the residual leaves its band at or after the onset in at least this
        fraction of the runs.

    Returns
    -------
    Signature
        ``gain`` holds the fraction of runs.
    """
    if not 0 < min_fraction <= 1:
        raise IsolationError(f"min_fraction: must be in (0, 1], got {min_fraction!r}")
    names = list(residuals_faulty)
    if not names:
        raise IsolationError("residuals_faulty: no fault given")
    k = bands.lower.size
    rows, fracs = [], []
    for f in names:
        ra = np.asarray(residuals_faulty[f], dtype=np.float64)
        ra = ra[None] if ra.ndim == 2 else ra
        if ra.ndim != 3 or ra.shape[2] != k:
            raise IsolationError(
                f"residuals_faulty[{f!r}]: expected (runs, samples, {k}), got {ra.shape}"
            )
        t0 = onset[f] if isinstance(onset, Mapping) else onset
        if not 0 <= int(t0) < ra.shape[1]:
            raise IsolationError(f"onset[{f!r}]: {t0} outside 0..{ra.shape[1] - 1}")
        fired = outside(ra[:, int(t0):], bands.lower, bands.upper).any(axis=1)  # (runs, k)
        frac = fired.mean(axis=0)
        fracs.append(frac)
        rows.append(frac >= min_fraction)
    labels = tuple(residual_names) if residual_names is not None else tuple(
        f"r{i + 1}" for i in range(k))
    return Signature(np.array(rows, dtype=np.int8), tuple(names), labels, np.array(fracs))



# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


def _fault_key(name: str) -> str:
    # "Thruster 2 Open" and "Gyro 1 Const." -> contract names "Thruster2Open", "Gyro1Const".
    return re.sub(r"[^0-9A-Za-z]", "", name)


def _read_tsv(path: str | os.PathLike[str]) -> tuple[list[str], list[dict[str, str]]]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise IsolationError(f"lecture_tsv: cannot read {p} ({exc})") from exc
    reader = csv.DictReader(io.StringIO(text), delimiter="\t")
    head = list(reader.fieldnames or [])
    if "fault_case" not in head:
        raise IsolationError(f"lecture_tsv: {p} has no 'fault_case' column (columns {head})")
    return head, list(reader)


def read_lecture_signature(path: str | os.PathLike[str]) -> Signature:
    """Signature matrix of a lecture table (``workflow/lecture/signature_thruster_*res.tsv``).

    Fault names are normalised to the contract names (``Thruster2Open``); residual columns
    are those named ``r<digits>``.
    """
    head, rows = _read_tsv(path)
    res = [h for h in head if re.fullmatch(r"r\d+", h)]
    try:
        M = np.array([[int(row[c]) for c in res] for row in rows], dtype=np.int8)
    except (TypeError, ValueError) as exc:
        raise IsolationError(f"lecture_tsv: {path}: non-0/1 residual entry ({exc})") from exc
    return Signature(M, tuple(_fault_key(r["fault_case"]) for r in rows), tuple(res))
