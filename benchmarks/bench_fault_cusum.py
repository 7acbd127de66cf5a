"""Cost of the actuator-fault CUSUM recursion per run (prints; asserts nothing).

Usage (from the project root)::

    python benchmarks/bench_fault_cusum.py
    python benchmarks/bench_fault_cusum.py --runs 25 --states 15 --repeat 5
    python benchmarks/bench_fault_cusum.py --record   # also into docs/benchmarks.md

Case: the default study's thruster detector in shape (a signature system of 15 states, 6
residual components, 6 input columns, 14 whitening bins), 25 runs × 10000 samples of white
whitened residuals, and two input changes: a valve stuck closed (a change on 15 % of the
samples, the commanded pulses) and one stuck open (a change on 97 %). Reported: the best of
``--repeat`` calls of the compiled recursion (``mexfdi.detection.fault_cusum._cusum``, what
:meth:`FaultCusum.statistics` runs once per fault), in ms per run, and the ratio to its numpy
reference (``cusum_reference``, one sample at a time) timed on ``--baseline-samples`` samples
and scaled linearly; the two are checked to agree on those samples. With ``--record`` the
printed figures also go into section ``fault-cusum`` of ``docs/benchmarks.md`` (``record.py``).
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
import record

from mexfdi.detection.actuator_signature import SignatureSystem
from mexfdi.detection.fault_cusum import _cusum, cusum_reference, rest_state, state_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=25)
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--states", type=int, default=15)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-samples", type=int, default=500)
    record.add_flag(ap)
    args = ap.parse_args()
    rec = record.Recording("fault-cusum", "The actuator-fault CUSUM (`bench_fault_cusum.py`)")
    rng = np.random.default_rng(2024)
    R, N, ns, k, m, bins = args.runs, args.samples, args.states, 6, 6, 14
    Ao = rng.normal(size=(ns, ns))
    Ao *= 0.9 / np.abs(np.linalg.eigvals(Ao)).max()
    sysm = SignatureSystem(tuple(f"u{i}" for i in range(m)), Ao, rng.normal(size=(ns, m)),
                           rng.normal(size=(k, ns)), np.zeros((k, m)))
    Ws = np.linalg.cholesky(np.eye(k) * rng.uniform(0.5, 2.0, size=(bins, 1, 1)))
    binned = rng.integers(0, bins, size=(R, N))
    z = rng.standard_normal((R, N, k))
    valid = np.ones((R, N), dtype=bool)
    case_line = f"{R} runs x {N} samples, {ns} states, {k} components, {m} inputs"
    print(f"fault cusum: {case_line}")
    rows = []
    for case, share in (("stuck closed", 0.15), ("stuck open", 0.97)):
        du = np.where(rng.random((R, N, 1)) < share, rng.uniform(0.0, 1.0, (R, N, m)), 0.0)
        args_c = (z, du, valid, binned, Ws, sysm.Ao, sysm.Bo, sysm.Co, sysm.Do, 0.99, 50,
                  np.zeros(R, dtype=np.int64), rest_state(R, ns, k), np.zeros(0, dtype=np.int64),
                  np.empty((R, 0, state_size(ns, k))))
        _cusum(*args_c)  # compile or load the cache
        t = min(timeit.repeat(lambda a=args_c: _cusum(*a), number=1, repeat=args.repeat))
        nb = args.baseline_samples
        part = (z[:, :nb], du[:, :nb], valid[:, :nb], binned[:, :nb], Ws, sysm, 0.99, 50)
        t0 = timeit.default_timer()
        ref = cusum_reference(*part)
        t_ref = (timeit.default_timer() - t0) * N / nb
        ours = _cusum(*args_c)[:, :nb]
        agree = np.allclose(ours, ref, rtol=1e-12, atol=1e-12, equal_nan=True)
        ms, ref_ms, ratio = f"{t * 1e3 / R:.2f}", f"{t_ref * 1e3 / R:.1f}", f"{t_ref / t:.0f}x"
        rows.append((case, ms, ref_ms, ratio, str(agree)))
        print(f"  {case:13s} {ms:>7} ms per run   numpy reference (scaled) "
              f"{ref_ms:>9} ms per run   ratio {ratio:>7}   agree {agree}")
    if args.record:
        rec.note(f"Fault CUSUM: {case_line}; the numpy reference timed on "
                 f"{args.baseline_samples} samples and scaled (best of {args.repeat}).")
        rec.table(("input change", "compiled, ms per run", "numpy reference (scaled), ms per run",
                   "ratio", "agree"), rows)
        rec.write()


if __name__ == "__main__":
    main()
