"""The Monte-Carlo campaign: shards of (fault case × fault time × chunk of runs), each
simulated, its residuals generated and every threshold setting judged, ``batch_runs`` runs at
a time, and its per-run outcomes (never traces) stored as a Parquet file; shards are dealt
into independent jobs (:func:`jobs`). What a shard measured of this machine (its process and
wall times) goes to a timing file of its own, so that the outcome file is the same bits
wherever it is computed.

Run ``r`` of every cell uses the campaign stream's run-``r`` random numbers and is judged on
its own valid samples, so a cell's outcomes do not depend on how its runs are chunked,
batched or dealt, and the tables do not depend on the shard size, the jobs or the number of
cores.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mexfdi import evaluation as ev
from mexfdi import signals, telemetry_checks
from mexfdi.adaptive import AdaptiveThreshold
from mexfdi.cells import (
    OUTCOME_COLUMNS,
    Cell,
    CellResiduals,
    activity_windows,
    cell_draws,
    cell_residuals,
    judge_cell,
    onsets,
    outcome_rows,
    save_statistics,
    scenario,
    simulate_cell,
)
from mexfdi.config import ConfigError
from mexfdi.detector import Detector, Setting, load_configured
from mexfdi.fault_cusum import FaultCusum
from mexfdi.fileio import atomic_path, reading, write_text
from mexfdi.matched import Matched
from mexfdi.setting_fields import SettingFieldError, check_fields
from mexfdi.statistical import Chi2, Cusum

if TYPE_CHECKING:
    from mexfdi.spacecraft import Scenario
    from mexfdi.spacecraft.scenario import Draws
    from mexfdi.tuning import DetectorThresholds

log = logging.getLogger(__name__)

FAULT_FREE = "None"
#: The measured column of an in-memory outcome row: in the timing file, not the outcomes.
CPU_TIME = "cpu_time_s"
#: Columns of an outcome file: :data:`mexfdi.cells.OUTCOME_COLUMNS` and the campaign's.
CAMPAIGN_COLUMNS = (*(c for c in OUTCOME_COLUMNS if c != CPU_TIME), "max_disturbance_time",
                    "simulation_time")
#: Columns of a timing file: the outcome row's key and its process time, s.
TIMING_COLUMNS = ("detector", "setting", "fault_case", "fault_time", "run", CPU_TIME)


class ThresholdsError(ValueError):
    """A ``thresholds.json`` that cannot be used (the message names the file, the detector,
    the setting, the field and the value)."""


class OutcomeError(ValueError):
    """A campaign shard file that cannot be used: unreadable, wrong columns or types, or not
    exactly the runs its shard should hold (the message names the file and the field)."""


@dataclass(frozen=True)
class Shard:
    """One campaign job: a fault case (or fault-free), a fault time and a chunk of runs."""

    case: str
    fault_time: float
    chunk: int
    runs: tuple[int, ...]

    @property
    def id(self) -> str:
        return f"{self.case}_{self.fault_time:g}_{self.chunk}"


def shards(cfg: Mapping[str, Any]) -> list[Shard]:
    """Every shard of the campaign, fault-free ones first."""
    c = cfg["campaign"]
    n, size = int(c["runs"]), int(c["shard_size"])
    chunks = [tuple(range(i, min(i + size, n))) for i in range(0, n, size)]
    out = [Shard(FAULT_FREE, 0.0, k, runs) for k, runs in enumerate(chunks)]
    for f in c["faults"]:
        for t in c["fault_times"]:
            out += [Shard(f, float(t), k, runs) for k, runs in enumerate(chunks)]
    return out


@dataclass(frozen=True)
class Job:
    """One Snakemake job of the campaign: ``campaign.shards_per_job`` shards, each still its
    own outcome file. Fat jobs spare a small machine the start-up of a Python process and
    its compiled kernels per shard (about 2 s of CPU each); a cluster wants them thin."""

    index: int
    shards: tuple[Shard, ...]
    #: Runs judged, counted once per detector that judges them (a fault-free run is judged
    #: by every detector): the job's rough cost, so that the costliest can start first.
    weight: int

    @property
    def id(self) -> str:
        return f"batch{self.index}"


def jobs(cfg: Mapping[str, Any]) -> list[Job]:
    """The campaign's shards dealt into the fewest jobs of at most
    ``campaign.shards_per_job`` each, heaviest shard first to the lightest job with room
    (longest-processing-time dealing: the jobs' weights differ by at most one shard's), so
    that the jobs of a small machine end together. A job's shards never change a number:
    each shard is its own file."""
    every = shards(cfg)
    per = int(cfg["campaign"]["shards_per_job"])
    n = -(-len(every) // per)
    dets = [d["faults"] for d in cfg["design"]["detectors"]]

    def weight(sh: Shard) -> int:
        return len(sh.runs) * sum(sh.case == FAULT_FREE or sh.case in f for f in dets)

    dealt: list[list[Shard]] = [[] for _ in range(n)]
    load = [0] * n
    for sh in sorted(every, key=weight, reverse=True):  # stable: campaign order within ties
        j = min((j for j in range(n) if len(dealt[j]) < per), key=lambda j: (load[j], j))
        dealt[j].append(sh)
        load[j] += weight(sh)
    return [Job(j, tuple(dealt[j]), load[j]) for j in range(n)]


def find_shard(cfg: Mapping[str, Any], shard_id: str) -> Shard:
    for s in shards(cfg):
        if s.id == shard_id:
            return s
    raise ConfigError(
        f"shard {shard_id!r} is not part of the configured campaign (campaign.faults, "
        "campaign.fault_times, campaign.runs, campaign.shard_size)"
    )


#: The setting kinds of ``thresholds.json`` (its field ``kind``) and the class that reads each.
SETTING_KINDS: dict[str, type[Setting]] = {
    "sigma": ev.Band, "th": ev.Band, "custom": ev.Band, "cusum": Cusum, "chi2": Chi2,
    "adaptive": AdaptiveThreshold, "matched": Matched, "fault_cusum": FaultCusum,
}


def settings(
    entry: Mapping[str, Any], where: str = "thresholds.json", k: int | None = None
) -> dict[str, Setting]:
    """The settings of one detector's entry of ``thresholds.json``, each read by the
    ``from_dict`` of its kind (:data:`SETTING_KINDS`), which checks its fields first.

    Parameters
    ----------
    entry : mapping
        ``{"settings": {name: object, ...}, ...}``.
    where : str
        Names the file and the detector in the errors.
    k : int, optional
        Residual components of every setting; by default those of the first.

    Raises
    ------
    ThresholdsError
        A setting not an object, of an unknown kind, or a field missing or of the wrong type
        or shape. A setting whose fields are right but that cannot be built raises the
        class's own error (:func:`read_thresholds` names it).
    """
    sets = entry["settings"]
    # Every setting's fields first, then the builds (each from_dict checks its fields again,
    # with k known by then): the error named is a file's first wrong field, before any setting
    # whose fields are right but that cannot be built.
    for name, s in sets.items():
        at = f"{where}, setting {name!r}"
        if not isinstance(s, dict):
            raise ThresholdsError(f"{at}: is {type(s).__name__} {str(s)[:60]!r}, expected object")
        kind = s.get("kind")
        if not isinstance(kind, str) or kind not in SETTING_KINDS:
            raise ThresholdsError(f"{at}: field 'kind' is {kind!r}, expected one of "
                                  f"{list(SETTING_KINDS)}")
        try:
            k = check_fields(s, SETTING_KINDS[kind].FIELDS, k)
        except SettingFieldError as exc:
            raise ThresholdsError(f"{at}: {exc}") from exc
    return {name: SETTING_KINDS[s["kind"]].from_dict(s, k) for name, s in sets.items()}


def write_thresholds(
    path: str | os.PathLike[str], doc: Mapping[str, DetectorThresholds | Mapping[str, Any]]
) -> None:
    """Write ``thresholds.json``, the form :func:`read_thresholds` reads, atomically.

    Parameters
    ----------
    path : path-like
    doc : mapping
        Detector → its thresholds from the tuning, or its entry as :func:`read_thresholds`
        returned it (:func:`merge_thresholds`).
    """
    out = {det: e if isinstance(e, Mapping) else _entry(e) for det, e in doc.items()}
    write_text(path, json.dumps(out, indent=1, allow_nan=True) + "\n")


def _entry(t: DetectorThresholds) -> dict[str, Any]:
    """A detector's entry: ``{"tuned", "settings", "headline"}``."""
    return {
        "tuned": {kind: {**res.band.to_dict(), "validation": asdict(res.validation)}
                  for kind, res in t.tuned.items()},
        "settings": {name: s.to_dict() for name, s in t.settings.items()},
        "headline": {"setting": t.headline.setting, "tuning": asdict(t.headline.tuning),
                     "validation": asdict(t.headline.validation)},
    }


def merge_thresholds(parts: Sequence[str | os.PathLike[str]]) -> dict[str, Any]:
    """One document from per-detector ``thresholds.json`` parts, each read and checked.

    Raises
    ------
    ThresholdsError
        A part that :func:`read_thresholds` rejects, or a detector in two parts.
    """
    doc: dict[str, Any] = {}
    for path in parts:
        for det, entry in read_thresholds(path).items():
            if det in doc:
                raise ThresholdsError(f"{path}: detector {det!r} is in another part too")
            doc[det] = entry
    return doc


def read_thresholds(
    path: str | os.PathLike[str],
    required: Mapping[str, Sequence[str]] | None = None,
    components: Mapping[str, int] | None = None,
    headline: bool = True,
) -> dict[str, Any]:
    """Read and validate ``thresholds.json``.

    Parameters
    ----------
    path : path-like
    required : mapping of str to sequence of str, optional
        Detector name → setting names the caller needs (the headline setting is always
        required).
    components : mapping of str to int, optional
        Detector name → residual components of its bank: every per-component list of its
        settings must have this length.
    headline : bool, default True
        Require each detector's ``headline.setting`` (the recordings need only their setting).

    Returns
    -------
    dict
        The document: detector → ``{"tuned", "settings", "headline"}``; its settings are
        checked and built by :func:`settings`.

    Raises
    ------
    ThresholdsError
        Missing or unreadable file, not JSON, a detector, setting or field missing, a value
        of the wrong type (a string where a number belongs), a non-finite number, lists of the
        wrong length; the message names the file, the detector, the setting and the field.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ThresholdsError(f"{p}: no such thresholds file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ThresholdsError(f"{p}: cannot read thresholds file ({exc})") from exc
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ThresholdsError(f"{p}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or not doc:
        raise ThresholdsError(f"{p}: expected an object of detectors, got {str(doc)[:60]!r}")
    for det in required or {}:
        if det not in doc:
            raise ThresholdsError(f"{p}: detector {det!r} is missing (has: {', '.join(doc)})")
    for det, entry in doc.items():
        where = f"{p}: detector {det!r}"
        if not isinstance(entry, dict):
            raise ThresholdsError(f"{where}: is {str(entry)[:60]!r}, expected an object")
        sets = entry.get("settings")
        if not isinstance(sets, dict) or not sets:
            raise ThresholdsError(f"{where}: field 'settings' is {str(sets)[:60]!r}, expected a "
                                  "non-empty object")
        head = entry.get("headline")
        name = head.get("setting") if isinstance(head, dict) else None
        if (headline or head is not None) and (not isinstance(name, str) or name not in sets):
            raise ThresholdsError(f"{where}: field 'headline.setting' is {name!r}, expected one "
                                  f"of its settings ({', '.join(sets)})")
        for need in (required or {}).get(det, ()):
            if need not in sets:
                raise ThresholdsError(f"{where}: setting {need!r} is missing (has: "
                                      f"{', '.join(sets)})")
        try:
            settings(entry, where, (components or {}).get(det))
        except ThresholdsError:
            raise
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            raise ThresholdsError(f"{where}: settings do not build evaluators ({exc})") from exc
    return doc


def run_shards(
    cfg: Mapping[str, Any], detectors: Sequence[Detector], thresholds: Mapping[str, Any],
    todo: Sequence[Shard],
) -> list[tuple[list[dict[str, Any]], float]]:
    """Simulate and judge shards, ``campaign.batch_runs`` runs at a time.

    Runs are independent (each draws its own random numbers, and every residual and
    decision is per run), so batching changes no outcome; it bounds a job's memory, which
    would otherwise grow with the shard (telemetry and residuals of 100 gyro runs are about
    2 GB), and keeps the arrays a size the machine reuses instead of faulting in afresh.
    A run's random draws do not depend on the fault (:func:`mexfdi.cells.cell_draws`), so
    the batches are taken in turn across the shards: the shards of a batch of runs (the
    fault cases and times of a job) share its draws, drawn once, and one batch's draws are
    held at a time. Nor does a run before its fault's onset: the batch's faulty shards
    resume at their onsets from its fault-free runs (:func:`_fault_free_base`), and so do
    their residuals from the fault-free runs' (:func:`_residual_bases`).

    Returns
    -------
    list of (rows, wall_s)
        Per shard, in order: one row per (detector, setting, run) in that order, columns
        :data:`CAMPAIGN_COLUMNS`; and its wall time, s (its share of the shared draws
        included).
    """
    ts = float(cfg["ts"])
    size = int(cfg["campaign"]["batch_runs"])
    scen = scenario(cfg, "campaign")
    sets = {det.name: settings(thresholds[det.name]) for det in detectors}
    judged = [[(det, sets[det.name]) for det in detectors
               if sh.case == FAULT_FREE or sh.case in det.faults] for sh in todo]
    batches: dict[tuple[int, ...], list[int]] = {}
    for k, sh in enumerate(todo):
        for i in range(0, len(sh.runs), size):
            batches.setdefault(tuple(sh.runs[i : i + size]), []).append(k)
    rows: list[list[dict[str, Any]]] = [[] for _ in todo]
    wall = [0.0] * len(todo)
    for runs, ks in batches.items():
        t0 = time.perf_counter()
        draws = cell_draws(cfg, scen, runs)
        batch = [todo[k] for k in ks]
        base = _fault_free_base(cfg, scen, batch, runs, draws)
        bases = _residual_bases(cfg, detectors, sets, batch, base)
        share = (time.perf_counter() - t0) / len(ks)
        for k in ks:
            wall[k] += share
        for k in ks:
            t0 = time.perf_counter()
            sh = todo[k]
            cell = (simulate_cell(cfg, scen, sh.case, sh.fault_time, runs, draws, resume=base)
                    if sh.case != FAULT_FREE else base)
            rows[k].extend(_batch_rows(cfg, judged[k], cell, ts, bases))
            wall[k] += time.perf_counter() - t0
    out = []
    for part, judges, w in zip(rows, judged, wall, strict=True):
        # The rows of a shard judged at once: by detector, setting, run.
        order = {key: i for i, key in enumerate((d.name, name) for d, ss in judges
                                                for name in ss)}
        part.sort(key=lambda r: (order[r["detector"], r["setting"]], r["run"]))
        out.append((part, w))
    return out


def _fault_free_base(
    cfg: Mapping[str, Any], scen: Scenario, shards: Sequence[Shard], runs: tuple[int, ...],
    draws: Draws,
) -> Cell | None:
    """The fault-free cell of a batch of runs, its runs' state saved at the onsets of the
    batch's faulty ``shards``: the cell of its fault-free shard, or one simulated for the
    faulty shards alone where it spares samples. It costs a whole run's and spares each
    faulty shard those before its onset, so it pays where their onsets sum past a run (the
    many shards of a fat job, not the one shard of a thin one); None where it does not."""
    cases = [(sh.case, sh.fault_time) for sh in shards if sh.case != FAULT_FREE]
    if not _pays(cfg, cases, len(cases) < len(shards)):
        return None
    return simulate_cell(cfg, scen, None, None, runs, draws, save_for=cases)


def _pays(cfg: Mapping[str, Any], cases: Sequence[tuple[str, float]], own: bool) -> bool:
    """Whether a fault-free base for the fault ``cases`` spares work: a whole run's worth
    against the samples before every onset, unless the batch's fault-free shard is the
    base (``own``) and costs nothing more."""
    return own or sum(onsets(cases, float(cfg["ts"]))) > int(cfg["n_samples"])


@dataclass(frozen=True)
class _ResidualBase:
    """A detector's residuals of a batch's fault-free base, saved for its faulty shards,
    and the process time they took, s."""

    residuals: CellResiduals
    cpu_s: float


def _residual_bases(
    cfg: Mapping[str, Any], detectors: Sequence[Detector],
    sets: Mapping[str, Mapping[str, Setting]], shards: Sequence[Shard], base: Cell | None,
) -> dict[str, _ResidualBase]:
    """Per detector, the residuals of the batch's fault-free ``base`` with the observers'
    states saved at the onsets of the faulty ``shards`` it judges, and its actuator-fault
    CUSUMs' (:func:`mexfdi.cells.save_statistics`), where that pays as the base does
    (:func:`_pays`): the fault-free shard's own residuals, or residuals for the faulty shards
    alone. ``sets``: each detector's settings, whose adaptive windows the residuals bring
    their input activity for."""
    if base is None:
        return {}
    own = any(sh.case == FAULT_FREE for sh in shards)
    out = {}
    for det in detectors:
        cases = [(sh.case, sh.fault_time) for sh in shards if sh.case in det.faults]
        if _pays(cfg, cases, own):
            t0 = time.process_time()
            res = cell_residuals(det, base, activity_windows(sets[det.name]), save_for=cases,
                                 ts=float(cfg["ts"]))
            res = save_statistics(det, res, sets[det.name], cases, float(cfg["ts"]))
            out[det.name] = _ResidualBase(res, time.process_time() - t0)
    return out


def _batch_rows(
    cfg: Mapping[str, Any], judged: Sequence[tuple[Detector, Mapping[str, Setting]]],
    cell: Cell, ts: float, bases: Mapping[str, _ResidualBase],
) -> list[dict[str, Any]]:
    """The outcome rows of one batch of a shard's runs, simulated in ``cell``; each
    detector's residuals resumed from its base in ``bases`` where it has one (the base's own
    for the fault-free shard)."""
    sim = cell.sim
    dist = sim.data[..., list(signals.indices("disturbance"))]
    mag = np.where(np.isnan(dist).any(axis=2), -np.inf,
                   np.linalg.norm(np.nan_to_num(dist), axis=2))
    extra = {
        "max_disturbance_time": np.argmax(mag, axis=1) * ts,
        "simulation_time": (sim.n_valid - 1) * ts,
    }
    rows = []
    for det, sets in judged:
        t0 = time.process_time()
        base = bases.get(det.name)
        if cell.fault is None and base is not None:
            res, res_cpu = base.residuals, base.cpu_s
        else:
            res = cell_residuals(det, cell, activity_windows(sets),
                                 resume=None if base is None else base.residuals, ts=ts)
            res_cpu = time.process_time() - t0
        out, _, cpu = judge_cell(det, res, sets, ts, int(cfg["tuning"]["persistence"]))
        # judge_cell times the judging alone when given the residuals.
        cpu += res_cpu / (len(cell.runs) * max(1, len(sets)))
        for row in outcome_rows(det, cell, out, cpu, ts):
            j = cell.runs.index(row["run"])
            row.update({k: float(v[j]) for k, v in extra.items()})
            rows.append(row)
    return rows


def shard_stage(
    cfg: Mapping[str, Any], shard_ids: Sequence[str], detectors: Sequence[str | os.PathLike[str]],
    thresholds: str | os.PathLike[str], outs: Sequence[str | os.PathLike[str]],
    timings: Sequence[str | os.PathLike[str]],
) -> None:
    """The campaign stage of one job: each of the shards ``shard_ids`` judged by the
    detectors of files ``detectors`` (checked against the config) with every setting of
    ``thresholds``; its per-run outcomes written to the file of ``outs`` at the same place
    (:func:`write_outcomes`) and its times to that of ``timings`` (:func:`write_timing`),
    all of them once every shard has run.

    Raises
    ------
    ConfigError
        A shard not of the configured campaign, or not one outcome and one timing file per
        shard.
    """
    if not len(shard_ids) == len(outs) == len(timings):
        raise ConfigError(f"campaign-shard: {len(shard_ids)} shards for {len(outs)} outcome "
                          f"and {len(timings)} timing files (one of each per shard)")
    todo = [find_shard(cfg, s) for s in shard_ids]
    dets = [load_configured(cfg, p) for p in detectors]
    doc = read_thresholds(thresholds, {d.name: () for d in dets},
                          {d.name: d.bank.n_components for d in dets})
    done = []
    for shard, (rows, wall) in zip(todo, run_shards(cfg, dets, doc, todo), strict=True):
        done.append((shard, rows, wall))
        log.info("shard %s: %d runs, %d outcome rows in %.2f s", shard.id, len(shard.runs),
                 len(rows), wall)
    # Written once every shard has run: a job that fails leaves none of its files.
    for (shard, rows, wall), out, timing in zip(done, outs, timings, strict=True):
        meta = {"shard": shard.id, "case": shard.case}
        write_outcomes(out, rows, meta)
        write_timing(timing, rows, {**meta, "wall_s": f"{wall:.6f}"})


def _schema(columns: Sequence[str] = CAMPAIGN_COLUMNS) -> pa.Schema:
    kinds = {
        "detector": pa.string(), "setting": pa.string(), "fault_case": pa.string(),
        "decided_fault": pa.string(), "failure_criterion": pa.string(), "run": pa.int64(),
        "n_valid": pa.int64(), "false_alarm": pa.bool_(), "detected": pa.bool_(),
        "correct_isolation": pa.bool_(), "dormant": pa.bool_(),
    }
    return pa.schema([(c, kinds.get(c, pa.float64())) for c in columns])


def _write(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]],
           meta: Mapping[str, str], columns: Sequence[str]) -> None:
    schema = _schema(columns).with_metadata({k: str(v) for k, v in meta.items()})
    table = pa.Table.from_pylist([{c: r[c] for c in columns} for r in rows], schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)


def write_outcomes(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], meta: Mapping[str, str]
) -> None:
    """Per-run outcomes as Parquet (atomic), with page checksums (verified on read): the
    columns :data:`CAMPAIGN_COLUMNS` of ``rows``, none measured."""
    _write(path, rows, meta, CAMPAIGN_COLUMNS)


def write_timing(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], meta: Mapping[str, str]
) -> None:
    """The process time of each outcome row (:data:`TIMING_COLUMNS`) as Parquet, like
    :func:`write_outcomes`; ``meta`` also holds the shard's wall time, ``wall_s``."""
    _write(path, rows, meta, TIMING_COLUMNS)


def _order(r: Mapping[str, Any]) -> tuple[Any, ...]:
    t = -1.0 if math.isnan(r["fault_time"]) else r["fault_time"]
    return (r["detector"], r["setting"], r["fault_case"], t, r["run"])


def expected_runs(
    cfg: Mapping[str, Any], thresholds: Mapping[str, Any]
) -> dict[str, tuple[Shard, set[tuple[str, str, int]]]]:
    """Shard id → (shard, the (detector, setting, run) rows its file must hold exactly once).

    A detector judges the fault-free shards and those of the faults it covers
    (``design.detectors[].faults``), with every setting of ``thresholds.json``.
    """
    dets = {d["name"]: d["faults"] for d in cfg["design"]["detectors"]}
    out = {}
    for sh in shards(cfg):
        keys = {(d, s, r) for d, faults in dets.items()
                if sh.case == FAULT_FREE or sh.case in faults
                for s in thresholds.get(d, {}).get("settings", {}) for r in sh.runs}
        out[sh.id] = (sh, keys)
    return out


def _read_shard(p: Path, columns: Sequence[str] = CAMPAIGN_COLUMNS,
                what: str = "campaign outcome") -> pa.Table:
    with reading(p, OutcomeError, what):
        t = pq.read_table(p, page_checksum_verification=True)
    want = _schema(columns)
    for f in want:
        if f.name not in t.column_names:
            raise OutcomeError(f"{p}: outcome column {f.name!r} is missing")
        got = t.schema.field(f.name).type
        if got != f.type:
            raise OutcomeError(f"{p}: outcome column {f.name!r} has type {got}, expected {f.type}")
        col = t.column(f.name)
        if col.null_count and f.type != pa.float64():
            raise OutcomeError(f"{p}: outcome column {f.name!r} has {col.null_count} nulls")
    return t


def _check_rows(p: Path, rows: Sequence[Mapping[str, Any]], shard: Shard,
                keys: set[tuple[str, str, int]], cfg: Mapping[str, Any]) -> None:
    """Exactly the expected (detector, setting, run) rows, each once, of this shard's case and
    fault time, with values in their physical ranges."""
    seen: dict[tuple[str, str, int], int] = {}
    span = int(cfg["n_samples"]) * float(cfg["ts"])  # s, the longest run
    limits = {
        "detection_time": (-span, span), "isolation_time": (-span, span),
        "failure_time": (0.0, span), "max_disturbance_time": (0.0, span),
        "simulation_time": (0.0, span),
        "max_depointing": (0.0, telemetry_checks.PHYSICAL_BOUNDS["attitude"]),
        "max_rate": (0.0, telemetry_checks.PHYSICAL_BOUNDS["gyro"]),
    }
    for i, r in enumerate(rows):
        key = (r["detector"], r["setting"], r["run"])
        if key in seen:
            raise OutcomeError(f"{p}: row {i} duplicates row {seen[key]} (detector "
                               f"{key[0]!r}, setting {key[1]!r}, run {key[2]})")
        seen[key] = i
        if key not in keys:
            raise OutcomeError(f"{p}: row {i} (detector {key[0]!r}, setting {key[1]!r}, run "
                               f"{key[2]}) is not part of shard {shard.id}")
        if r["fault_case"] != shard.case:
            raise OutcomeError(f"{p}: row {i}: field 'fault_case' is {r['fault_case']!r}, "
                               f"expected {shard.case!r}")
        ft = r["fault_time"]
        if (shard.case == FAULT_FREE) != math.isnan(ft) or (
                shard.case != FAULT_FREE and ft != shard.fault_time):
            raise OutcomeError(f"{p}: row {i}: field 'fault_time' is {ft!r}, expected "
                               f"{shard.fault_time if shard.case != FAULT_FREE else math.nan}")
        if not 1 <= r["n_valid"] <= int(cfg["n_samples"]):
            raise OutcomeError(f"{p}: row {i}: field 'n_valid' is {r['n_valid']}, expected "
                               f"1..{cfg['n_samples']}")
        for c, (lo, hi) in limits.items():
            v = r[c]
            if v is None or not (math.isnan(v) or lo <= v <= hi):
                raise OutcomeError(f"{p}: row {i}: field {c!r} is {v!r}, outside [{lo:g}, "
                                   f"{hi:g}]")
    missing = sorted(keys - seen.keys())
    if missing:
        d, s, r = missing[0]
        raise OutcomeError(f"{p}: {len(missing)} of the {len(keys)} rows of shard {shard.id} "
                           f"are missing, e.g. detector {d!r}, setting {s!r}, run {r} "
                           f"(file has {len(rows)} rows)")


def _metadata(t: pa.Table) -> dict[str, str]:
    return {k.decode(errors="replace"): v.decode(errors="replace")
            for k, v in (t.schema.metadata or {}).items()}


def read_outcomes(
    paths: Sequence[str | os.PathLike[str]],
    cfg: Mapping[str, Any] | None = None,
    thresholds: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """All rows of the shard files, sorted.

    Parameters
    ----------
    paths : sequence of path-like
        Shard Parquet files.
    cfg, thresholds : mapping, optional
        Given (the ``tables`` stage gives both), the files must be exactly the campaign's
        shards, each holding exactly its expected runs (:func:`expected_runs`): no shard
        missing or repeated, no row missing, duplicated or foreign, values in range.

    Raises
    ------
    OutcomeError
        An unreadable or damaged file (page checksums are verified), a column missing or of
        another type, a shard's rows not its expected runs; the message names the file.
    """
    rows: list[dict[str, Any]] = []
    expected = expected_runs(cfg, thresholds) if cfg is not None and thresholds else None
    done: dict[str, Path] = {}
    for p in map(Path, paths):
        t = _read_shard(p)
        meta = _metadata(t)
        part = t.to_pylist()
        if expected is not None:
            sid = meta.get("shard")
            if sid not in expected:
                raise OutcomeError(f"{p}: metadata 'shard' is {sid!r}, not a shard of the "
                                   "configured campaign")
            if sid in done:
                raise OutcomeError(f"{p}: shard {sid} already read from {done[sid]}")
            done[sid] = p
            shard, keys = expected[sid]
            if meta.get("case") != shard.case:
                raise OutcomeError(f"{p}: metadata 'case' is {meta.get('case')!r}, expected "
                                   f"{shard.case!r}")
            _check_rows(p, part, shard, keys, cfg)
        rows.extend(part)
    if expected is not None:
        absent = [sid for sid in expected if sid not in done]
        if absent:
            raise OutcomeError(f"shard {absent[0]} of the configured campaign has no outcome "
                               f"file among the {len(done)} given")
    rows.sort(key=_order)
    return rows


@dataclass(frozen=True)
class Timings:
    """What the campaign's jobs measured: per outcome row its process time (columns
    :data:`TIMING_COLUMNS`), and per fault case the wall time of its shards, s."""

    rows: list[dict[str, Any]]
    wall_s: dict[str, float]


def read_timings(paths: Sequence[str | os.PathLike[str]]) -> Timings:
    """The timing files of the campaign's shards (:func:`write_timing`).

    Raises
    ------
    OutcomeError
        An unreadable or damaged file, a column missing or of another type, a time that is
        not a finite number of seconds >= 0; the message names the file and the field.
    """
    rows: list[dict[str, Any]] = []
    wall: dict[str, float] = {}
    for p in map(Path, paths):
        t = _read_shard(p, TIMING_COLUMNS, "campaign timing")
        meta = _metadata(t)
        try:
            w = float(meta.get("wall_s", "nan"))
        except ValueError:
            w = math.nan
        if not (math.isfinite(w) and w >= 0):
            raise OutcomeError(f"{p}: metadata 'wall_s' is {meta.get('wall_s')!r}, expected a "
                               "time >= 0 s")
        part = t.to_pylist()
        for i, r in enumerate(part):
            if not (math.isfinite(r[CPU_TIME]) and r[CPU_TIME] >= 0):
                raise OutcomeError(f"{p}: row {i}: field {CPU_TIME!r} is {r[CPU_TIME]!r}, "
                                   "expected a time >= 0 s")
        rows.extend(part)
        case = meta.get("case", "?")
        wall[case] = wall.get(case, 0.0) + w
    rows.sort(key=_order)
    return Timings(rows, wall)
