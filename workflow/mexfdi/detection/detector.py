"""A detector: a residual bank, the directional residuals it selects and their fault
signature, as the design stage writes it and every later stage reads it (``detectors/
{name}.json`` beside its bank's ``.npz``). The judging of its residuals under a setting is
:mod:`mexfdi.detection.judging`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi.detection import isolation as iso
from mexfdi.detection.adaptive import activity
from mexfdi.errors import DetectorError
from mexfdi.fileio import write_text
from mexfdi.residuals.bankfile import load_bank
from mexfdi.residuals.generation import Checkpoints, residual_checkpoints, residuals
from mexfdi.residuals.observer import ResidualBank
from mexfdi.spacecraft.faults import Fault, FaultError

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Detector:
    """A residual bank with its selected directional residuals and their signature.

    Attributes
    ----------
    name : str
        ``thruster`` or ``gyro`` (one detector per fault family, as in the lecture's tables).
    bank : ResidualBank
    faults : tuple of str
        Rows of ``signature``.
    selected : tuple of int
        Indices into the directional residuals of the bank.
    signature : ndarray of int8, shape (faults, len(selected))
    residual_names : tuple of str
        Names of the selected directional residuals.
    window : int
        Samples of symptom memory.
    burn_in : int
        Samples ignored at the start of a run (observer transient).
    isolation : {"signature", "voting"}
        Signature matching on the symptom memory, or the lecture's voting scheme: the
        selected residual with the largest windowed ``Σ (r/threshold)²`` names the fault.
    """

    name: str
    bank: ResidualBank
    faults: tuple[str, ...]
    selected: tuple[int, ...]
    signature: NDArray[np.int8]
    residual_names: tuple[str, ...]
    window: int
    burn_in: int
    isolation: str = "signature"

    def __post_init__(self) -> None:
        if self.isolation not in iso.ISOLATION_METHODS:
            raise DetectorError(
                f"isolation: expected one of {iso.ISOLATION_METHODS}, got {self.isolation!r}"
            )

    @cached_property
    def signature_table(self) -> NDArray[np.int64] | None:
        """The decision of signature isolation for every alarm pattern of the selected
        residuals (:func:`mexfdi.detection.isolation.signature_table`), None under voting or beyond
        the table's residuals; built once, since every setting of every cell reads it."""
        return iso.signature_table(self.signature) if self.isolation == "signature" else None

    def voting_map(self) -> NDArray[np.int64]:
        """Fault decided when selected residual ``j`` wins the vote: the most specific fault
        whose signature has residual ``j`` (fewest other symptoms), −1 if none has it."""
        sig = self.signature.astype(np.int64)
        weight = np.where(sig == 1, sig.sum(axis=1, keepdims=True), np.iinfo(np.int64).max)
        return np.where(sig.any(axis=0), np.argmin(weight, axis=0), -1).astype(np.int64)

    def channels(self, data: Any, columns: Sequence[str] | None = None, n_valid: Any = None) -> Arr:
        """All directional residuals, (runs, samples, 2·components)."""
        return residuals(self.bank, data, columns, n_valid, directional=True)

    def channel_checkpoints(self, data: Any, save_at: Sequence[int]) -> Checkpoints:
        """:meth:`channels` of fault-free telemetry, the observers' states saved before the
        samples ``save_at`` (:func:`mexfdi.residuals.generation.residual_checkpoints`)."""
        return residual_checkpoints(self.bank, data, save_at, directional=True)

    def activity(self, data: Any, window: int) -> Arr:
        """Input activity of the bank's inputs over ``window`` samples, (runs, samples).

        ``data`` is a :class:`mexfdi.telemetry.Telemetry`; see
        :func:`mexfdi.detection.adaptive.activity`.
        """
        from mexfdi import signals

        cols = [signals.index(c) for c in self.bank.observers[0].inputs]
        return activity(data.data[..., cols], window)

    def save(self, path: str | os.PathLike[str], bank_path: str) -> None:
        """Write the detector description as JSON (the bank is its own ``.npz``)."""
        doc = {
            "format": "mexfdi.detector/1",
            "name": self.name,
            "bank": bank_path,
            "faults": list(self.faults),
            "selected": list(self.selected),
            "signature": self.signature.tolist(),
            "residual_names": list(self.residual_names),
            "window": self.window,
            "burn_in": self.burn_in,
            "isolation": self.isolation,
        }
        write_text(path, json.dumps(doc, indent=1))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Detector:
        """Read a detector JSON and its bank (path relative to the JSON's folder or absolute).

        Raises
        ------
        DetectorError
            Unreadable file, a field missing or of the wrong type, an unknown or repeated
            fault name, ``selected`` outside the bank's directional residuals, ``window`` < 1,
            ``burn_in`` < 0, a signature not of 0/1 of shape (faults, selected); the message
            names the file, the field and the value. The bank's own errors
            (:class:`~mexfdi.residuals.bankfile.ResidualFileError`) pass through.
        """
        doc = _read_detector_file(path)
        where = f"{path}: field"
        if not isinstance(doc["name"], str) or not doc["name"]:
            raise DetectorError(f"{where} 'name' is {doc['name']!r}, expected a non-empty string")
        if not isinstance(doc["bank"], str):
            raise DetectorError(f"{where} 'bank' is {doc['bank']!r}, expected a file name")
        faults = doc["faults"]
        if not (isinstance(faults, list) and faults and all(isinstance(f, str) for f in faults)):
            raise DetectorError(f"{where} 'faults' is {repr(faults)[:60]}, expected fault names")
        for f in faults:
            try:
                Fault(f, 0.0)
            except FaultError as exc:
                raise DetectorError(f"{where} 'faults': {exc}") from exc
        if len(set(faults)) != len(faults):
            raise DetectorError(f"{where} 'faults' repeats a fault: {faults}")
        bank_path = Path(doc["bank"])
        if not bank_path.is_absolute():
            bank_path = Path(path).parent / bank_path
        bank = load_bank(bank_path)
        selected = _ints(where, "selected", doc["selected"], 0, 2 * bank.n_components)
        window = _ints(where, "window", doc["window"], 1)[0]
        burn_in = _ints(where, "burn_in", doc["burn_in"], 0)[0]
        if isinstance(doc["window"], list) or isinstance(doc["burn_in"], list):
            raise DetectorError(f"{where} 'window' and 'burn_in' must be single integers")
        names = doc["residual_names"]
        if not (isinstance(names, list) and len(names) == len(selected)
                and all(isinstance(x, str) for x in names)):
            raise DetectorError(f"{where} 'residual_names' is {repr(names)[:60]}, expected "
                                f"{len(selected)} names (one per selected residual)")
        sig = _signature(where, doc["signature"], (len(faults), len(selected)))
        isolation = doc.get("isolation", "signature")
        if isolation not in iso.ISOLATION_METHODS:
            raise DetectorError(f"{where} 'isolation' is {isolation!r}, expected one of "
                                f"{iso.ISOLATION_METHODS}")
        return cls(doc["name"], bank, tuple(faults), tuple(selected), sig, tuple(names),
                   window, burn_in, isolation)


def _read_detector_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A detector file's object, with every required field present and its format checked."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DetectorError(f"{path}: cannot read detector file: {exc}") from exc
    if not isinstance(doc, dict):
        raise DetectorError(f"{path}: expected a JSON object, got {str(doc)[:60]!r}")
    for key in ("format", "name", "bank", "faults", "selected", "signature", "window",
                "burn_in", "residual_names"):
        if key not in doc:
            raise DetectorError(f"{path}: field {key!r} is missing")
    if doc["format"] != "mexfdi.detector/1":
        raise DetectorError(f"{path}: field 'format' is {doc['format']!r}")
    return doc


def _ints(where: str, key: str, v: Any, lo: int, hi: int | None = None) -> list[int]:
    """Field ``key`` of value ``v``: an integer or a list of integers in ``[lo, hi)``, as a
    list."""
    items = v if isinstance(v, list) else [v]
    if not items or not all(
        isinstance(x, int) and not isinstance(x, bool) and x >= lo
        and (hi is None or x < hi) for x in items
    ):
        rng = f"{lo}..{hi - 1}" if hi is not None else f">= {lo}"
        raise DetectorError(f"{where} {key!r} is {repr(v)[:60]}, expected integers {rng}")
    return items


def _signature(where: str, raw: Any, shape: tuple[int, int]) -> NDArray[np.int8]:
    """The ``signature`` field: rows of 0/1, shape (faults, selected residuals)."""
    if not (isinstance(raw, list) and all(isinstance(r, list) and all(
            x in (0, 1) and not isinstance(x, float) for x in r) for r in raw)):
        raise DetectorError(f"{where} 'signature' is {repr(raw)[:60]}, expected rows of 0/1")
    try:
        sig = np.asarray(raw, dtype=np.int8)
    except ValueError as exc:
        raise DetectorError(f"{where} 'signature': rows of unequal length ({exc})") from exc
    if sig.shape != shape:
        raise DetectorError(f"{where} 'signature' has shape {sig.shape}, expected {shape}")
    return sig


def load_configured(cfg: Mapping[str, Any], path: str | os.PathLike[str]) -> Detector:
    """A detector file, checked against the config's detector of the same name (its faults,
    so no campaign fault is silently left unjudged).

    Raises
    ------
    DetectorError
        :meth:`Detector.load`'s, a name not among ``design.detectors``, or faults other than
        the config's detector's.
    """
    det = Detector.load(path)
    specs = {d["name"]: d for d in cfg["design"]["detectors"]}
    if det.name not in specs:
        raise DetectorError(f"{path}: field 'name' is {det.name!r}, not a detector of the config "
                            f"({', '.join(specs)})")
    want = tuple(specs[det.name]["faults"])
    if det.faults != want:
        raise DetectorError(f"{path}: field 'faults' is {list(det.faults)}, the config's "
                            f"design.detectors {det.name!r} has {list(want)}")
    return det
