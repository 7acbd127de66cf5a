"""File helpers: atomic writes, and the checked opening of the project's ``.npz`` files.

Every artefact of the pipeline is either complete or absent: a stage that fails part-way
must leave nothing half-written in ``results/`` (the design rule of the project), so all
writers go through :func:`atomic_path`, :func:`atomic_open` and :func:`write_text`. The
readers of the project's own ``.npz`` formats (model files, residual banks) open them with
:func:`read_npz`, so a missing, corrupt or foreign file fails the same way everywhere.
"""

from __future__ import annotations

import contextlib
import os
import uuid
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path next to ``path``, renamed over it only if the block succeeds.

    The temporary name keeps the target's suffix (writers that infer the format from it,
    such as matplotlib, see the right one) and is not created here, so the writer creates
    it with the usual umask permissions. Same directory, so the rename is atomic.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp{target.suffix}")
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file for writing (``"wb"`` or ``"w"``); it replaces ``path``, synced
    to disk, only if the block succeeds."""
    with atomic_path(path) as tmp, open(tmp, mode.replace("w", "x")) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)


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
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError as exc:
        raise error(f"{p}: no such {kind} file") from exc
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise error(f"{p}: not a readable .npz {kind} file ({exc})") from exc
    fmt = data.get("format")
    if fmt is None or str(fmt) != file_format:
        raise error(f"{p}: field 'format' is {fmt!r}, expected {file_format!r}")
    return data
