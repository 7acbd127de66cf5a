"""Tab-separated text: the one writer and the one plain reader of the project's TSV tables.

Every table the pipeline writes (order sweeps, trade-off curves, Monte-Carlo tables, the
failure pattern) is one header line of column names and one line per row, tab-separated, no
quoting, so ``pandas.read_csv(sep="\\t")`` and pyarrow's CSV reader read each file as one
table. How a value is printed is the caller's (each table has its own precision); the layout
is here.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

#: How one value of a column is printed: ``fmt(value, column) -> text``.
Formatter = Callable[[Any, str], str]


def to_text(rows: Sequence[Mapping[str, Any]], cols: Sequence[str], fmt: Formatter) -> str:
    """Tab-separated text of ``rows`` (header ``cols``, one line per row, final newline)."""
    lines = ["\t".join(cols)] + ["\t".join(fmt(r[c], c) for c in cols) for r in rows]
    return "\n".join(lines) + "\n"


def read(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of a TSV file as dictionaries keyed by its header (values unparsed)."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def _four_decimals(v: Any, col: str) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4f}"
    return str(v)


def scores(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> str:
    """Tab-separated text of a table of scores (order sweeps, trade-off curves): floats to
    four decimals, ``nan`` for a non-finite one."""
    return to_text(rows, cols, _four_decimals)


def figures(counts: Sequence[str], plain: Sequence[str] = ("fault_time",)) -> Formatter:
    """The formatter of a table of figures: the columns ``counts`` as integers, ``plain`` in
    the shortest form (``%g``), every other float to three decimals, ``nan`` for NaN."""

    def fmt(v: Any, col: str) -> str:
        if col in counts:
            return str(int(v))
        if col in plain:
            return f"{float(v):g}"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.3f}"
        return str(v)

    return fmt
