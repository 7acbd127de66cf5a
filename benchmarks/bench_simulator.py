"""Simulator throughput: 100 runs × 10000 samples, flexible modes on (issue floor: ≤ 10 s).

Prints the closed-loop batch time, run-samples per second, and the ratio to a baseline
measured in the same run: the plant alone (RK4 substeps, no controller or sensors) integrated
by the vectorised numpy reference of :mod:`mexfdi.spacecraft.dynamics` over the same runs,
timed on 1000 samples and scaled to 10000.

Usage: ``python benchmarks/bench_simulator.py [--runs 100] [--samples 10000]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mexfdi import config
from mexfdi.spacecraft import Scenario, Spacecraft, draw, simulate
from mexfdi.spacecraft.dynamics import Body, rk4_step

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=10000)
    args = ap.parse_args()
    cfg = config.load(ROOT / "config" / "config.yaml")
    cfg["n_samples"] = args.samples
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    runs = range(args.runs)

    small = dict(cfg, n_samples=20)
    simulate(Spacecraft.from_config(small), scen, cfg["seed"], [0])  # compile / load the cache

    t0 = time.perf_counter()
    d = draw(sc, scen, cfg["seed"], runs)
    t_draw = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = simulate(sc, scen, cfg["seed"], runs, draws=d)
    t_sim = time.perf_counter() - t0
    total = t_draw + t_sim
    run_samples = float(res.n_valid.sum())

    body = Body(d.J, sc.flexible.delta, sc.flexible.omega, sc.flexible.zeta)
    s = np.zeros((args.runs, 7 + 2 * body.modes))
    s[:, 0] = 1.0
    torque = np.zeros((args.runs, 3))
    h = sc.ts / sc.substeps
    n_base = 1000
    t0 = time.perf_counter()
    for _ in range(n_base * sc.substeps):
        s = rk4_step(body, s, torque, h)
    t_base = (time.perf_counter() - t0) * args.samples / n_base

    print(f"batch: {args.runs} runs x {args.samples} samples, flexible modes: {body.modes}")
    print(f"random draws            {t_draw:8.3f} s")
    print(f"closed-loop simulation  {t_sim:8.3f} s")
    print(f"total                   {total:8.3f} s   (floor: 10 s)")
    print(f"run-samples per second  {run_samples / total:12.0f}")
    print(f"numpy plant-only baseline (scaled) {t_base:8.3f} s")
    print(f"ratio baseline / ours   {t_base / total:8.1f}x")


if __name__ == "__main__":
    main()
