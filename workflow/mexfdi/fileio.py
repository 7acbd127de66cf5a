"""Atomic file writes: every artefact of the pipeline is either complete or absent.

A stage that fails part-way must leave nothing half-written in ``results/`` (the design
rule of the project); all writers go through these three helpers.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO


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
