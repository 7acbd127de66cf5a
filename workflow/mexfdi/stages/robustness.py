"""The robustness stages: the study's headline detectors, as tuned, judged on the campaign's
runs with the plant's uncertainty scaled (:mod:`mexfdi.config.robustness`;
:func:`scale_stage`), and the table of their rates by scale (:func:`robustness_stage`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mexfdi import tsv
from mexfdi.campaign import metrics
from mexfdi.campaign.outcomes import read_outcomes, write_outcomes
from mexfdi.campaign.shards import FAULT_FREE, Shard, run_shards
from mexfdi.config import Study
from mexfdi.config import robustness as rb
from mexfdi.detection.detector import load_configured
from mexfdi.errors import OutcomeError
from mexfdi.fileio import write_text
from mexfdi.files.thresholds import read_thresholds

log = logging.getLogger(__name__)

#: Columns of ``robustness.tsv``: one row per (scale, detector, cell).
ROBUSTNESS_COLUMNS = (
    "scale", "detector", "setting", "fault_case", "fault_time", "false_alarm_rate",
    "false_alarm_rate_hi", "fault_free_runs", "correct_isolation_rate",
    "correct_isolation_rate_lo", "correct_isolation_rate_hi", "missed_fault_rate",
    "dormant_rate", "detected_before_failure_rate", "median_detection_time",
    "monte_carlo_runs",
)


def robustness_shards(cfg: Mapping[str, Any]) -> list[Shard]:
    """The runs each scale judges: ``robustness.fault_free_runs`` fault-free campaign runs and
    ``robustness.runs`` of every campaign fault at each of ``robustness.fault_times``."""
    sp = rb.spec(cfg)
    out = [Shard(FAULT_FREE, 0.0, 0, tuple(range(int(sp["fault_free_runs"]))))]
    runs = tuple(range(int(sp["runs"])))
    out += [Shard(f, float(t), 0, runs) for f in cfg["campaign"]["faults"]
            for t in sp["fault_times"]]
    return out


def _headline_only(doc: Mapping[str, Any]) -> dict[str, Any]:
    # Each detector's entry with its headline setting alone: the table judges nothing else.
    return {d: {**e, "settings": {e["headline"]["setting"]:
                                  e["settings"][e["headline"]["setting"]]}}
            for d, e in doc.items()}


def scale_stage(study: Study, scale: float, detectors: Sequence[str | os.PathLike[str]],
                thresholds: str | os.PathLike[str], out: str | os.PathLike[str]) -> None:
    """One scale: the headline detectors of ``detectors`` and ``thresholds`` (tuned on the
    study's own plant) judged on the campaign's runs of :func:`robustness_shards` with the
    plant scaled by ``scale``; every row written to ``out`` (the campaign's outcome
    columns, the scale in the file's metadata)."""
    plant = Study.of(rb.scaled(study.cfg, scale))
    dets = [load_configured(study.cfg, p) for p in detectors]
    doc = _headline_only(read_thresholds(thresholds, {d.name: () for d in dets},
                                         {d.name: d.bank.n_components for d in dets}))
    shards = robustness_shards(study.cfg)
    rows = [r for part, _ in run_shards(plant, dets, doc, shards) for r in part]
    write_outcomes(out, rows, {"scale": rb.scale_name(scale)})
    log.info("scale %s: %d outcome rows", rb.scale_name(scale), len(rows))


def robustness_rows(scales: Sequence[float], outcome_files: Sequence[str | os.PathLike[str]],
                    cfg: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The rows of ``robustness.tsv`` (:data:`ROBUSTNESS_COLUMNS`): ``outcome_files[i]`` is
    scale ``scales[i]``'s :func:`scale_stage` file.

    Raises
    ------
    OutcomeError
        Not one file per scale, or a cell with no runs.
    """
    if len(scales) != len(outcome_files):
        raise OutcomeError(f"robustness: {len(scales)} scales and {len(outcome_files)} outcome "
                           "files, expected one file per scale")
    dets = {d["name"]: d["faults"] for d in cfg["design"]["detectors"]}
    cells = [(s.case, s.fault_time) for s in robustness_shards(cfg) if s.case != FAULT_FREE]
    out = []
    for scale, path in zip(scales, outcome_files, strict=True):
        rows = read_outcomes([path])
        for det, faults in dets.items():
            mine = [r for r in rows if r["detector"] == det]
            free = [r for r in mine if r["fault_case"] == FAULT_FREE]
            for case, t in ((c, t) for c, t in cells if c in faults):
                runs = [r for r in mine if r["fault_case"] == case and r["fault_time"] == t]
                if not runs or not free:
                    raise OutcomeError(f"{path}: no runs of {case} at {t:g} s or fault-free "
                                       f"for detector {det!r}")
                out.append({"scale": float(scale), "detector": det,
                            "setting": runs[0]["setting"], "fault_case": case,
                            "fault_time": t, **metrics.cell_row(runs, free)})
    return out


_fmt = tsv.figures(("fault_free_runs", "monte_carlo_runs"), ("scale", "fault_time"))


def robustness_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """``robustness.md``: per detector, the false alarm at every scale, then per cell the
    correct isolation and the median detection time at every scale side by side."""
    scales = sorted({r["scale"] for r in rows})
    lines = ["# Robustness: the detectors as tuned, on plants that differ more from the model",
             "", "Scale × the plant's uncertainty (the scatter of inertia, thrust, misalignment "
             "and centre of mass, the sensors' noise and biases; the arrays' modes "
             f"{rb.MODE_SHIFT:.0%} softer per unit of scale beyond 1); 1: the study's own plant. "
             "The campaign's runs at every scale (the same random numbers).", ""]
    for det in dict.fromkeys(r["detector"] for r in rows):
        mine = [r for r in rows if r["detector"] == det]
        first = {r["scale"]: r for r in reversed(mine)}  # a row per scale: its false alarm
        lines += [f"## {det} (`{mine[0]['setting']}`)", "",
                  "| scale | false alarm | 95 % upper bound | fault-free runs |",
                  "| --- | --- | --- | --- |"]
        lines += [f"| × {s:g} | {first[s]['false_alarm_rate']:.4f} | "
                  f"{first[s]['false_alarm_rate_hi']:.4f} | {int(first[s]['fault_free_runs'])} |"
                  for s in scales]
        lines += ["", "| fault case | fault time, s | "
                  + " | ".join(f"× {s:g}: correct isolation / median detection, s"
                               for s in scales) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in scales) + " |"]
        for case, t in dict.fromkeys((r["fault_case"], r["fault_time"]) for r in mine):
            per = {r["scale"]: r for r in mine if (r["fault_case"], r["fault_time"]) == (case, t)}
            cells = []
            for sc in scales:
                med = per[sc]["median_detection_time"]
                cells.append(f"{per[sc]['correct_isolation_rate']:.2f} / "
                             + ("—" if med != med else f"{med:.1f}"))
            lines.append(f"| {case} | {t:g} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def robustness_stage(study: Study, scales: Sequence[float],
                     outcome_files: Sequence[str | os.PathLike[str]],
                     out_dir: str | os.PathLike[str]) -> None:
    """``robustness.tsv`` and ``robustness.md`` into ``out_dir``."""
    rows = robustness_rows(scales, outcome_files, study.cfg)
    out = Path(out_dir)
    write_text(out / "robustness.tsv", tsv.to_text(rows, ROBUSTNESS_COLUMNS, _fmt))
    write_text(out / "robustness.md", robustness_markdown(rows))
