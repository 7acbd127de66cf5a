"""What each rule of a study used against what it declares: from a Snakemake log (each job's
rule, ``benchmark:`` file and resources) and the benchmark files it names.

Usage, from the working directory of a finished run whose log is not quiet (no ``-q``)::

    python benchmarks/resources.py --log .snakemake/log/<run>.snakemake.log

Prints, per rule: its jobs, the largest wall time (s) and peak RSS (MB) over their
``benchmark:`` files, the declared ``runtime`` (min) and ``mem_mb``, and the headroom
(declared / used). The rules' resources, which a cluster profile submits them with, are set
from this table (README, "On a cluster"); a headroom under 1 is a job a cluster would kill.

:func:`logged_jobs` is the log's parser; ``tests/test_slurm.py`` reads the SLURM run's log
with it.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

_BLOCK = re.compile(r"^(local)?rule (\S+):$")
_FIELD = re.compile(r"^\s+(jobid|benchmark|resources): (.*)$")
_SUBMITTED = re.compile(r"^Job (\d+) has been submitted with SLURM jobid (\d+)")


@dataclass(frozen=True)
class LoggedJob:
    """A job of a Snakemake log.

    Attributes
    ----------
    jobid : str
        Snakemake's job id.
    rule : str
    local : bool
        A ``localrule`` (run by the submitting Snakemake itself).
    benchmark : str or None
        Its ``benchmark:`` file, relative to the working directory.
    resources : dict of str to str
        As logged (``mem_mb``, ``runtime`` in minutes, …).
    slurm_ids : tuple of str
        The SLURM job ids it was submitted as (one per attempt); empty when not submitted.
    """

    jobid: str
    rule: str
    local: bool
    benchmark: str | None
    resources: dict[str, str]
    slurm_ids: tuple[str, ...]


def logged_jobs(log: str) -> list[LoggedJob]:
    """The jobs of a Snakemake log, in the order it first names them (a job that is retried
    appears once, with one SLURM id per attempt)."""
    # By job id, its first block: (rule, localrule, the block's fields).
    first: dict[str, tuple[str, bool, dict[str, str]]] = {}
    ids: dict[str, list[str]] = defaultdict(list)
    block: dict[str, str] | None = None
    head: tuple[str, bool] = ("", False)
    for line in log.splitlines():
        if m := _BLOCK.match(line):
            head, block = (m.group(2), bool(m.group(1))), {}
        elif block is not None and (m := _FIELD.match(line)):
            block[m.group(1)] = m.group(2).strip()
            if m.group(1) == "jobid":
                first.setdefault(block["jobid"], (*head, block))
        elif m := _SUBMITTED.match(line):
            ids[m.group(1)].append(m.group(2))
        elif not line.startswith(" "):
            block = None
    out = []
    for jobid, (rule, local, f) in first.items():
        res = dict(kv.split("=", 1) for kv in f.get("resources", "").split(", ") if "=" in kv)
        out.append(LoggedJob(jobid, rule, local, f.get("benchmark"), res, tuple(ids[jobid])))
    return out


@dataclass(frozen=True)
class RuleUse:
    """A rule's jobs: their largest use and the rule's declared resources."""

    rule: str
    jobs: int
    wall_s: float
    rss_mb: float
    runtime_min: int | None
    mem_mb: int | None


def _benchmark(path: Path) -> tuple[float, float]:
    """(wall s, peak RSS MB) of a Snakemake benchmark file (its last repeat)."""
    with path.open(newline="") as fh:
        row = list(csv.DictReader(fh, delimiter="\t"))[-1]
    rss = row.get("max_rss", "NA")
    return float(row["s"]), float(rss) if rss not in ("NA", "-", "") else 0.0


def rule_use(jobs: list[LoggedJob], workdir: Path) -> list[RuleUse]:
    """Per rule with benchmark files (rules that differ by a trailing number as one), the
    largest wall time and peak RSS of its jobs."""
    by: dict[str, list[tuple[LoggedJob, float, float]]] = defaultdict(list)
    for job in jobs:
        if job.benchmark and (workdir / job.benchmark).is_file():
            # One rule per campaign job (campaign_batch0, …): one row for them all.
            by[re.sub(r"\d+$", "*", job.rule)].append((job, *_benchmark(workdir / job.benchmark)))
    def most(rows: list[tuple[LoggedJob, float, float]], key: str) -> int | None:
        vals = [int(j.resources[key]) for j, _, _ in rows if j.resources.get(key, "").isdigit()]
        return max(vals, default=None)

    out = [RuleUse(rule, len(rows), max(w for _, w, _ in rows), max(r for _, _, r in rows),
                   most(rows, "runtime"), most(rows, "mem_mb"))
           for rule, rows in by.items()]
    return sorted(out, key=lambda u: u.rule)


def table(uses: list[RuleUse]) -> str:
    """The Markdown table of :func:`rule_use`."""
    lines = ["| rule | jobs | max wall, s | runtime, min | headroom | max RSS, MB | mem_mb "
             "| headroom |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for u in uses:
        t = f"{u.runtime_min * 60 / u.wall_s:.0f}x" if u.runtime_min and u.wall_s else ""
        m = f"{u.mem_mb / u.rss_mb:.1f}x" if u.mem_mb and u.rss_mb else ""
        lines.append(f"| {u.rule} | {u.jobs} | {u.wall_s:.1f} | {u.runtime_min or ''} | {t} "
                     f"| {u.rss_mb:.0f} | {u.mem_mb or ''} | {m} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", required=True, type=Path, help="a Snakemake log, not quiet")
    ap.add_argument("--workdir", type=Path, default=Path("."),
                    help="the run's working directory (default: .)")
    args = ap.parse_args(argv)
    jobs = logged_jobs(args.log.read_text())
    uses = rule_use(jobs, args.workdir)
    if not uses:
        print(f"{args.log}: no job with a benchmark file under {args.workdir} (a quiet log?)",
              file=sys.stderr)
        return 1
    print(table(uses))
    return 0


if __name__ == "__main__":
    sys.exit(main())
