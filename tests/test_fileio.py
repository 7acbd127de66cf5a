"""Atomic writes: a target is either the complete new content or untouched."""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from mexfdi.errors import ResultsWriteError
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


@pytest.fixture
def mounted(tmp_path):
    """``mounted(options)``: a small tmpfs at a fresh folder (unmounted after the test);
    skipped with the reason where this process cannot mount one (not root, no tmpfs)."""
    points = []

    def mount(options: str) -> Path:
        point = tmp_path / f"mnt{len(points)}"
        point.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'not root'})")
        points.append(point)
        return point

    yield mount
    for point in points:
        subprocess.run(["umount", str(point)], check=False)


def test_read_only_disk_is_one_error_naming_the_file(mounted) -> None:
    # It was OSError [Errno 30] from the temporary path, then a second one from its cleanup.
    ro = mounted("ro,size=64k")
    with pytest.raises(ResultsWriteError) as info:
        write_text(ro / "sub" / "a.tsv", "x\n")
    assert str(info.value) == (f"{ro / 'sub' / 'a.tsv'}: cannot write it: Read-only file "
                               "system (EROFS)")
    assert info.value.errno == errno.EROFS


def test_full_disk_is_one_error_and_leaves_nothing(mounted) -> None:
    full = mounted("size=64k")
    with pytest.raises(ResultsWriteError, match=r"No space left on device \(ENOSPC\)"):
        write_text(full / "big.tsv", "x" * (1 << 20))
    assert list(full.iterdir()) == []


def test_the_cli_says_one_line_on_a_read_only_results_folder(mounted) -> None:
    ro = mounted("ro,size=64k")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "mexfdi", "config", "--config",
                           str(root / "config" / "config.yaml"), "--out",
                           str(ro / "results" / "config.json")],
                          capture_output=True, text=True, cwd=root)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0] == (f"mexfdi config: error: {ro / 'results' / 'config.json'}: cannot write "
                        "it: Read-only file system (EROFS)")
