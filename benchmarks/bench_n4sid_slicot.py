"""N4SID of one order against SLICOT's IB01AD + IB01BD on the same data (prints; asserts
nothing).

Usage (from the project root; SLICOT through the optional ``bench`` extra,
``pip install -e '.[bench]'``)::

    python benchmarks/bench_n4sid_slicot.py               # 1 BLAS thread, then the default
    python benchmarks/bench_n4sid_slicot.py --threads 1   # one setting only (0 = default)
    python benchmarks/bench_n4sid_slicot.py --record      # also into docs/benchmarks.md

Case: the ident benchmark case (``ident_case.bench_case``: random stable order-8
innovation model, 4 inputs, 3 outputs, N = 10000), order 8, 20 block rows. Ours:
``mexfdi.ident.n4sid`` (correlation + Cholesky factor, N4SID weighting, ``A, C`` by shift
invariance, ``B`` by the orthogonal complement, Kalman gain, ``x0``). SLICOT: ``ib01ad``
(N4SID, Cholesky of the correlation matrix, the same data route as ours, plus its order
estimate) then ``ib01bd`` (``A, C, B, D`` and the Kalman gain; no ``x0``). Each figure is the
best of ``--repeat`` back-to-back pairs, and the ratio is the median of the pairs' ratios (the
stable figure on a shared machine). The two models are compared on realisation-independent
quantities: poles and Markov parameters.

The thread count must be set before numpy (and SLICOT's OpenBLAS) is loaded, so each setting
runs in its own Python process. With ``--record`` each setting's printed figures also go into
its section of ``docs/benchmarks.md``, ``n4sid-slicot-threads-1`` or
``n4sid-slicot-threads-default`` (``record.py``); without SLICOT nothing is recorded.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import record

from mexfdi import jobenv  # loads no numpy: the threads below are set before it is


def _parse() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS threads (0 = do not touch the environment); "
                         "default: 1, then the default")
    ap.add_argument("--repeat", type=int, default=7)
    record.add_flag(ap)
    return ap.parse_args()


ARGS = _parse()
if ARGS.threads is None:
    for threads in (1, 0):
        subprocess.run([sys.executable, __file__, "--threads", str(threads),
                        "--repeat", str(ARGS.repeat), *(["--record"] if ARGS.record else [])],
                       check=True)
    sys.exit(0)
if ARGS.threads > 0:
    # Must happen before numpy is imported to take effect.
    os.environ.update(jobenv.threads(ARGS.threads))

import numpy as np  # noqa: E402
from ident_case import bench_case, paired  # noqa: E402

import mexfdi.ident as mi  # noqa: E402

try:
    import ctrlsys
except ImportError:
    ctrlsys = None

ORDER, BLOCK_ROWS = 8, 20
THREADS = f"{ARGS.threads}" if ARGS.threads > 0 else "default"
REC = record.Recording(f"n4sid-slicot-threads-{THREADS}",
                       f"N4SID against SLICOT, BLAS threads {THREADS} (`bench_n4sid_slicot.py`)")


def slicot_n4sid(u: np.ndarray, y: np.ndarray, n: int, nobr: int) -> tuple[mi.StateSpaceModel,
                                                                           int]:
    """SLICOT's N4SID of order ``n`` (IB01AD, then IB01BD with the Kalman gain) as an
    innovation model with ``x0 = 0``, and IB01AD's order estimate."""
    m, nl = u.shape[1], y.shape[1]
    # meth N4SID, alg Cholesky, jobd (MOESP only), one batch, not connected, no prompts;
    # rcond 0 and tol -1: SLICOT's default rank tolerance and the largest-gap order estimate.
    n_est, r, _sv, _iwarn, info = ctrlsys.ib01ad("N", "C", "N", "O", "N", "N", nobr, m, nl,
                                                  u, y, 0.0, -1.0)
    if info:
        raise RuntimeError(f"ib01ad: info = {info}")
    A, C, B, D, _Q, _Ry, _S, K, _iwarn, info = ctrlsys.ib01bd("N", "A", "K", nobr, n, m, nl,
                                                               u.shape[0], r, 0.0)
    if info:
        raise RuntimeError(f"ib01bd: info = {info}")
    return mi.StateSpaceModel(A, B, C, D, K, np.zeros(n)), int(n_est)


def main() -> None:
    case = bench_case()
    u, y = case.u, case.y
    case_line = (f"order {ORDER}, block rows {BLOCK_ROWS}, N={u.shape[0]}, m={u.shape[1]}, "
                 f"l={y.shape[1]}, BLAS threads={THREADS}, best of {ARGS.repeat} pairs")
    print(f"N4SID vs SLICOT: {case_line}")
    if ctrlsys is None:
        print("  skipped: ctrlsys (SLICOT) is not installed (pip install -e '.[bench]')")
        if ARGS.record:
            print("  nothing recorded")
        return
    # SLICOT is Fortran: column-major data, converted once outside the timing.
    uf, yf = np.asfortranarray(u), np.asfortranarray(y)
    ours = mi.n4sid(u, y, ORDER, block_rows=BLOCK_ROWS)
    ref, n_est = slicot_n4sid(uf, yf, ORDER, BLOCK_ROWS)

    def poles(M: mi.StateSpaceModel) -> np.ndarray:
        return np.sort_complex(M.poles())

    def markov_diff(M: mi.StateSpaceModel, R: mi.StateSpaceModel) -> float:
        gm = M.markov(30)
        return float(np.max(np.abs(gm - R.markov(30))) / np.max(np.abs(gm)))

    pole_d, markov_d = (f"{np.max(np.abs(poles(ours) - poles(ref))):.1e}",
                        f"{markov_diff(ours, ref):.1e}")
    ours_true, ref_true = (f"{markov_diff(ours, case.true):.1e}",
                           f"{markov_diff(ref, case.true):.1e}")
    print(f"  agreement: max pole distance {pole_d}, "
          f"max relative Markov difference (30 lags) {markov_d}; "
          f"each to the true system: ours {ours_true}, "
          f"SLICOT {ref_true}; SLICOT's order estimate {n_est}")
    t_ref, t_ours, ratio = paired(lambda: slicot_n4sid(uf, yf, ORDER, BLOCK_ROWS),
                                  lambda: mi.n4sid(u, y, ORDER, block_rows=BLOCK_ROWS),
                                  ARGS.repeat)
    ref_ms, ours_ms, ratio_s = f"{t_ref * 1e3:.1f}", f"{t_ours * 1e3:.1f}", f"{ratio:.2f}"
    print(f"  {'SLICOT ib01ad + ib01bd':30s} {ref_ms:>8} ms")
    print(f"  {'mexfdi n4sid':30s} {ours_ms:>8} ms")
    print(f"  n4sid / SLICOT = {ratio_s} (median of {ARGS.repeat} pairs; target <= 2)")
    if ARGS.record:
        REC.note(f"Case: {case_line}; SLICOT's data converted to column-major outside the "
                 "timing.")
        REC.figures([("SLICOT ib01ad + ib01bd, ms", ref_ms), ("mexfdi n4sid, ms", ours_ms),
                     (f"n4sid / SLICOT (median of {ARGS.repeat} pairs; target <= 2)", ratio_s),
                     ("max pole distance", pole_d),
                     ("max relative Markov difference (30 lags)", markov_d),
                     ("relative Markov difference to the true system, ours", ours_true),
                     ("relative Markov difference to the true system, SLICOT", ref_true),
                     ("SLICOT's order estimate", str(n_est))])
        REC.write()


if __name__ == "__main__":
    main()
