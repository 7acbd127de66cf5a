"""What an interrupted campaign job keeps: each finished batch of runs, so that its rerun
judges only the batches it had not finished.

A job takes its shards' runs a batch at a time, every shard of the batch at once
(:func:`mexfdi.campaign.shards.run_shards`), and writes its outcome files only at the end,
and a job killed after most of its batches would lose them all. :class:`BatchStore` saves
each batch's rows (outcome and process time, the shards' wall-time shares) as it finishes, in
a folder keyed by everything the rows depend on: the config, the detector and thresholds
files and the library's own source. A rerun with the same key takes the saved batches as
they are; any other key finds an empty folder. The job removes the folder once its files
are written.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mexfdi.campaign.outcomes import CAMPAIGN_COLUMNS, CPU_TIME, schema
from mexfdi.errors import OutcomeError
from mexfdi.fileio import atomic_path, reading

__all__ = ["BatchStore", "inputs_key"]

#: The columns of a saved batch: the outcome row and its process time.
_COLUMNS = (*CAMPAIGN_COLUMNS, CPU_TIME)


def inputs_key(files: Iterable[str | os.PathLike[str]], names: Sequence[str]) -> str:
    """A digest of the files a job's rows depend on, of ``names`` (the config's hash, the
    shards) and of the library's source (another code gives other rows), 16 hex digits."""
    h = hashlib.sha256()
    library = Path(__file__).resolve().parents[1]
    sources = sorted(library.rglob("*.py"))
    for p in [*map(Path, files), *sources]:
        h.update(str(p.name).encode() + b"\0" + p.read_bytes() + b"\0")
    h.update("\0".join(names).encode())
    return h.hexdigest()[:16]


class BatchStore:
    """The finished batches of one job, in ``folder / key``.

    Parameters
    ----------
    folder : path-like
        The job's resume folder (the rule names it; not a result).
    key : str
        :func:`inputs_key` of the job.
    """

    def __init__(self, folder: str | os.PathLike[str], key: str) -> None:
        self.folder = Path(folder)
        self.path = self.folder / key

    def _file(self, runs: Sequence[int], shard: str) -> Path:
        return self.path / f"{shard}_{runs[0]}-{runs[-1]}.parquet"

    def load(self, runs: Sequence[int], shards: Sequence[str]
             ) -> list[tuple[list[dict[str, Any]], float]] | None:
        """Each shard's rows and wall-time share of batch ``runs``, or None where the batch
        did not finish (a shard's file is missing)."""
        files = [self._file(runs, s) for s in shards]
        if not all(f.exists() for f in files):
            return None
        out = []
        for f in files:
            with reading(f, OutcomeError, "saved campaign batch"):
                t = pq.read_table(f, page_checksum_verification=True)
            if t.schema.remove_metadata() != schema(_COLUMNS):
                raise OutcomeError(f"{f}: not a saved batch of this code's columns")
            out.append((t.to_pylist(), float(t.schema.metadata[b"wall_s"])))
        return out

    def save(self, runs: Sequence[int], shards: Sequence[str],
             parts: Sequence[tuple[Sequence[Mapping[str, Any]], float]]) -> None:
        """Save batch ``runs``: per shard its rows (:data:`_COLUMNS`) and wall-time share, s."""
        for shard, (rows, wall) in zip(shards, parts, strict=True):
            meta = {"wall_s": json.dumps(wall)}
            table = pa.Table.from_pylist([{c: r[c] for c in _COLUMNS} for r in rows],
                                         schema=schema(_COLUMNS).with_metadata(meta))
            with atomic_path(self._file(runs, shard)) as tmp:
                pq.write_table(table, tmp, write_page_checksum=True)

    def clear(self) -> None:
        """Remove the job's resume folder (its files are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)
