"""The Monte-Carlo campaign: shards of (fault case × fault time × chunk of runs), each an
independent job that simulates, generates residuals, judges every threshold setting and
stores per-run outcomes (never traces) as Parquet.

Run ``r`` of every cell uses the campaign stream's run-``r`` random numbers, so a cell's
outcomes do not depend on how its runs are chunked, and the tables do not depend on the
shard size or the number of cores.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mexfdi import evaluation as ev
from mexfdi import telemetry
from mexfdi.detector import Detector, Setting
from mexfdi.fileio import atomic_path
from mexfdi.montecarlo import OUTCOME_COLUMNS, judge_cell, outcome_rows, scenario, simulate_cell

FAULT_FREE = "None"
#: Extra per-run columns of the campaign beyond :data:`mexfdi.montecarlo.OUTCOME_COLUMNS`.
CAMPAIGN_COLUMNS = (*OUTCOME_COLUMNS, "max_disturbance_time", "simulation_time")


@dataclass(frozen=True)
class Shard:
    """One campaign job: a fault case (or fault-free), a fault time and a chunk of runs."""

    case: str
    fault_time: float
    chunk: int
    runs: tuple[int, ...]

    @property
    def id(self) -> str:
        return f"{self.case}_{self.fault_time:g}_{self.chunk}"


def shards(cfg: Mapping[str, Any]) -> list[Shard]:
    """Every shard of the campaign, fault-free ones first."""
    c = cfg["campaign"]
    n, size = int(c["runs"]), int(c["shard_size"])
    chunks = [tuple(range(i, min(i + size, n))) for i in range(0, n, size)]
    out = [Shard(FAULT_FREE, 0.0, k, runs) for k, runs in enumerate(chunks)]
    for f in c["faults"]:
        for t in c["fault_times"]:
            out += [Shard(f, float(t), k, runs) for k, runs in enumerate(chunks)]
    return out


def find_shard(cfg: Mapping[str, Any], shard_id: str) -> Shard:
    for s in shards(cfg):
        if s.id == shard_id:
            return s
    raise ValueError(f"shard {shard_id!r} is not part of the configured campaign")


def settings(entry: Mapping[str, Any]) -> dict[str, Setting]:
    """The evaluators of one detector from ``thresholds.json``: bands, CUSUM, χ², adaptive,
    matched test."""
    out: dict[str, Setting] = {}
    for name, s in entry["settings"].items():
        if s["kind"] == "matched":
            out[name] = ev.Matched.from_dict(s)
            continue
        arr = {k: np.asarray(v, float) for k, v in s.items() if isinstance(v, list)}
        if s["kind"] == "cusum":
            out[name] = ev.Cusum(arr["mean"], arr["std"], float(s["h"]), float(s["k"]),
                                 float(s["arl"]))  # fmt: skip
        elif s["kind"] == "chi2":
            out[name] = ev.Chi2(arr["mean"], arr["std"], arr["W"], float(s["threshold"]),
                                float(s["arl"]), float(s["symptom_sigma"]))  # fmt: skip
        elif s["kind"] == "adaptive":
            out[name] = ev.AdaptiveBand(arr["centre"], arr["c"], arr["alpha"], float(s["th"]),
                                        int(s["window"]))  # fmt: skip
        else:
            out[name] = ev.Band(arr["lower"], arr["upper"], s["kind"], float(s["parameter"]))
    return out


def run_shard(
    cfg: Mapping[str, Any], detectors: Sequence[Detector], thresholds: Mapping[str, Any],
    shard: Shard,
) -> tuple[list[dict[str, Any]], float]:  # fmt: skip
    """Simulate and judge one shard.

    Returns
    -------
    rows : list of dict
        One per (detector, setting, run), columns :data:`CAMPAIGN_COLUMNS`.
    wall_s : float
        Wall time of the shard, s.
    """
    t0 = time.perf_counter()
    ts = float(cfg["ts"])
    fault = None if shard.case == FAULT_FREE else shard.case
    cell = simulate_cell(cfg, scenario(cfg, "campaign"), fault, shard.fault_time if fault else None,
                         shard.runs)  # fmt: skip
    sim = cell.sim
    dist = sim.data[..., list(telemetry.indices("disturbance"))]
    mag = np.where(np.isnan(dist).any(axis=2), -np.inf, np.linalg.norm(np.nan_to_num(dist), axis=2))
    extra = {
        "max_disturbance_time": np.argmax(mag, axis=1) * ts,
        "simulation_time": (sim.n_valid - 1) * ts,
    }
    rows: list[dict[str, Any]] = []
    for det in detectors:
        if fault is not None and fault not in det.faults:
            continue
        out, _, cpu = judge_cell(det, cell, settings(thresholds[det.name]), ts,
                                 int(cfg["tuning"]["persistence"]))  # fmt: skip
        for row in outcome_rows(det, cell, out, cpu, ts):
            i = cell.runs.index(row["run"])
            row.update({k: float(v[i]) for k, v in extra.items()})
            rows.append(row)
    return rows, time.perf_counter() - t0


def _schema() -> pa.Schema:
    kinds = {
        "detector": pa.string(), "setting": pa.string(), "fault_case": pa.string(),
        "decided_fault": pa.string(), "failure_criterion": pa.string(), "run": pa.int64(),
        "n_valid": pa.int64(), "false_alarm": pa.bool_(), "detected": pa.bool_(),
        "correct_isolation": pa.bool_(), "dormant": pa.bool_(),
    }  # fmt: skip
    return pa.schema([(c, kinds.get(c, pa.float64())) for c in CAMPAIGN_COLUMNS])


def write_outcomes(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], meta: Mapping[str, str]
) -> None:
    """Per-run outcomes as Parquet (atomic)."""
    schema = _schema().with_metadata({k: str(v) for k, v in meta.items()})
    table = pa.Table.from_pylist(list(rows), schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def _order(r: Mapping[str, Any]) -> tuple[Any, ...]:
    t = -1.0 if math.isnan(r["fault_time"]) else r["fault_time"]
    return (r["detector"], r["setting"], r["fault_case"], t, r["run"])


def read_outcomes(
    paths: Sequence[str | os.PathLike[str]],
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """All rows of the shard files, sorted, and the wall time (s) per fault case."""
    rows: list[dict[str, Any]] = []
    wall: dict[str, float] = {}
    for p in paths:
        t = pq.read_table(p)
        missing = [c for c in CAMPAIGN_COLUMNS if c not in t.column_names]
        if missing:
            raise ValueError(f"{p}: outcome column {missing[0]!r} is missing")
        rows.extend(t.to_pylist())
        meta = t.schema.metadata or {}
        case = meta.get(b"case", b"?").decode()
        wall[case] = wall.get(case, 0.0) + float(meta.get(b"wall_s", b"nan"))
    rows.sort(key=_order)
    return rows, wall
