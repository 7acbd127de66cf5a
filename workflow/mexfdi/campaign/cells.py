"""Monte-Carlo cells: simulate a batch of runs of one fault case, generate the residuals,
judge them under several threshold settings, and return per-run outcomes.

The same engine serves the tuning (on the tuning seeds) and the campaign (on the campaign
seeds); :mod:`mexfdi.campaign.shards` is the campaign's stage around it (shards, outcome files, the
thresholds file). A cell never keeps whole traces: it returns one row per (run, setting), so memory
per cell is bounded by one batch of telemetry whatever the number of runs.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mexfdi import signals, telemetry
from mexfdi.config import Study, check_simulation
from mexfdi.detection import evaluation as ev
from mexfdi.detection.detector import Detector
from mexfdi.detection.diagnosis import distinguishable, names
from mexfdi.detection.directional import components
from mexfdi.detection.judging import Outcome, judge
from mexfdi.detection.setting import Inputs, Resumable, SavedStatistics, SettingKind
from mexfdi.residuals.generation import Checkpoints, resumed_residuals
from mexfdi.spacecraft import Fault, Scenario, SimulationResult, simulate
from mexfdi.spacecraft.scenario import Draws, draw
from mexfdi.spacecraft.simulate import batch_rows

#: Columns of a per-run outcome row, in order.
OUTCOME_COLUMNS = (
    "detector", "setting", "fault_case", "fault_time", "run", "false_alarm", "detected",
    "detection_time", "decided_fault", "correct_isolation", "isolation_time", "cpu_time_s",
    "failure_criterion", "failure_time", "max_depointing", "max_rate", "n_valid", "dormant",
    "diagnosis", "distinguishable",
)


@dataclass(frozen=True)
class Cell:
    """Simulated runs of one fault case (or fault-free: ``fault is None``)."""

    fault: str | None
    fault_time: float | None
    runs: tuple[int, ...]
    sim: SimulationResult


def simulate_cell(
    study: Study, scen: Scenario, fault: str | None, fault_time: float | None,
    runs: Sequence[int], draws: Draws | None = None, *,
    save_for: Sequence[tuple[str, float]] = (), resume: Cell | None = None,
) -> Cell:
    """Simulate the runs of one cell.

    Parameters
    ----------
    study : Study
    scen : Scenario
        One of ``study``'s (:meth:`~mexfdi.config.Study.scenario`).
    fault : str or None
        Fault case, None for fault-free.
    fault_time : float or None
        s.
    runs : sequence of int
    draws : Draws, optional
        :func:`cell_draws` of the same runs, when the caller shares them between the fault
        cases of these runs.
    save_for : sequence of (fault, fault time), optional
        The fault cases of these runs to come, which a fault-free cell saves its runs' state
        for, at their onsets.
    resume : Cell, optional
        A fault-free cell of the same scenario holding these runs, saved for this case: the
        faulty runs start at the onset from its state and take their samples before it from
        there (:func:`mexfdi.spacecraft.simulate`), the same numbers as from sample 0.
    """
    f = Fault(fault, float(fault_time)) if fault is not None else None
    sim = simulate(study.spacecraft, scen, study.seed, list(runs), f, draws,
                   save_at=onsets(save_for, study.ts),
                   resume=None if resume is None else resume.sim)
    check_simulation(study.cfg, sim.data, sim.n_valid,
                     f"scenario {scen.name!r}, fault {fault} at {fault_time} s")
    return Cell(fault, fault_time, tuple(int(r) for r in runs), sim)


def onsets(cases: Sequence[tuple[str, float]], ts: float) -> list[int]:
    """The onset sample of each (fault, fault time) case."""
    return [Fault(c, float(t)).onset_sample(ts) for c, t in cases]


def cell_draws(study: Study, scen: Scenario, runs: Sequence[int]) -> Draws:
    """The random draws of ``runs`` of ``scen``, which every fault case of those runs shares:
    a run's draws depend on the root seed, the scenario's stream and the run index alone
    (:func:`mexfdi.spacecraft.scenario.draw`), and the simulator only reads them."""
    return draw(study.spacecraft, scen, study.seed, list(runs))


def first_action(cell: Cell, ts: float) -> np.ndarray:
    """Per run, shape (runs,): the first sample from the onset on at which the fault acts on
    the plant, −1 where it never does (fault-free cells: −1 for every run).

    A stuck-closed valve acts only when the flight computer commands it (its drive, from the
    truth); every other fault acts from its onset sample. The effect shows in the residual
    of the sample after.
    """
    runs = len(cell.runs)
    if cell.fault is None:
        return np.full(runs, -1, dtype=np.int64)
    f = Fault(cell.fault, float(cell.fault_time))
    k0 = f.onset_sample(ts)
    if f.component != "thruster" or f.mode != "Closed":
        return np.full(runs, k0, dtype=np.int64)
    drive = np.nan_to_num(cell.sim.data[:, k0:, signals.index(f"thruster.t{f.index + 1}")]) > 0.0
    return np.where(drive.any(axis=1), k0 + np.argmax(drive, axis=1), -1).astype(np.int64)


def dormant(cell: Cell, ts: float) -> np.ndarray:
    """Per run, shape (runs,): the fault can never show, because the faulty actuator is
    never commanded from the onset on (a stuck-closed valve whose drive stays off).

    From the truth (the fault and the flight computer's valve drive), not from any residual:
    these runs are still counted as missed where they are missed.
    """
    if cell.fault is None:
        return np.zeros(len(cell.runs), dtype=bool)
    return first_action(cell, ts) < 0


@dataclass(frozen=True)
class CellResiduals:
    """One detector's residuals of a cell, generated once to judge many settings (the tuning
    judges every grid point and every setting on the same cells).

    Attributes
    ----------
    cell : Cell
    channels : ndarray, shape (runs, samples, 2·components)
        The directional residuals (:meth:`mexfdi.detection.detector.Detector.channels`).
    mode : ndarray of int64, shape (runs, samples)
        The flight mode (:meth:`mexfdi.telemetry.Telemetry.flight_mode`).
    activity : mapping of int to ndarray, shape (runs, samples)
        Input activity per window (samples), for adaptive thresholds.
    data : ndarray, shape (runs, samples, signals)
        The telemetry (catalogue order), for the actuator-fault CUSUM's signatures.
    checkpoints : Checkpoints or None
        A fault-free cell's residuals with the observers' states saved at the onsets of the
        fault cases to come (:func:`cell_residuals`' ``save_for``).
    statistics : mapping of str to SavedStatistics
        A fault-free cell's statistics of each resumable setting by name, their recursions'
        states saved at the same onsets (:func:`save_statistics`).
    base : CellResiduals or None
        The fault-free cell's residuals these were resumed from (:func:`cell_residuals`'
        ``resume``), whose saved statistics the judging resumes too.
    """

    cell: Cell
    channels: np.ndarray
    mode: np.ndarray
    activity: Mapping[int, np.ndarray]
    data: np.ndarray
    checkpoints: Checkpoints | None = None
    statistics: Mapping[str, SavedStatistics] = field(default_factory=dict)
    base: CellResiduals | None = None

    @property
    def fault(self) -> str | None:
        return self.cell.fault

    @property
    def fault_time(self) -> float | None:
        return self.cell.fault_time


def cell_residuals(
    det: Detector, cell: Cell, windows: Sequence[int] = (), *,
    save_for: Sequence[tuple[str, float]] = (), resume: CellResiduals | None = None,
    ts: float | None = None,
) -> CellResiduals:
    """The residuals of a cell for ``det``, with the input activity over ``windows``.

    Parameters
    ----------
    det : Detector
    cell : Cell
    windows : sequence of int
        Activity windows, samples.
    save_for : sequence of (fault, fault time), optional
        The fault cases of these runs to come (``cell`` fault-free): the observers' states
        are saved at their onsets (:attr:`CellResiduals.checkpoints`).
    resume : CellResiduals, optional
        ``det``'s residuals of a fault-free cell holding these runs, saved for this cell's
        case: the observers start at its onset from their states there and the residuals
        before it are taken from there, the same numbers as from sample 0.
    ts : float, optional
        Sample time, s: needed with ``save_for`` and ``resume``.

    Raises
    ------
    ValueError
        ``save_for`` or ``resume`` without ``ts``, ``resume`` of another bank, without
        checkpoints or without these runs.
    """
    tel = cell.sim.to_telemetry({})
    if (save_for or resume is not None) and ts is None:
        raise ValueError("cell_residuals: save_for and resume need the sample time ts")
    ck = None
    if save_for:
        ck = det.channel_checkpoints(tel, onsets(save_for, ts))
        channels = ck.residuals
    elif resume is not None:
        channels = resumed_residuals(_resume_base(det, resume), tel,
                                     Fault(cell.fault, float(cell.fault_time)).onset_sample(ts),
                                     batch_rows(resume.cell.runs, cell.runs))
    else:
        channels = det.channels(tel)
    return CellResiduals(cell, channels, tel.flight_mode(),
                         {int(w): det.activity(tel, int(w)) for w in windows}, tel.data, ck,
                         base=resume)


def save_statistics(
    det: Detector, res: CellResiduals, settings: Mapping[str, SettingKind],
    save_for: Sequence[tuple[str, float]], ts: float,
) -> CellResiduals:
    """A fault-free cell's residuals with the statistics of every resumable setting of
    ``settings`` computed, each recursion's state saved at the onsets of the fault cases
    ``save_for`` to come (:attr:`CellResiduals.statistics`): :func:`judge_cell` reads the
    statistics of the cell itself from there, and resumes those of a fault case resumed
    from it (the actuator-fault CUSUM is the costliest statistic to judge)."""
    if res.fault is not None:
        raise ValueError(f"save_statistics: the base must be fault-free, got {res.fault}")
    at = onsets(save_for, ts)
    r = components(res.channels)
    return replace(res, statistics={
        name: b.checkpoints(det.bank, r, res.data, res.mode, ts, at)
        for name, b in settings.items() if isinstance(b, Resumable)
    })


def _resumed_statistics(res: CellResiduals, name: str, test: Resumable, ts: float,
                        onset: int | None) -> np.ndarray | None:
    """The statistics of resumable setting ``name`` where a fault-free base has them for
    this very setting: the base's own, or a fault case's resumed from the base's at the
    onset; None where the judging computes them itself."""
    own = res.statistics.get(name)
    if own is not None and own.setting is test:
        return own.g
    base = res.base
    saved = None if base is None else base.statistics.get(name)
    if saved is None or saved.setting is not test or onset is None:
        return None
    return test.resumed(saved, components(res.channels), res.data, res.mode, ts, onset,
                        batch_rows(base.cell.runs, res.cell.runs))


def _resume_base(det: Detector, resume: CellResiduals) -> Checkpoints:
    ck = resume.checkpoints
    if ck is None or ck.bank is not det.bank:
        raise ValueError(f"cell_residuals: resume holds no saved states of detector "
                         f"{det.name!r}'s bank")
    return ck


def activity_windows(settings: Mapping[str, SettingKind]) -> list[int]:
    """The input-activity windows (samples) the settings among ``settings`` read."""
    return sorted({w for b in settings.values() for w in b.activity_windows()})


def judge_cell(
    det: Detector, cell: Cell | CellResiduals, settings: Mapping[str, SettingKind], ts: float,
    persistence: int = 1,
) -> tuple[dict[str, Outcome], np.ndarray, float]:
    """Residuals of a cell judged under every threshold setting.

    Returns
    -------
    outcomes : dict of setting → Outcome
    channels : ndarray (runs, samples, 2·components)
        The directional residuals (for callers that need them, e.g. trade-off curves).
    cpu_per_run : float
        Process time of residual generation (unless ``cell`` brings its residuals) and
        judging per run and setting, s.
    """
    t0 = time.process_time()
    windows = activity_windows(settings)
    res = cell if isinstance(cell, CellResiduals) else cell_residuals(det, cell, windows)
    missing = [w for w in windows if w not in res.activity]
    if missing:
        raise ev.EvaluationError(f"adaptive band: no input activity over {missing[0]} samples")
    c = res.cell
    onset = Fault(c.fault, float(c.fault_time)).onset_sample(ts) if c.fault else None
    truth = det.faults.index(c.fault) if c.fault in det.faults else None
    # Once for every setting. numpy's fancy index on the last axis returns it residual-major,
    # which suits the settings' elementwise alarms: a (k,) threshold broadcast against a
    # C-ordered (runs, samples, k) array would run k-long inner loops.
    picked = res.channels[..., list(det.selected)]
    valid = ~np.isnan(res.channels[..., 0])
    inputs = Inputs(res.activity, res.mode, res.data, picked, valid)
    out = {
        name: judge(det, res.channels, b, onset, truth, ts, persistence,
                    replace(inputs, statistic=_resumed_statistics(res, name, b, ts, onset))
                    if isinstance(b, Resumable) else inputs)
        for name, b in settings.items()
    }
    cpu = (time.process_time() - t0) / (len(c.runs) * max(1, len(settings)))
    return out, res.channels, cpu


def outcome_rows(
    det: Detector, cell: Cell, outcomes: Mapping[str, Outcome], cpu: float, ts: float
) -> list[dict[str, Any]]:
    """One row per (run, setting), columns :data:`OUTCOME_COLUMNS`."""
    rows = []
    sim = cell.sim
    asleep = dormant(cell, ts)
    onset = Fault(cell.fault, float(cell.fault_time)).onset_sample(ts) if cell.fault else None
    apart = distinguishable(det.faults, cell.fault, sim.data, onset)
    for name, o in outcomes.items():
        for i, run in enumerate(cell.runs):
            dec = int(o.decided[i])
            decided = det.faults[dec] if dec >= 0 else "None"
            diagnosis = "|".join(names(det.faults, int(o.diagnosis[i]))) or "None"
            rows.append({
                "detector": det.name, "setting": name,
                "fault_case": cell.fault or "None",
                "fault_time": float("nan") if cell.fault_time is None else float(cell.fault_time),
                "run": run, "false_alarm": bool(o.false_alarm[i]), "detected": bool(o.detected[i]),
                "detection_time": float(o.detection_time[i]),
                "decided_fault": decided,
                "correct_isolation": bool(o.detected[i]) and decided == cell.fault,
                "isolation_time": float(o.isolation_time[i]), "cpu_time_s": cpu,
                "failure_criterion": sim.criterion[i], "failure_time": float(sim.failure_time[i]),
                "max_depointing": float(sim.max_depointing_deg[i]),
                "max_rate": float(sim.max_rate_deg_s[i]), "n_valid": int(sim.n_valid[i]),
                "dormant": bool(asleep[i]), "diagnosis": diagnosis,
                "distinguishable": bool(apart[i]),
            })
    return rows


def simulate_scenario(
    study: Study,
    scenario: str,
    fault: Fault | None = None,
    runs: Sequence[int] | None = None,
) -> telemetry.Telemetry:
    """Simulate the runs of a configured scenario and return them as telemetry.

    Parameters
    ----------
    study : Study
    scenario : str
        Key of the config's ``scenarios``.
    fault : Fault, optional
    runs : sequence of int, optional
        Global run indices; default ``range(runs)`` of the scenario.

    Returns
    -------
    Telemetry
        With metadata ``config_hash``, ``seed``, ``scenario``, ``fault``, ``fault_time``,
        ``runs`` (first:stop of the global run indices).
    """
    if runs is None:
        runs = range(int(study.cfg["scenarios"][scenario].get("runs", 1)))
    runs = list(runs)
    result = simulate(study.spacecraft, study.scenario(scenario), study.seed, runs, fault)
    check_simulation(study.cfg, result.data, result.n_valid, f"scenario {scenario!r}")
    meta = {
        "config_hash": study.config_hash,
        "seed": str(study.seed),
        "scenario": scenario,
        "fault": fault.name if fault else "None",
        "fault_time": f"{fault.onset_s:g}" if fault else "",
        "runs": ",".join(str(r) for r in runs),
        "criterion": ",".join(result.criterion),
    }
    return result.to_telemetry(meta)
