"""A user's telemetry log (Parquet or MCAP of the documented schema), read strictly.

The pipeline's own files (:mod:`mexfdi.files.telemetry`) are read as the simulator wrote
them. A log from elsewhere (a flight, a hardware-in-the-loop bench, another simulator) is read
here instead, with the user's names for our columns (``datasets.columns``), and every defect
is named by the file, the column and the row of the file, before anything is computed from
it: a missing or an extra channel, a column of another type than the layout's, a null, NaN
or infinite sample, time that goes backwards, repeats or jumps (a gap), a sample time other
than the study's ``ts`` (the pipeline never resamples), a run shorter than the study needs.
What passes is then checked as the pipeline's telemetry
(:func:`mexfdi.files.telemetry_checks.check_pipeline`: flags, cycle times, physical bounds).

Layout (``docs/telemetry.md``): Parquet in long format (``run``, ``time``, one float64
column per catalogue signal); MCAP with one JSON channel a group, whose field ``f`` of topic
``/mexfdi/<group>`` (or ``/<group>``) is the column ``<group>.f``. A log of one run may leave
out ``run``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader

from mexfdi.fileio import reading
from mexfdi.files.telemetry import _VERSION_KEY, SCHEMA_VERSION, _from_long
from mexfdi.files.telemetry_checks import check_pipeline
from mexfdi.signals import COLUMNS, TelemetryError
from mexfdi.telemetry import RESERVED_PREFIX, Telemetry

__all__ = ["Log", "read_log"]

#: The columns of the layout besides the signals.
_INDEX = ("run", "time")
_MCAP_PREFIX = "/mexfdi/"
#: Tolerance on a time step, relative to ``ts`` (as the pipeline's check: rounding only).
_TS_RTOL = 1e-6


@dataclass(frozen=True)
class Log:
    """A log read and checked.

    Attributes
    ----------
    path : Path
    telemetry : Telemetry
        Its runs on one time grid, values in the catalogue's units.
    metadata : dict of str to str
        The file's own metadata (the format's keys left out).
    """

    path: Path
    telemetry: Telemetry
    metadata: dict[str, str]


@dataclass(frozen=True)
class _Columns:
    """A file's columns as read: name → values (rows,), and each column's type."""

    values: dict[str, np.ndarray]
    types: dict[str, str]
    metadata: dict[str, str]


def read_log(
    path: str | os.PathLike[str], ts: float, columns: Mapping[str, str] | None = None,
    n_samples: int | None = None, min_samples: int = 1,
) -> Log:
    """Read a user's ``.parquet`` or ``.mcap`` log and check every row of it.

    Parameters
    ----------
    path : path-like
    ts : float
        The study's sample time, s: every step of the log's time must be it.
    columns : mapping of str to str, optional
        Our column → the log's name for it (``datasets.columns``); the others by our names.
    n_samples : int, optional
        Samples every run must have (the datasets: the study's ``n_samples``).
    min_samples : int
        Samples every run must have at least (detect: the detectors' horizon).

    Raises
    ------
    TelemetryError
        ``<file>: column <name>: ... at row <k> ...`` for the first defect (module notes).
    """
    path = Path(path)
    rename = {theirs: ours for ours, theirs in (columns or {}).items()}
    suffix = path.suffix
    if suffix not in (".parquet", ".mcap"):
        raise TelemetryError(f"{path}: unknown telemetry suffix {suffix!r}, expected "
                             "'.mcap' or '.parquet'")
    load = _parquet if suffix == ".parquet" else _mcap
    with reading(path, TelemetryError, f"{suffix[1:]} telemetry"):
        raw = load(path)
        tel = _telemetry(raw, rename, ts, n_samples, max(1, int(min_samples)))
    check_pipeline(tel, float(ts), str(path))
    return Log(path, tel, raw.metadata)


def _their(col: str, rename: Mapping[str, str]) -> str:
    """How a message names our column ``col``: with the log's name where it is mapped."""
    theirs = next((k for k, v in rename.items() if v == col), None)
    return repr(col) if theirs is None else f"{col!r} (the log's {theirs!r}, datasets.columns)"


def _telemetry(raw: _Columns, rename: Mapping[str, str], ts: float, n_samples: int | None,
               min_samples: int) -> Telemetry:
    """The checked telemetry of a file's columns (every message without the file's name,
    which :func:`mexfdi.fileio.reading` puts in front)."""
    cols = {rename.get(k, k): v for k, v in raw.values.items()}
    types = {rename.get(k, k): v for k, v in raw.types.items()}
    known = set(_INDEX) | set(COLUMNS)
    extra = [k for k in raw.values if rename.get(k, k) not in known]
    if extra:
        raise TelemetryError(f"column {extra[0]!r} is neither a catalogue column "
                             "(docs/telemetry.md) nor mapped to one by datasets.columns: an "
                             "extra channel")
    for c in ("time", *COLUMNS):
        if c not in cols:
            raise TelemetryError(f"column {_their(c, rename)} missing")
    rows = cols["time"].size
    run = cols.get("run", np.zeros(rows, np.int64))
    if "run" in cols and types["run"] not in ("int64", "int32", "int16", "int8", "integer"):
        raise TelemetryError(f"column 'run' has type {types['run']}, expected int64")
    for c in ("time", *COLUMNS):
        if types[c] not in ("double", "number"):
            raise TelemetryError(f"column {_their(c, rename)} has type {types[c]}, expected "
                                 "double (float64)")
    run = np.asarray(run, dtype=np.int64)
    time = cols["time"]
    values = np.column_stack([cols[c] for c in COLUMNS]).astype(np.float64, copy=False)
    _check_rows(run, time, values, rename, ts)
    n = np.bincount(run)
    short = np.flatnonzero(n < max(min_samples, n_samples or 0))
    if short.size:
        r = int(short[0])
        need = max(min_samples, n_samples or 0)
        raise TelemetryError(
            f"run {r} (rows {int(n[:r].sum())}-{int(n[: r + 1].sum()) - 1}) has {int(n[r])} "
            f"samples ({n[r] * ts:g} s), shorter than the {need} the study needs "
            f"({need * ts:g} s: " + ("n_samples, the models' horizon)" if n_samples else
                                     "the detectors' horizon)"))
    if n_samples is not None and np.any(n > n_samples):
        r = int(np.flatnonzero(n > n_samples)[0])
        raise TelemetryError(f"run {r} has {int(n[r])} samples, more than the study's "
                             f"n_samples {n_samples}: cut the log or set n_samples")
    meta = {k: v for k, v in raw.metadata.items() if not k.startswith(RESERVED_PREFIX)}
    return _from_long(run, time, values, {**meta, _VERSION_KEY: SCHEMA_VERSION})


def _check_rows(run: np.ndarray, time: np.ndarray, values: np.ndarray,
                rename: Mapping[str, str], ts: float) -> None:
    """Run order, time steps and finite samples, row by row: the first defect raises."""
    if run.size == 0:
        raise TelemetryError("no rows")
    back = np.flatnonzero((np.diff(run) < 0) | (np.diff(run) > 1))
    if run[0] != 0 or back.size:
        k = int(back[0]) + 1 if back.size else 0
        raise TelemetryError(f"column 'run': value {int(run[k])} at row {k}: rows must be "
                             "ordered by run, numbered 0, 1, ... without a gap")
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        k = int(bad[0])
        raise TelemetryError(f"column 'time': value {float(time[k])!r} at row {k} is not finite")
    same = run[1:] == run[:-1]
    step = np.diff(time)
    # Time that repeats or goes back first: it would show as a gap beside it too.
    order = np.flatnonzero(same & (step <= 0))
    off = order if order.size else np.flatnonzero(same & (np.abs(step - ts) > _TS_RTOL * ts))
    if off.size:
        k = int(off[0]) + 1
        where = (f"column 'time': row {k} (run {int(run[k])}) at {time[k]:.10g} s after row "
                 f"{k - 1} at {time[k - 1]:.10g} s")
        d = float(step[k - 1])
        if d == 0:
            raise TelemetryError(f"{where}: a duplicated sample (time must increase by ts)")
        if d < 0:
            raise TelemetryError(f"{where}: time goes backwards (rows must be in time order)")
        m = d / ts
        if round(m) >= 2 and abs(m - round(m)) <= _TS_RTOL * m:
            raise TelemetryError(f"{where}: a gap of {round(m) - 1} missing sample(s) at the "
                                 f"study's ts = {ts!r} s (a log must have every sample)")
        raise TelemetryError(f"{where}: step {d:.6g} s is not the study's ts = {ts!r} s (the "
                             "pipeline does not resample: resample the log or set ts)")
    hit = np.argwhere(~np.isfinite(values))
    if hit.size:
        k, j = (int(v) for v in hit[0])
        raise TelemetryError(f"column {_their(COLUMNS[j], rename)}: value "
                             f"{float(values[k, j])!r} at row {k} (run {int(run[k])}, time "
                             f"{time[k]:.10g} s) is not finite")


def _parquet(path: Path) -> _Columns:
    pf = pq.ParquetFile(path, page_checksum_verification=True)
    table = pf.read()
    raw = pf.schema_arrow.metadata or {}
    values, types = {}, {}
    for name, col in zip(table.column_names, table.columns, strict=True):
        if col.null_count:
            k = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise TelemetryError(f"column {name!r}: null at row {k} (every sample must be "
                                 "there)")
        types[name] = str(col.type)
        numeric = pa.types.is_integer(col.type) or pa.types.is_floating(col.type)
        values[name] = col.to_numpy() if numeric else np.zeros(len(col))
    meta = {k.decode(): v.decode() for k, v in raw.items() if not k.startswith(b"ARROW:")}
    return _Columns(values, types, meta)


def _mcap(path: Path) -> _Columns:
    """An MCAP log's JSON channels as columns ``<group>.<field>`` (module notes), rows in
    (run, time) order of every channel, which must all cover the same rows."""
    blocks: dict[str, list[tuple[int, float, dict[str, Any]]]] = {}
    meta: dict[str, str] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for m in reader.iter_metadata():
            meta.update(m.metadata)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                raise TelemetryError(f"channel {channel.topic!r}: message encoding "
                                     f"{channel.message_encoding!r}, expected 'json'")
            msg = json.loads(message.data)
            run = msg.get("run", 0) if isinstance(msg, dict) else None
            if isinstance(run, bool) or not isinstance(run, int) or not isinstance(
                    msg.get("time"), list):
                raise TelemetryError(f"channel {channel.topic!r}: a message without an integer "
                                     "'run' and an array 'time'")
            t0 = msg["time"][0] if msg["time"] else -np.inf
            blocks.setdefault(channel.topic, []).append((run, t0, msg))
    if not blocks:
        raise TelemetryError("no messages")
    values: dict[str, np.ndarray] = {}
    types: dict[str, str] = {}
    rows: tuple[np.ndarray, np.ndarray] | None = None
    first = ""
    for topic, items in blocks.items():
        # Message order carries no meaning in MCAP: blocks by (run, first time).
        items.sort(key=lambda it: (it[0], it[1]))
        group = topic.removeprefix(_MCAP_PREFIX).strip("/").replace("/", ".")
        fields = [k for k in items[0][2] if k != "run"]
        run = np.concatenate([np.full(len(m["time"]), r, np.int64) for r, _, m in items])
        for name in fields:
            col = "time" if name == "time" else f"{group}.{name}"
            parts = []
            offset = 0
            for r, _, m in items:
                v = m.get(name)
                if not isinstance(v, list) or len(v) != len(m["time"]):
                    raise TelemetryError(f"channel {topic!r}, run {r}: field {name!r} is not an "
                                         "array as long as 'time'")
                arr = np.asarray(v)
                # The element-wise scan only on a failure: it would cost most of a read.
                if arr.dtype.kind not in "iuf":
                    wrong = next(i for i, x in enumerate(v) if isinstance(x, bool)
                                 or not isinstance(x, int | float))
                    raise TelemetryError(f"column {col!r}: value {v[wrong]!r} at row "
                                         f"{offset + wrong} is {type(v[wrong]).__name__}, "
                                         "expected a number")
                parts.append(arr.astype(np.float64, copy=False))
                offset += len(v)
            arr = np.concatenate(parts)
            if name == "time":
                if rows is None:
                    rows, first = (run, arr), topic
                elif not (np.array_equal(rows[0], run) and np.array_equal(rows[1], arr)):
                    raise TelemetryError(f"channel {topic!r} covers other (run, time) rows "
                                         f"than {first!r}")
                continue
            values[col], types[col] = arr, "number"
    assert rows is not None
    values["run"], types["run"] = rows[0], "integer"
    values["time"], types["time"] = rows[1], "number"
    return _Columns(values, types, meta)
