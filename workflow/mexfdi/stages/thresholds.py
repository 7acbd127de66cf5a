"""The thresholds stage: every setting of a detector fitted on the tuning data, the ``th`` and
``σ`` bands tuned on held-out tuning runs, and the headline setting chosen.

The candidate bands are computed from the fault-free residuals of the tuning dataset
(``results/data/tune.parquet``); they are scored on *other* runs of the tuning stream
(fault-free and with every fault at every fault time, run indices from
``tuning.first_run``), and the chosen value is validated on a second held-out set drawn
from its own stream (``tune-validation``). The fault tests' thresholds are then scaled for a
stated per-run false-alarm probability on fault-free plants of a third stream
(``tune-calibration``, :func:`calibrated_tests`). No seed of the identification, validation
or campaign data is used.

Cost (lexicographic, smaller is better): false-alarm rate, clipped at its target
(``tuning.false_alarm_target``: any value at or under the target is as good as the target);
then missed-fault rate; then wrong-isolation rate; then mean detection time. Ties go to the
smaller parameter (the more sensitive band).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mexfdi import tsv
from mexfdi.campaign.cells import (
    Cell,
    CellResiduals,
    cell_draws,
    cell_residuals,
    judge_cell,
    save_statistics,
    simulate_cell,
)
from mexfdi.campaign.metrics import Rates, rates
from mexfdi.config import Study
from mexfdi.detection import evaluation as ev
from mexfdi.detection import kinds
from mexfdi.detection.calibration import Calibration, conformal_scale, run_levels
from mexfdi.detection.detector import Detector
from mexfdi.detection.directional import components
from mexfdi.detection.setting import FaultTest, Inputs, SettingKind, Tuning
from mexfdi.fileio import write_text
from mexfdi.files import plots
from mexfdi.residuals.generation import residuals
from mexfdi.spacecraft import Scenario, nominal_torques
from mexfdi.telemetry import Telemetry

log = logging.getLogger(__name__)

#: Seed stream of the fault-free plants that set the fault tests' false-alarm scale: a
#: stream of its own, so neither the tuning's other runs nor the campaign's share one.
CALIBRATION_STREAM = "tune-calibration"

#: Columns of a trade-off table.
TRADEOFF_COLUMNS = (
    "parameter", "false_alarm_rate", "missed_fault_rate", "wrong_isolation_rate",
    "correct_isolation_rate", "mean_detection_time", "mean_isolation_time", "runs",
)


def grid(spec: Sequence[float]) -> np.ndarray:
    """``[start, stop, step]`` → the candidate values, stop included."""
    start, stop, step = (float(x) for x in spec)
    return np.round(np.arange(start, stop + step / 2, step), 6)


def score_settings(
    det: Detector, cells: Sequence[Cell | CellResiduals], settings: Mapping[str, SettingKind],
    ts: float,
    persistence: int = 1, pre_onset: bool = True,
) -> dict[str, Rates]:
    """Rates of every setting over the cells (fault-free cells have ``fault is None``)."""
    per: dict[str, tuple[list, list, list]] = {k: ([], [], []) for k in settings}
    for cell in cells:
        out, _, _ = judge_cell(det, cell, settings, ts, persistence)
        for k, o in out.items():
            faulty, free, truth = per[k]
            if cell.fault is None:
                free.append(o)
            else:
                faulty.append(o)
                truth.append(det.faults.index(cell.fault))
    return {k: rates(*v, pre_onset=pre_onset) for k, v in per.items()}


@dataclass(frozen=True)
class Tuned:
    """Result of tuning one band kind of one detector."""

    kind: str
    parameter: float
    band: ev.Band
    rows: tuple[dict[str, Any], ...]
    validation: Rates


def cost(r: Mapping[str, Any], fa_target: float) -> tuple[float, ...]:
    """The lexicographic cost of a row of rates (module docstring); smaller is better."""

    def v(x: float) -> float:
        return float("inf") if not np.isfinite(x) else float(x)

    return (
        max(v(r["false_alarm_rate"]), fa_target),
        v(r["missed_fault_rate"]),
        v(r["wrong_isolation_rate"]),
        v(r["mean_detection_time"]),
    )


def choose(rows: Sequence[Mapping[str, Any]], fa_target: float) -> float:
    """The parameter of the best row under the lexicographic cost (module docstring)."""
    best = min(rows, key=lambda r: (*cost(r, fa_target), float(r["parameter"])))
    return float(best["parameter"])


def choose_setting(scores: Mapping[str, Rates], fa_target: float) -> str:
    """The headline setting: the best of a detector's settings on the held-out tuning runs
    under the same cost; ties go to the setting listed first."""
    order = {name: i for i, name in enumerate(scores)}
    return min(scores, key=lambda k: (*cost(_rates_row(scores[k]), fa_target), order[k]))


def tune(
    det: Detector, kind: str, values: np.ndarray, r_ff: np.ndarray,
    cells: Sequence[Cell | CellResiduals], check: Sequence[Cell | CellResiduals], ts: float,
    fa_target: float, persistence: int = 1,
) -> Tuned:
    """Score every candidate on ``cells``, choose, and validate the choice on ``check``."""
    candidates = {f"{p:g}": b for p, b in zip(values, ev.bands(kind, r_ff, values), strict=True)}
    scores = score_settings(det, cells, candidates, ts, persistence)
    rows = tuple({"parameter": float(p), **_rates_row(scores[f"{p:g}"])} for p in values)
    best = choose(rows, fa_target)
    chosen = next(b for b in candidates.values() if b.parameter == best)
    val = score_settings(det, check, {"chosen": chosen}, ts, persistence)["chosen"]
    return Tuned(kind, best, chosen, rows, val)


def _rates_row(r: Rates) -> dict[str, Any]:
    return {
        "false_alarm_rate": r.false_alarm_rate,
        "missed_fault_rate": r.missed_fault_rate,
        "wrong_isolation_rate": r.wrong_isolation_rate,
        "correct_isolation_rate": r.correct_isolation_rate,
        "mean_detection_time": r.mean_detection_time,
        "mean_isolation_time": r.mean_isolation_time,
        "runs": r.runs,
    }


@dataclass(frozen=True)
class Headline:
    """A detector's headline setting, chosen on the held-out tuning runs (:func:`choose_setting`).

    Attributes
    ----------
    setting : str
    tuning, validation : Rates
        Its rates on the held-out tuning runs and on the second held-out set.
    """

    setting: str
    tuning: Rates
    validation: Rates


@dataclass(frozen=True)
class DetectorThresholds:
    """One detector's outcome of the thresholds stage: its entry of ``thresholds.json``
    (:func:`mexfdi.files.thresholds.write_thresholds` writes it).

    Attributes
    ----------
    tuned : mapping of str to Tuned
        ``"sigma"`` and ``"th"``: the tuned bands.
    settings : mapping of str to SettingKind
        Every setting the campaign judges, by name (``tuned_sigma``, ``tuned_th``, the fixed
        bands ``sigma3`` …, ``cusum``, ``chi2``, ``adaptive``, ``matched``).
    headline : Headline
    """

    tuned: Mapping[str, Tuned]
    settings: Mapping[str, SettingKind]
    headline: Headline

    def entry(self) -> dict[str, Any]:
        """The detector's entry of ``thresholds.json``: ``{"tuned", "settings", "headline"}``."""
        return {
            "tuned": {kind: {**res.band.to_dict(), "validation": asdict(res.validation)}
                      for kind, res in self.tuned.items()},
            "settings": {name: s.to_dict() for name, s in self.settings.items()},
            "headline": {"setting": self.headline.setting,
                         "tuning": asdict(self.headline.tuning),
                         "validation": asdict(self.headline.validation)},
        }


def thresholds_stage(
    study: Study, tune_tel: Telemetry, detectors: Sequence[Detector],
    out_dir: str | Path,
) -> dict[str, DetectorThresholds]:
    """The thresholds stage: every detector's settings, with its trade-off tables and plots
    (``{detector}_{sigma,th}_tradeoff.tsv``, ``.png``) written to ``out_dir``.

    Parameters
    ----------
    study : Study
    tune_tel : Telemetry
        The fault-free tuning dataset (the bands, CUSUM, χ² and adaptive threshold are set on
        it).
    detectors : sequence of Detector
    out_dir : path-like

    Returns
    -------
    dict of str to DetectorThresholds
        By detector name, for :func:`mexfdi.files.thresholds.write_thresholds`.
    """
    cfg, tc = study.cfg, study.cfg["tuning"]
    first, n, n_free = int(tc["first_run"]), int(tc["runs"]), int(tc["fault_free_runs"])
    # The fault-free cells are the same plants for every detector: simulated once, saving
    # the runs' state at every fault case's onset, where its faulty cells start.
    tune_scen, val_scen = study.scenario("tune"), study.scenario("tune", "tune-validation")
    val_runs = range(int(tc["validation_runs"]))
    cases = [(f, t) for det in detectors for f in det.faults
             for t in cfg["campaign"]["fault_times"]]
    free = simulate_cell(study, tune_scen, None, None, range(first, first + n_free),
                         save_for=cases)
    free_val = simulate_cell(study, val_scen, None, None, val_runs, save_for=cases)
    ts = study.ts
    windows = kinds.tuning_windows(tc, ts)
    out = {}
    for det in detectors:
        t0 = time.perf_counter()
        # Each cell's residuals once: every grid point and every setting judges them.
        held = _residuals(det, _cells(study, tune_scen, free, range(first, first + n),
                                      det.faults), windows, ts)
        check = _residuals(det, _cells(study, val_scen, free_val, val_runs, det.faults),
                           windows, ts)
        out[det.name] = tune_detector(study, det, tune_tel, held, check, Path(out_dir))
        log.info("%s tuned in %.1f s", det.name, time.perf_counter() - t0)
    return out


def _cells(study: Study, scen: Scenario, free: Cell, runs: Sequence[int],
           faults: Sequence[str]) -> list[Cell]:
    """``free`` and a cell per (fault, campaign fault time), resumed from ``free`` where it
    holds the runs."""
    plan = [(f, t) for f in faults for t in study.cfg["campaign"]["fault_times"]]
    out = [free]
    draws = cell_draws(study, scen, runs)  # the same runs in every cell
    base = free if set(runs) <= set(free.runs) else None
    for i, (f, t) in enumerate(plan, 1):
        out.append(simulate_cell(study, scen, f, t, runs, draws, resume=base))
        # A periodic line: the tuning simulates many cells before it can report.
        log.info("%s: simulated cell %d/%d (%s at %s s, %d runs)", scen.name, i, len(plan), f, t,
                 len(runs))
    return out


def _residuals(det: Detector, cells: Sequence[Cell], windows: Sequence[int],
               ts: float) -> list[CellResiduals]:
    """``det``'s residuals of ``cells`` (:func:`_cells`: the fault-free cell, then the faulty
    ones, all of the same runs or of runs the fault-free cell holds): the faulty ones
    resumed at their onsets from the fault-free one's where it holds their runs."""
    free, faulty = cells[0], cells[1:]
    if not all(set(c.runs) <= set(free.runs) for c in faulty):
        return [cell_residuals(det, c, windows) for c in cells]
    base = cell_residuals(det, free, windows, ts=ts,
                          save_for=[(c.fault, c.fault_time) for c in faulty])
    return [base, *(cell_residuals(det, c, windows, resume=base, ts=ts) for c in faulty)]


def _with_statistics(det: Detector, cells: Sequence[CellResiduals],
                     settings: Mapping[str, SettingKind], ts: float) -> list[CellResiduals]:
    """``cells`` (:func:`_residuals`) with the fault-free cell's actuator-fault CUSUMs of
    ``settings`` saved for the fault cases resumed from it, which then resume them too
    (:func:`mexfdi.campaign.cells.save_statistics`)."""
    base, faulty = cells[0], cells[1:]
    resumed = [c for c in faulty if c.base is base]
    if not resumed:
        return list(cells)
    cases = [(c.cell.fault, c.cell.fault_time) for c in resumed]
    saved = save_statistics(det, base, settings, cases, ts)
    return [saved, *(replace(c, base=saved) if c.base is base else c for c in faulty)]


def tune_detector(
    study: Study, det: Detector, tune_tel: Telemetry,
    held: Sequence[CellResiduals], check: Sequence[CellResiduals], out_dir: Path,
) -> DetectorThresholds:
    """One detector's settings: the ``th`` and ``σ`` bands tuned on the held-out cells
    ``held`` and validated on ``check`` (their trade-offs written to ``out_dir``), the
    settings fitted on the tuning data, and the headline setting."""
    tc, ts = study.cfg["tuning"], study.ts
    fa_target, persistence = float(tc["false_alarm_target"]), int(tc["persistence"])
    r_ff = residuals(det.bank, tune_tel)[:, det.burn_in :]
    tuned: dict[str, Tuned] = {}
    for kind, spec in (("sigma", tc["sigma_grid"]), ("th", tc["th_grid"])):
        res = tune(det, kind, grid(spec), r_ff, held, check, ts, fa_target, persistence)
        log.info("%s: %s", det.name, res.band.describe())
        write_text(out_dir / f"{det.name}_{kind}_tradeoff.tsv",
                   tsv.scores(res.rows, TRADEOFF_COLUMNS))
        plots.tradeoff(res.rows, kind, res.parameter,
                       f"{det.name} detector: {kind} band on held-out tuning runs",
                       out_dir / f"{det.name}_{kind}.png")
        tuned[kind] = res
    sets: dict[str, SettingKind] = {f"tuned_{kind}": res.band for kind, res in tuned.items()}
    sets.update(calibrated_tests(study, det, fitted_settings(study, det, tune_tel, r_ff, held)))
    # The headline setting, chosen on the held-out tuning runs like the bands, and its rates
    # on the second held-out set.
    scores = score_settings(det, _with_statistics(det, held, sets, ts), sets, ts, persistence)
    name = choose_setting(scores, fa_target)
    chosen = {name: sets[name]}
    val = score_settings(det, _with_statistics(det, check, chosen, ts), chosen, ts,
                         persistence)[name]
    log.info("%s: headline setting %s", det.name, name)
    return DetectorThresholds(tuned, sets, Headline(name, scores[name], val))


def calibrated_tests(
    study: Study, det: Detector, sets: Mapping[str, SettingKind]
) -> dict[str, SettingKind]:
    """``sets`` with every fault test's thresholds scaled for a per-run false alarm of at
    most ``tuning.false_alarm.alpha`` (:mod:`mexfdi.detection.calibration`), from
    ``calibration_runs`` fault-free runs of the tuning scenario on their own seed stream
    (:data:`CALIBRATION_STREAM`), simulated and judged ``campaign.batch_runs`` at a time."""
    tests = {name: s for name, s in sets.items() if isinstance(s, FaultTest)}
    if not tests:
        return dict(sets)
    spec, tc = study.cfg["tuning"]["false_alarm"], study.cfg["tuning"]
    alpha, n = float(spec["alpha"]), int(spec["calibration_runs"])
    size, persistence = int(study.cfg["campaign"]["batch_runs"]), int(tc["persistence"])
    scen = study.scenario("tune", CALIBRATION_STREAM)
    levels: dict[str, list[np.ndarray]] = {name: [] for name in tests}
    for first in range(0, n, size):
        res = cell_residuals(det, simulate_cell(study, scen, None, None,
                                                range(first, min(first + size, n))))
        r, inputs = components(res.channels), Inputs(mode=res.mode, data=res.data)
        for name, test in tests.items():
            g, _ = test.fault_statistics(det.bank, r, inputs, study.ts)
            h = test.thresholds(res.mode, g.shape[:2])
            levels[name].append(run_levels(g, h, persistence, det.burn_in))
        log.info("%s: judged calibration runs %d-%d of %d", det.name, first,
                 min(first + size, n) - 1, n)
    out = dict(sets)
    for name, test in tests.items():
        c = conformal_scale(np.concatenate(levels[name]), alpha)
        out[name] = test.calibrated(Calibration(alpha, n, c))
        log.info("%s: %s thresholds × %.3f for a per-run false alarm <= %g (%d runs)",
                 det.name, name, c, alpha, n)
    return out


def fitted_settings(
    study: Study, det: Detector, tune_tel: Telemetry, r_ff: np.ndarray,
    held: Sequence[CellResiduals],
) -> dict[str, SettingKind]:
    """The settings not tuned on a grid: every registered kind that applies to the detector
    (:func:`mexfdi.detection.kinds.tune_all`), fitted on the fault-free tuning residuals
    ``r_ff`` (runs, samples, k), the tuning telemetry and the held-out cells."""
    return kinds.tune_all(Tuning(det, study.cfg["tuning"], study.ts, r_ff, tune_tel, held,
                                 nominal_torques(study.spacecraft)))
