"""The Monte-Carlo campaign's shards and jobs: shards of (fault case × fault time × chunk of
runs), each simulated, its residuals generated and every threshold setting judged,
``batch_runs`` runs at a time (:func:`run_shards`); shards are dealt into independent jobs
(:func:`jobs`). The stage around it is :mod:`mexfdi.stages.campaign`, the files it writes
:mod:`mexfdi.campaign.outcomes`.

Run ``r`` of every cell uses the campaign stream's run-``r`` random numbers and is judged on
its own valid samples, so a cell's outcomes do not depend on how its runs are chunked,
batched or dealt, and the tables do not depend on the shard size, the jobs or the number of
cores.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mexfdi import signals
from mexfdi.campaign.cells import (
    Cell,
    CellResiduals,
    activity_windows,
    cell_draws,
    cell_residuals,
    judge_cell,
    onsets,
    outcome_rows,
    save_statistics,
    simulate_cell,
)
from mexfdi.detection.detector import Detector
from mexfdi.detection.setting import SettingKind
from mexfdi.errors import ConfigError
from mexfdi.files.thresholds import settings

if TYPE_CHECKING:
    from mexfdi.campaign.resume import BatchStore
    from mexfdi.config import Study
    from mexfdi.spacecraft import Scenario
    from mexfdi.spacecraft.scenario import Draws

log = logging.getLogger(__name__)

FAULT_FREE = "None"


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
    """Every shard of the campaign, fault-free ones first: ``campaign.fault_free_runs``
    fault-free runs (enough to bound a small false-alarm rate), ``campaign.runs`` of each
    fault case; a faulty cell's runs are the first fault-free runs, fault added."""
    c = cfg["campaign"]
    size = int(c["shard_size"])

    def chunks(n: int) -> list[tuple[int, ...]]:
        return [tuple(range(i, min(i + size, n))) for i in range(0, n, size)]

    out = [Shard(FAULT_FREE, 0.0, k, runs) for k, runs in enumerate(chunks(int(
        c["fault_free_runs"])))]
    faulty = chunks(int(c["runs"]))
    for f in c["faults"]:
        for t in c["fault_times"]:
            out += [Shard(f, float(t), k, runs) for k, runs in enumerate(faulty)]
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


def run_shards(
    study: Study, detectors: Sequence[Detector], thresholds: Mapping[str, Any],
    todo: Sequence[Shard], store: BatchStore | None = None,
) -> list[tuple[list[dict[str, Any]], float]]:
    """Simulate and judge shards, ``campaign.batch_runs`` runs at a time.

    Runs are independent (each draws its own random numbers, and every residual and
    decision is per run), so batching changes no outcome; it bounds a job's memory, which
    would otherwise grow with the shard (telemetry and residuals of 100 gyro runs are about
    2 GB), and keeps the arrays a size the machine reuses instead of faulting in afresh.
    A run's random draws do not depend on the fault (:func:`mexfdi.campaign.cells.cell_draws`), so
    the batches are taken in turn across the shards: the shards of a batch of runs (the
    fault cases and times of a job) share its draws, drawn once, and one batch's draws are
    held at a time. Nor does a run before its fault's onset: the batch's faulty shards
    resume at their onsets from its fault-free runs (:func:`_fault_free_base`), and so do
    their residuals from the fault-free runs' (:func:`_residual_bases`). With a ``store``,
    each finished batch is saved there, and a batch it holds already is taken from it
    instead of judged again (:mod:`mexfdi.campaign.resume`).

    Returns
    -------
    list of (rows, wall_s)
        Per shard, in order: one row per (detector, setting, run) in that order, columns
        :data:`CAMPAIGN_COLUMNS`; and its wall time, s (its share of the shared draws
        included).
    """
    size = int(study.cfg["campaign"]["batch_runs"])
    scen = study.scenario("campaign")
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
        ids = [todo[k].id for k in ks]
        saved = store.load(runs, ids) if store is not None else None
        if saved is not None:
            for k, (part, w) in zip(ks, saved, strict=True):
                rows[k].extend(part)
                wall[k] += w
            continue
        before = {k: (len(rows[k]), wall[k]) for k in ks}
        t0 = time.perf_counter()
        draws = cell_draws(study, scen, runs)
        batch = [todo[k] for k in ks]
        base = _fault_free_base(study, scen, batch, runs, draws)
        bases = _residual_bases(study, detectors, sets, batch, base)
        share = (time.perf_counter() - t0) / len(ks)
        for k in ks:
            wall[k] += share
        for k in ks:
            t0 = time.perf_counter()
            sh = todo[k]
            cell = (simulate_cell(study, scen, sh.case, sh.fault_time, runs, draws, resume=base)
                    if sh.case != FAULT_FREE else base)
            rows[k].extend(_batch_rows(study, judged[k], cell, bases))
            wall[k] += time.perf_counter() - t0
        if store is not None:
            store.save(runs, ids, [(rows[k][before[k][0]:], wall[k] - before[k][1]) for k in ks])
    out = []
    for part, judges, w in zip(rows, judged, wall, strict=True):
        # The rows of a shard judged at once: by detector, setting, run.
        order = {key: i for i, key in enumerate((d.name, name) for d, ss in judges
                                                for name in ss)}
        part.sort(key=lambda r: (order[r["detector"], r["setting"]], r["run"]))
        out.append((part, w))
    return out


def _fault_free_base(
    study: Study, scen: Scenario, shards: Sequence[Shard], runs: tuple[int, ...],
    draws: Draws,
) -> Cell | None:
    """The fault-free cell of a batch of runs, its runs' state saved at the onsets of the
    batch's faulty ``shards``: the cell of its fault-free shard, or one simulated for the
    faulty shards alone where it spares samples. It costs a whole run's and spares each
    faulty shard those before its onset, so it pays where their onsets sum past a run (the
    many shards of a fat job, not the one shard of a thin one); None where it does not."""
    cases = [(sh.case, sh.fault_time) for sh in shards if sh.case != FAULT_FREE]
    if not _pays(study, cases, len(cases) < len(shards)):
        return None
    return simulate_cell(study, scen, None, None, runs, draws, save_for=cases)


def _pays(study: Study, cases: Sequence[tuple[str, float]], own: bool) -> bool:
    """Whether a fault-free base for the fault ``cases`` spares work: a whole run's worth
    against the samples before every onset, unless the batch's fault-free shard is the
    base (``own``) and costs nothing more."""
    return own or sum(onsets(cases, study.ts)) > study.n_samples


@dataclass(frozen=True)
class _ResidualBase:
    """A detector's residuals of a batch's fault-free base, saved for its faulty shards,
    and the process time they took, s."""

    residuals: CellResiduals
    cpu_s: float


def _residual_bases(
    study: Study, detectors: Sequence[Detector],
    sets: Mapping[str, Mapping[str, SettingKind]], shards: Sequence[Shard], base: Cell | None,
) -> dict[str, _ResidualBase]:
    """Per detector, the residuals of the batch's fault-free ``base`` with the observers'
    states saved at the onsets of the faulty ``shards`` it judges, and its actuator-fault
    CUSUMs' (:func:`mexfdi.campaign.cells.save_statistics`), where that pays as the base does
    (:func:`_pays`): the fault-free shard's own residuals, or residuals for the faulty shards
    alone. ``sets``: each detector's settings, whose adaptive windows the residuals bring
    their input activity for."""
    if base is None:
        return {}
    own = any(sh.case == FAULT_FREE for sh in shards)
    out = {}
    for det in detectors:
        cases = [(sh.case, sh.fault_time) for sh in shards if sh.case in det.faults]
        if _pays(study, cases, own):
            t0 = time.process_time()
            res = cell_residuals(det, base, activity_windows(sets[det.name]), save_for=cases,
                                 ts=study.ts)
            res = save_statistics(det, res, sets[det.name], cases, study.ts)
            out[det.name] = _ResidualBase(res, time.process_time() - t0)
    return out


def _batch_rows(
    study: Study, judged: Sequence[tuple[Detector, Mapping[str, SettingKind]]],
    cell: Cell, bases: Mapping[str, _ResidualBase],
) -> list[dict[str, Any]]:
    """The outcome rows of one batch of a shard's runs, simulated in ``cell``; each
    detector's residuals resumed from its base in ``bases`` where it has one (the base's own
    for the fault-free shard)."""
    sim, ts = cell.sim, study.ts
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
        out, _, cpu = judge_cell(det, res, sets, ts, int(study.cfg["tuning"]["persistence"]))
        # judge_cell times the judging alone when given the residuals.
        cpu += res_cpu / (len(cell.runs) * max(1, len(sets)))
        for row in outcome_rows(det, cell, out, cpu, ts):
            j = cell.runs.index(row["run"])
            row.update({k: float(v[j]) for k, v in extra.items()})
            rows.append(row)
    return rows
