"""Cost of one Monte-Carlo run and how it scales with the runs of a job (prints; asserts
nothing).

Usage (from the project root, on a finished study: its config, detectors and thresholds)::

    python benchmarks/bench_campaign.py --results results
    python benchmarks/bench_campaign.py --results results --runs 10 100 --case Thruster2Closed
    python benchmarks/bench_campaign.py --results results --jobs   # the study's own jobs
    python benchmarks/bench_campaign.py --results results --record # also into the doc

For each number of runs, a fresh process runs one shard of that many runs of the case (at
the first campaign fault time; ``None`` for fault-free) as a campaign job does, without the
files: it simulates them ``campaign.batch_runs`` at a time, generates the residuals of every
detector that has the fault and judges every threshold setting of ``thresholds.json``. With
``--times K`` the job has a shard at each of the first K fault times, which share their
runs' random draws as a campaign job's shards do. It prints the process CPU time per run
(ms, amortised over the job's runs) and the process's peak RSS (flat in the runs: the
batches bound it). The ratio of the largest shard's time to the
smallest's, over the ratio of their runs, is the linearity figure (1.00: cost proportional to
the runs).

With ``--jobs`` each campaign job of the study (``campaign.jobs`` of its config: the shards
dealt as ``snakemake`` runs them) runs in a fresh process the same way, and the figure is its
CPU time over its runs: the amortised cost of a run as the study pays it, with the fault cases
that share a job's fault-free runs resuming from them.

Every process runs in a campaign job's environment: ``mexfdi.jobenv``'s and one BLAS thread,
as Snakemake gives a rule without ``threads:``.

With ``--record`` the printed figures also go into section ``campaign`` (``campaign-jobs``
with ``--jobs``) of ``docs/benchmarks.md`` (``record.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import record

from mexfdi import jobenv

ROOT = Path(__file__).resolve().parents[1]


def one_batch(results: Path, case: str, runs: int, times: int = 1) -> dict[str, float]:
    """CPU seconds and peak RSS (MB) of a job of one shard of ``runs`` runs at each of the
    first ``times`` fault times, in this process."""
    from mexfdi.campaign.shards import FAULT_FREE, Shard

    # What a campaign job does with a shard of the case (at the first campaign fault time),
    # without the files: simulate and judge campaign.batch_runs runs at a time, with the
    # detectors that have the fault and every setting of thresholds.json.
    study, detectors, doc = _study(
        results, lambda d: case == FAULT_FREE or case in d["faults"])
    t_faults = [0.0] if case == FAULT_FREE else study.cfg["campaign"]["fault_times"][:times]
    return _timed(study, detectors, doc,
                  [Shard(case, float(t), 0, tuple(range(runs))) for t in t_faults])


def one_job(results: Path, index: int) -> dict[str, float]:
    """CPU seconds, runs and peak RSS (MB) of the study's campaign job ``index``, in this
    process, without its files."""
    from mexfdi.campaign.shards import jobs

    study, detectors, doc = _study(results, lambda d: True)
    job = jobs(study.cfg)[index]
    return {**_timed(study, detectors, doc, list(job.shards)),
            "runs": sum(len(s.runs) for s in job.shards)}


def _study(results: Path, wanted: Callable[[Mapping[str, Any]], bool]
           ) -> tuple[Any, list[Any], dict[str, Any]]:
    """A finished study (:class:`mexfdi.config.Study`), the detectors of its config entries
    that ``wanted`` accepts, and their thresholds document."""
    from mexfdi import config
    from mexfdi.detection.detector import Detector
    from mexfdi.files.thresholds import read_thresholds

    study = config.study(results / "config.json")
    detectors = [Detector.load(results / "design" / f"{d['name']}.json")
                 for d in study.cfg["design"]["detectors"] if wanted(d)]
    doc = read_thresholds(results / "tuning" / "thresholds.json",
                          {d.name: [] for d in detectors})
    return study, detectors, doc


def _timed(study: Any, detectors: Sequence[Any], doc: Mapping[str, Any],
           todo: Sequence[Any]) -> dict[str, float]:
    """CPU seconds and peak RSS (MB) of ``campaign.run_shards`` of ``todo``."""
    from mexfdi.campaign.shards import run_shards

    t0 = time.process_time()
    run_shards(study, detectors, doc, todo)
    cpu = time.process_time() - t0
    return {"cpu_s": cpu, "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _child(results: Path, *args: str) -> dict[str, float]:
    """The last line of this script run with ``args`` in a fresh process in a campaign
    job's environment, as JSON."""
    out = subprocess.run([sys.executable, __file__, "--results", str(results), *args],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, **jobenv.ENVIRONMENT, **jobenv.threads(1)})
    return json.loads(out.stdout.strip().splitlines()[-1])


def study_jobs(results: Path, rec: record.Recording | None = None) -> None:
    """Print every campaign job's CPU per run and the campaign's; into ``rec`` too when
    given."""
    from mexfdi import config
    from mexfdi.campaign.shards import jobs

    todo = jobs(config.load(results / "config.json"))
    cpu = runs = 0.0
    rows = []
    for job in todo:
        r = _child(results, "--job-child", str(job.index))
        cpu, runs = cpu + r["cpu_s"], runs + r["runs"]
        ms, job_s, rss = (f"{1e3 * r['cpu_s'] / r['runs']:.1f}", f"{r['cpu_s']:.1f}",
                          f"{r['max_rss_mb']:.0f}")
        rows.append((job.id, str(len(job.shards)), str(r["runs"]), ms, job_s, rss))
        print(f"campaign job {job.id} ({len(job.shards)} shards, {r['runs']} runs): "
              f"{ms:>5} ms of CPU per run, {job_s} s; peak RSS {rss} MB")
    ms, all_s, label = f"{1e3 * cpu / runs:.1f}", f"{cpu:.1f}", f"the campaign's {len(todo)} jobs"
    rows.append((label, "", str(int(runs)), ms, all_s, ""))
    print(f"{label}: {ms:>5} ms of CPU per run "
          f"(simulate, residuals, every setting), {int(runs)} runs in {all_s} s")
    if rec is not None:
        rec.note("Each campaign job of the study in a fresh process, as Snakemake runs it: its "
                 "CPU over its runs (simulate, residuals, every setting).")
        rec.table(("campaign job", "shards", "runs", "ms of CPU per run", "CPU, s",
                   "peak RSS, MB"), rows)
        rec.write()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--case", default="Thruster2Closed")
    ap.add_argument("--runs", type=int, nargs="+", default=[10, 100])
    ap.add_argument("--times", type=int, default=1,
                    help="shards at the first TIMES fault times, sharing their draws")
    ap.add_argument("--jobs", action="store_true",
                    help="time the study's campaign jobs instead (--case, --runs, --times unused)")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--job-child", type=int, help=argparse.SUPPRESS)
    record.add_flag(ap)
    args = ap.parse_args()
    rec = record.Recording("campaign-jobs" if args.jobs else "campaign",
                           "The campaign's jobs (`bench_campaign.py --jobs`)" if args.jobs
                           else "One Monte-Carlo run and its scaling (`bench_campaign.py`)")
    if args.child:
        print(json.dumps(one_batch(args.results, args.case, args.child, args.times)))
        return 0
    if args.job_child is not None:
        print(json.dumps(one_job(args.results, args.job_child)))
        return 0
    if args.jobs:
        study_jobs(args.results, rec if args.record else None)
        return 0
    shards = 1 if args.case == "None" else args.times
    runs, rows = [], []
    for n in args.runs:
        r = _child(args.results, "--case", args.case, "--times", str(args.times),
                   "--child", str(n))
        runs.append((n, r))
        ms, rss = f"{1e3 * r['cpu_s'] / (n * shards):.1f}", f"{r['max_rss_mb']:.0f}"
        rows.append((args.case, f"{shards} x {n}", ms, rss))
        print(f"{args.case}, {shards} x {n:5d} runs: {ms:>7} ms "
              f"of CPU per run (simulate, residuals, every setting); peak RSS {rss} MB")
    (n0, r0), (n1, r1) = runs[0], runs[-1]
    linearity = None
    if n1 != n0:
        linearity = (f"{n1 / n0:g}×", f"{r1['cpu_s'] / r0['cpu_s']:.2f}×",
                     f"{r1['cpu_s'] / r0['cpu_s'] / (n1 / n0):.2f}")
        print(f"linearity: {linearity[0]} the runs cost {linearity[1]} the CPU "
              f"({linearity[2]} of proportional)")
    if args.record:
        where = ("fault-free" if args.case == "None" else "at the first campaign fault time"
                 if shards == 1 else f"at each of the first {shards} fault times, sharing "
                 "their draws")
        rec.note(f"A job of {args.case} shards ({where}) in a fresh process, as a campaign "
                 "job runs them without the files: its CPU over its runs.")
        rec.table(("case", "shards x runs", "ms of CPU per run", "peak RSS, MB"), rows)
        if linearity:
            rec.table(("runs ×", "CPU ×", "of proportional"), [linearity],
                      "Linearity (1.00: cost proportional to the runs):")
        rec.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
