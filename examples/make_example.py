"""Write a small example flight log, examples/flight.mcap, with a fault you are not told.

The log is one run of the study's campaign scenario (its plant and noise drawn from the
study's seed, a run index no campaign cell uses) with one of the campaign's faults injected
at some time: which and when follow from a fixed seed, so the file is the same bits every
time for the same config. Generated on demand (a few MB), not committed. Run it after the
study, then let the detectors find the fault:

    python examples/make_example.py
    snakemake -c all detect --config detect=examples/flight.mcap
    rerun results/detect/flight/recording.rrd

``--reveal`` prints what was injected, once you have looked.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mexfdi import config
from mexfdi.stages.detect import export_run

#: The example's own seed: the fault and its time (the plant's draws are the study's).
SEED = 20_261_225


def main() -> None:
    here = Path(__file__).resolve().parent
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="results/config.json", help="the study's resolved config")
    p.add_argument("--out", default=str(here / "flight.mcap"), help="the log (.mcap, .parquet)")
    p.add_argument("--reveal", action="store_true", help="print the injected fault and time")
    args = p.parse_args()
    study = config.study(args.config)
    rng = np.random.default_rng(SEED)
    c = study.cfg["campaign"]
    fault = str(rng.choice(c["faults"]))
    horizon = study.n_samples * study.ts
    onset = round(float(rng.uniform(0.2, 0.6)) * horizon, 1)
    # Beyond every campaign cell's runs: a plant the campaign never flew.
    run = int(c["fault_free_runs"]) + int(rng.integers(1, 100))
    export_run(study, fault, onset, run, args.out, tell=False)
    print(f"wrote {args.out}: {study.n_samples} samples at ts = {study.ts:g} s")
    if args.reveal:
        print(f"injected: {fault} at {onset:g} s (campaign run {run})")


if __name__ == "__main__":
    main()
