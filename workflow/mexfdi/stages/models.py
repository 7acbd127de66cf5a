"""The ``models`` stage: order sweeps on telemetry, selection, the lecture's VAF table.

For each model set of the config (method, input signals, output signals) the models of every
order are fitted on the identification dataset and scored on it and on the validation
dataset; the order is then chosen by :func:`~mexfdi.ident.metrics.select_order` on a
validation one-step-prediction score (PPCRE by default, or VAF).

Why one-step prediction: the identified innovation model *is* the residual generator, whose
output error is the one-step prediction error, so its VAF is the figure of merit of the
detector. Free-run simulation VAF is reported too, but the attitude plant contains rigid-body
integrators (rate = ∫ torque / J), so a free run of any model drifts and that VAF is not a
usable selection criterion.

Signals are mean-removed with the identification means before fitting; the means are stored
with the model (``meta["u_mean"]``, ``meta["y_mean"]``) so residual generators apply the same
offsets. Inputs constant over the identification record (a thruster never fired) cannot be
identified and are dropped; the kept columns are stored in ``meta["inputs"]``.
"""

from __future__ import annotations

import csv
import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi import signals, telemetry, tsv
from mexfdi.config import Study
from mexfdi.errors import ConfigError
from mexfdi.fileio import write_text
from mexfdi.files import htmltable
from mexfdi.files import telemetry as telemetry_files
from mexfdi.ident.equation_error import ArxModel, arx_sweep
from mexfdi.ident.errors import IdentificationError, SweepFileError
from mexfdi.ident.errors_in_variables import frisch
from mexfdi.ident.metrics import aic, fpe, ppcre, select_order, vaf
from mexfdi.ident.model import StateSpaceModel
from mexfdi.ident.prediction_error import pem
from mexfdi.ident.subspace import n4sid_sweep

log = logging.getLogger(__name__)

#: The lecture's names of the signal groups (``vaf_order_selection.tsv``).
LECTURE_LABELS = {
    "cpse": "CPSE Commands",
    "thruster": "Thrusters On/Off",
    "gyro": "Gyro Measurements",
    "quaternion": "Measured Quaternions",
    "torque": "Torques",
    "attitude": "Attitude",
}
#: Method → the lecture's model type.
TYPES = {"arx": "ARX", "eiv": "EIV", "n4sid": "SS", "pem": "SS"}
#: Columns of the order-sweep table, in order.
SWEEP_COLUMNS = (
    "model", "method", "type", "inputs", "outputs", "order", "n_params",
    "vaf_pred_ident_pct", "vaf_pred_valid_pct", "vaf_sim_ident_pct", "vaf_sim_valid_pct",
    "ppcre_valid_pct", "aic_ident", "fpe_ident", "singular_value", "selected",
)
#: Columns of the lecture-style table: the lecture's six, then ours.
VAF_COLUMNS = (
    "type", "inputs", "outputs", "order", "vaf_ident_pct", "vaf_valid_pct",
    "model", "method", "vaf_sim_valid_pct", "ppcre_valid_pct",
)


@dataclass(frozen=True)
class ModelSpec:
    """One model set of the config.

    Attributes
    ----------
    name : str
        File stem of the selected model (``results/models/{name}.npz``).
    method : {"arx", "eiv", "n4sid", "pem"}
    inputs, outputs : tuple of str
        Telemetry groups (``"thruster"``) or columns (``"cpse.duration1"``).
    exclude : tuple of str
        Columns removed from the inputs (e.g. ``cpse.mode``).
    """

    name: str
    method: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    exclude: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, entry: Mapping[str, Any]) -> ModelSpec:
        def as_tuple(v: Any) -> tuple[str, ...]:
            return (v,) if isinstance(v, str) else tuple(v)

        return cls(
            name=entry["name"],
            method=entry["method"],
            inputs=as_tuple(entry["inputs"]),
            outputs=as_tuple(entry["outputs"]),
            exclude=as_tuple(entry.get("exclude", ())),
        )

    @property
    def label_inputs(self) -> str:
        return " + ".join(LECTURE_LABELS.get(g, g) for g in self.inputs)

    @property
    def label_outputs(self) -> str:
        return " + ".join(LECTURE_LABELS.get(g, g) for g in self.outputs)


@dataclass(frozen=True)
class Record:
    """Mean-removed input–output arrays of run 0 of a dataset.

    ``u`` (samples, inputs) and ``y`` (samples, outputs) in telemetry units, minus the
    identification means ``u_mean``, ``y_mean``; ``inputs``/``outputs`` their columns.
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    u_mean: NDArray[np.float64]
    y_mean: NDArray[np.float64]


def records(
    spec: ModelSpec, ident: telemetry.Telemetry, valid: telemetry.Telemetry
) -> tuple[Record, Record]:
    """Identification and validation records of a model set (run 0, valid samples)."""
    cols_u = signals.columns(spec.inputs, spec.exclude)
    cols_y = signals.columns(spec.outputs)

    def take(t: telemetry.Telemetry, cols: Sequence[str]) -> NDArray[np.float64]:
        return t.data[0, : t.n_valid[0], [signals.index(c) for c in cols]].T

    u_id, y_id = take(ident, cols_u), take(ident, cols_y)
    keep = np.std(u_id, axis=0) > 0.0
    if not keep.any():
        raise IdentificationError(
            f"model {spec.name!r}: every input of {spec.inputs} is constant in the "
            "identification data"
        )
    cols_u = [c for c, k in zip(cols_u, keep, strict=True) if k]
    u_id = u_id[:, keep]
    mu, my = u_id.mean(axis=0), y_id.mean(axis=0)
    u_va, y_va = take(valid, cols_u), take(valid, cols_y)
    make = lambda u, y: Record(u - mu, y - my, tuple(cols_u), tuple(cols_y), mu, my)  # noqa: E731
    return make(u_id, y_id), make(u_va, y_va)


@dataclass(frozen=True)
class SweepResult:
    """Scores of every order of one model set, and the selected model.

    ``rows``: one dict per order with :data:`SWEEP_COLUMNS`; ``singular_values``: (k,) for
    subspace methods, else empty; ``selected``: the chosen order; ``model``: the chosen model
    as a state-space model carrying its signal columns and offsets in ``meta``.
    """

    rows: tuple[dict[str, Any], ...]
    singular_values: NDArray[np.float64]
    selected: int
    model: StateSpaceModel


def _scores(m: StateSpaceModel | ArxModel, rec: Record, skip: int) -> tuple[float, float]:
    if isinstance(m, StateSpaceModel):
        yp = m.predict(rec.u, rec.y, m.estimate_initial_state(rec.u, rec.y, mode="predict"))
        with np.errstate(all="ignore"):
            ys = m.simulate(rec.u, m.estimate_initial_state(rec.u, rec.y, mode="simulate"))
    else:
        yp = m.predict(rec.u, rec.y)
        with np.errstate(all="ignore"):
            ys = m.simulate(rec.u)
    sl = slice(skip, None)
    with np.errstate(all="ignore"):
        sim = float(np.mean(vaf(rec.y[sl], np.nan_to_num(ys[sl], nan=0.0, posinf=0.0, neginf=0.0))))
    return float(np.mean(vaf(rec.y[sl], yp[sl]))), sim


def _fit_orders(
    spec: ModelSpec, rid: Record, orders: list[int], *, ts: float, block_rows: int,
    pem_iterations: int,
) -> tuple[dict[int, StateSpaceModel | ArxModel], NDArray[np.float64]]:
    """Models of every order on the identification record, and the subspace singular values
    (empty for ARX and EIV)."""
    sv = np.zeros(0)
    models: dict[int, StateSpaceModel | ArxModel] = {}
    if spec.method in ("n4sid", "pem"):
        # The unweighted N4SID predicts these data best (docs/identification.md, "Default
        # weighting"); the plant integrates torque into rate, so free runs drift: no warning.
        sw = n4sid_sweep(rid.u, rid.y, orders, block_rows=block_rows, weighting="N4SID",
                         feedthrough=False, ts=ts, unstable="ignore")
        sv = sw.singular_values
        for n in orders:
            if spec.method == "pem":
                models[n] = pem(rid.u, rid.y, sw[n], max_iter=pem_iterations)
                # PEM dominates the stage: one line per order shows it progressing.
                log.info("%s: PEM order %d refined", spec.name, n)
            else:
                models[n] = sw[n]
    elif spec.method == "arx":
        asw = arx_sweep(rid.u, rid.y, orders, nk=1, ts=ts)
        models = {n: asw[n] for n in orders}
    elif spec.method == "eiv":
        models = {n: frisch(rid.u, rid.y, n, ts=ts) for n in orders}
    else:
        raise IdentificationError(f"model {spec.name!r}: unknown method {spec.method!r}")
    return models, sv


def _sweep_row(
    spec: ModelSpec, n: int, m: StateSpaceModel | ArxModel, rid: Record, rva: Record,
    skip: int, sv: NDArray[np.float64],
) -> dict[str, Any]:
    """The :data:`SWEEP_COLUMNS` of order ``n`` except ``selected``; scores ignore the first
    ``skip`` samples."""
    p_id, s_id = _scores(m, rid, skip)
    p_va, s_va = _scores(m, rva, skip)
    ss = m if isinstance(m, StateSpaceModel) else m.to_statespace_model()
    e = rid.y - ss.predict(rid.u, rid.y, ss.x0)  # the estimation record's own initial state
    e_va = rva.y - ss.predict(rva.u, rva.y, ss.estimate_initial_state(rva.u, rva.y))
    return {
        "model": spec.name, "method": spec.method, "type": TYPES[spec.method],
        "inputs": spec.label_inputs, "outputs": spec.label_outputs, "order": n,
        "n_params": m.n_params,
        "vaf_pred_ident_pct": p_id, "vaf_pred_valid_pct": p_va,
        "vaf_sim_ident_pct": s_id, "vaf_sim_valid_pct": s_va,
        "ppcre_valid_pct": ppcre(rva.y[skip:], rva.y[skip:] - e_va[skip:]),
        "aic_ident": aic(e[skip:], m.n_params), "fpe_ident": fpe(e[skip:], m.n_params),
        "singular_value": float(sv[n - 1]) if sv.size >= n else float("nan"),
    }


def _selected_model(
    spec: ModelSpec, chosen: StateSpaceModel | ArxModel, best: int, rid: Record
) -> StateSpaceModel:
    """The chosen model in state-space form with its signal columns and offsets in ``meta``."""
    ss = chosen if isinstance(chosen, StateSpaceModel) else chosen.to_statespace_model()
    meta = dict(ss.meta)
    meta.update(
        name=spec.name, method=spec.method, order=best,
        inputs=list(rid.inputs), outputs=list(rid.outputs),
        u_mean=rid.u_mean.tolist(), y_mean=rid.y_mean.tolist(),
    )
    return ss.replace(meta=meta)


def sweep(
    spec: ModelSpec,
    ident: telemetry.Telemetry,
    valid: telemetry.Telemetry,
    orders: Sequence[int],
    *,
    ts: float,
    block_rows: int = 20,
    select_by: str = "ppcre",
    tolerance_pct: float = 1.0,
    pem_iterations: int = 10,
) -> SweepResult:
    """Fit, score and select one model set over ``orders``.

    Parameters
    ----------
    spec : ModelSpec
    ident, valid : Telemetry
        Identification and validation datasets (run 0 of each is used).
    orders : sequence of int
    ts : float
        Sample time, s (stored in the models).
    block_rows : int
        Block rows of the subspace methods.
    select_by : {"ppcre", "vaf"}
        Validation score the order is selected on: PPCRE (the one-step prediction cost
        reduction over the naive predictor ŷ(t) = y(t−1), which separates orders better than
        VAF on smooth signals such as gyro rates, where even the naive predictor has a high
        VAF) or the one-step-prediction VAF.
    tolerance_pct : float
        Selection tolerance: the smallest order within this many points of the best.
    pem_iterations : int
        Gauss–Newton iterations of each PEM refinement.

    Returns
    -------
    SweepResult
    """
    rid, rva = records(spec, ident, valid)
    orders = sorted(set(int(o) for o in orders))
    models, sv = _fit_orders(spec, rid, orders, ts=ts, block_rows=block_rows,
                             pem_iterations=pem_iterations)
    skip = max(orders)
    rows = [_sweep_row(spec, n, models[n], rid, rva, skip, sv) for n in orders]
    key = {"ppcre": "ppcre_valid_pct", "vaf": "vaf_pred_valid_pct"}[select_by]
    best = select_order({r["order"]: r[key] for r in rows}, tol=tolerance_pct)
    for r in rows:
        r["selected"] = int(r["order"] == best)
    return SweepResult(tuple(rows), sv, best, _selected_model(spec, models[best], best, rid))


def read_sweep(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """Rows of one model set's order-sweep TSV (written by the ``models`` stage), checked.

    Raises
    ------
    SweepFileError
        Missing or unreadable file, a header other than :data:`SWEEP_COLUMNS`, no rows (an
        empty sweep would silently drop its model from the tables), a row of another length,
        a non-numeric ``order``/``selected``/score, more than one model name, not exactly
        one selected order; the message names the file, the row and the field.
    """
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as f:
            lines = list(csv.reader(f, delimiter="\t"))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SweepFileError(f"{p}: cannot read sweep file ({exc})") from exc
    if not lines or tuple(lines[0]) != SWEEP_COLUMNS:
        raise SweepFileError(f"{p}: header is {lines[0] if lines else []!r}, expected "
                             f"{list(SWEEP_COLUMNS)}")
    if len(lines) < 2:
        raise SweepFileError(f"{p}: no rows (a sweep has one row per order)")
    rows = []
    for i, line in enumerate(lines[1:], 1):
        if len(line) != len(SWEEP_COLUMNS):
            raise SweepFileError(f"{p}: row {i} has {len(line)} fields, expected "
                                 f"{len(SWEEP_COLUMNS)}")
        r = dict(zip(SWEEP_COLUMNS, line, strict=True))
        for c in ("order", "n_params", "selected"):
            if not r[c].isdigit():
                raise SweepFileError(f"{p}: row {i}: field {c!r} is {r[c]!r}, expected an "
                                     "integer >= 0")
        if r["selected"] not in ("0", "1"):
            raise SweepFileError(f"{p}: row {i}: field 'selected' is {r['selected']!r}, "
                                 "expected 0 or 1")
        for c in SWEEP_COLUMNS[7:-1]:
            try:
                float(r[c])
            except ValueError as exc:
                raise SweepFileError(f"{p}: row {i}: field {c!r} is {r[c]!r}, expected a "
                                     "number") from exc
        rows.append(r)
    models = {r["model"] for r in rows}
    if len(models) != 1:
        raise SweepFileError(f"{p}: field 'model' has {len(models)} values {sorted(models)}, "
                             "expected one model set")
    chosen = [r["order"] for r in rows if r["selected"] == "1"]
    if len(chosen) != 1:
        raise SweepFileError(f"{p}: field 'selected': {len(chosen)} selected orders "
                             f"{chosen}, expected exactly one")
    return rows


def vaf_table(sweep_rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The lecture-style table: the selected order of each model set."""
    out = []
    for r in sweep_rows:
        if int(r["selected"]):
            out.append({
                "type": r["type"], "inputs": r["inputs"], "outputs": r["outputs"],
                "order": r["order"], "vaf_ident_pct": r["vaf_pred_ident_pct"],
                "vaf_valid_pct": r["vaf_pred_valid_pct"], "model": r["model"],
                "method": r["method"], "vaf_sim_valid_pct": r["vaf_sim_valid_pct"],
                "ppcre_valid_pct": r["ppcre_valid_pct"],
            })
    return out


def fit_model_set(study: Study, name: str, ident_path: str, valid_path: str,
                  sweep_path: str, vaf_plot: str, sv_plot: str, out: str) -> SweepResult:
    """The models stage for the model set ``name`` of ``ident.models``: its order sweep on
    the identification and validation telemetry, written as the sweep TSV, the VAF-against-
    order and singular-value plots, and the selected model (``.npz``).

    Raises
    ------
    ConfigError
        No model set named ``name``.
    """
    # Imported here: matplotlib is for this stage only, not for every user of the sweep.
    from mexfdi.files import plots

    ic = study.cfg["ident"]
    entries = {m["name"]: m for m in ic["models"]}
    if name not in entries:
        raise ConfigError(f"config key 'ident.models': no model set named {name!r} "
                          f"(known: {', '.join(entries)})")
    spec = ModelSpec.from_config(entries[name])
    orders = {"pem": ic["pem_orders"], "eiv": ic["eiv_orders"]}.get(
        spec.method, range(ic["orders"][0], ic["orders"][1] + 1))
    ts, n = study.ts, study.n_samples
    t0 = time.perf_counter()
    res = sweep(spec, telemetry_files.read(ident_path, ts=ts, n_samples=n,
                                           expect=study.telemetry_metadata("ident")),
                telemetry_files.read(valid_path, ts=ts, n_samples=n,
                                     expect=study.telemetry_metadata("valid")), list(orders),
                ts=ts, block_rows=int(ic["block_rows"]), select_by=ic["select_by"],
                tolerance_pct=float(ic["tolerance_pct"]),
                pem_iterations=int(ic["pem_iterations"]))
    log.info("%s: %d orders in %.1f s, selected order %d", spec.name, len(res.rows),
             time.perf_counter() - t0, res.selected)
    title = f"{spec.method.upper()} {spec.label_inputs} → {spec.label_outputs}"
    plots.vaf_vs_order(res.rows, title, vaf_plot)
    plots.singular_values(res.singular_values, res.selected, title, sv_plot)
    write_text(sweep_path, tsv.scores(res.rows, SWEEP_COLUMNS))
    res.model.save(out)
    return res


#: The VAF table's columns as a reader sees them (the HTML page), and what each is.
VAF_HEADERS = {
    "type": ("type", "model structure: ARX, EIV or state space (N4SID, PEM)"),
    "inputs": ("inputs", "the model's input signals"),
    "outputs": ("outputs", "the model's output signals"),
    "order": ("order", "the order selected on the validation data (ident.select_by)"),
    "vaf_ident_pct": ("VAF ident, %", "one-step-ahead VAF on the identification data"),
    "vaf_valid_pct": ("VAF valid, %", "one-step-ahead VAF on the validation data"),
    "model": ("model", "the model set's name (ident.models)"),
    "method": ("method", "arx, eiv, n4sid or pem"),
    "vaf_sim_valid_pct": ("VAF free run valid, %", "free-run (simulation) VAF on the "
                          "validation data, its initial state estimated on them"),
    "ppcre_valid_pct": ("PPCRE valid, %", "reduction of the one-step prediction cost "
                        "against the random-walk predictor, per output, on the validation "
                        "data (mexfdi.ident.metrics.ppcre)"),
}


def merge_sweeps(sweeps: Sequence[str], order_sweep: str, vaf_table_path: str) -> None:
    """The vaf-table stage: the per-model sweeps (checked by :func:`read_sweep`) merged into
    one order-sweep TSV and the lecture-style table of the selected models, as TSV and as the
    HTML page the report shows beside it (``.html``)."""
    rows: list[dict[str, str]] = []
    for p in sweeps:
        rows.extend(read_sweep(p))
    write_text(order_sweep, tsv.scores(rows, SWEEP_COLUMNS))
    table = vaf_table(rows)
    write_text(vaf_table_path, tsv.scores(table, VAF_COLUMNS))
    cells = tsv.scores(table, VAF_COLUMNS).splitlines()[1:]
    write_text(Path(vaf_table_path).with_suffix(".html"), htmltable.page(
        "VAF of the selected models", [VAF_HEADERS[c][0] for c in VAF_COLUMNS],
        [line.split("\t") for line in cells],
        glossary={h: d for h, d in VAF_HEADERS.values()}))
