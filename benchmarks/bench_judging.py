"""Judging one setting under signature isolation: the compiled pass against the array chain
(prints; asserts nothing).

Usage (from the project root)::

    python benchmarks/bench_judging.py [--runs 100] [--samples 10000] [--repeat 5] [--record]

Case: the default study's thruster detector in shape (3 selected directional residuals of 3
components, 4 faults, a symptom window and burn-in of 200 samples, persistence 1), a fixed
band, a fault from sample 3000 in half the runs and a quarter of the runs stopping early.
Timed, best of ``--repeat``: :func:`mexfdi.detection.detector.judge` as a campaign cell calls it for
each band setting (the selected residuals picked once, the alarms and outcome in one
compiled pass per run), and the same outcome read array by array from the library's
functions: the band's alarms, persistence, burn-in, the symptom memory
(``trailing_count``), :func:`mexfdi.detection.isolation.isolate_signature` and the outcome of the
alarms and decisions. The two outcomes are checked equal; the ratio is printed. With
``--record`` the printed figures also go into section ``judging`` of ``docs/benchmarks.md``
(``record.py``).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from dataclasses import fields

import record

from mexfdi import jobenv

os.environ.update(jobenv.threads(1))  # a campaign job's BLAS threads, before numpy loads

import numpy as np

from mexfdi.detection import evaluation as ev
from mexfdi.detection import isolation as iso
from mexfdi.detection.detector import Detector
from mexfdi.detection.directional import directional
from mexfdi.detection.judging import Outcome, _outcome, judge
from mexfdi.detection.setting import Inputs

TS = 0.1
SIGNATURE = np.array([[1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=np.int8)
SELECTED = (0, 1, 5)


def case(runs: int, samples: int) -> tuple[Detector, np.ndarray, ev.Band, int]:
    """The detector, its directional residuals (runs, samples, 6), a band and the onset."""
    rng = np.random.default_rng(15)
    # No bank: judging reads the residuals, not the observers.
    det = Detector("thruster", None,  # type: ignore[arg-type]
                   ("T2Open", "T2Closed", "T4Open", "T4Closed"), SELECTED, SIGNATURE,
                   ("r1+", "r2+", "r3-"), 200, 200)
    r = rng.standard_normal((runs, samples, 3))
    onset = min(3000, samples // 3)
    r[: runs // 2, onset + 1 :] += np.array([4.0, 4.0, -4.0])
    for i in range(0, runs, 4):
        r[i, samples - samples // (5 + i % 3) :] = np.nan
    band = ev.Band(np.full(3, -3.9), np.full(3, 3.9), kind="th", parameter=0.0)
    return det, directional(r), band, onset


def chain(det: Detector, ch: np.ndarray, band: ev.Band, onset: int, truth: int) -> Outcome:
    """The outcome array by array (what the compiled pass stands for)."""
    sel = list(det.selected)
    db = band.directional()
    alarms = ev.persistent(ev.outside(ch[..., sel], db.lower[sel], db.upper[sel]), 1)
    alarms[:, : det.burn_in] = False
    memory = ev.trailing_count(alarms, det.window) > 0
    decisions = iso.isolate_signature(memory, det.signature)
    return _outcome(alarms, decisions, ~np.isnan(ch[..., 0]), onset, truth, TS)


def best(f: Callable[[], Outcome], repeat: int) -> tuple[float, Outcome]:
    out = f()  # compiles or loads the cache
    t_best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=5)
    record.add_flag(ap)
    args = ap.parse_args()
    rec = record.Recording("judging", "Judging one band setting (`bench_judging.py`)")
    det, ch, band, onset = case(args.runs, args.samples)
    picked = ch[..., list(det.selected)]
    valid = ~np.isnan(ch[..., 0])
    t_pass, got = best(lambda: judge(det, ch, band, onset, 1, TS, 1,
                                     Inputs(picked=picked, valid=valid)), args.repeat)
    t_chain, want = best(lambda: chain(det, ch, band, onset, 1), args.repeat)
    same = all(np.array_equal(getattr(got, f.name), getattr(want, f.name), equal_nan=True)
               for f in fields(Outcome))
    case_line = (f"{args.runs} runs x {args.samples} samples, {len(det.selected)} residuals, "
                 f"{len(det.faults)} faults (best of {args.repeat})")
    pass_ms, chain_ms = f"{1e3 * t_pass:.2f}", f"{1e3 * t_chain:.2f}"
    ratio, outcomes = f"{t_chain / t_pass:.1f}", "equal" if same else "DIFFER"
    detected, false_alarms = str(int(got.detected.sum())), str(int(got.false_alarm.sum()))
    print(f"signature judging of one band setting, {case_line}")
    print(f"  compiled pass (judge)   {pass_ms:>8} ms")
    print(f"  array chain             {chain_ms:>8} ms")
    print(f"  chain / pass = {ratio}; outcomes {outcomes}; "
          f"detected {detected}, false alarms {false_alarms}")
    if args.record:
        rec.note(f"Signature judging of one band setting, {case_line}.")
        rec.figures([("compiled pass (judge), ms", pass_ms), ("array chain, ms", chain_ms),
                     ("chain / pass", ratio), ("outcomes", outcomes), ("detected", detected),
                     ("false alarms", false_alarms)])
        rec.write()


if __name__ == "__main__":
    main()
