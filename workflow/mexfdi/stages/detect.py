"""The ``detect`` stage: the study's detectors, under their headline settings and thresholds,
run over a user's telemetry log; and :func:`export_run`, a campaign run written as a log.

A log (:func:`mexfdi.files.telemetry_logs.read_log`: the documented layout, every row
checked, the study's ``ts``) is judged as a campaign cell of its runs: the residuals by
:func:`mexfdi.campaign.cells.cell_residuals`, the outcome by
:func:`mexfdi.campaign.cells.judge_cell` and :func:`mexfdi.campaign.cells.outcome_rows`, a
fault test's per-sample statistics, thresholds and decisions by
:func:`mexfdi.detection.judging.fault_trace`, the chain ``judge`` reads. So every decision
is the campaign's: causal, each from the samples up to its time. With the injected fault and
its onset (a test bench knows them) the outcome's detection and isolation times are the
campaign's for that run; without them the log is judged as a fault-free run is, and its
alarms and decisions are what the detectors say.

Per log ``{name}`` (the file's stem), into ``results/detect/{name}/``: ``events.tsv`` (each
alarm episode: run, detector, setting, start and end, the decision, its diagnosis set, the
peak statistic over its threshold and the fault it belongs to), ``summary.md`` and
``recording.rrd`` (its first run, as the campaign's recordings draw a run; further runs
``recording_run{k}.rrd``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mexfdi import signals, tsv
from mexfdi.campaign.cells import (
    Cell,
    activity_windows,
    cell_residuals,
    judge_cell,
    outcome_rows,
    simulate_cell,
)
from mexfdi.config import ConfigError, Study
from mexfdi.detection import evaluation as ev
from mexfdi.detection.detector import Detector
from mexfdi.detection.diagnosis import diagnosis_sets, names
from mexfdi.detection.judging import fault_trace
from mexfdi.detection.setting import ChannelSetting, FaultTest, Inputs
from mexfdi.fileio import write_text
from mexfdi.files import telemetry as telemetry_files
from mexfdi.files.recording import (
    Event,
    Geometry,
    HeadlinePanel,
    Recording,
    recording_id,
    residual_panel,
    telemetry_groups,
    write,
)
from mexfdi.files.telemetry_logs import Log, read_log
from mexfdi.files.thresholds import RESIDUAL_BAND, Judged, headlines
from mexfdi.lineage import sha256_file
from mexfdi.spacecraft import Fault, SimulationResult
from mexfdi.telemetry import Telemetry

log = logging.getLogger(__name__)

#: Columns of ``events.tsv``.
EVENT_COLUMNS = ("run", "detector", "setting", "start_s", "end_s", "decision", "diagnosis",
                 "peak_ratio", "peak_fault")
_CRITERIA = ("Attitude", "Torque", "Rate")


def horizon(judged: Sequence[Judged]) -> int:
    """Samples a log's run needs at least: every detector's burn-in and one symptom window
    after it (fewer, and nothing could alarm)."""
    return max(j.detector.burn_in + j.detector.window for j in judged) + 1


@dataclass(frozen=True)
class Episode:
    """One alarm episode of a detector on one run: alarms from ``start_s`` to ``end_s`` (s),
    none longer apart than the detector's symptom window; the decision at its last alarm and
    its diagnosis set; the peak of the statistic over its threshold (``peak_ratio``, > 1) and
    the fault whose statistic it is (a fault test; NaN and the decision otherwise)."""

    run: int
    detector: str
    setting: str
    start_s: float
    end_s: float
    decision: str
    diagnosis: str
    peak_ratio: float
    peak_fault: str


@dataclass(frozen=True)
class Detection:
    """A log judged: its outcome rows (detector → one row per run, the campaign's columns),
    its alarm episodes and its recordings (one per run)."""

    log: Log
    rows: Mapping[str, Sequence[Mapping[str, Any]]]
    episodes: tuple[Episode, ...]
    recordings: tuple[Recording, ...]
    fault: str | None
    onset_s: float | None


def _as_result(tel: Telemetry, ts: float) -> SimulationResult:
    """A log as the campaign's simulated batch: the failure criterion each run's last sample
    flags; a log has no truth, so the depointing and rate maxima are NaN and the attitude
    shown is the measured quaternion."""
    last = tel.group("failure")[np.arange(tel.runs), tel.n_valid - 1]
    crit = tuple(next((c for c, f in zip(_CRITERIA, row, strict=True) if f == 1.0), "None")
                 for row in last)
    fail = np.where([c != "None" for c in crit], (tel.n_valid - 1) * ts, np.nan)
    nan = np.full(tel.runs, np.nan)
    return SimulationResult(tel.time, tel.data, tel.n_valid, crit, fail, nan, nan.copy(),
                            np.nan_to_num(tel.group("quaternion")),
                            np.full((tel.runs, tel.samples, 3), np.nan),
                            tuple(range(tel.runs)))


def detect_log(study: Study, judged: Sequence[Judged], path: str | os.PathLike[str],
               columns: Mapping[str, str] | None = None, fault: str | None = None,
               onset_s: float | None = None) -> Detection:
    """Judge one log (module notes).

    Parameters
    ----------
    study : Study
    judged : sequence of Judged
        :func:`headlines`.
    path : path-like
        A ``.parquet`` or ``.mcap`` log.
    columns : mapping of str to str, optional
        Our column → the log's name (``detect.columns``).
    fault, onset_s : str and float, optional
        The injected fault and its onset (s), both or neither: the outcome's detection and
        isolation times then count from the onset, as the campaign's do.

    Raises
    ------
    TelemetryError
        A defect of the log (file, column, row).
    ConfigError
        ``fault`` without ``onset_s`` or the other way, or a fault no detector knows.
    """
    if (fault is None) != (onset_s is None):
        raise ConfigError(f"detect: the fault ({fault!r}) and its onset ({onset_s!r}) go "
                          "together: give both or neither")
    if fault is not None and not any(fault in j.detector.faults for j in judged):
        known = sorted({f for j in judged for f in j.detector.faults})
        raise ConfigError(f"detect: fault {fault!r} is none of the detectors' faults {known}")
    ts, persistence = study.ts, int(study.cfg["tuning"]["persistence"])
    lg = read_log(path, ts, columns, min_samples=horizon(judged))
    tel = lg.telemetry
    cell = Cell(fault, onset_s, tuple(range(tel.runs)), _as_result(tel, ts))
    onset = None if fault is None else Fault(fault, float(onset_s)).onset_sample(ts)
    rows: dict[str, list[dict[str, Any]]] = {}
    episodes: list[Episode] = []
    drawn = []
    for j in judged:
        det = j.detector
        sets = {j.setting: j.test, RESIDUAL_BAND: j.band}
        res = cell_residuals(det, cell, activity_windows(sets))
        outcomes, _, _ = judge_cell(det, res, {j.setting: j.test}, ts, persistence)
        rows[det.name] = outcome_rows(det, cell, outcomes, 0.0, ts)
        inputs = Inputs(res.activity, res.mode, res.data)
        if isinstance(j.test, FaultTest):
            tr = fault_trace(det, j.test, res.channels, persistence, inputs, ts)
            alarms, decisions, ratio = tr.alarms, tr.decisions, tr.statistic / tr.threshold
            statistic, threshold = tr.statistic, tr.threshold
        else:
            alarms = _channel_alarms(det, j.test, res.channels, persistence, inputs)
            decisions = None
            statistic = res.channels[..., list(det.selected)]
            threshold = np.broadcast_to(
                np.concatenate((j.band.upper, -j.band.lower))[list(det.selected)],
                statistic.shape)
            ratio = None
        episodes += _episodes(j, tel, alarms, decisions, ratio, rows[det.name], ts)
        drawn.append((j, res.channels, statistic, threshold, decisions))
    recs = tuple(_recording(study, lg, i, drawn, rows, episodes, onset)
                 for i in range(tel.runs))
    return Detection(lg, rows, tuple(episodes), recs, fault, onset_s)


def _channel_alarms(det: Detector, setting: ChannelSetting, channels: np.ndarray,
                    persistence: int, inputs: Inputs) -> np.ndarray:
    """A channel setting's alarms of the selected residuals, (runs, samples, selected): its
    own alarms held for the persistence, none in the burn-in (the judging's reading)."""
    alarms = ev.persistent(setting.channel_alarms(channels, list(det.selected), inputs),
                           persistence)
    alarms[:, : det.burn_in] = False
    return alarms


def _episodes(j: Judged, tel: Telemetry, alarms: np.ndarray, decisions: np.ndarray | None,
              ratio: np.ndarray | None, rows: Sequence[Mapping[str, Any]],
              ts: float) -> list[Episode]:
    """The alarm episodes of one detector on every run of a log: its valid samples where
    any of its alarms is on, split where none has been for longer than the symptom window
    (the episodes a fault test's decisions are latched over)."""
    det = j.detector
    out = []
    valid = np.arange(tel.samples)[None, :] < tel.n_valid[:, None]
    on_any = alarms.any(axis=-1) & valid
    for r in range(tel.runs):
        on = np.flatnonzero(on_any[r])
        if not on.size:
            continue
        cut = np.flatnonzero(np.diff(on) > det.window)
        for a, b in zip(on[np.r_[0, cut + 1]], on[np.r_[cut, on.size - 1]], strict=True):
            if decisions is None:
                decided = str(rows[r]["decided_fault"])
                dec = det.faults.index(decided) if decided in det.faults else -1
            else:
                dec = int(decisions[r, b])
            diag = diagnosis_sets(det.faults, np.array([dec]), np.array([a]),
                                  tel.data[r : r + 1], valid[r : r + 1], det.window)
            if ratio is None:
                peak, peak_fault = float("nan"), det.faults[dec] if dec >= 0 else "None"
            else:
                seg = np.where(alarms[r, a : b + 1], ratio[r, a : b + 1], -np.inf)
                k, f = np.unravel_index(int(np.argmax(seg)), seg.shape)
                peak, peak_fault = float(seg[k, f]), det.faults[int(f)]
            out.append(Episode(r, det.name, j.setting, float(a * ts), float(b * ts),
                               det.faults[dec] if dec >= 0 else "None",
                               "|".join(names(det.faults, int(diag[0]))) or "None", peak,
                               peak_fault))
    return out


def _recording(study: Study, lg: Log, i: int, drawn: Sequence[tuple], rows: Mapping[str, Any],
               episodes: Sequence[Episode], onset: int | None) -> Recording:
    """Run ``i`` of a log drawn as the campaign's recordings draw a run: each detector's
    headline statistic over its threshold with its decisions, the selected residuals against
    the residual band, the telemetry, the episodes and the outcome in the event log."""
    tel, ts = lg.telemetry, study.ts
    n = int(tel.n_valid[i])
    heads, bands = [], []
    for j, channels, statistic, threshold, decisions in drawn:
        det = j.detector
        labels = det.faults if decisions is not None else tuple(det.residual_names)
        heads.append(HeadlinePanel(det.name, j.setting, labels, statistic[i, :n],
                                   threshold[i, :n], det.faults,
                                   None if decisions is None else decisions[i, :n],
                                   j.test.describe()))
        bands.append(residual_panel(det.name, channels[i, :n], det.selected,
                                    det.residual_names, det.bank.component_labels,
                                    j.band.lower, j.band.upper, j.band.describe(),
                                    RESIDUAL_BAND))
    events = [] if onset is None else [Event(onset * ts, "fault onset (given)", "WARN",
                                             "onset")]
    for e in episodes:
        if e.run == i:
            events.append(Event(e.start_s, f"{e.detector} ({e.setting}): alarm, decided "
                                f"{e.decision} (diagnosis {e.diagnosis}), peak "
                                f"{e.peak_ratio:.3g} × threshold, until {e.end_s:.1f} s",
                                "WARN", "alarm", e.detector))
    for name, rs in rows.items():
        row = rs[i]
        if onset is not None and row["detected"]:
            dt = float(row["detection_time"])
            events.append(Event(onset * ts + dt, f"{name}: fault detected {dt:.1f} s after the "
                                "onset", "ERROR", "detection", name))
    props = {"mexfdi": {"config_hash": study.config_hash, "file": lg.path.name,
                        "sha256": sha256_file(lg.path), "run": str(i)}}
    for name, rs in rows.items():
        props[f"outcome_{name}"] = {k: str(v) for k, v in rs[i].items()}
    data = tel.data[i]
    return Recording(
        title=f"mexfdi detect {lg.path.name} run {i}", time=tel.time[:n],
        headline=tuple(heads), residuals=tuple(bands), telemetry=telemetry_groups(data, n),
        q_true=np.nan_to_num(tel.group("quaternion")[i, :n]),
        thruster_on=data[:n, signals.indices("thruster")],
        geometry=Geometry.from_spacecraft(study.spacecraft),
        events=tuple(sorted(events, key=lambda e: e.time_s)), properties=props,
    )


def _fmt(v: Any, col: str) -> str:
    if isinstance(v, float):
        return repr(v) if np.isfinite(v) else "nan"
    return str(v)


def events_text(d: Detection) -> str:
    """``events.tsv``: one row an episode (:data:`EVENT_COLUMNS`), times and ratios by
    ``repr`` (they read back exactly)."""
    return tsv.to_text([vars(e) for e in d.episodes], EVENT_COLUMNS, _fmt)


def summary_text(d: Detection) -> str:
    """``summary.md``: the log, each detector's outcome per run, the episodes' count."""
    tel, p = d.log.telemetry, d.log.path
    lines = [f"# Detection on `{p.name}`", "",
             f"SHA-256 `{sha256_file(p)}`; {tel.runs} run(s), {tel.samples} samples "
             f"({tel.time[0]:g}–{tel.time[-1]:g} s); {len(d.episodes)} alarm episode(s) "
             "in `events.tsv`, the recording in `recording.rrd`.", ""]
    if d.fault is not None:
        lines += [f"Judged against the given fault `{d.fault}` at {d.onset_s:g} s.", ""]
    cols = ["run", "detector (setting)", "alarmed", "decided", "diagnosis", "first alarm, s"]
    if d.fault is not None:
        cols += ["detected", "detection time, s", "isolation time, s"]
    lines += ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for name, rs in d.rows.items():
        for i, row in enumerate(rs):
            mine = [e for e in d.episodes if e.detector == name and e.run == i]
            cells = [str(i), f"{name} ({row['setting']})", "yes" if mine else "no",
                     str(row["decided_fault"]), str(row["diagnosis"]),
                     f"{mine[0].start_s:.1f}" if mine else "-"]
            if d.fault is not None:
                cells += ["yes" if row["detected"] else "no", f"{row['detection_time']:.1f}",
                          f"{row['isolation_time']:.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_detection(d: Detection, out: Path, config_hash: str) -> None:
    """``events.tsv``, ``summary.md`` and the recordings of a judged log into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    stem = d.log.path.stem
    for i, rec in enumerate(d.recordings):
        write(out / ("recording.rrd" if i == 0 else f"recording_run{i}.rrd"), rec,
              recording_id(config_hash, "detect", stem, i))
    write_text(out / "events.tsv", events_text(d))
    write_text(out / "summary.md", summary_text(d))


def detect_stage(study: Study, detector_paths: Sequence[str], thresholds_path: str,
                 logs: Sequence[str], out_root: Path, columns: Mapping[str, str] | None = None,
                 fault: str | None = None, onset_s: float | None = None) -> int:
    """The detect stage: every log judged into ``out_root/{stem}/``; returns the number of
    alarm episodes over all logs.

    Raises
    ------
    ConfigError
        Two logs of the same stem (their folders would collide).
    """
    stems = [Path(p).stem for p in logs]
    twice = next((s for s in stems if stems.count(s) > 1), None)
    if twice is not None:
        raise ConfigError(f"detect: two logs named {twice!r}: their results would share "
                          f"results/detect/{twice}")
    judged = headlines(detector_paths, thresholds_path)
    total = 0
    for p in logs:
        d = detect_log(study, judged, p, columns, fault, onset_s)
        write_detection(d, out_root / Path(p).stem, study.config_hash)
        total += len(d.episodes)
        log.info("%s: %d alarm episode(s) → %s", p, len(d.episodes), out_root / Path(p).stem)
    return total


def export_run(study: Study, fault: str | None, fault_time: float | None, run: int,
               path: str | os.PathLike[str], tell: bool = True) -> Telemetry:
    """Campaign run ``run`` of ``fault`` at ``fault_time`` (s; None, None: fault-free)
    simulated with the campaign's draws (:func:`mexfdi.campaign.cells.simulate_cell`) and
    written as a log (``.mcap`` or ``.parquet``, by suffix).

    ``tell``: the fault and its time in the file's metadata; False leaves them out (an
    example whose fault the user is not told).
    """
    cell = simulate_cell(study, study.scenario("campaign"), fault, fault_time, [int(run)])
    meta = {"config_hash": study.config_hash, "seed": str(study.seed), "scenario": "campaign",
            "runs": str(int(run)), "criterion": cell.sim.criterion[0]}
    if tell:
        meta |= {"fault": fault or "None",
                 "fault_time": "" if fault_time is None else f"{fault_time:g}"}
    tel = cell.sim.to_telemetry(meta)
    telemetry_files.write(path, tel)
    return tel
