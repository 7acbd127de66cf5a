"""Simulator throughput: 100 runs × 10000 samples, flexible modes on (issue floor: ≤ 10 s).

Prints the closed-loop batch time, run-samples per second, and the ratio to a baseline
measured in the same run: the plant alone (RK4 substeps, no controller or sensors) integrated
by the vectorised numpy reference of :mod:`mexfdi.spacecraft.dynamics` over the same runs,
timed on 1000 samples and scaled to 10000.

Usage: ``python benchmarks/bench_simulator.py [--runs 100] [--samples 10000] [--record]``
(``--record``: the printed figures also go into section ``simulator`` of
``docs/benchmarks.md``, by ``record.py``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import record

from mexfdi import config
from mexfdi.spacecraft import Scenario, Spacecraft, draw, simulate
from mexfdi.spacecraft.dynamics import Body, rk4_step

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=10000)
    record.add_flag(ap)
    args = ap.parse_args()
    rec = record.Recording("simulator", "Simulator throughput (`bench_simulator.py`)")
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

    case_line = f"{args.runs} runs x {args.samples} samples, flexible modes: {body.modes}"
    draw_s, sim_s, total_s = f"{t_draw:.3f}", f"{t_sim:.3f}", f"{total:.3f}"
    rate, base_s, ratio = f"{run_samples / total:.0f}", f"{t_base:.3f}", f"{t_base / total:.1f}x"
    print(f"batch: {case_line}")
    print(f"random draws            {draw_s:>8} s")
    print(f"closed-loop simulation  {sim_s:>8} s")
    print(f"total                   {total_s:>8} s   (floor: 10 s)")
    print(f"run-samples per second  {rate:>12}")
    print(f"numpy plant-only baseline (scaled) {base_s:>8} s")
    print(f"ratio baseline / ours   {ratio:>9}")
    if args.record:
        rec.note(f"Batch: {case_line}; the baseline timed on {n_base} samples and scaled "
                 "(floor of the total: 10 s).")
        rec.figures([("random draws, s", draw_s), ("closed-loop simulation, s", sim_s),
                     ("total, s", total_s), ("run-samples per second", rate),
                     ("numpy plant-only baseline (scaled), s", base_s),
                     ("ratio baseline / ours", ratio)])
        rec.write()


if __name__ == "__main__":
    main()
