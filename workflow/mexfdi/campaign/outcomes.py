"""The campaign's files: each shard's per-run outcomes (:func:`write_outcomes`, never traces
nor times) and what its job measured (:func:`write_timing`: each row's process time, the
shard's wall time), both Parquet with page checksums; and their readers, which check that
the files are exactly the campaign's shards, each with exactly its expected runs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mexfdi.campaign.cells import OUTCOME_COLUMNS
from mexfdi.campaign.shards import FAULT_FREE, Shard, shards
from mexfdi.errors import OutcomeError
from mexfdi.fileio import atomic_path, reading
from mexfdi.files import telemetry_checks

#: The measured column of an in-memory outcome row: in the timing file, not the outcomes.
CPU_TIME = "cpu_time_s"


#: Columns of an outcome file: :data:`mexfdi.campaign.cells.OUTCOME_COLUMNS` and the campaign's.
CAMPAIGN_COLUMNS = (*(c for c in OUTCOME_COLUMNS if c != CPU_TIME), "max_disturbance_time",
                    "simulation_time")


#: Columns of a timing file: the outcome row's key and its process time, s.
TIMING_COLUMNS = ("detector", "setting", "fault_case", "fault_time", "run", CPU_TIME)


def schema(columns: Sequence[str] = CAMPAIGN_COLUMNS) -> pa.Schema:
    """The Arrow schema of rows of ``columns``."""
    kinds = {
        "detector": pa.string(), "setting": pa.string(), "fault_case": pa.string(),
        "decided_fault": pa.string(), "failure_criterion": pa.string(), "run": pa.int64(),
        "n_valid": pa.int64(), "false_alarm": pa.bool_(), "detected": pa.bool_(),
        "correct_isolation": pa.bool_(), "dormant": pa.bool_(), "diagnosis": pa.string(),
        "distinguishable": pa.bool_(),
    }
    return pa.schema([(c, kinds.get(c, pa.float64())) for c in columns])


def _write(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]],
           meta: Mapping[str, str], columns: Sequence[str]) -> None:
    kinds = schema(columns).with_metadata({k: str(v) for k, v in meta.items()})
    table = pa.Table.from_pylist([{c: r[c] for c in columns} for r in rows], schema=kinds)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)


def write_outcomes(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], meta: Mapping[str, str]
) -> None:
    """Per-run outcomes as Parquet (atomic), with page checksums (verified on read): the
    columns :data:`CAMPAIGN_COLUMNS` of ``rows``, none measured."""
    _write(path, rows, meta, CAMPAIGN_COLUMNS)


def write_timing(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], meta: Mapping[str, str]
) -> None:
    """The process time of each outcome row (:data:`TIMING_COLUMNS`) as Parquet, like
    :func:`write_outcomes`; ``meta`` also holds the shard's wall time, ``wall_s``."""
    _write(path, rows, meta, TIMING_COLUMNS)


def _order(r: Mapping[str, Any]) -> tuple[Any, ...]:
    t = -1.0 if math.isnan(r["fault_time"]) else r["fault_time"]
    return (r["detector"], r["setting"], r["fault_case"], t, r["run"])


def expected_runs(
    cfg: Mapping[str, Any], thresholds: Mapping[str, Any]
) -> dict[str, tuple[Shard, set[tuple[str, str, int]]]]:
    """Shard id → (shard, the (detector, setting, run) rows its file must hold exactly once).

    A detector judges the fault-free shards and those of the faults it covers
    (``design.detectors[].faults``), with every setting of ``thresholds.json``.
    """
    dets = {d["name"]: d["faults"] for d in cfg["design"]["detectors"]}
    out = {}
    for sh in shards(cfg):
        keys = {(d, s, r) for d, faults in dets.items()
                if sh.case == FAULT_FREE or sh.case in faults
                for s in thresholds.get(d, {}).get("settings", {}) for r in sh.runs}
        out[sh.id] = (sh, keys)
    return out


def _read_shard(p: Path, columns: Sequence[str] = CAMPAIGN_COLUMNS,
                what: str = "campaign outcome") -> pa.Table:
    with reading(p, OutcomeError, what):
        t = pq.read_table(p, page_checksum_verification=True)
    want = schema(columns)
    for f in want:
        if f.name not in t.column_names:
            raise OutcomeError(f"{p}: outcome column {f.name!r} is missing")
        got = t.schema.field(f.name).type
        if got != f.type:
            raise OutcomeError(f"{p}: outcome column {f.name!r} has type {got}, expected {f.type}")
        col = t.column(f.name)
        if col.null_count and f.type != pa.float64():
            raise OutcomeError(f"{p}: outcome column {f.name!r} has {col.null_count} nulls")
    return t


def _check_rows(p: Path, rows: Sequence[Mapping[str, Any]], shard: Shard,
                keys: set[tuple[str, str, int]], cfg: Mapping[str, Any]) -> None:
    """Exactly the expected (detector, setting, run) rows, each once, of this shard's case and
    fault time, with values in their physical ranges."""
    seen: dict[tuple[str, str, int], int] = {}
    span = int(cfg["n_samples"]) * float(cfg["ts"])  # s, the longest run
    limits = {
        "detection_time": (-span, span), "isolation_time": (-span, span),
        "failure_time": (0.0, span), "max_disturbance_time": (0.0, span),
        "simulation_time": (0.0, span),
        "max_depointing": (0.0, telemetry_checks.PHYSICAL_BOUNDS["attitude"]),
        "max_rate": (0.0, telemetry_checks.PHYSICAL_BOUNDS["gyro"]),
    }
    dets = {d["name"]: d["faults"] for d in cfg["design"]["detectors"]}
    for i, r in enumerate(rows):
        key = (r["detector"], r["setting"], r["run"])
        if key in seen:
            raise OutcomeError(f"{p}: row {i} duplicates row {seen[key]} (detector "
                               f"{key[0]!r}, setting {key[1]!r}, run {key[2]})")
        seen[key] = i
        if key not in keys:
            raise OutcomeError(f"{p}: row {i} (detector {key[0]!r}, setting {key[1]!r}, run "
                               f"{key[2]}) is not part of shard {shard.id}")
        if r["fault_case"] != shard.case:
            raise OutcomeError(f"{p}: row {i}: field 'fault_case' is {r['fault_case']!r}, "
                               f"expected {shard.case!r}")
        ft = r["fault_time"]
        if (shard.case == FAULT_FREE) != math.isnan(ft) or (
                shard.case != FAULT_FREE and ft != shard.fault_time):
            raise OutcomeError(f"{p}: row {i}: field 'fault_time' is {ft!r}, expected "
                               f"{shard.fault_time if shard.case != FAULT_FREE else math.nan}")
        _check_diagnosis(p, i, r, dets[r["detector"]])
        if not 1 <= r["n_valid"] <= int(cfg["n_samples"]):
            raise OutcomeError(f"{p}: row {i}: field 'n_valid' is {r['n_valid']}, expected "
                               f"1..{cfg['n_samples']}")
        for c, (lo, hi) in limits.items():
            v = r[c]
            if v is None or not (math.isnan(v) or lo <= v <= hi):
                raise OutcomeError(f"{p}: row {i}: field {c!r} is {v!r}, outside [{lo:g}, "
                                   f"{hi:g}]")
    missing = sorted(keys - seen.keys())
    if missing:
        d, s, r = missing[0]
        raise OutcomeError(f"{p}: {len(missing)} of the {len(keys)} rows of shard {shard.id} "
                           f"are missing, e.g. detector {d!r}, setting {s!r}, run {r} "
                           f"(file has {len(rows)} rows)")


def _check_diagnosis(p: Path, i: int, r: Mapping[str, Any], faults: Sequence[str]) -> None:
    """A row's diagnosis set: ``None`` with no decision, else faults of its detector, in
    their order, the decided one among them."""
    got, dec = r["diagnosis"], r["decided_fault"]
    members = [] if got == "None" else got.split("|")
    ordered = [f for f in faults if f in members]
    if (dec == "None") != (got == "None") or members != ordered or (
            dec != "None" and dec not in members):
        raise OutcomeError(f"{p}: row {i}: field 'diagnosis' is {got!r}, expected 'None' or "
                           f"faults of detector {r['detector']!r} that hold the decided fault "
                           f"{dec!r}")


def _metadata(t: pa.Table) -> dict[str, str]:
    return {k.decode(errors="replace"): v.decode(errors="replace")
            for k, v in (t.schema.metadata or {}).items()}


def read_outcomes(
    paths: Sequence[str | os.PathLike[str]],
    cfg: Mapping[str, Any] | None = None,
    thresholds: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """All rows of the shard files, sorted.

    Parameters
    ----------
    paths : sequence of path-like
        Shard Parquet files.
    cfg, thresholds : mapping, optional
        Given (the ``tables`` stage gives both), the files must be exactly the campaign's
        shards, each holding exactly its expected runs (:func:`expected_runs`): no shard
        missing or repeated, no row missing, duplicated or foreign, values in range.

    Raises
    ------
    OutcomeError
        An unreadable or damaged file (page checksums are verified), a column missing or of
        another type, a shard's rows not its expected runs; the message names the file.
    """
    rows: list[dict[str, Any]] = []
    expected = expected_runs(cfg, thresholds) if cfg is not None and thresholds else None
    done: dict[str, Path] = {}
    for p in map(Path, paths):
        t = _read_shard(p)
        meta = _metadata(t)
        part = t.to_pylist()
        if expected is not None:
            sid = meta.get("shard")
            if sid not in expected:
                raise OutcomeError(f"{p}: metadata 'shard' is {sid!r}, not a shard of the "
                                   "configured campaign")
            if sid in done:
                raise OutcomeError(f"{p}: shard {sid} already read from {done[sid]}")
            done[sid] = p
            shard, keys = expected[sid]
            if meta.get("case") != shard.case:
                raise OutcomeError(f"{p}: metadata 'case' is {meta.get('case')!r}, expected "
                                   f"{shard.case!r}")
            _check_rows(p, part, shard, keys, cfg)
        rows.extend(part)
    if expected is not None:
        absent = [sid for sid in expected if sid not in done]
        if absent:
            raise OutcomeError(f"shard {absent[0]} of the configured campaign has no outcome "
                               f"file among the {len(done)} given")
    rows.sort(key=_order)
    return rows


@dataclass(frozen=True)
class Timings:
    """What the campaign's jobs measured: per outcome row its process time (columns
    :data:`TIMING_COLUMNS`), and per fault case the wall time of its shards, s."""

    rows: list[dict[str, Any]]
    wall_s: dict[str, float]


def read_timings(paths: Sequence[str | os.PathLike[str]]) -> Timings:
    """The timing files of the campaign's shards (:func:`write_timing`).

    Raises
    ------
    OutcomeError
        An unreadable or damaged file, a column missing or of another type, a time that is
        not a finite number of seconds >= 0; the message names the file and the field.
    """
    rows: list[dict[str, Any]] = []
    wall: dict[str, float] = {}
    for p in map(Path, paths):
        t = _read_shard(p, TIMING_COLUMNS, "campaign timing")
        meta = _metadata(t)
        try:
            w = float(meta.get("wall_s", "nan"))
        except ValueError:
            w = math.nan
        if not (math.isfinite(w) and w >= 0):
            raise OutcomeError(f"{p}: metadata 'wall_s' is {meta.get('wall_s')!r}, expected a "
                               "time >= 0 s")
        part = t.to_pylist()
        for i, r in enumerate(part):
            if not (math.isfinite(r[CPU_TIME]) and r[CPU_TIME] >= 0):
                raise OutcomeError(f"{p}: row {i}: field {CPU_TIME!r} is {r[CPU_TIME]!r}, "
                                   "expected a time >= 0 s")
        rows.extend(part)
        case = meta.get("case", "?")
        wall[case] = wall.get(case, 0.0) + w
    rows.sort(key=_order)
    return Timings(rows, wall)
