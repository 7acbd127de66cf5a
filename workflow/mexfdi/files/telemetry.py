"""Telemetry files: Parquet and MCAP, written atomically, read and validated.

On disk (see ``docs/telemetry.md``):

- Parquet (``.parquet``): long format, one row per valid (run, sample), columns ``run``,
  ``time`` and one float64 column per catalogue signal.
- MCAP (``.mcap``): one JSON channel per group (``/mexfdi/<group>``) with a JSON Schema, one
  message per block of consecutive samples of one run.

Both readers reduce the file to the same long arrays and share one validation path
(:func:`_from_long`, then the checks of :class:`~mexfdi.telemetry.Telemetry` on
construction), so both formats reject the same defects with the same messages. :func:`read`
and :func:`write` choose the format by the suffix; given the config's sample time,
:func:`read` also checks the data as the pipeline's
(:func:`mexfdi.files.telemetry_checks.check_pipeline`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap.writer import Writer

from mexfdi.fileio import atomic_open, reading
from mexfdi.files.telemetry_checks import check_pipeline
from mexfdi.signals import (
    COLUMNS,
    GROUP_DESCRIPTIONS,
    GROUPS,
    SIGNALS,
    TelemetryError,
    indices,
    signal,
)
from mexfdi.telemetry import RESERVED_PREFIX, Telemetry

__all__ = [
    "SCHEMA_VERSION",
    "json_schema",
    "read",
    "read_mcap",
    "read_parquet",
    "write",
    "write_mcap",
    "write_parquet",
]

#: Version of the on-disk layout; stored in every file, checked on read.
SCHEMA_VERSION = "1"
_VERSION_KEY = RESERVED_PREFIX + "schema_version"
_MCAP_METADATA = "mexfdi"
_TOPIC_PREFIX = "/mexfdi/"


# --------------------------------------------------------------------------------------------
# Shared file machinery
# --------------------------------------------------------------------------------------------


def _long(t: Telemetry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid samples in run-major order: run (N,), time (N,), values (N, signals)."""
    valid = np.arange(t.samples)[None, :] < t.n_valid[:, None]
    run = np.broadcast_to(np.arange(t.runs, dtype=np.int64)[:, None], valid.shape)[valid]
    time = np.broadcast_to(t.time[None, :], valid.shape)[valid]
    return run, time, t.data[valid]


def _file_metadata(t: Telemetry) -> dict[str, str]:
    return {**t.metadata, _VERSION_KEY: SCHEMA_VERSION}


def _from_long(
    run: np.ndarray, time: np.ndarray, values: np.ndarray, metadata: Mapping[str, str]
) -> Telemetry:
    """Rebuild a :class:`Telemetry` from rows ordered by run, then time (the shared validator).

    Parameters
    ----------
    run : ndarray, shape (N,)
        Run index of each row; runs must be 0..R-1, rows of one run contiguous.
    time : ndarray, shape (N,)
        Sample time of each row, s; strictly increasing within a run, same grid in every run.
    values : ndarray, shape (N, signals)
        Signal values in catalogue order.
    metadata : mapping of str to str
        File metadata including the format keys.
    """
    metadata = dict(metadata)
    version = metadata.pop(_VERSION_KEY, None)
    if version != SCHEMA_VERSION:
        raise TelemetryError(f"metadata {_VERSION_KEY} = {version!r}, expected {SCHEMA_VERSION!r}")
    if run.size == 0:
        raise TelemetryError("no samples (0 rows)")
    if not np.all(np.isfinite(time)):
        k = int(np.flatnonzero(~np.isfinite(time))[0])
        raise TelemetryError(f"time = {time[k]} at row {k} is not finite")
    back = np.flatnonzero(np.diff(run) < 0)
    if back.size or run[0] != 0:
        k = int(back[0]) + 1 if back.size else 0
        raise TelemetryError(f"run = {run[k]} at row {k}: rows must be ordered by run from 0")
    n_valid = np.bincount(run)
    if np.any(n_valid == 0):
        raise TelemetryError(
            f"run {int(np.flatnonzero(n_valid == 0)[0])} missing: runs must be 0..R-1"
        )
    same = run[1:] == run[:-1]
    bad = np.flatnonzero(same & (np.diff(time) <= 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise TelemetryError(
            f"time not strictly increasing in run {run[k]} at row {k}: "
            f"{time[k]} after {time[k - 1]}"
        )
    start = np.concatenate([[0], np.cumsum(n_valid)[:-1]])
    pos = np.arange(run.size) - start[run]  # sample index of each row
    longest = int(np.argmax(n_valid))
    grid = time[start[longest] : start[longest] + n_valid[longest]]
    off = np.flatnonzero(time != grid[pos])
    if off.size:
        k = int(off[0])
        raise TelemetryError(
            f"time = {time[k]} at run {run[k]}, sample {pos[k]} differs from the grid of run "
            f"{longest} ({grid[pos[k]]}): all runs must share one time grid"
        )
    data = np.full((n_valid.size, grid.size, len(COLUMNS)), np.nan)
    data[run, pos] = values
    return Telemetry(grid.copy(), data, n_valid.astype(np.int64), metadata)


# --------------------------------------------------------------------------------------------
# Parquet
# --------------------------------------------------------------------------------------------


def _arrow_schema(metadata: Mapping[str, str]) -> pa.Schema:
    fields = [
        pa.field(
            "run", pa.int64(), nullable=False, metadata={"description": "run index within the file"}
        ),
        pa.field(
            "time",
            pa.float64(),
            nullable=False,
            metadata={"unit": "s", "description": "sample time"},
        ),
    ]
    fields += [
        pa.field(
            s.column,
            pa.float64(),
            nullable=False,
            metadata={"unit": s.unit, "description": s.description},
        )
        for s in SIGNALS
    ]
    return pa.schema(fields, metadata=dict(metadata))


def write_parquet(path: str | os.PathLike[str], telemetry: Telemetry) -> None:
    """Write telemetry as long-format Parquet, atomically.

    Parameters
    ----------
    path : path-like
        Target file; replaced only once the new file is complete.
    telemetry : Telemetry
        Data to write; only valid samples become rows.

    Notes
    -----
    Columns: ``run`` (int64), ``time`` (float64, s), then every
    :data:`~mexfdi.signals.COLUMNS` entry as float64 (flags too, so every signal column has
    one type). File key-value metadata holds ``telemetry.metadata`` plus
    ``mexfdi.schema_version``; each field carries ``unit`` and ``description`` in its Arrow
    field metadata.
    """
    run, time, values = _long(telemetry)
    schema = _arrow_schema(_file_metadata(telemetry))
    arrays = [pa.array(run), pa.array(time)] + [
        pa.array(values[:, j]) for j in range(values.shape[1])
    ]
    table = pa.Table.from_arrays(arrays, schema=schema)
    with atomic_open(path) as f:
        # Page checksums (CRC-32 of every data page), verified by read_parquet: a flipped
        # byte in the values fails the read instead of reading back as another number.
        pq.write_table(table, f, compression="zstd", write_page_checksum=True)


def read_parquet(path: str | os.PathLike[str]) -> Telemetry:
    """Read and validate a Parquet telemetry file written by :func:`write_parquet`.

    Parameters
    ----------
    path : path-like
        Parquet file.

    Returns
    -------
    Telemetry
        ``data`` of shape ``(runs, samples, signals)`` with NaN after each run's valid part.

    Raises
    ------
    TelemetryError
        Missing file or column, wrong column type, rows not ordered by run and strictly
        increasing time, runs not 0..R-1, different time grids, non-finite values, unknown
        schema version, a data page whose checksum does not match (a damaged file), or an
        unreadable file; the message names the file and the field.
    """
    path = Path(path)
    with reading(path, TelemetryError, "Parquet telemetry"):
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        names = set(pf.schema_arrow.names)
        for col in ("run", "time", *COLUMNS):
            if col not in names:
                raise TelemetryError(f"column {col!r} missing")
        raw = pf.schema_arrow.metadata or {}
        metadata = {k.decode(): v.decode() for k, v in raw.items() if not k.startswith(b"ARROW:")}
        table = pf.read(columns=["run", "time", *COLUMNS])

        def column(name: str, kinds: str) -> np.ndarray:
            col = table.column(name)
            if col.null_count:
                raise TelemetryError(f"column {name!r} has {col.null_count} null values")
            arr = col.to_numpy()
            if arr.dtype.kind not in kinds:
                raise TelemetryError(f"column {name!r} has type {col.type}, expected numeric")
            return arr

        run = column("run", "iu").astype(np.int64)
        time = column("time", "fiu").astype(np.float64)
        values = np.column_stack([column(c, "fiu").astype(np.float64) for c in COLUMNS])
        return _from_long(run, time, values, metadata)


# --------------------------------------------------------------------------------------------
# MCAP
# --------------------------------------------------------------------------------------------


def json_schema(group: str) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of one MCAP message of a group.

    Parameters
    ----------
    group : str
        Group name.

    Returns
    -------
    dict
        Object schema with ``run`` (integer), ``time`` (array of numbers, s) and one
        array-of-numbers property per signal (short name, e.g. ``g1``), all required and of
        equal length.
    """
    props: dict[str, Any] = {
        "run": {"type": "integer", "minimum": 0, "description": "run index within the file"},
        "time": {"type": "array", "items": {"type": "number"}, "description": "sample times [s]"},
    }
    indices(group)  # unknown group -> TelemetryError naming it
    for col in GROUPS[group]:
        s = signal(col)
        props[s.name] = {
            "type": "array",
            "items": {"type": "number"},
            "description": f"{s.description} [{s.unit}]",
        }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mexfdi.{group}",
        "description": f"{GROUP_DESCRIPTIONS[group]}; a block of consecutive samples of one run",
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


def write_mcap(path: str | os.PathLike[str], telemetry: Telemetry, block: int = 100) -> None:
    """Write telemetry as MCAP with one JSON channel per group, atomically.

    Parameters
    ----------
    path : path-like
        Target file; replaced only once the new file is complete.
    telemetry : Telemetry
        Data to write; ``time`` must be >= 0 (MCAP log times are unsigned nanoseconds).
    block : int, default 100
        Samples per message; the last block of a run may be shorter.

    Notes
    -----
    Topic ``/mexfdi/<group>``, message encoding ``json``, schema encoding ``jsonschema``
    (:func:`json_schema`). ``log_time`` and ``publish_time`` are the time of the block's first
    sample in ns, so runs overlap in log time and are told apart by the ``run`` field. A
    metadata record ``mexfdi`` holds ``telemetry.metadata`` and ``mexfdi.schema_version``.
    Floats are written with ``repr`` by :mod:`json`, which round-trips exactly.
    """
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise TelemetryError(f"block = {block!r}: must be an integer >= 1")
    if telemetry.time[0] < 0:
        raise TelemetryError(f"time[0] = {telemetry.time[0]}: MCAP log times must be >= 0")
    names = {g: [signal(c).name for c in cols] for g, cols in GROUPS.items()}
    with atomic_open(path) as f:
        writer = Writer(f)
        writer.start(profile="", library="mexfdi.telemetry")
        channels = {}
        for g in GROUPS:
            schema_id = writer.register_schema(
                name=f"mexfdi.{g}", encoding="jsonschema", data=json.dumps(json_schema(g)).encode()
            )
            channels[g] = writer.register_channel(
                topic=_TOPIC_PREFIX + g, message_encoding="json", schema_id=schema_id
            )
        seq = 0
        for r in range(telemetry.runs):
            for b in range(0, int(telemetry.n_valid[r]), block):
                e = min(b + block, int(telemetry.n_valid[r]))
                stamp = round(float(telemetry.time[b]) * 1e9)
                times = telemetry.time[b:e].tolist()
                for g, cols in names.items():
                    vals = telemetry.group(g)[r, b:e].T.tolist()
                    msg = {"run": r, "time": times, **dict(zip(cols, vals, strict=True))}
                    writer.add_message(
                        channels[g],
                        log_time=stamp,
                        data=json.dumps(msg).encode(),
                        publish_time=stamp,
                        sequence=seq,
                    )
                seq += 1
        writer.add_metadata(_MCAP_METADATA, _file_metadata(telemetry))
        writer.finish()


def read_mcap(path: str | os.PathLike[str]) -> Telemetry:
    """Read and validate an MCAP telemetry file written by :func:`write_mcap`.

    Parameters
    ----------
    path : path-like
        MCAP file.

    Returns
    -------
    Telemetry
        Arrays identical to those written.

    Raises
    ------
    TelemetryError
        Missing file, channel or signal, blocks of unequal length, channels that disagree on
        (run, time), a summary that disagrees with the messages, plus everything
        :func:`read_parquet` rejects; the message names the file and the field.
    """
    path = Path(path)
    with reading(path, TelemetryError, "MCAP telemetry"), open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        # Our writer always writes a summary; without one the file is truncated, and the
        # library's fallback would silently return whatever chunks survived.
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise TelemetryError("no summary section (truncated file?)")
        topics = {c.topic: c for c in summary.channels.values()}
        for g in GROUPS:
            ch = topics.get(_TOPIC_PREFIX + g)
            if ch is None:
                raise TelemetryError(f"channel {_TOPIC_PREFIX + g!r} missing")
            if ch.message_encoding != "json":
                raise TelemetryError(
                    f"channel {ch.topic!r}: message encoding {ch.message_encoding!r}, "
                    "expected 'json'"
                )
        metadata = next(
            (m.metadata for m in reader.iter_metadata() if m.name == _MCAP_METADATA), None
        )
        if metadata is None:
            raise TelemetryError(f"metadata record {_MCAP_METADATA!r} missing")

        blocks: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = {g: [] for g in GROUPS}
        wanted = [_TOPIC_PREFIX + g for g in GROUPS]
        count = 0
        for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
            g = channel.topic.removeprefix(_TOPIC_PREFIX)
            blocks[g].append(_decode_block(g, message.data))
            count += 1
        expected = sum(
            summary.statistics.channel_message_counts.get(topics[t].id, 0) for t in wanted
        )
        if count != expected:
            raise TelemetryError(
                f"read {count} messages but the summary counts {expected} (truncated file?)"
            )

        rows: tuple[np.ndarray, np.ndarray] | None = None
        parts = []
        for g, items in blocks.items():
            # Message order carries no meaning in MCAP (runs overlap in log time): order
            # blocks by (run, first time) and keep the order inside a block, so _from_long
            # still sees and rejects a block whose own times go backwards.
            items.sort(key=lambda it: (it[0], it[1][0] if it[1].size else -np.inf))
            run = np.concatenate(
                [np.full(t.size, r, np.int64) for r, t, _ in items] or [np.zeros(0, np.int64)]
            )
            time = np.concatenate([t for _, t, _ in items] or [np.zeros(0)])
            parts.append(np.concatenate([v for *_, v in items] or [np.zeros((0, len(GROUPS[g])))]))
            if rows is None:
                rows = (run, time)
            elif not (np.array_equal(rows[0], run) and np.array_equal(rows[1], time)):
                raise TelemetryError(
                    f"channel {_TOPIC_PREFIX + g!r} covers other (run, time) samples than "
                    f"{_TOPIC_PREFIX + next(iter(GROUPS))!r}"
                )
        assert rows is not None
        return _from_long(rows[0], rows[1], np.hstack(parts), metadata)


def _decode_block(group: str, payload: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """Decode one message: (run, time (n,), values (n, k)) with k the group's signals."""
    msg = json.loads(payload)
    where = f"channel {_TOPIC_PREFIX + group!r}"
    if not isinstance(msg, dict):
        raise TelemetryError(f"{where}: message is {type(msg).__name__}, expected an object")
    run = msg.get("run")
    if isinstance(run, bool) or not isinstance(run, int):
        raise TelemetryError(f"{where}: field 'run' = {run!r}, expected an integer")
    time = _numbers(msg.get("time"), f"{where}, run {run}: field 'time'")
    cols = []
    for col in GROUPS[group]:
        name = signal(col).name
        if name not in msg:
            raise TelemetryError(f"{where}, run {run}: column {col!r} (field {name!r}) missing")
        v = _numbers(msg[name], f"{where}, run {run}: column {col!r}")
        if v.size != time.size:
            raise TelemetryError(
                f"{where}, run {run}: column {col!r} has {v.size} values, time has {time.size}"
            )
        cols.append(v)
    return run, time, np.column_stack(cols)


def _numbers(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in value
    ):
        raise TelemetryError(f"{where} must be an array of numbers, got {str(value)[:80]}")
    return np.asarray(value, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Dispatch on suffix
# --------------------------------------------------------------------------------------------

_READERS = {".parquet": read_parquet, ".mcap": read_mcap}
_WRITERS = {".parquet": write_parquet, ".mcap": write_mcap}


def _suffix(path: str | os.PathLike[str]) -> str:
    suffix = Path(path).suffix
    if suffix not in _READERS:
        raise TelemetryError(
            f"{path}: unknown telemetry suffix {suffix!r}, expected one of {sorted(_READERS)}"
        )
    return suffix


def read(
    path: str | os.PathLike[str], ts: float | None = None, n_samples: int | None = None,
    expect: Mapping[str, str] | None = None,
) -> Telemetry:
    """Read a ``.parquet`` or ``.mcap`` file (:func:`read_parquet`, :func:`read_mcap`).

    Parameters
    ----------
    path : path-like
    ts : float, optional
        The config's sample time, s. Given (every pipeline stage gives it), the data are also
        checked as the pipeline's telemetry by
        :func:`~mexfdi.files.telemetry_checks.check_pipeline`.
    n_samples : int, optional
        The config's samples per run, checked with ``ts``.
    expect : mapping of str to str, optional
        Metadata the file must carry, such as the ``scenario`` a stage reads and the
        ``config_hash`` of the config it runs with: a swapped, copied or stale file stops here.

    Raises
    ------
    TelemetryError
        Naming the file, and the metadata field with its value and the one expected.
    """
    tel = _READERS[_suffix(path)](path)
    if ts is not None:
        check_pipeline(tel, float(ts), str(path), n_samples)
    for key, want in (expect or {}).items():
        got = tel.metadata.get(key)
        if got != want:
            raise TelemetryError(
                f"{path}: metadata {key!r} is {got!r}, expected {want!r} (a file of another "
                "scenario or config: rerun the datasets stage)")
    return tel


def write(path: str | os.PathLike[str], telemetry: Telemetry) -> None:
    """Write a ``.parquet`` or ``.mcap`` file (:func:`write_parquet`, :func:`write_mcap`)."""
    _WRITERS[_suffix(path)](path, telemetry)
