"""``detect`` on one 10⁴-sample log, after start-up (prints; asserts nothing).

Usage (from the project root, after a study: its config, detectors and thresholds)::

    python benchmarks/bench_detect.py [--results results] [--samples 10000] [--repeat 5]

A campaign run with a thruster fault at a third of the log, exported as MCAP and as
Parquet (:func:`mexfdi.stages.detect.export_run`, the study's plant on a grid of ``--samples``), is
judged by :func:`mexfdi.stages.detect.detect_log` with every detector's headline setting:
the read and every check of the file, the residuals, the judging, the episodes and the
recording built (not written). Timed, best of ``--repeat`` after one call that loads the
compiled kernels (the start-up every process pays once).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mexfdi import config
from mexfdi.config import Study
from mexfdi.stages.detect import detect_log, export_run, headlines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default="results", help="a finished study's results folder")
    p.add_argument("--samples", type=int, default=10_000)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    res = Path(args.results)
    cfg = config.load(res / "config.json")
    long = Study.of({**cfg, "n_samples": args.samples})
    judged = headlines(sorted(map(str, (res / "design").glob("*.json"))),
                       res / "tuning" / "thresholds.json")
    fault = next(f for f in cfg["campaign"]["faults"] if f.startswith("Thruster"))
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in (".mcap", ".parquet"):
            log = Path(tmp) / f"log{suffix}"
            export_run(long, fault, round(args.samples * long.ts / 3, 1), 0, log)
            d = detect_log(long, judged, log)
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                detect_log(long, judged, log)
                best = min(best, time.perf_counter() - t0)
            print(f"detect {suffix}: {args.samples} samples, {len(judged)} detectors "
                  f"({', '.join(f'{j.detector.name}: {j.setting}' for j in judged)}), "
                  f"{len(d.episodes)} episode(s): {best:.3f} s (best of {args.repeat})")


if __name__ == "__main__":
    main()
