"""The headline figures of a study, generated from its headline tables.

The README's "Headline results" block is :func:`render`'s text for the default study, between
the markers :data:`BEGIN` and :data:`END`: ``python -m mexfdi summary --write README.md``
writes it, ``--check README.md`` fails when it differs from what the study's tables say (CI
runs it after the default study), so no figure there is typed by hand.

Per detector: its headline setting, its false-alarm rate on the campaign's fault-free runs
with the Clopper–Pearson 95 % upper bound, and per fault case over the campaign's fault times
(one value, or the range): the correct-isolation rate beside its isolability bound, the rate
of runs with the true fault in their diagnosis set, and the median detection time.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mexfdi import tsv
from mexfdi.errors import SummaryError

__all__ = ["BEGIN", "END", "CaseFigures", "DetectorSummary", "SummaryError", "check", "read",
           "render", "replace_block"]

BEGIN = "<!-- headline figures: written by `python -m mexfdi summary --write`; do not edit -->"
END = "<!-- end of headline figures -->"


@dataclass(frozen=True)
class CaseFigures:
    """One fault case's headline figures, one value per fault time.

    Attributes
    ----------
    case : str
    correct, bound, in_set : tuple of float
        Correct-isolation rate, its isolability bound, and the rate of runs detected with the
        true fault in their diagnosis set.
    median_detection : tuple of float
        Median detection time, s (NaN: no detection).
    """

    case: str
    correct: tuple[float, ...]
    bound: tuple[float, ...]
    in_set: tuple[float, ...]
    median_detection: tuple[float, ...]


@dataclass(frozen=True)
class DetectorSummary:
    """One detector's headline figures.

    Attributes
    ----------
    detector, setting : str
    runs, fault_free_runs : int
        Monte-Carlo runs per cell, and fault-free runs.
    false_alarm_rate, false_alarm_upper : float
        Per-run false-alarm rate on the fault-free runs and its 95 % upper bound.
    cases : tuple of CaseFigures
        Per fault case, in the table's order.
    """

    detector: str
    setting: str
    runs: int
    fault_free_runs: int
    false_alarm_rate: float
    false_alarm_upper: float
    cases: tuple[CaseFigures, ...]


def _number(path: Path, row: dict[str, str], col: str) -> float:
    try:
        return float(row[col])
    except (KeyError, TypeError, ValueError):
        raise SummaryError(f"{path}: column {col!r} is {row.get(col)!r}, expected a number") \
            from None


def read(tables: str | os.PathLike[str], thresholds: str | os.PathLike[str]
         ) -> list[DetectorSummary]:
    """Every detector's headline figures from ``tables/{detector}_headline.tsv`` and the
    headline setting's name from ``thresholds`` (``tuning/thresholds.json``).

    Raises
    ------
    SummaryError
        No headline table, a column missing or not a number, a detector without a headline.
    """
    try:
        doc = json.loads(Path(thresholds).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SummaryError(f"{thresholds}: cannot be read as JSON ({e})") from None
    # In the config's detector order, which the thresholds document keeps.
    order = {d: i for i, d in enumerate(doc)} if isinstance(doc, dict) else {}
    paths = sorted(Path(tables).glob("*_headline.tsv"),
                   key=lambda p: (order.get(p.name.removesuffix("_headline.tsv"), len(order)),
                                  p.name))
    if not paths:
        raise SummaryError(f"{tables}: no headline table (*_headline.tsv)")
    out = []
    for p in paths:
        det = p.name.removesuffix("_headline.tsv")
        try:
            setting = doc[det]["headline"]["setting"]
            rows = tsv.read(p)
        except (KeyError, TypeError):
            raise SummaryError(f"{thresholds}: detector {det!r} has no headline setting") \
                from None
        except OSError as e:
            raise SummaryError(f"{p}: cannot be read ({e})") from None
        if not rows:
            raise SummaryError(f"{p}: no rows")
        cols = ("correct_isolation_rate", "isolability_bound", "true_fault_in_set_rate",
                "median_detection_time")
        cases: dict[str, list[list[float]]] = {}
        for r in rows:
            for values, col in zip(cases.setdefault(r.get("fault_case", "?"), [[] for _ in cols]),
                                   cols, strict=True):
                values.append(_number(p, r, col))
        first = rows[0]
        out.append(DetectorSummary(
            det, setting, int(_number(p, first, "monte_carlo_runs")),
            int(_number(p, first, "fault_free_runs")), _number(p, first, "false_alarm_rate"),
            _number(p, first, "false_alarm_rate_hi"),
            tuple(CaseFigures(c, *(tuple(v) for v in vs)) for c, vs in cases.items())))
    return out


def _span(values: Sequence[float], digits: int) -> str:
    """``a`` or ``a–b`` (min–max, NaN left out); ``none`` where every value is NaN."""
    x = [v for v in values if not math.isnan(v)]
    if not x:
        return "none"
    lo, hi = f"{min(x):.{digits}f}", f"{max(x):.{digits}f}"
    return lo if lo == hi else f"{lo}–{hi}"


def render(summaries: Sequence[DetectorSummary]) -> str:
    """The README block: a Markdown table, a row per detector and fault case, between
    :data:`BEGIN` and :data:`END`."""
    lines = [BEGIN, "",
             "| detector (headline setting) | false alarm (95 % upper bound) | fault case | "
             "correct isolation (isolability bound) | true fault in diagnosis set | "
             "median detection time, s |",
             "| --- | --- | --- | --- | --- | --- |"]
    for s in summaries:
        head = [f"{s.detector} (`{s.setting}`)",
                f"{s.false_alarm_rate:.3f} ({s.false_alarm_upper:.3f}) of {s.fault_free_runs}"]
        for c in s.cases:
            lines.append(f"| {head[0]} | {head[1]} | {c.case} | {_span(c.correct, 2)} "
                         f"({_span(c.bound, 2)}) | {_span(c.in_set, 2)} | "
                         f"{_span(c.median_detection, 1)} |")
            head = ["", ""]
    runs = sorted({s.runs for s in summaries})
    lines += ["", f"Runs per cell: {', '.join(map(str, runs))}; ranges are over the campaign's "
              "fault times.", "", END]
    return "\n".join(lines)


def replace_block(text: str, block: str, where: str = "README") -> str:
    """``text`` with the part from :data:`BEGIN` to :data:`END` replaced by ``block``.

    Raises
    ------
    SummaryError
        The markers are missing, repeated or out of order.
    """
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i or text.count(BEGIN) != 1 or text.count(END) != 1:
        raise SummaryError(f"{where}: expected one headline block between the markers "
                           f"{BEGIN!r} and {END!r}")
    return text[:i] + block + text[j + len(END):]


def check(readme: str | os.PathLike[str], summaries: Sequence[DetectorSummary]) -> bool:
    """Whether ``readme``'s headline block is :func:`render` of ``summaries``."""
    text = Path(readme).read_text(encoding="utf-8")
    return replace_block(text, render(summaries), str(readme)) == text
