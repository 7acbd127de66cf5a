"""Write a benchmark script's figures into its section of ``docs/benchmarks.md``.

The scripts of ``benchmarks/`` that print figures take ``--record`` (:func:`add_flag`): after
their normal printout they hand the figures they printed, as the printed strings, to a
:class:`Recording`, which rewrites the script's section of the doc, the text between

    <!-- bench:NAME start -->
    <!-- bench:NAME end -->

with a heading, a header (the command, the date in UTC and the run's length, the commit with
``+dirty`` when the checkout had changes, the CPU model and core count, the 1-minute load
average at the start and at the end of the run) and Markdown tables of the figures.
Everything outside the section is kept byte for byte; a section the doc does not have yet is
appended. The doc is replaced atomically (a temporary file renamed over it), so an
interrupted run leaves the old doc. Two scripts recording at the same time may lose one
section (each rewrites the whole file), and timings taken side by side disturb each other
anyway: record one at a time.

A plain module, not part of the library: a script imports it as ``import record`` (the
script's folder comes first on ``sys.path``). It imports nothing of the library or numpy at
import time, so the scripts that set the BLAS threads before numpy loads may import it first.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shlex
import sys
import textwrap
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "benchmarks.md"
#: The width the notes' paragraphs are wrapped to.
WIDTH = 95

#: What a section name may hold (it goes inside an HTML comment).
_NAME = re.compile(r"[a-z0-9][a-z0-9_.-]*")
#: A cell that reads as a number (``12.3``, ``-4e-05``, ``2.9x``, ``13.1%``): right-aligned.
_NUMBER = re.compile(r"[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?\s*[x×%]?")


class SectionError(ValueError):
    """The doc's markers of a section are broken: one without the other, out of order, or
    twice."""


def markers(name: str) -> tuple[str, str]:
    """The start and end markers of section ``name``."""
    if not _NAME.fullmatch(name):
        raise ValueError(f"section name {name!r}: lower-case letters, digits, '_', '.' and "
                         "'-' only")
    return f"<!-- bench:{name} start -->", f"<!-- bench:{name} end -->"


def replace_section(text: str, name: str, body: str) -> str:
    """``text`` with section ``name`` holding ``body``: the text between its markers
    replaced, or the section appended when ``text`` has neither marker.

    Raises
    ------
    SectionError
        When ``text`` has one marker of the section without the other, the end before the
        start, or either marker more than once.
    """
    start, end = markers(name)
    block = "\n".join([start, body.strip("\n"), end])
    n_start, n_end = text.count(start), text.count(end)
    if n_start == n_end == 0:
        return text.rstrip("\n") + "\n\n" + block + "\n" if text.strip() else block + "\n"
    if n_start != 1 or n_end != 1:
        missing = end if n_end == 0 else start if n_start == 0 else None
        what = (f"has no {missing!r} marker to match the other" if missing
                else f"has its markers {n_start} and {n_end} times, not once each")
        raise SectionError(f"section {name!r} {what}")
    i, j = text.index(start), text.index(end)
    if j < i:
        raise SectionError(f"section {name!r} has its end marker before its start marker")
    return text[:i] + block + text[j + len(end):]


def write_section(name: str, body: str, doc: Path = DOC) -> None:
    """Rewrite section ``name`` of ``doc`` to hold ``body`` (see :func:`replace_section`),
    atomically; the doc is created when missing."""
    from mexfdi.fileio import atomic_open

    try:
        with open(doc, encoding="utf-8", newline="") as f:
            text = f.read()
    except FileNotFoundError:
        text = ""
    try:
        new = replace_section(text, name, body)
    except SectionError as exc:
        raise SectionError(f"{_portable(str(doc))}: {exc}") from None
    with atomic_open(doc, "wb") as f:
        f.write(new.encode("utf-8"))


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table; columns whose every filled cell reads as a number are right-aligned.

    The cells are strings, the figures as the script printed them: this module formats no
    number, so the table holds exactly what the printout shows.
    """
    for row in rows:
        if len(row) != len(columns):
            raise ValueError(f"row {list(row)} has {len(row)} cells for {len(columns)} columns")
        if not all(isinstance(c, str) for c in row):
            raise TypeError(f"row {list(row)}: cells must be the printed strings")

    def cell(value: str) -> str:
        return value.strip().replace("|", r"\|").replace("\n", " ")

    filled = [[row[k].strip() for row in rows if row[k].strip()] for k in range(len(columns))]
    numeric = [bool(cells) and all(_NUMBER.fullmatch(c) for c in cells) for cells in filled]
    lines = ["| " + " | ".join(cell(c) for c in columns) + " |",
             "| " + " | ".join("---:" if r else "---" for r in numeric) + " |"]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def commit(root: Path = ROOT) -> str:
    """The checkout's short commit hash, ``+dirty`` when it has changes (as
    ``results/provenance.json`` counts them: the study's outputs do not)."""
    from mexfdi.stages.provenance import git_record

    rec = git_record(root)
    if rec["commit"] is None:
        return "unknown (no git checkout)"
    return rec["commit"][:7] + ("+dirty" if rec["dirty"] else "")


def cpu() -> str:
    """The CPU model and the number of cores this process sees."""
    from mexfdi.stages.provenance import cpu_model

    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            model = cpu_model(f.read())
    except OSError:
        model = None
    return f"{model or platform.processor() or 'unknown CPU'}, {os.cpu_count()} cores"


def load_average() -> str:
    """The 1-minute load average, or ``n/a`` where the system has none."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except (AttributeError, OSError):
        return "n/a"


def _portable(arg: str) -> str:
    """A command-line argument without the machine's paths: an absolute path inside the
    project relative to it, any other absolute path as ``.../`` and its name."""
    if not os.path.isabs(arg):
        return arg
    try:
        return Path(arg).resolve().relative_to(ROOT).as_posix() or "."
    except ValueError:
        return f".../{Path(arg).name}"


def _wrap(text: str) -> str:
    """``text`` as one paragraph wrapped to :data:`WIDTH` (words and paths kept whole)."""
    return textwrap.fill(text.strip(), WIDTH, break_long_words=False, break_on_hyphens=False)


def command_line(argv: Sequence[str]) -> str:
    """The command that ran the script (``argv``: ``sys.argv``), as typed from the project
    root."""
    script = _portable(os.path.abspath(argv[0])) if argv else ""
    return shlex.join(["python", script, *(_portable(a) for a in argv[1:])])


def add_flag(ap: argparse.ArgumentParser) -> None:
    """Add ``--record`` to a script's options."""
    ap.add_argument("--record", action="store_true",
                    help="after the printout, also write the figures into their section of "
                         "docs/benchmarks.md")


class Recording:
    """The figures of one run for section ``name``, collected while the script prints them.

    Create it when the script starts (the header's date and start load are taken then), add
    tables and notes with the printed strings, and :meth:`write` it at the end.
    """

    def __init__(self, name: str, title: str, argv: Sequence[str] | None = None) -> None:
        markers(name)  # a bad name fails before the benchmark, not after it
        self.name, self.title = name, title
        self.command = command_line(sys.argv if argv is None else argv)
        self.started = datetime.now(UTC)
        self._t0 = time.monotonic()
        self.load_start = load_average()
        self.parts: list[str] = []

    def table(self, columns: Sequence[str], rows: Sequence[Sequence[str]],
              caption: str = "") -> None:
        """Add a table (``caption``, when given, is a line above it)."""
        self.parts.append((f"{_wrap(caption)}\n\n" if caption else "")
                          + markdown_table(columns, rows))

    def figures(self, rows: Sequence[tuple[str, str]], caption: str = "") -> None:
        """Add a two-column table of named figures."""
        self.table(("figure", "value"), rows, caption)

    def note(self, text: str) -> None:
        """Add a paragraph (what the run checked, its case), wrapped as the doc's prose."""
        self.parts.append(_wrap(text))

    def header(self) -> str:
        """The heading and the list saying what produced the figures."""
        took = time.monotonic() - self._t0
        return "\n".join([
            f"## {self.title}",
            "",
            f"- command: `{self.command}`",
            f"- date: {self.started:%Y-%m-%d %H:%M} UTC, the run took {took:.0f} s",
            f"- commit: `{commit()}`",
            f"- CPU: {cpu()}",
            f"- load average (1 min): {self.load_start} at the start, {load_average()} at "
            "the end",
        ])

    def body(self) -> str:
        """The section's text between its markers."""
        return "\n\n".join([self.header(), *self.parts])

    def write(self, doc: Path = DOC) -> None:
        """Rewrite this section of ``doc`` and say so."""
        write_section(self.name, self.body(), doc)
        print(f"recorded section {self.name!r} of {_portable(str(doc))}")
