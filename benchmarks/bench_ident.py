"""Timing figures for mexfdi.ident (prints; asserts nothing).

Usage (from the project root)::

    python benchmarks/bench_ident.py            # OpenBLAS pinned to 1 thread (default)
    python benchmarks/bench_ident.py --threads 0  # leave the BLAS thread count alone
    python benchmarks/bench_ident.py --record     # also into docs/benchmarks.md

Case: random stable order-8 innovation model, 4 inputs, 3 outputs, N = 10000 samples,
20 block rows. Every figure is the best of several runs and is also given as a ratio to a
plain-numpy N4SID written below (explicit block-Hankel matrix, one QR of it for the LQ
factor, pseudo-inverse oblique projection, SVD, shift invariance, least squares for B,
DARE for the gain), timed in the same run.

The figures are dominated by many small dense operations; on a small shared machine the
start-up cost of a multi-threaded BLAS dominates those, hence one thread by default. With
``--record`` the printed figures also go into section ``ident`` of ``docs/benchmarks.md``
(``record.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit

import record

from mexfdi import jobenv  # loads no numpy: the threads below are set before it is


def _setup_threads() -> tuple[str, int, bool]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads (0 = do not touch the environment)")
    ap.add_argument("--repeat", type=int, default=5)
    record.add_flag(ap)
    args = ap.parse_args()
    if args.threads > 0:
        # Must happen before numpy is imported to take effect.
        os.environ.update(jobenv.threads(args.threads))
    return f"{args.threads}" if args.threads > 0 else "default", args.repeat, args.record


THREADS, REPEAT, RECORD = _setup_threads()
REC = record.Recording("ident", "Identification (`bench_ident.py`)")

import numpy as np  # noqa: E402
from ident_case import bench_case, paired  # noqa: E402

import mexfdi.ident as mi  # noqa: E402
from mexfdi.ident.errors import as_io_data  # noqa: E402
from mexfdi.ident.riccati import dare_doubling_batch, riccati_problem  # noqa: E402
from mexfdi.ident.subspace import (  # noqa: E402
    N4sidSweep,
    _factor,
    _finish_order,
    _fit_order,
    _subspace,
    _sweep_from_factor,
    hankel_correlation,
)


def plain_lq_n4sid(u: np.ndarray, y: np.ndarray, orders, i: int) -> N4sidSweep:
    """Reference: explicit block-Hankel data matrix, LQ by one numpy QR, then the same
    projection/SVD/least-squares algebra as the library (so only the route to the factor
    differs: O(N·(2i(m+l))²) QR of the data instead of lagged correlations + Cholesky)."""
    N = u.shape[0]
    j = N - 2 * i + 1
    z = np.hstack([u, y])
    # rows ordered (block row, channel), as the library's factor
    Hk = np.vstack([z[s : s + j].T for s in range(2 * i)])
    L = np.linalg.qr(Hk.T, mode="r").T / np.sqrt(j)
    d = as_io_data(u, y)
    ords = tuple(orders) if not isinstance(orders, int) else tuple(range(1, orders + 1))
    return _sweep_from_factor(L, "numpy-lq", d, i, ords, "N4SID", False, True, "moesp", 1.0)


def best(fn, repeat: int) -> float:
    return min(timeit.repeat(fn, number=1, repeat=repeat))


def sweep_parts(u: np.ndarray, y: np.ndarray, ords: tuple[int, ...], i: int,
                repeat: int) -> dict[str, float]:
    """Best-of times (s) of the stages of ``n4sid_sweep``, called in the library's order:
    the order-independent part (correlation, factor, projections, SVD), the per-order
    fits (A, C, B and the state-residual covariance), the batched Riccati equations, the
    gains and stability checks, and the initial states."""
    d = as_io_data(u, y)

    def shared():
        F, _ = _factor(hankel_correlation(np.hstack([d.u, d.y]), 2 * i))
        return _subspace(F, d, i, max(ords), "N4SID")

    sub = shared()

    def fit():
        return [_fit_order(sub, n, d, i, False, "moesp", {}) for n in ords]

    fits = fit()

    def riccati():
        return dare_doubling_batch([riccati_problem(f.A, f.C, f.joint) for f in fits])

    Ps = riccati()

    def finish(x0: bool):
        return [_finish_order(f, P, d, x0, "moesp", 1.0) for f, P in zip(fits, Ps, strict=True)]

    gains = best(lambda: finish(False), repeat)
    return {"shared": best(shared, repeat), "fits": best(fit, repeat),
            "riccati": best(riccati, repeat), "gains": gains,
            "x0": best(lambda: finish(True), repeat) - gains}


def main() -> None:
    n, m, nl, N, i = 8, 4, 3, 10000, 20
    case = bench_case(n, m, nl, N)
    true, u, y = case.true, case.u, case.y

    # Sanity: both implementations find the same system.
    ours = mi.n4sid(u, y, n, block_rows=i)
    ref = plain_lq_n4sid(u, y, [n], i).models[0]
    gm = ours.markov(30)
    dmk = np.max(np.abs(gm - ref.markov(30))) / np.max(np.abs(gm))

    t_ref = best(lambda: plain_lq_n4sid(u, y, [n], i), REPEAT)
    t_ref_sweep = best(lambda: plain_lq_n4sid(u, y, 30, i), REPEAT)
    t_one, t_sweep, ratio = paired(lambda: mi.n4sid(u, y, n, block_rows=i),
                                   lambda: mi.n4sid_sweep(u, y, 30, block_rows=i), REPEAT)
    t_arx = best(lambda: mi.arx_sweep(u, y, 30), REPEAT)
    init20 = mi.n4sid(u, y, 20, block_rows=i)
    res = {}

    def run_pem() -> None:
        res["m"] = mi.pem(u, y, init20)

    t_pem = best(run_pem, max(1, min(REPEAT, 2)))
    pm = res["m"]

    case_line = (f"n={n}, m={m}, l={nl}, N={N}, block rows={i}, BLAS threads={THREADS}, "
                 f"best of {REPEAT}")
    versions = f"python {sys.version.split()[0]}, numpy {np.__version__}"
    agreement = f"{dmk:.1e}"
    print(f"mexfdi.ident benchmark: {case_line}")
    print(versions)
    print(f"agreement with the plain LQ route: max relative Markov difference {agreement}")
    print()
    print(f"{'figure':42s} {'time':>10s} {'target':>10s} {'÷ plain N4SID':>14s}")
    rows = []
    for name, t, target in [
        ("plain numpy LQ+SVD N4SID, order 8", t_ref, None),
        ("plain numpy LQ+SVD N4SID, sweep 1..30", t_ref_sweep, None),
        ("n4sid, order 8", t_one, 0.030),
        ("n4sid_sweep, orders 1..30", t_sweep, None),
        ("arx_sweep, orders 1..30", t_arx, 0.2),
        ("pem, order 20 from n4sid", t_pem, 5.0),
    ]:
        ms, tgt, rel = f"{t * 1e3:.1f}", f"<= {target:g} s" if target else "", f"{t / t_ref:.2f}"
        rows.append((name, ms, tgt, rel))
        print(f"{name:42s} {ms:>8}ms {tgt:>10} {rel:>14}")
    print()
    sweep_ratio, plain_ratio = f"{ratio:.2f}", f"{t_ref_sweep / t_ref:.2f}"
    print(f"sweep / one order = {sweep_ratio} (median of {REPEAT} back-to-back pairs; "
          f"target <= 3); plain LQ route: {plain_ratio}")
    print("time by stage, ms (shared = correlation, factor, projections, SVD; fits = A, C, "
          "B and the state covariance):")
    stages = []
    for label, ords in (("order 8", (n,)), ("orders 1..30", tuple(range(1, 31)))):
        parts = {k: f"{v * 1e3:.1f}" for k, v in sweep_parts(u, y, ords, i, REPEAT).items()}
        stages.append((label, *parts.values()))
        print(f"  {label:13s} " + "  ".join(f"{k} {v:>5}" for k, v in parts.items()))
    its, stop, n_par = str(pm.meta["iterations"]), str(pm.meta["stop"]), str(pm.meta["n_params"])
    cost0, cost = f"{pm.meta['initial_cost']:.4e}", f"{pm.meta['cost']:.4e}"
    cost_true = f"{mi.pem_cost(true, u, y):.4e}"
    print(f"pem order 20: {its} iterations, stop={stop}, cost {cost0} -> {cost} "
          f"(true model {cost_true}), {n_par} free parameters")
    if RECORD:
        REC.note(f"Case: {case_line}; {versions}. Ratios to the plain numpy LQ + SVD N4SID "
                 "of order 8, timed in the same run.")
        REC.table(("figure", "time, ms", "target", "÷ plain N4SID"), rows)
        REC.figures([("max relative Markov difference to the plain LQ route", agreement),
                     (f"sweep / one order (median of {REPEAT} pairs; target <= 3)", sweep_ratio),
                     ("sweep / one order, plain LQ route", plain_ratio)])
        REC.table(("stages, ms", *parts), stages,
                  "Time by stage, ms (shared = correlation, factor, projections, SVD; fits = "
                  "A, C, B and the state covariance):")
        REC.table(("PEM, order 20", "iterations", "stop", "initial cost", "cost",
                   "true model's cost", "free parameters"),
                  [("from n4sid", its, stop, cost0, cost, cost_true, n_par)])
        REC.write()


if __name__ == "__main__":
    main()
