"""Atomic writes: a target is either the complete new content or untouched."""

from __future__ import annotations

import os
import stat

import pytest

from mexfdi.fileio import atomic_open, atomic_path, write_text


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path) -> None:
    target = tmp_path / "sub" / "a.tsv"
    write_text(target, "old\n")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as f:
        f.write("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.tsv"]


def test_atomic_path_keeps_the_suffix_and_umask_permissions(tmp_path) -> None:
    target = tmp_path / "fig.png"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".png" and not tmp.exists()
        tmp.write_bytes(b"x")
    assert target.read_bytes() == b"x"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
