"""Lineage: what wrote each results file and from what, so that a file changed since (a hand
edit, a swap, a copy from another study) stops the stage that reads it.

Every file a stage writes gets a record beside it, ``<folder>/.lineage/<name>.json``: its
SHA-256, the stage (the CLI subcommand), the SHA-256 of every file the stage read, and the
hand edits accepted upstream. A stage reading a file with a record checks the file against
it first (:func:`check`): another hash is a :class:`~mexfdi.errors.LineageError` naming the
file, the stage that wrote it and the two ways on (regenerate it, or accept the edit). A
file without a record (a user's telemetry, a config, results of an older version) is read as
it is.

A deliberate edit is accepted by naming the file in ``MEXFDI_ACCEPT_EDITED`` (paths
separated by ``os.pathsep``): its record is rewritten with the new hash and the file marked
edited, and every file computed from it carries the mark on (:func:`edits_behind`), so the
tables say that they rest on an edited file.

A process keeps a journal of its stage's files: :func:`check` notes each file read and
:func:`note_written` each file written (:mod:`mexfdi.fileio` calls them for every checked
read and atomic write, the CLI for its input arguments), then :func:`write_records` writes
the records once the stage has succeeded, or :func:`discard` forgets them when it failed.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mexfdi.errors import LineageError, ResultsWriteError

#: Environment variable listing the files whose hand edits are accepted.
ACCEPT_ENV = "MEXFDI_ACCEPT_EDITED"
FORMAT = "mexfdi.lineage/1"

_read: dict[Path, str] = {}  # file read → its SHA-256
_written: list[Path] = []
_hashes: dict[tuple[Path, int, int], str] = {}  # (file, size, mtime_ns) → SHA-256


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, hex, read in blocks of 1 MiB (size costs no memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _digest(path: Path) -> str:
    # A file read twice by one stage (its JSON, then the arrays it names) is hashed once.
    st = path.stat()
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _hashes:
        _hashes[key] = sha256_file(path)
    return _hashes[key]


def record_path(path: str | os.PathLike[str]) -> Path:
    """The lineage record of ``path``: ``<folder>/.lineage/<name>.json``."""
    p = Path(path)
    return p.parent / ".lineage" / f"{p.name}.json"


def read_record(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The lineage record of ``path``, None where it has none (or an unreadable one: a
    record is evidence, never a reason to stop)."""
    try:
        doc = json.loads(record_path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        return None
    return doc


def accepted() -> set[Path]:
    """The files named in ``MEXFDI_ACCEPT_EDITED``, resolved."""
    raw = os.environ.get(ACCEPT_ENV, "")
    return {Path(p).resolve() for p in raw.split(os.pathsep) if p.strip()}


def check(path: str | os.PathLike[str]) -> None:
    """Check ``path`` against its lineage record, and note it read by this process's stage.

    Raises
    ------
    LineageError
        The file's SHA-256 is not its record's, and the file is not named in
        ``MEXFDI_ACCEPT_EDITED``.
    """
    p = Path(path)
    if not p.is_file():
        return  # the reader names a missing file
    digest = _digest(p)
    rec = read_record(p)
    if rec is not None and rec.get("sha256") != digest:
        if p.resolve() not in accepted():
            raise LineageError(
                f"{p}: changed since `mexfdi {rec.get('stage')}` wrote it (sha256 "
                f"{str(rec.get('sha256'))[:12]}… in {record_path(p)}, the file has "
                f"{digest[:12]}…). Delete it and run the workflow again to regenerate it, "
                f"or, to use the edited file, set {ACCEPT_ENV}={p} (the tables then say "
                "they rest on an edited file).")
        edited = sorted({*rec.get("edited", []), str(p)})
        _write_record(p, {**rec, "sha256": digest, "edited": edited, "accepted_edit": True})
    _read[p] = digest


def note_written(path: str | os.PathLike[str]) -> None:
    """Note a file this process's stage has just written, and drop its old record: a file
    rewritten by a stage that then dies has no record rather than a wrong one."""
    p = Path(path)
    record_path(p).unlink(missing_ok=True)
    _written.append(p)


def edits_behind(paths: Iterable[str | os.PathLike[str]]) -> list[str]:
    """The accepted hand edits that the files ``paths`` rest on (their records' ``edited``)."""
    out: set[str] = set()
    for p in paths:
        rec = read_record(p)
        if rec is not None:
            out.update(rec.get("edited", []))
    return sorted(out)


def write_records(stage: str) -> list[Path]:
    """Write the record of every file this process wrote and still holds: its hash, the
    ``stage``, the files read and the edits they rest on; then clear the journal.

    Returns
    -------
    list of Path
        The records written.
    """
    inputs = {str(p): h for p, h in sorted(_read.items()) if p not in set(_written)}
    edited = edits_behind(inputs)
    out = []
    for p in dict.fromkeys(_written):
        if p.is_file():
            _write_record(p, {"format": FORMAT, "file": p.name, "sha256": sha256_file(p),
                              "stage": stage, "inputs": inputs, "edited": edited})
            out.append(record_path(p))
    discard()
    return out


def discard() -> None:
    """Clear the journal: a stage that failed leaves the files it wrote without records
    (:func:`note_written` dropped their old ones)."""
    _read.clear()
    _written.clear()


def _write_record(path: Path, doc: dict[str, Any]) -> None:
    # Atomic like every results file (temporary name, then a rename), but not journalled.
    target = record_path(path)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=True), encoding="utf-8")
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ResultsWriteError(f"{target}: cannot write it: {exc.strerror or exc}") from exc
