"""Wall time of a whole study and where its job-seconds go (prints; asserts nothing).

Usage (from the project root, with the project's environment active)::

    python benchmarks/bench_study.py --run            # the default study in a scratch folder
    python benchmarks/bench_study.py --run -c 2 --configfile config/test.yaml
    python benchmarks/bench_study.py --results results  # summarise a finished study
    python benchmarks/bench_study.py --numerics 2     # pinned numerics against the host's
    python benchmarks/bench_study.py --against REV --pairs 2  # the tree against commit REV
    python benchmarks/bench_study.py --run --record   # also into docs/benchmarks.md

With ``--run`` the workflow runs from an empty ``results/`` in a temporary folder (``-d``), so
a study already in the project is left alone, and its wall time is printed. Either way the
``benchmark:`` files of every job (``results/benchmarks/**.tsv``) are summed per stage: jobs,
job-seconds (wall) and the largest peak RSS of a job (their ``cpu_time`` is left out:
Snakemake samples it, and here jobs of 20–40 s read about 15 s). Start-up is measured in the
same run: the wall time of a fresh interpreter importing what each stage's job imports
(``python -m mexfdi <stage>`` runs ``mexfdi.cli`` and then the stage's module), times the
number of jobs of that stage; its share of the job-seconds is printed.

With ``--numerics K`` the study runs 2K times back to back, alternately with the pinned
numerics (``mexfdi.jobenv``) and with every choice left to the host (``MEXFDI_NUMERICS=host``),
after one unmeasured run of each to compile both targets' kernels; it prints every wall time
and the ratio of the medians, pinned / host: what the pinning costs.

With ``--against REV --pairs K`` the study of the working tree and that of commit ``REV``
(exported with ``git archive``, its library put first on ``PYTHONPATH``) run K times each,
alternated in the same way; it prints the ratio of the medians, tree / ``REV``: what the
changes since ``REV`` cost.

With ``--record`` the printed figures also go into section ``study`` (``study-numerics`` with
``--numerics``, ``study-against`` with ``--against``) of ``docs/benchmarks.md`` (``record.py``).
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import record

ROOT = Path(__file__).resolve().parents[1]

#: The module each stage's job imports after ``mexfdi.cli`` (benchmark file → stage).
STAGE_MODULES = {
    "config": "mexfdi.config",
    "datasets": "mexfdi.stages.datasets",
    "models": "mexfdi.stages.models",
    "design": "mexfdi.stages.design",
    "thresholds": "mexfdi.stages.thresholds",
    "campaign": "mexfdi.stages.campaign",
    "tables": "mexfdi.stages.tables",
    "recordings": "mexfdi.stages.recordings",
}


def _stage(path: Path, bench: Path) -> str:
    """The stage of a benchmark file: its folder under ``benchmarks/`` or its name's stem."""
    rel = path.relative_to(bench)
    name = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    return next((s for s in STAGE_MODULES if name.startswith(s)), name)


def summarise(results: Path) -> dict[str, dict[str, float]]:
    """Per stage: jobs, wall s and the largest max_rss (MB) of its benchmark files."""
    bench = results / "benchmarks"
    out: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for path in sorted(bench.rglob("*.tsv")):
        with open(path, newline="") as f:
            row = next(csv.DictReader(f, delimiter="\t"))
        st = out[_stage(path, bench)]
        st["jobs"] += 1
        st["wall_s"] += float(row["s"])
        st["max_rss_mb"] = max(st["max_rss_mb"], float(row["max_rss"] or 0.0))
    return out


def startup_s(module: str, repeat: int = 3) -> float:
    """Median wall time of a fresh interpreter importing ``mexfdi.cli`` and ``module``."""
    code = f"import mexfdi.cli, {module}"
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run_study(cores: int, extra: list[str], env: dict[str, str] | None = None,
              root: Path = ROOT) -> tuple[Path, float]:
    """Run the workflow of the tree at ``root`` from an empty results folder in a scratch
    directory; its wall time."""
    work = Path(tempfile.mkdtemp(prefix="mexfdi-study-"))
    cmd = [sys.executable, "-m", "snakemake", "-s", str(root / "Snakefile"), "-d", str(work),
           f"-c{cores}", "-q", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=root, env=env)
    return work / "results", time.perf_counter() - t0


@dataclass(frozen=True)
class Variant:
    """One side of an alternated comparison: a tree of the project and its environment."""

    root: Path
    env: dict[str, str]


def alternate(cores: int, extra: list[str], variants: dict[str, Variant], pairs: int
              ) -> dict[str, list[float]]:
    """Wall times of ``pairs`` studies of each variant, alternated (ABBA…), after one
    unmeasured run of each that compiles its kernels into numba's cache."""
    for v in variants.values():
        run_study(cores, extra, v.env, v.root)
    names = list(variants)
    secs: dict[str, list[float]] = {k: [] for k in names}
    for i in range(pairs):
        for name in (names if i % 2 == 0 else names[::-1]):
            wall = run_study(cores, extra, variants[name].env, variants[name].root)[1]
            secs[name].append(wall)
            print(f"{name:<10} run {len(secs[name])}: {wall:.1f} s", flush=True)
    return secs


def report_ratio(secs: dict[str, list[float]], note: str, rec: record.Recording | None
                 ) -> None:
    """Print the medians of the two variants of ``secs`` and their ratio, first / second;
    into ``rec`` too when given."""
    (a, sa), (b, sb) = secs.items()
    med = {k: f"{statistics.median(v):.1f}" for k, v in secs.items()}
    ratio = f"{statistics.median(sa) / statistics.median(sb):.3f}"
    print(f"median wall, {a} {med[a]} s, {b} {med[b]} s: {a} / {b} = {ratio}")
    if rec is not None:
        rec.note(note)
        rec.table(("run", f"{a}, s", f"{b}, s"),
                  [*((str(k + 1), f"{x:.1f}", f"{y:.1f}") for k, (x, y) in
                     enumerate(zip(sa, sb, strict=True))),
                   ("median", med[a], med[b])])
        rec.figures([(f"{a} / {b} (medians)", ratio)])
        rec.write()


def numerics_ratio(cores: int, extra: list[str], pairs: int,
                   rec: record.Recording | None = None) -> None:
    """The pinned numerics against the host's choices (:func:`alternate`)."""
    from mexfdi import jobenv

    pinned = {k: v for k, v in os.environ.items() if k != jobenv.SWITCH}
    secs = alternate(cores, extra, {"pinned": Variant(ROOT, pinned),
                                    "host": Variant(ROOT, {**pinned, jobenv.SWITCH: "host"})},
                     pairs)
    report_ratio(secs, f"The study with -c{cores}, pinned numerics (`mexfdi.jobenv`) and "
                 "the host's own choices (`MEXFDI_NUMERICS=host`) alternated, after one "
                 "unmeasured run of each that compiles both targets' kernels.", rec)


def against_ratio(cores: int, extra: list[str], rev: str, pairs: int,
                  rec: record.Recording | None = None) -> None:
    """The working tree against commit ``rev`` (:func:`alternate`): ``rev``'s files
    exported to a scratch folder, its library imported from there."""
    base = Path(tempfile.mkdtemp(prefix="mexfdi-rev-"))
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
    here = dict(os.environ)
    old = {**here, "PYTHONPATH": os.pathsep.join(
        [str(base / "workflow"), *filter(None, [here.get("PYTHONPATH")])])}
    short = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.strip()
    secs = alternate(cores, extra, {"tree": Variant(ROOT, here),
                                    short: Variant(base, old)}, pairs)
    report_ratio(secs, f"The study with -c{cores}: the working tree and commit `{short}` "
                 "alternated, after one unmeasured run of each that compiles its kernels.",
                 rec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run the study first (scratch folder)")
    ap.add_argument("-c", "--cores", type=int, default=2)
    ap.add_argument("--configfile", nargs="*", default=[], help="passed to snakemake")
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--numerics", type=int, metavar="K",
                    help="K alternated pairs of pinned and host runs: the pinning's cost")
    ap.add_argument("--against", metavar="REV",
                    help="the working tree against commit REV, --pairs K studies each")
    ap.add_argument("--pairs", type=int, default=2, metavar="K")
    record.add_flag(ap)
    args = ap.parse_args()
    section, title = (
        ("study-numerics", "Pinned numerics against the host's (`bench_study.py --numerics`)")
        if args.numerics else
        ("study-against", "The study against an earlier commit (`bench_study.py --against`)")
        if args.against else ("study", "A whole study (`bench_study.py`)"))
    rec = record.Recording(section, title)
    wall = None
    results = args.results
    extra = ["--configfile", *args.configfile] if args.configfile else []
    if args.numerics:
        numerics_ratio(args.cores, extra, args.numerics, rec if args.record else None)
        return 0
    if args.against:
        against_ratio(args.cores, extra, args.against, args.pairs,
                      rec if args.record else None)
        return 0
    if args.run:
        results, wall = run_study(args.cores, extra)
    stages = summarise(results)
    start = {s: startup_s(m) for s, m in STAGE_MODULES.items() if s in stages}
    columns = ("stage", "jobs", "job-s", "start-up s", "max RSS MB")
    line = "{:<16}{:>6}{:>10}{:>12}{:>12}"
    print(line.format(*columns))
    tot = defaultdict(float)
    rows = []
    for s, st in stages.items():
        up = start.get(s, 0.0) * st["jobs"]
        tot["jobs"] += st["jobs"]
        tot["wall_s"] += st["wall_s"]
        tot["startup_s"] += up
        rows.append((s, str(int(st["jobs"])), f"{st['wall_s']:.1f}", f"{up:.1f}",
                     f"{st['max_rss_mb']:.0f}"))
        print(line.format(*rows[-1]))
    rows.append(("all", str(int(tot["jobs"])), f"{tot['wall_s']:.1f}", f"{tot['startup_s']:.1f}",
                 ""))
    print(line.format(*rows[-1]).rstrip())
    share = f"{tot['startup_s'] / tot['wall_s']:.1%}"
    print(f"start-up share of the job-seconds: {share}")
    figures = [("start-up share of the job-seconds", share)]
    if wall is not None:
        wall_s = f"{wall:.1f}"
        figures.append((f"study wall time with -c{args.cores}, s", wall_s))
        print(f"study wall time with -c{args.cores}: {wall_s} s ({results.parent})")
    if args.record:
        rec.note("Job-seconds per stage: the wall time of each job from its `benchmark:` file, "
                 "summed; start-up: a fresh interpreter importing the stage's modules, times "
                 "its jobs; peak RSS: the stage's largest job."
                 + (" The study ran from an empty `results/` in a scratch folder."
                    if wall is not None else ""))
        rec.table(columns, rows)
        rec.figures(figures)
        rec.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
