"""File helpers: atomic writes, and the checked reading of files (the project's ``.npz`` formats).

Every write and checked read is noted in the stage's lineage (:mod:`mexfdi.lineage`), and a
read file is checked against the record of the stage that wrote it. Every artefact of the
pipeline is either complete or absent: a stage that fails part-way
must leave nothing half-written in ``results/`` (the design rule of the project), so all
writers go through :func:`atomic_path`, :func:`atomic_open` and :func:`write_text`. Readers
open their files inside :func:`reading`, and those of the project's own ``.npz`` formats
(model files, residual banks) through :func:`read_npz`, which does so too: a missing, corrupt
or foreign file fails with the reader's typed error naming the file, the same way everywhere.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

from mexfdi import lineage
from mexfdi.errors import ResultsWriteError

#: Start of this process (seconds since the epoch, as file modification times): a temporary
#: file older than this was left by an earlier process, which can no longer be writing it.
_PROCESS_START = time.time()
_TMP_RE = r"\.{name}\.[0-9a-f]{{32}}\.tmp{suffix}"


def temp_name(target: Path) -> Path:
    """A fresh temporary path next to ``target``: ``.<name>.<32 hex>.tmp<suffix>``."""
    return target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp{target.suffix}")


def remove_stale_temps(target: str | os.PathLike[str]) -> list[Path]:
    """Delete the temporary files of ``target`` left by killed earlier writers.

    Only files of ``target``'s own pattern (:func:`temp_name`) whose modification time is
    before the start of this process are removed: a writer running in parallel on another
    target, or on this one in this process, is never touched.

    Returns
    -------
    list of Path
        The files removed.
    """
    target = Path(target)
    pattern = re.compile(_TMP_RE.format(name=re.escape(target.name),
                                        suffix=re.escape(target.suffix)))
    removed = []
    try:
        candidates = list(target.parent.glob(f".{glob.escape(target.name)}.*.tmp*"))
    except OSError:
        return removed
    for p in candidates:
        if pattern.fullmatch(p.name) is None:
            continue
        try:
            if p.stat().st_mtime < _PROCESS_START:
                p.unlink()
                removed.append(p)
        except FileNotFoundError:
            continue
    return removed


def fsync_path(path: str | os.PathLike[str], directory: bool = False) -> None:
    """Flush a file's (or a directory's entries') data to disk."""
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path next to ``path``, renamed over it only if the block succeeds.

    The temporary name keeps the target's suffix (writers that infer the format from it,
    such as matplotlib, see the right one) and is not created here, so the writer creates
    it with the usual umask permissions. Same directory, so the rename is atomic. Before the
    block, temporary files of the same target left by an earlier, killed process are deleted
    (:func:`remove_stale_temps`); after it, the file is synced to disk before the rename and
    the directory after it, so a crash leaves either the old or the new complete file.
    """
    target = Path(path)
    tmp = temp_name(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(target)
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, target)
        fsync_path(target.parent, directory=True)
        lineage.note_written(target)
    except BaseException as exc:
        # On a read-only disk the unlink fails too: the first error is the one to report.
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, ResultsWriteError):
            raise write_error(target, exc) from exc
        raise


def write_error(target: str | os.PathLike[str], exc: OSError) -> ResultsWriteError:
    """``exc``, a failure to write ``target``, as the one-line error naming the file and the
    system's reason (``No space left on device (ENOSPC)``)."""
    name = errno.errorcode.get(exc.errno, "") if exc.errno is not None else ""
    reason = exc.strerror or str(exc)
    err = ResultsWriteError(f"{target}: cannot write it: {reason}" + (f" ({name})" if name
                                                                         else ""))
    err.errno, err.filename = exc.errno, str(target)
    return err


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file for writing (``"wb"`` or ``"w"``); it replaces ``path``, synced
    to disk (by :func:`atomic_path`), only if the block succeeds."""
    with atomic_path(path) as tmp, open(tmp, mode.replace("w", "x")) as f:
        yield f


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)


@contextlib.contextmanager
def reading(path: str | os.PathLike[str], error: type[Exception], what: str,
            container: str | None = None) -> Iterator[Path]:
    """Turn any failure while reading ``path`` into ``error`` naming the file.

    Readers of binary formats (numpy, pyarrow, mcap) raise many types for damaged input
    (ArrowInvalid, OSError from thrift, checksum mismatches, McapError, struct.error, zstd
    errors, BadZipFile, EOFError, ...); callers need one type, with the file's name and what it
    should have been.

    Parameters
    ----------
    path : path-like
    error : exception type
        Raised with ``"<path>: no such <what> file"`` when the file is missing, with
        ``"<path>: <message>"`` when the block raises it, and with ``"<path>: not a readable
        <what> file (<type>: <message>)"`` when the block raises anything else.
    what : str
        What the file should be ("Parquet telemetry", "campaign outcome", "model").
    container : str, optional
        The container format of a project file when ``what`` does not name it (``".npz"``):
        the message of an unreadable file is then ``"not a readable <container> <what> file
        (<message>)"``, the library's message without its type.
    """
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: no such {what} file")
    lineage.check(p)
    try:
        yield p
    except error as exc:
        raise error(f"{p}: {exc}") from exc
    except Exception as exc:
        if container is not None:
            raise error(f"{p}: not a readable {container} {what} file ({exc})") from exc
        raise error(f"{p}: not a readable {what} file ({type(exc).__name__}: {exc})") from exc


def read_npz(path: str | os.PathLike[str], file_format: str, error: type[Exception],
             kind: str) -> dict[str, np.ndarray]:
    """Every array of a project ``.npz`` file, loaded without pickle, format tag checked.

    Parameters
    ----------
    path : path-like
    file_format : str
        Expected value of the file's ``format`` field.
    error : exception type
        Raised (with a message naming the file and, for a wrong tag, the field) when the
        file is missing, unreadable or of another format.
    kind : str
        What the file is, for the messages (``"model"``, ``"bank"``).
    """
    with reading(path, error, kind, ".npz") as p, np.load(p, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    fmt = data.get("format")
    if fmt is None or str(fmt) != file_format:
        raise error(f"{p}: field 'format' is {fmt!r}, expected {file_format!r}")
    return data
