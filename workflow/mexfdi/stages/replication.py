"""The replication stages: every replica's headline detectors judged on fault-free plants no
replica drew (:func:`unseen_stage`), and the replication table (:func:`replication_stage`).

The replicas themselves are the study's own stages run at other root seeds
(:mod:`mexfdi.config.replication`, ``workflow/rules/replication.smk``). Here, each replica's
headline table gives its rates per cell; :func:`unseen_stage` simulates plants of the
study's campaign scenario on :data:`~mexfdi.config.replication.UNSEEN_STREAM`, once for every
replica, and judges them with each replica's detectors under their headline settings; the
table puts the replicas side by side, with each rate's Clopper–Pearson interval and the
spread across replicas.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mexfdi import tsv
from mexfdi.campaign.cells import (
    activity_windows,
    cell_residuals,
    judge_cell,
    outcome_rows,
    simulate_cell,
)
from mexfdi.campaign.metrics import clopper_pearson
from mexfdi.config import Study
from mexfdi.config.replication import UNSEEN_STREAM
from mexfdi.detection.detector import Detector, load_configured
from mexfdi.errors import OutcomeError
from mexfdi.fileio import atomic_path, reading, write_text
from mexfdi.files.thresholds import read_thresholds, settings

log = logging.getLogger(__name__)

#: Columns of an unseen-stream outcome file: one row per (replica, detector, run).
UNSEEN_COLUMNS = ("seed", "detector", "setting", "run", "false_alarm")
#: Columns of ``replication.tsv``: one row per (replica, detector, cell); the cell
#: ``unseen`` is the fault-free plants of the unseen stream, ``None`` the campaign's own.
REPLICATION_COLUMNS = (
    "seed", "detector", "setting", "fault_case", "fault_time", "cell", "false_alarm_rate",
    "false_alarm_rate_hi", "fault_free_runs", "correct_isolation_rate",
    "correct_isolation_rate_lo", "correct_isolation_rate_hi", "isolability_bound",
    "true_fault_in_set_rate", "missed_fault_rate", "dormant_rate",
    "detected_before_failure_rate", "median_detection_time", "monte_carlo_runs",
)
#: The headline-table columns a replication row keeps.
_KEPT = tuple(c for c in REPLICATION_COLUMNS if c not in ("seed", "detector", "setting", "cell"))


@dataclass(frozen=True)
class Replica:
    """One replica's outcome of the pipeline: its root seed, its detectors and its
    ``thresholds.json`` document."""

    seed: int
    detectors: tuple[Detector, ...]
    thresholds: Mapping[str, Any]


def load_replicas(study: Study, seeds: Sequence[int], thresholds: Sequence[str | os.PathLike],
                  detectors: Sequence[str | os.PathLike]) -> list[Replica]:
    """The replicas from their files: ``thresholds[i]`` is seed ``seeds[i]``'s
    ``tuning/thresholds.json``, and each detector file belongs to the replica whose results
    folder holds it (``<results>/design/{detector}.json``).

    Raises
    ------
    OutcomeError
        Counts that do not match, or a detector file outside every replica's folder.
    """
    if len(seeds) != len(thresholds):
        raise OutcomeError(f"replication: {len(seeds)} seeds and {len(thresholds)} thresholds "
                           "files, expected one file per seed")
    roots = {Path(t).resolve().parents[1]: i for i, t in enumerate(thresholds)}
    dets: list[list[Detector]] = [[] for _ in seeds]
    for p in detectors:
        i = roots.get(Path(p).resolve().parents[1])
        if i is None:
            raise OutcomeError(f"{p}: not the detector file of a replica (expected "
                               "<replica results>/design/<detector>.json)")
        dets[i].append(load_configured(study.cfg, p))
    return [Replica(int(s), tuple(d), read_thresholds(t))
            for s, d, t in zip(seeds, dets, thresholds, strict=True)]


def unseen_rows(study: Study, replicas: Sequence[Replica], runs: range) -> list[dict[str, Any]]:
    """Every replica's detectors under their headline settings on fault-free plants
    ``runs`` of the unseen stream: each batch of plants simulated once for all replicas.

    Returns
    -------
    list of dict
        Columns :data:`UNSEEN_COLUMNS`, by batch, replica, detector and run.
    """
    scen = study.scenario("campaign", UNSEEN_STREAM)
    size, ts = int(study.cfg["campaign"]["batch_runs"]), study.ts
    persistence = int(study.cfg["tuning"]["persistence"])
    rows: list[dict[str, Any]] = []
    for first in range(runs.start, runs.stop, size):
        cell = simulate_cell(study, scen, None, None, range(first, min(first + size, runs.stop)))
        for rep in replicas:
            for det in rep.detectors:
                name = rep.thresholds[det.name]["headline"]["setting"]
                chosen = {name: settings(rep.thresholds[det.name])[name]}
                res = cell_residuals(det, cell, activity_windows(chosen))
                out, _, _ = judge_cell(det, res, chosen, ts, persistence)
                rows += [{"seed": rep.seed, "detector": det.name, "setting": name,
                          "run": r["run"], "false_alarm": r["false_alarm"]}
                         for r in outcome_rows(det, cell, out, 0.0, ts)]
        log.info("unseen stream: judged runs %d-%d", first, cell.runs[-1])
    return rows


def _schema() -> pa.Schema:
    return pa.schema([("seed", pa.int64()), ("detector", pa.string()), ("setting", pa.string()),
                      ("run", pa.int64()), ("false_alarm", pa.bool_())])


def unseen_stage(study: Study, replicas: Sequence[Replica], runs: range,
                 out: str | os.PathLike[str]) -> None:
    """:func:`unseen_rows` written to ``out`` (Parquet with page checksums, atomic)."""
    rows = unseen_rows(study, replicas, runs)
    table = pa.Table.from_pylist(rows, schema=_schema())
    with atomic_path(out) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)


def read_unseen(paths: Sequence[str | os.PathLike[str]]) -> list[dict[str, Any]]:
    """The rows of unseen-stream outcome files.

    Raises
    ------
    OutcomeError
        A file that is not one (unreadable, damaged, other columns), naming it.
    """
    rows: list[dict[str, Any]] = []
    for p in paths:
        with reading(p, OutcomeError, "unseen-stream outcome"):
            t = pq.read_table(p, page_checksum_verification=True)
        if t.schema.remove_metadata() != _schema():
            raise OutcomeError(f"{p}: columns {t.schema.names}, expected {list(UNSEEN_COLUMNS)}")
        rows += t.to_pylist()
    return rows


def _number(v: str) -> float | str:
    try:
        return float(v)
    except ValueError:
        return v


def replication_rows(seeds: Sequence[int], headline_tables: Sequence[str | os.PathLike[str]],
                     unseen: Sequence[Mapping[str, Any]], n_unseen: int,
                     ) -> list[dict[str, Any]]:
    """The rows of ``replication.tsv`` (:data:`REPLICATION_COLUMNS`).

    Parameters
    ----------
    seeds : sequence of int
    headline_tables : sequence of path-like
        Every replica's ``tables/{detector}_headline.tsv``; the replica is the one whose
        results folder holds it, in the order of ``seeds``.
    unseen : sequence of mapping
        :func:`read_unseen`'s rows.
    n_unseen : int
        Unseen plants each (replica, detector) must have been judged on.

    Raises
    ------
    OutcomeError
        An unseen count other than ``n_unseen``, or a table with no rows.
    """
    out: list[dict[str, Any]] = []
    by_seed: dict[int, list[Path]] = {int(s): [] for s in seeds}
    for p in headline_tables:
        seed = _seed_of(Path(p), seeds)
        by_seed[seed].append(Path(p))
    for seed in (int(s) for s in seeds):
        for p in by_seed[seed]:
            det = p.name.removesuffix("_headline.tsv")
            rows = tsv.read(p)
            if not rows:
                raise OutcomeError(f"{p}: no rows")
            mine = [u for u in unseen if u["seed"] == seed and u["detector"] == det]
            if not mine or len(mine) != n_unseen:
                raise OutcomeError(f"replication: replica {seed}, detector {det!r}: "
                                   f"{len(mine)} unseen runs judged, expected {n_unseen}")
            setting = mine[0]["setting"]  # the headline, which the unseen judging used
            try:
                out += [{"seed": seed, "detector": det, "setting": setting, "cell": "campaign",
                         **{c: _number(r[c]) for c in _KEPT}} for r in rows]
            except KeyError as e:
                raise OutcomeError(f"{p}: column {e.args[0]!r} is missing") from None
            k = sum(bool(u["false_alarm"]) for u in mine)
            out.append({**dict.fromkeys(REPLICATION_COLUMNS, math.nan), "seed": seed,
                        "detector": det, "setting": setting, "fault_case": "None",
                        "cell": "unseen",
                        "false_alarm_rate": k / n_unseen,
                        "false_alarm_rate_hi": clopper_pearson(k, n_unseen)[1],
                        "fault_free_runs": n_unseen, "monte_carlo_runs": 0})
    return out


def _seed_of(path: Path, seeds: Sequence[int]) -> int:
    # <...>/seed{seed}/results/tables/{detector}_headline.tsv
    folder = path.resolve().parents[2].name
    for s in seeds:
        if folder == f"seed{int(s)}":
            return int(s)
    raise OutcomeError(f"{path}: not a replica's headline table (expected "
                       "replication/seed<seed>/results/tables/<detector>_headline.tsv)")


_fmt = tsv.figures(("seed", "fault_free_runs", "monte_carlo_runs"))


def _span(values: Sequence[float]) -> str:
    x = [v for v in values if isinstance(v, float) and not math.isnan(v)]
    return "—" if not x else (f"{min(x):.3f}" if min(x) == max(x)
                              else f"{min(x):.3f}–{max(x):.3f}")


def replication_markdown(rows: Sequence[Mapping[str, Any]], seeds: Sequence[int]) -> str:
    """``replication.md``: per detector, the false alarms of every replica (campaign and
    unseen plants, with the 95 % upper bound), and per cell the correct isolation of every
    replica with its interval and the spread across replicas."""
    lines = ["# Replication: the study at other root seeds", "",
             f"Replicas at root seeds {', '.join(str(int(s)) for s in seeds)}; each is the whole "
             "pipeline (data, identification, design, tuning, campaign). `unseen`: fault-free "
             f"plants of stream `{UNSEEN_STREAM}`, which no replica drew.", ""]
    for det in dict.fromkeys(r["detector"] for r in rows):
        mine = [r for r in rows if r["detector"] == det]
        lines += [f"## {det} (`{mine[0]['setting']}`)", "",
                  "| seed | false alarm, campaign (95 % upper) | runs | false alarm, unseen "
                  "(95 % upper) | runs |", "| --- | --- | --- | --- | --- |"]
        for s in seeds:
            camp = next(r for r in mine if r["seed"] == s and r["cell"] == "campaign")
            uns = next(r for r in mine if r["seed"] == s and r["cell"] == "unseen")
            lines.append(f"| {int(s)} | {camp['false_alarm_rate']:.4f} "
                         f"({camp['false_alarm_rate_hi']:.4f}) | {int(camp['fault_free_runs'])} "
                         f"| {uns['false_alarm_rate']:.4f} ({uns['false_alarm_rate_hi']:.4f}) | "
                         f"{int(uns['fault_free_runs'])} |")
        lines += ["", "| fault case | fault time, s | "
                  + " | ".join(f"correct isolation, seed {int(s)}" for s in seeds)
                  + " | spread | median detection time, s (spread) |",
                  "| --- | --- | " + " | ".join("---" for _ in seeds) + " | --- | --- |"]
        cells = dict.fromkeys((r["fault_case"], r["fault_time"]) for r in mine
                              if r["cell"] == "campaign")
        for case, t in cells:
            per = [next(r for r in mine if r["seed"] == s and r["cell"] == "campaign"
                        and (r["fault_case"], r["fault_time"]) == (case, t)) for s in seeds]
            lines.append(
                f"| {case} | {float(t):g} | "
                + " | ".join(f"{r['correct_isolation_rate']:.2f} "
                             f"[{r['correct_isolation_rate_lo']:.2f}, "
                             f"{r['correct_isolation_rate_hi']:.2f}]" for r in per)
                + f" | {_span([r['correct_isolation_rate'] for r in per])} | "
                + f"{_span([r['median_detection_time'] for r in per])} |")
        lines.append("")
    return "\n".join(lines)


def replication_stage(seeds: Sequence[int], headline_tables: Sequence[str | os.PathLike[str]],
                      unseen_files: Sequence[str | os.PathLike[str]], n_unseen: int,
                      out_dir: str | os.PathLike[str]) -> None:
    """``replication.tsv`` and ``replication.md`` into ``out_dir``."""
    rows = replication_rows(seeds, headline_tables, read_unseen(unseen_files), n_unseen)
    out = Path(out_dir)
    write_text(out / "replication.tsv", tsv.to_text(rows, REPLICATION_COLUMNS, _fmt))
    write_text(out / "replication.md", replication_markdown(rows, seeds))
