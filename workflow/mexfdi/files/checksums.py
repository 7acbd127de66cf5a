"""The published checksums of a study, and their check against a results folder.

A study's numbers reproduce bit for bit on any machine whose numerics are pinned
(:mod:`mexfdi.jobenv`, ``provenance.json``'s ``numerics.pinned``). Its manifest, such as
``config/default.sha256``, lists the SHA-256 of every file that must reproduce
(:data:`REPRODUCIBLE`) in the text format of GNU ``sha256sum``: one ``<64 hex>  <path>`` line
per file, the path relative to the results folder, sorted by path, after a comment line
(``sha256sum -c`` skips lines that begin with ``#``). So either of::

    python -m mexfdi checksums --results results --manifest config/default.sha256
    cd results && sha256sum -c ../config/default.sha256

checks a study. :func:`check` also reports reproducible files the manifest does not list
(``unexpected``), which ``sha256sum -c`` cannot see.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

from mexfdi.errors import ManifestError
from mexfdi.fileio import write_text
from mexfdi.lineage import sha256_file

__all__ = [
    "REPRODUCIBLE",
    "STATUSES",
    "Entry",
    "ManifestError",
    "Report",
    "check",
    "digest",
    "read_manifest",
    "render",
    "write_manifest",
]

#: Glob patterns, relative to the results folder, of the files that must reproduce bit for
#: bit: the config, data, models, tables and every other computed product. Not figures
#: (*.png), recordings (rerun/), logs/, benchmarks/, timing/ (measured CPU and wall times)
#: or provenance.json: they depend on the host, the clock or the plotting library.
REPRODUCIBLE = (
    "config.json",
    "data/*.parquet",
    "data/*.mcap",
    "models/*.npz",
    "ident/order_sweep.tsv",
    "ident/vaf_table.tsv",
    "ident/sweep/*.tsv",
    "design/*.npz",
    "design/*.json",
    "design/*.tsv",
    "design/*.md",
    "tuning/*.json",
    "tuning/*.tsv",
    "campaign/*.parquet",
    "tables/*.tsv",
    "tables/*.md",
    "tables/*.tex",
    "tables/*.html",
    "ident/vaf_table.html",
)
#: Products of the targets outside the default one (``replication``, ``robustness``): they
#: reproduce too, but a default study's manifest does not hold them, so a folder that also
#: ran them still checks against it.
OPTIONAL = ("tables/replication.*", "tables/robustness.*")

#: The first line of a written manifest (``sha256sum -c`` skips it, as :func:`read_manifest`).
HEADER = "# mexfdi checksums: SHA-256 of the reproducible files, paths relative to results/"

Status = Literal["same", "differs", "missing", "unexpected"]

#: The statuses of a file in a :class:`Report`, in the order of its summary.
STATUSES: tuple[Status, ...] = ("same", "differs", "missing", "unexpected")

#: A line of the format: the digest, a space, a space (text) or ``*`` (binary), the path.
_LINE = re.compile(r"([0-9a-fA-F]{64}) [ *](.+)")



@dataclass(frozen=True)
class Entry:
    """One file of a check.

    Attributes
    ----------
    path : str
        Relative to the results folder, ``/``-separated.
    status : {"same", "differs", "missing", "unexpected"}
    expected, actual : str or None
        SHA-256 hex digests in the manifest and of the file (None where there is none).
    """

    path: str
    status: Status
    expected: str | None
    actual: str | None


@dataclass(frozen=True)
class Report:
    """The outcome of :func:`check`: one entry per file, sorted by path."""

    entries: tuple[Entry, ...]

    @property
    def ok(self) -> bool:
        """Every file of the manifest is the same and no reproducible file is unlisted."""
        return all(e.status == "same" for e in self.entries)

    def count(self, status: Status) -> int:
        """How many files have ``status``."""
        return sum(e.status == status for e in self.entries)


def _reproducible(results: Path) -> list[str]:
    found: set[str] = set()
    for pattern in REPRODUCIBLE:
        for p in results.glob(pattern):
            # Dot files are the temporaries of writers (fileio.temp_name), not products.
            if p.is_file() and not p.name.startswith("."):
                found.add(p.relative_to(results).as_posix())
    optional = {p.relative_to(results).as_posix() for pattern in OPTIONAL
                for p in results.glob(pattern)}
    return sorted(found - optional)


def digest(results: str | os.PathLike[str]) -> dict[str, str]:
    """SHA-256 of every reproducible file of a results folder.

    Parameters
    ----------
    results : path-like
        The results folder (``results/``); a missing folder has no files.

    Returns
    -------
    dict
        Path relative to ``results`` (``/``-separated) → hex digest, sorted by path. Files
        are read in blocks of 1 MiB, so size costs no memory.
    """
    root = Path(results)
    return {rel: sha256_file(root / rel) for rel in _reproducible(root)}


def render(digests: dict[str, str]) -> str:
    """The manifest text of ``digests`` (:func:`digest`): header, then sorted lines.

    Raises
    ------
    ManifestError
        For a path that the format cannot hold (a newline or backslash in it).
    """
    lines = [HEADER]
    for rel in sorted(digests):
        if "\n" in rel or "\\" in rel:
            # sha256sum would escape such names; no product of the study has one.
            raise ManifestError(f"{rel!r}: a file name with a newline or backslash")
        lines.append(f"{digests[rel]}  {rel}")
    return "\n".join(lines) + "\n"


def write_manifest(results: str | os.PathLike[str], out: str | os.PathLike[str]) -> int:
    """Write the manifest of a results folder's reproducible files to ``out`` atomically.

    Returns
    -------
    int
        The number of files listed.

    Raises
    ------
    ManifestError
        When the folder holds no reproducible file (a manifest of nothing checks nothing).
    """
    digests = digest(results)
    if not digests:
        raise ManifestError(f"{os.fspath(results)}: no reproducible file in the results folder")
    write_text(out, render(digests))
    return len(digests)


def read_manifest(manifest: str | os.PathLike[str]) -> dict[str, str]:
    """The entries of a manifest: relative path → lower-case hex digest.

    Lines beginning with ``#`` and blank lines are skipped, as ``sha256sum -c`` does.

    Raises
    ------
    ManifestError
        Naming the file, and the line number and text of a malformed line: not the format,
        a path that leaves the results folder, or a path listed twice.
    """
    name = os.fspath(manifest)
    try:
        with open(manifest, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError as exc:
        raise ManifestError(f"{name}: no such manifest file") from exc
    except OSError as exc:
        raise ManifestError(f"{name}: cannot read the manifest ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ManifestError(f"{name}: the manifest is not UTF-8 text ({exc})") from exc
    out: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        m = _LINE.fullmatch(line)
        if m is None:
            raise ManifestError(f"{name}: line {number} is not '<64 hex>  <path>': {line!r}")
        hexdigest, rel = m.group(1).lower(), m.group(2)
        parts = PurePosixPath(rel).parts
        if rel.startswith("/") or ".." in parts or "\\" in rel:
            raise ManifestError(f"{name}: line {number} names a path outside the results "
                                f"folder: {line!r}")
        rel = PurePosixPath(rel).as_posix()
        if rel in out:
            raise ManifestError(f"{name}: line {number} lists {rel!r} again: {line!r}")
        out[rel] = hexdigest
    return out


def check(results: str | os.PathLike[str], manifest: str | os.PathLike[str]) -> Report:
    """Compare a results folder with a manifest.

    Every file the manifest lists is ``same``, ``differs`` or ``missing``; every reproducible
    file (:data:`REPRODUCIBLE`) of the folder it does not list is ``unexpected``.

    Raises
    ------
    ManifestError
        When the manifest cannot be read or has a malformed line (:func:`read_manifest`).
    """
    expected = read_manifest(manifest)
    root = Path(results)
    present = set(_reproducible(root))
    entries = []
    for rel in sorted(expected.keys() | present):
        want = expected.get(rel)
        p = root / rel
        have = sha256_file(p) if p.is_file() else None
        if want is None:
            status: Status = "unexpected"
        elif have is None:
            status = "missing"
        else:
            status = "same" if have == want else "differs"
        entries.append(Entry(rel, status, want, have))
    return Report(tuple(entries))
