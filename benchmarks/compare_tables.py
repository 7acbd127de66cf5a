"""Where two studies' tables differ, cell by cell (prints the differences; exit 1 if any).

Usage (from the project root)::

    python benchmarks/compare_tables.py BEFORE/results/tables AFTER/results/tables

Every ``*.tsv`` of either folder is compared cell by cell; a table present in one folder only
is a difference. ``python -m mexfdi checksums`` says which files of a study differ from the
published manifest; this says which figures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _rows(path: Path) -> list[list[str]]:
    """The table's rows, header first."""
    return [line.split("\t") for line in path.read_text(encoding="utf-8").splitlines()]


def differences(before: Path, after: Path) -> list[str]:
    """Human-readable differences between the TSV tables of two folders (empty if none)."""
    names = sorted({p.name for p in before.glob("*.tsv")} | {p.name for p in after.glob("*.tsv")})
    out: list[str] = []
    for name in names:
        a, b = before / name, after / name
        if not a.exists() or not b.exists():
            out.append(f"{name}: only in {after if b.exists() else before}")
            continue
        ra, rb = _rows(a), _rows(b)
        if len(ra) != len(rb):
            out.append(f"{name}: {len(ra)} rows before, {len(rb)} after")
            continue
        header = ra[0] if ra else []
        for k, (x, y) in enumerate(zip(ra, rb, strict=True)):
            for j, (u, v) in enumerate(zip(x, y, strict=False)):
                if u != v:
                    col = header[j] if j < len(header) else str(j)
                    out.append(f"{name}: row {k} column {col}: {u!r} -> {v!r}")
            if len(x) != len(y):
                out.append(f"{name}: row {k} has {len(x)} fields before, {len(y)} after")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    args = ap.parse_args()
    for folder in (args.before, args.after):
        if not folder.is_dir():
            print(f"not a folder: {folder}", file=sys.stderr)
            return 2
    diff = differences(args.before, args.after)
    n = len(list(args.before.glob("*.tsv")))
    for line in diff[:200]:
        print(line)
    print(f"{n} tables compared: "
          f"{'identical' if not diff else f'{len(diff)} differences'}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
