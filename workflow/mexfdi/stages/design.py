"""The ``design`` stage: residual banks from the selected models, fault signatures, the
residual set that isolates, and the isolability report.

One detector per fault family, as in the lecture's tables: ``thruster`` (faults on the
inputs) and ``gyro`` (faults on the outputs). A bank is either the selected model's own
observer (``full``: one observer, one residual component per output) or a structured bank
re-identified with the selected model's method and order on the identification data:
``dos`` (observer i reads output i only) or ``gos`` (observer i reads every output but i).
A detector may add hardware-redundancy residuals (``redundancy``: pairs of co-aligned
sensor channels, :func:`mexfdi.residuals.structured.redundancy_observer`) beside the model's, on the
readings and on their stuck-reading indicators (``redundancy_indicators``,
:mod:`mexfdi.residuals.indicators`).

The simulated signature comes from held-out tuning runs (the ``tune`` scenario's seeds, never
the campaign's) with each fault at ``design.onset_s``: a directional residual responds to a
fault when it leaves its fault-free ``th`` band after the onset in at least
``design.min_fraction`` of the runs.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mexfdi import signals, telemetry, tsv
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import Study
from mexfdi.detection import evaluation as ev
from mexfdi.detection import isolation as iso
from mexfdi.detection import signatures as sig
from mexfdi.detection.detector import Detector
from mexfdi.detection.directional import directional_labels
from mexfdi.errors import ConfigError
from mexfdi.fileio import write_text
from mexfdi.files import telemetry as telemetry_files
from mexfdi.ident import StateSpaceModel, arx, n4sid, pem
from mexfdi.ident.errors import ModelFileError
from mexfdi.residuals import indicators
from mexfdi.residuals.bankfile import save_bank
from mexfdi.residuals.generation import residuals
from mexfdi.residuals.observer import Observer, ResidualBank
from mexfdi.residuals.structured import identify_bank, redundancy_observer
from mexfdi.residuals.whitening import whiten_bank
from mexfdi.spacecraft import Fault
from mexfdi.spacecraft.faults import reading_twins

log = logging.getLogger(__name__)

#: Identification methods a design model can come from (``ident.models[].method``).
MODEL_METHODS = ("arx", "eiv", "n4sid", "pem")


def load_model(path: str | os.PathLike[str], ts: float, name: str | None = None
               ) -> StateSpaceModel:
    """A selected model file, checked as a design input.

    Beyond :meth:`StateSpaceModel.load` (arrays, shapes, finiteness): the ``meta`` fields the
    design reads (``inputs`` and ``outputs``: catalogue columns, one per column of ``B`` and
    row of ``C``; ``method``; ``order`` >= 1; ``u_mean`` and ``y_mean`` of matching lengths),
    the sample time equal to the config's and a convergent one-step predictor,
    ``ρ(A − HC) < 1`` (the residual generator is that predictor; an unstable one gives
    residuals that grow without a fault).

    Parameters
    ----------
    path : path-like
        ``results/models/<name>.npz``.
    ts : float
        The config's sample time, s.
    name : str, optional
        The model set the file must be of (``meta.name``): a swapped file stops here.

    Raises
    ------
    ModelFileError
        The message names the file, the field and the value.
    """
    m = StateSpaceModel.load(path)
    meta = m.meta
    n_in, n_out = m.B.shape[1], m.C.shape[0]
    for key, size in (("inputs", n_in), ("outputs", n_out)):
        cols = meta.get(key)
        if not (isinstance(cols, list) and all(isinstance(c, str) for c in cols)):
            raise ModelFileError(f"{path}: field 'meta.{key}' is {cols!r}, expected a list of "
                                 "telemetry columns")
        if len(cols) != size:
            raise ModelFileError(f"{path}: field 'meta.{key}' has {len(cols)} columns, the "
                                 f"model's matrices {size}")
        unknown = [c for c in cols if c not in signals.COLUMNS]
        if unknown:
            raise ModelFileError(f"{path}: field 'meta.{key}': unknown column {unknown[0]!r}")
    for key, size in (("u_mean", n_in), ("y_mean", n_out)):
        v = meta.get(key)
        ok = isinstance(v, list) and len(v) == size and all(
            isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x) for x in v)
        if not ok:
            raise ModelFileError(f"{path}: field 'meta.{key}' is {str(v)[:60]!r}, expected "
                                 f"{size} finite numbers")
    if meta.get("method") not in MODEL_METHODS:
        raise ModelFileError(f"{path}: field 'meta.method' is {meta.get('method')!r}, expected "
                             f"one of {MODEL_METHODS}")
    order = meta.get("order")
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ModelFileError(f"{path}: field 'meta.order' is {order!r}, expected an integer >= 1")
    if not math.isclose(m.ts, ts, rel_tol=1e-9):
        raise ModelFileError(f"{path}: field 'ts' is {m.ts!r} s, the config's ts is {ts!r} s")
    rho = float(np.max(np.abs(np.linalg.eigvals(m.A - m.H @ m.C)))) if m.A.size else 0.0
    if not rho < 1.0:
        raise ModelFileError(f"{path}: fields 'A', 'H', 'C': predictor spectral radius "
                             f"ρ(A − HC) = {rho:.6g} >= 1 (unstable observer)")
    if name is not None and meta.get("name") != name:
        raise ModelFileError(f"{path}: field 'meta.name' is {meta.get('name')!r}, expected "
                             f"{name!r} (a file of another model set: rerun the models stage)")
    return m


def identifier(method: str, ts: float) -> Callable[[np.ndarray, np.ndarray, int], Any]:
    """The identification callable of a model method, for structured banks."""
    if method == "arx":
        return lambda u, y, n: arx(u, y, n, ts=ts).to_statespace_model()
    # The models stage's subspace options (stages/models.py), so a structured bank's models
    # are fitted as the order sweep's are.
    def subspace(u: np.ndarray, y: np.ndarray, n: int) -> StateSpaceModel:
        return n4sid(u, y, n, ts=ts, weighting="N4SID", feedthrough=False, unstable="ignore")

    if method == "pem":
        return lambda u, y, n: pem(u, y, subspace(u, y, n), max_iter=5)
    # n4sid, and eiv (whose predictor is not the point of an EIV model): subspace
    return subspace


def build_bank(
    spec: Mapping[str, Any],
    model: StateSpaceModel,
    ident: telemetry.Telemetry,
    tune: telemetry.Telemetry,
    ts: float,
    burn_in: int,
    weighting: str,
) -> ResidualBank:
    """The residual bank of one detector (see the module docstring for the schemes)."""
    ins = tuple(model.meta["inputs"])
    # Groups ("gyro") expand to their columns, as in the model's own outputs.
    outs = tuple(signals.columns(spec.get("outputs") or model.meta["outputs"]))
    scheme = spec["scheme"]
    if scheme == "full":
        if outs != tuple(model.meta["outputs"]):
            raise ValueError(
                f"design.detectors.{spec['name']}.outputs: a 'full' bank uses the model's "
                f"outputs {list(model.meta['outputs'])}, got {list(outs)}"
            )
        bank = ResidualBank((Observer.from_model(model, name="r1"),), "full")
    else:
        subsets = (
            [(ins, (o,)) for o in outs]
            if scheme == "dos"
            else [(ins, tuple(x for x in outs if x != o)) for o in outs]
        )
        bank = identify_bank(
            identifier(model.meta["method"], ts), ident, None, subsets, int(model.meta["order"])
        )
        bank = ResidualBank(bank.observers, scheme)
    if weighting == "whiten":
        bank = whiten_bank(bank, tune, burn_in=burn_in)
    pairs = spec.get("redundancy") or []
    if pairs:
        # Hardware redundancy beside the model's residuals: one observer per co-aligned pair
        # and weighting window (a short one sees a step at once, a long one tells a ramp from
        # an oscillation).
        windows = [float(w) for w in spec.get("redundancy_windows_s", [2.0])]
        extra = [redundancy_observer(a, b, w, ts, f"d{i}_{w:g}s")
                 for w in windows for i, (a, b) in enumerate(pairs, 1)]
        # The same difference of each pair's stuck-reading indicators: a frozen or dead
        # channel stops moving where a drifting one does not (mexfdi.residuals.indicators).
        extra += [redundancy_observer(indicators.column(a, k), indicators.column(b, k), w, ts,
                                      f"d{i}{k}_{w:g}s")
                  for k in spec.get("redundancy_indicators", [])
                  for w in windows for i, (a, b) in enumerate(pairs, 1)]
        bank = ResidualBank((*bank.observers, *extra), f"{bank.scheme}+redundancy")
    return bank


@dataclass(frozen=True)
class Design:
    """Everything the design stage decides for one detector."""

    detector: Detector
    structural: sig.Signature
    simulated: sig.Signature
    choice: iso.ResidualSet
    band: ev.Band
    identical: tuple[tuple[str, str, int, int], ...] = ()


def identical_readings(
    faults: Sequence[str], data: Mapping[str, np.ndarray], onset: int
) -> tuple[tuple[str, str, int, int], ...]:
    """Faulty runs that read exactly as another fault of the detector: a sensor frozen at its
    reading at the onset (``Const``) whose reading there was exactly 0 gives, bit for bit, the
    telemetry of the same sensor reading 0 (``Null``), so no residual can tell them apart.

    Parameters
    ----------
    faults : sequence of str
    data : mapping fault → ndarray, shape (runs, samples, signals)
        Telemetry of each fault's runs (catalogue order), onset at sample ``onset``.
    onset : int

    Returns
    -------
    tuple of (const, null, runs, of)
        For every ``Gyro<k>Const`` of ``faults`` whose ``Gyro<k>Null`` is there too: the
        runs of the first whose frozen reading is exactly 0, out of ``of``.
    """
    out = []
    for twin in reading_twins(faults):
        frozen = data[twin.const][:, onset, signals.index(twin.channel)]
        out.append((twin.const, twin.null, int(np.sum(frozen == 0.0)), int(frozen.size)))
    return tuple(out)


def design_detector(
    study: Study,
    spec: Mapping[str, Any],
    model: StateSpaceModel,
    ident: telemetry.Telemetry,
    tune: telemetry.Telemetry,
) -> Design:
    """Build the bank, simulate the faulty tuning runs, derive the signatures and choose.

    Parameters
    ----------
    study : Study
        The ``design`` section and the simulator.
    spec : mapping
        One entry of ``design.detectors``.
    model : StateSpaceModel
        The selected model named by ``spec["model"]``.
    ident, tune : Telemetry
        Identification data (structured banks are identified on it) and fault-free tuning
        data (bands and whitening).
    """
    dc, ts = study.cfg["design"], study.ts
    burn_in = round(float(dc["burn_in_s"]) / ts)
    bank = build_bank(spec, model, ident, tune, ts, burn_in, dc["weighting"])
    r_ff = residuals(bank, tune)
    band = ev.th_band(r_ff[:, burn_in:], float(dc["th"]))
    faults = list(spec["faults"])
    onset = Fault(faults[0], float(dc["onset_s"])).onset_sample(ts)
    runs = range(int(dc["runs"]))
    runs_of = {f: simulate_scenario(study, "tune", Fault(f, dc["onset_s"]), runs) for f in faults}
    faulty = {f: residuals(bank, tel, directional=True) for f, tel in runs_of.items()}
    simulated = sig.simulated_signature(
        faulty, band.directional(), onset,
        residual_names=directional_labels(bank.component_labels),
        min_fraction=float(dc["min_fraction"]),
    )
    choice = iso.choose_residual_set(simulated)
    column = (
        "thruster.t{k}"
        if any(c.startswith("thruster.") for c in bank.columns)
        else ("cpse.duration{k}")
    )
    structural = sig.structural_signature(bank, faults, thruster_column=column)
    detector = Detector(
        name=spec["name"], bank=bank, faults=tuple(faults), selected=choice.indices,
        signature=choice.signature.matrix, residual_names=choice.signature.residuals,
        window=round(float(dc["window_s"]) / ts), burn_in=burn_in, isolation=dc["isolation"],
    )
    same = identical_readings(faults, {f: tel.data for f, tel in runs_of.items()}, onset)
    return Design(detector, structural, simulated, choice, band, same)


#: Columns of ``design/signatures.tsv``: one row per (detector, source, fault, residual).
SIGNATURE_COLUMNS = ("detector", "source", "fault_case", "residual", "responds")


def signatures_tsv(designs: Sequence[Design], lecture: Mapping[str, str | None]) -> str:
    """Every detector's fault signatures as one long table (:data:`SIGNATURE_COLUMNS`): the
    structural and the simulated signature, and the lecture's where ``lecture`` names its
    TSV for the detector; ``responds`` is 1 where the residual responds to the fault."""
    rows = []
    for d in designs:
        name = d.detector.name
        path = lecture.get(name)
        sources = [("structural", d.structural), ("simulated", d.simulated),
                   ("lecture", sig.read_lecture_signature(path) if path else None)]
        for source, signature in sources:
            if signature is None:
                continue
            for i, fault in enumerate(signature.faults):
                rows += [{"detector": name, "source": source, "fault_case": fault,
                          "residual": r, "responds": int(signature.matrix[i, j])}
                         for j, r in enumerate(signature.residuals)]
    return tsv.to_text(rows, SIGNATURE_COLUMNS, lambda v, _c: str(v))


def isolability_md(designs: Sequence[Design]) -> str:
    """The isolability report of every detector, structural and simulated, and the choice."""
    parts = ["# Isolability\n"]
    for d in designs:
        det = d.detector
        parts.append(f"## Detector `{det.name}` ({det.bank.scheme} bank, "
                     f"{len(det.bank.observers)} observer(s))\n")
        parts.append(iso.isolability_report(d.structural, title="From the model structure"))
        parts.append(iso.isolability_report(d.simulated, title="From the simulated tuning runs"))
        ch = d.choice
        names = ", ".join(ch.signature.residuals)
        parts.append(
            f"### Chosen residual set\n\n{len(ch.indices)} directional residual(s): {names} "
            f"({ch.search} search). Every fault isolable: {'yes' if ch.isolable else 'no'}; "
            f"minimum Hamming distance between rows: {ch.min_distance}.\n"
        )
        if ch.non_isolable_pairs:
            parts.append("Pairs that the chosen set cannot tell apart: " + "; ".join(
                f"{a} / {b}" for a, b in ch.non_isolable_pairs) + ".\n")
        if ch.undetectable:
            parts.append("Faults no chosen residual responds to: " + ", ".join(ch.undetectable)
                         + ".\n")
        for const, null, k, n in d.identical:
            parts.append(
                f"### Runs no residual can tell apart\n\n**{const}** read exactly as "
                f"**{null}** in {k} of the {n} faulty tuning runs: the reading frozen at the "
                "onset was exactly 0 (a quantised sensor), and from then on the telemetry is "
                f"bit for bit that of {null}. In such a run either decision is a guess, so "
                f"{const}'s correct isolation cannot be expected above the share of runs "
                f"frozen elsewhere ({1 - k / n:.2f} here, without giving up {null}'s).\n"
            )
    return "\n".join(parts)


def write_design(study: Study, ident_path: str, tune_path: str,
                 model_paths: Sequence[str], lecture_dir: str | None, out: Path) -> None:
    """The design stage: ``{detector}_bank.npz`` and ``{detector}.json`` of every configured
    detector from its selected model (one of ``model_paths``, named by its file stem),
    ``signatures.tsv`` (beside the lecture's thruster signature where ``lecture_dir`` has it)
    and ``isolability.md``, into ``out``.

    Raises
    ------
    ConfigError
        A detector's model is not among ``model_paths``.
    """
    ts, n = study.ts, study.n_samples
    ident = telemetry_files.read(ident_path, ts=ts, n_samples=n,
                                 expect=study.telemetry_metadata("ident"))
    tune = telemetry_files.read(tune_path, ts=ts, n_samples=n,
                                expect=study.telemetry_metadata("tune"))
    models = {Path(p).stem: p for p in model_paths}
    designs = []
    for spec in study.cfg["design"]["detectors"]:
        if spec["model"] not in models:
            raise ConfigError(f"config key 'design.detectors': model {spec['model']!r} not "
                              "among the inputs")
        d = design_detector(study, spec, load_model(models[spec["model"]], ts, spec["model"]),
                            ident, tune)
        save_bank(d.detector.bank, out / f"{spec['name']}_bank.npz")
        d.detector.save(out / f"{spec['name']}.json", f"{spec['name']}_bank.npz")
        log.info("%s: residuals %s, isolable %s", spec["name"],
                 ", ".join(d.choice.signature.residuals), d.choice.isolable)
        designs.append(d)
    thruster = Path(lecture_dir) / "signature_thruster_3res.tsv" if lecture_dir else None
    lecture = {"thruster": str(thruster) if thruster and thruster.exists() else None}
    write_text(out / "signatures.tsv", signatures_tsv(designs, lecture))
    write_text(out / "isolability.md", isolability_md(designs))
