"""Wall time of a whole study and where its job-seconds go (prints; asserts nothing).

Usage (from the project root, with the project's environment active)::

    python benchmarks/bench_study.py --run            # the default study in a scratch folder
    python benchmarks/bench_study.py --run -c 2 --configfile config/test.yaml
    python benchmarks/bench_study.py --results results  # summarise a finished study
    python benchmarks/bench_study.py --numerics 2     # pinned numerics against the host's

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
from pathlib import Path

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


def run_study(cores: int, extra: list[str], env: dict[str, str] | None = None
              ) -> tuple[Path, float]:
    """Run the workflow from an empty results folder in a scratch directory; its wall time."""
    work = Path(tempfile.mkdtemp(prefix="mexfdi-study-"))
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(work),
           f"-c{cores}", "-q", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)
    return work / "results", time.perf_counter() - t0


def numerics_ratio(cores: int, extra: list[str], pairs: int) -> None:
    """Print the wall times of ``pairs`` pinned and host runs, alternated, and their ratio."""
    from mexfdi import jobenv

    pinned = {k: v for k, v in os.environ.items() if k != jobenv.SWITCH}
    envs = {"pinned": pinned, "host": {**pinned, jobenv.SWITCH: "host"}}
    for env in envs.values():  # compiles each target's kernels into numba's cache
        run_study(cores, extra, env)
    walls: dict[str, list[float]] = {k: [] for k in envs}
    for i in range(pairs):
        for name in (("pinned", "host") if i % 2 == 0 else ("host", "pinned")):
            walls[name].append(run_study(cores, extra, envs[name])[1])
            print(f"{name:<7} run {len(walls[name])}: {walls[name][-1]:.1f} s", flush=True)
    med = {k: statistics.median(v) for k, v in walls.items()}
    print(f"median wall, pinned {med['pinned']:.1f} s, host {med['host']:.1f} s: "
          f"pinned / host = {med['pinned'] / med['host']:.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run the study first (scratch folder)")
    ap.add_argument("-c", "--cores", type=int, default=2)
    ap.add_argument("--configfile", nargs="*", default=[], help="passed to snakemake")
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--numerics", type=int, metavar="K",
                    help="K alternated pairs of pinned and host runs: the pinning's cost")
    args = ap.parse_args()
    wall = None
    results = args.results
    extra = ["--configfile", *args.configfile] if args.configfile else []
    if args.numerics:
        numerics_ratio(args.cores, extra, args.numerics)
        return 0
    if args.run:
        results, wall = run_study(args.cores, extra)
    stages = summarise(results)
    start = {s: startup_s(m) for s, m in STAGE_MODULES.items() if s in stages}
    print(f"{'stage':<16}{'jobs':>6}{'job-s':>10}{'start-up s':>12}{'max RSS MB':>12}")
    tot = defaultdict(float)
    for s, st in stages.items():
        up = start.get(s, 0.0) * st["jobs"]
        tot["jobs"] += st["jobs"]
        tot["wall_s"] += st["wall_s"]
        tot["startup_s"] += up
        print(f"{s:<16}{int(st['jobs']):>6}{st['wall_s']:>10.1f}{up:>12.1f}"
              f"{st['max_rss_mb']:>12.0f}")
    print(f"{'all':<16}{int(tot['jobs']):>6}{tot['wall_s']:>10.1f}{tot['startup_s']:>12.1f}")
    print(f"start-up share of the job-seconds: {tot['startup_s'] / tot['wall_s']:.1%}")
    if wall is not None:
        print(f"study wall time with -c{args.cores}: {wall:.1f} s ({results.parent})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
