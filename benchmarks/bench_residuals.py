"""Timing figures for mexfdi.residuals.generation (prints; asserts nothing).

Usage (from the project root)::

    python benchmarks/bench_residuals.py              # OpenBLAS pinned to 1 thread (default)
    python benchmarks/bench_residuals.py --threads 0  # leave the BLAS thread count alone
    python benchmarks/bench_residuals.py --record     # also into docs/benchmarks.md

Case (the issue's target): 100 runs × 10000 samples through a bank of 10 observers of
order 20, each driven by 8 inputs and 3 outputs (random stable innovation models). Reported:
the best of ``--repeat`` calls of :func:`mexfdi.residuals.generation.residuals` with 1 and 2
observer threads, and the ratio to a plain-numpy baseline timed in the same run: a per-sample
loop with the runs axis vectorised (``x = x @ Fᵀ + …`` for all runs at once, one observer
after the other), timed on ``--baseline-samples`` samples and scaled linearly to 10000. The
baseline's residuals are checked against the library's on those samples. With ``--record``
the printed figures also go into section ``residuals`` of ``docs/benchmarks.md``
(``record.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import record

from mexfdi import jobenv  # loads no numpy: the threads below are set before it is


def _setup() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads (0 = do not touch the environment)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--observers", type=int, default=10)
    ap.add_argument("--order", type=int, default=20)
    ap.add_argument("--baseline-samples", type=int, default=1000)
    record.add_flag(ap)
    args = ap.parse_args()
    if args.threads > 0:
        # Must happen before numpy is imported to take effect.
        os.environ.update(jobenv.threads(args.threads))
    return args


ARGS = _setup()
REC = record.Recording("residuals", "Residual generation (`bench_residuals.py`)")

import numpy as np  # noqa: E402

from mexfdi.residuals.generation import residuals  # noqa: E402
from mexfdi.residuals.observer import Observer, ResidualBank  # noqa: E402

M_IN, L_OUT = 8, 3
INPUTS = tuple(f"thruster.t{k}" for k in range(1, M_IN + 1))
OUTPUTS = ("gyro.g1", "gyro.g2", "gyro.g3")


def random_observer(name: str, n: int, rng: np.random.Generator) -> Observer:
    while True:
        A = rng.normal(size=(n, n))
        A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
        C = rng.normal(size=(L_OUT, n))
        H = 0.1 * rng.normal(size=(n, L_OUT))
        if np.max(np.abs(np.linalg.eigvals(A - H @ C))) < 0.98:
            return Observer(name, A, rng.normal(size=(n, M_IN)), C, np.zeros((L_OUT, M_IN)), H,
                            np.eye(L_OUT), INPUTS, OUTPUTS, np.full(M_IN, 0.5),
                            np.zeros(L_OUT))


def baseline(bank: ResidualBank, data: np.ndarray, columns: tuple[str, ...]) -> np.ndarray:
    """Plain numpy: per-sample recursion, runs vectorised, one observer after the other."""
    runs, samples, _ = data.shape
    out = np.empty((runs, samples, bank.n_components))
    for o, sl in zip(bank.observers, bank.slices, strict=True):
        u = data[:, :, [columns.index(c) for c in o.inputs]] - o.u_mean
        y = data[:, :, [columns.index(c) for c in o.outputs]] - o.y_mean
        At, Bt, Ct, Dt, Ht, Wt = (np.ascontiguousarray(m.T) for m in (o.A, o.B, o.C, o.D, o.H,
                                                                      o.W))
        x = np.broadcast_to(o.x0, (runs, o.n_states)).copy()
        for t in range(samples):
            eps = y[:, t] - x @ Ct - u[:, t] @ Dt
            out[:, t, sl] = eps @ Wt
            x = x @ At + u[:, t] @ Bt + eps @ Ht
    return out


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    rng = np.random.default_rng(0)
    bank = ResidualBank(tuple(random_observer(f"r{i + 1}", ARGS.order, rng)
                              for i in range(ARGS.observers)))
    columns = INPUTS + OUTPUTS
    data = np.concatenate([(rng.uniform(size=(ARGS.runs, ARGS.samples, M_IN)) < 0.3) * 1.0,
                           rng.normal(size=(ARGS.runs, ARGS.samples, L_OUT))], axis=2)
    t0 = time.perf_counter()
    residuals(bank, data[:1, :10], columns)  # compile or load the numba cache
    warm = time.perf_counter() - t0

    t1 = best_of(ARGS.repeat, lambda: residuals(bank, data, columns, threads=1))
    t2 = best_of(ARGS.repeat, lambda: residuals(bank, data, columns, threads=2))

    nb = min(ARGS.baseline_samples, ARGS.samples)
    part = np.ascontiguousarray(data[:, :nb])
    tb = best_of(1, lambda: baseline(bank, part, columns)) * ARGS.samples / nb
    err = np.max(np.abs(baseline(bank, part[:, :200], columns)
                        - residuals(bank, part[:, :200], columns)))

    case_line = (f"{ARGS.runs} runs x {ARGS.samples} samples, {ARGS.observers} observers of "
                 f"order {ARGS.order}, {M_IN} inputs, {L_OUT} outputs; BLAS threads "
                 f"{ARGS.threads if ARGS.threads > 0 else 'default'}; {os.cpu_count()} CPUs")
    warm_s, t1_s, t2_s, tb_s = f"{warm:.2f}", f"{t1:.3f}", f"{t2:.3f}", f"{tb:.2f}"
    up1, up2, err_s = f"{tb / t1:.1f}x", f"{tb / t2:.1f}x", f"{err:.2e}"
    print(f"case: {case_line}")
    print(f"first call (numba compile or cache load): {warm_s} s")
    print(f"residuals, 1 thread : {t1_s} s (best of {ARGS.repeat})")
    print(f"residuals, 2 threads: {t2_s} s (best of {ARGS.repeat})")
    print(f"numpy per-sample baseline: {tb_s} s (timed on {nb} samples, scaled)")
    print(f"speed-up vs baseline: {up1} (1 thread), {up2} (2 threads)")
    print(f"max |baseline - residuals| on 200 samples: {err_s}")
    if ARGS.record:
        REC.note(f"Case: {case_line}. Best of {ARGS.repeat}; the baseline timed on {nb} "
                 "samples and scaled.")
        REC.figures([("first call (numba compile or cache load), s", warm_s),
                     ("residuals, 1 thread, s", t1_s), ("residuals, 2 threads, s", t2_s),
                     ("numpy per-sample baseline (scaled), s", tb_s),
                     ("speed-up vs baseline, 1 thread", up1),
                     ("speed-up vs baseline, 2 threads", up2),
                     ("max |baseline - residuals| on 200 samples", err_s)])
        REC.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
