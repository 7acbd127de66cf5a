"""Evidence for N4SID's default weighting: free-run validation VAF and stability of every
order and block-row count, per weighting, on the DaISy records present and on the study's
identification data.

Usage::

    python benchmarks/ident_weighting.py [--daisy ../shared/data/daisy] [--results results]

``--daisy``: the folder of the DaISy ``.dat`` files (``docs/identification.md``, "Test
data"); records missing there are skipped, saying so. ``--results``: a results folder
holding the study's ``data/ident.parquet`` and ``data/valid.parquet`` (e.g. after
``snakemake -c1 results/ident/vaf_table.tsv``), with the config it was built from
(``--config``, default ``config/config.yaml``); without it the study's rows are skipped.

Protocol for DaISy (as ``tests/test_ident_daisy.py``): means of the first half removed,
identified on the first half, validated on the second; for the study, identified on the
identification record and validated on the validation record of each subspace model set, as
the models stage does. The free run starts from the least-squares initial state of the
validation record (``mode="simulate"``). Per (record, weighting) the table prints the models
fitted (orders × block rows), how many have ``ρ(A) >= 1``, and the minimum, median and
maximum free-run validation VAF (mean over outputs, %, clipped below at -999 for printing)
and the median one-step-prediction validation VAF (the models stage's figure: the study's
plant integrates torque into rate, so no free run of it stays on the data).
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import mexfdi.ident as mi

WEIGHTINGS = ("N4SID", "MOESP", "CVA")
#: DaISy records: file stem → (input columns, output columns), 0-based (README of the data).
DAISY = {
    "dryer": ([0], [1]),
    "robot_arm": ([0], [1]),
    "ballbeam": ([0], [1]),
    "exchanger": ([1], [2]),
    "CD_player_arm": ([0, 1], [2, 3]),
}
DAISY_ORDERS = range(1, 11)
DAISY_BLOCK_ROWS = (10, 15, 20, 30)
STUDY_ORDERS = range(1, 31)
STUDY_BLOCK_ROWS = (15, 20, 25)


@dataclass(frozen=True)
class Split:
    name: str
    ui: np.ndarray
    yi: np.ndarray
    uv: np.ndarray
    yv: np.ndarray


def daisy_splits(folder: Path) -> Iterator[Split]:
    for name, (cu, cy) in DAISY.items():
        path = folder / f"{name}.dat"
        if not path.is_file():
            print(f"# skipped {name}: {path.name} not found in --daisy")
            continue
        d = np.loadtxt(path)
        h = len(d) // 2
        u = d[:, cu] - d[:h, cu].mean(axis=0)
        y = d[:, cy] - d[:h, cy].mean(axis=0)
        yield Split(name, u[:h], y[:h], u[h:], y[h:])


def study_splits(results: Path, config: Path) -> Iterator[Split]:
    from mexfdi import config as mconfig
    from mexfdi.files import telemetry as telemetry_files
    from mexfdi.stages.models import ModelSpec, records

    study = mconfig.study(config)
    data = {s: telemetry_files.read(results / "data" / f"{s}.parquet", ts=study.ts,
                                    n_samples=study.n_samples,
                                    expect=study.telemetry_metadata(s))
            for s in ("ident", "valid")}
    seen = set()
    for entry in study.cfg["ident"]["models"]:
        spec = ModelSpec.from_config(entry)
        # PEM starts from the N4SID sweep of the same data: one row per data set
        key = (spec.inputs, spec.outputs, spec.exclude)
        if spec.method not in ("n4sid", "pem") or key in seen:
            continue
        seen.add(key)
        rid, rva = records(spec, data["ident"], data["valid"])
        yield Split(f"study {spec.name}", rid.u, rid.y, rva.u, rva.y)


def free_run_vaf(M: mi.StateSpaceModel, u: np.ndarray, y: np.ndarray) -> float:
    with np.errstate(all="ignore"):
        ys = M.simulate(u, M.estimate_initial_state(u, y, mode="simulate"))
        v = mi.vaf(y, np.nan_to_num(ys, nan=0.0, posinf=0.0, neginf=0.0))
    return float(np.mean(v))


def one_step_vaf(M: mi.StateSpaceModel, u: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean(mi.vaf(y, M.predict(u, y))))


def measure(s: Split, weighting: str, orders: range,
            block_rows: tuple[int, ...]) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Models fitted, how many unstable, their free-run and one-step validation VAFs."""
    vafs, preds, unstable = [], [], 0
    for i in block_rows:
        top = min(max(orders), s.yi.shape[1] * (i - 1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the guard's warnings are what is counted here
            sw = mi.n4sid_sweep(s.ui, s.yi, [n for n in orders if n <= top], block_rows=i,
                                weighting=weighting, unstable="ignore")
        for M in sw.models:
            unstable += M.meta["spectral_radius_A"] >= 1.0
            vafs.append(free_run_vaf(M, s.uv, s.yv))
            preds.append(one_step_vaf(M, s.uv, s.yv))
    return len(vafs), unstable, np.array(vafs), np.array(preds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--daisy", type=Path,
                    default=Path(__file__).resolve().parents[2] / "shared" / "data" / "daisy")
    ap.add_argument("--results", type=Path, default=None)
    ap.add_argument("--config", type=Path,
                    default=Path(__file__).resolve().parents[1] / "config" / "config.yaml")
    args = ap.parse_args()
    cases = [(s, DAISY_ORDERS, DAISY_BLOCK_ROWS) for s in daisy_splits(args.daisy)]
    if args.results is None:
        print("# skipped the study: no --results folder given")
    else:
        cases += [(s, STUDY_ORDERS, STUDY_BLOCK_ROWS)
                  for s in study_splits(args.results, args.config)]
    print(f"# DaISy: orders {DAISY_ORDERS.start}-{DAISY_ORDERS.stop - 1}, block rows "
          f"{DAISY_BLOCK_ROWS}; study: orders {STUDY_ORDERS.start}-{STUDY_ORDERS.stop - 1}, "
          f"block rows {STUDY_BLOCK_ROWS}")
    print("| record | weighting | models | ρ(A) ≥ 1 | free run: min | median | max "
          "| one step: median |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for s, orders, rows in cases:
        for w in WEIGHTINGS:
            k, bad, v, p = measure(s, w, orders, rows)
            lo, med, hi, pm = (max(float(x), -999.0)
                               for x in (v.min(), np.median(v), v.max(), np.median(p)))
            print(f"| {s.name} | {w} | {k} | {bad} | {lo:.1f} | {med:.1f} | {hi:.1f} "
                  f"| {pm:.1f} |", flush=True)


if __name__ == "__main__":
    main()
