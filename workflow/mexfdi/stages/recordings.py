"""The recordings stage: Rerun recordings of campaign runs judged under each detector's
headline setting, the same outcome the campaign finds for those runs.

A run is named ``{fault_case}_{fault_time}_run{k}`` (:class:`RunId`): a campaign fault or
``FaultFree`` (fault time 0), the fault time as the campaign's shard ids print it, the run's
index in its cell. Its plant and noise are the campaign's run ``k`` (a run's random draws
depend on the seed, the campaign stream and ``k`` alone, :func:`mexfdi.campaign.cells.
cell_draws`), simulated, its residuals generated and judged by
:func:`mexfdi.campaign.cells.judge_cell` and its row made by
:func:`mexfdi.campaign.cells.outcome_rows`, the campaign's own code; a fault test's
statistics, thresholds and per-sample decisions are the same chain's arrays
(:func:`mexfdi.detection.judging.fault_trace`). So the decision and the times a recording
shows are the campaign's for that run, from the config, the seed and the thresholds alone.

Three entry points: :func:`write_recordings` (run 0 of every fault case and a fault-free
run, with a PNG of each detector's residuals), :func:`write_run` (any one run, on demand) and
:func:`write_notable` (every run the headline setting got wrong in the campaign: false alarms,
misses, wrong isolations, with an index ``notable.md``). How a recording is drawn is
:mod:`mexfdi.files.recording`.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mexfdi import signals
from mexfdi.campaign.cells import (
    activity_windows,
    cell_residuals,
    judge_cell,
    outcome_rows,
    simulate_cell,
)
from mexfdi.campaign.outcomes import read_outcomes
from mexfdi.config import Study
from mexfdi.detection.detector import Detector
from mexfdi.detection.evaluation import Band
from mexfdi.detection.judging import FaultTrace, fault_trace
from mexfdi.detection.setting import FaultTest, Inputs, SettingKind
from mexfdi.errors import ConfigError
from mexfdi.fileio import write_text
from mexfdi.files import plots
from mexfdi.files.recording import (
    Event,
    Geometry,
    HeadlinePanel,
    Recording,
    ResidualPanel,
    recording_id,
    residual_panel,
    telemetry_groups,
    write,
)
from mexfdi.files.thresholds import RESIDUAL_BAND, headlines, read_thresholds
from mexfdi.spacecraft import Fault

log = logging.getLogger(__name__)

#: The run of every fault case that :func:`write_recordings` shows.
RUN = 0
#: The case name of a fault-free run.
FAULT_FREE = "FaultFree"
_NAME = re.compile(r"(?P<case>[A-Za-z0-9]+)_(?P<time>[0-9.e+-]+)_run(?P<run>[0-9]+)")


@dataclass(frozen=True)
class RunId:
    """One campaign run: ``case`` (a campaign fault or :data:`FAULT_FREE`), ``fault_time``
    (s; 0 for fault-free) and ``run``, its index in the cell."""

    case: str
    fault_time: float
    run: int

    @property
    def fault(self) -> str | None:
        return None if self.case == FAULT_FREE else self.case

    @property
    def name(self) -> str:
        """``{case}_{fault_time}_run{k}``, the fault time printed as the shard ids print it."""
        return f"{self.case}_{self.fault_time:g}_run{self.run}"

    @classmethod
    def parse(cls, name: str, cfg: Mapping[str, Any]) -> RunId:
        """The run of ``name`` (:attr:`name`), checked against the configured campaign.

        Raises
        ------
        ConfigError
            A name not of that form, a case not a campaign fault, a fault time not one of
            ``campaign.fault_times`` (fault-free: not 0), a run beyond the cell's runs.
        """
        c = cfg["campaign"]
        m = _NAME.fullmatch(name)
        if m is None:
            raise ConfigError(f"run {name!r}: expected {{fault_case}}_{{fault_time}}_run{{k}}, "
                              f"e.g. {FAULT_FREE}_0_run0")
        case, k = m["case"], int(m["run"])
        if case == FAULT_FREE:
            times, n = ["0"], int(c["fault_free_runs"])
        elif case in c["faults"]:
            times, n = [f"{float(t):g}" for t in c["fault_times"]], int(c["runs"])
        else:
            raise ConfigError(f"run {name!r}: case {case!r} is not {FAULT_FREE} nor one of "
                              f"campaign.faults {list(c['faults'])}")
        if m["time"] not in times:
            raise ConfigError(f"run {name!r}: fault time {m['time']!r} is not one of {times} "
                              "(campaign.fault_times)")
        if k >= n:
            raise ConfigError(f"run {name!r}: run {k} is beyond the cell's {n} runs "
                              f"(campaign.{'fault_free_runs' if case == FAULT_FREE else 'runs'})")
        return cls(case, float(m["time"]), k)

    @classmethod
    def of_row(cls, row: Mapping[str, Any]) -> RunId:
        """The run of a campaign outcome row."""
        if row["fault_case"] == "None":
            return cls(FAULT_FREE, 0.0, int(row["run"]))
        return cls(str(row["fault_case"]), float(row["fault_time"]), int(row["run"]))


@dataclass(frozen=True)
class Headlines:
    """Every detector with the settings a recording judges and draws.

    Attributes
    ----------
    detectors : tuple of Detector
    headline : mapping of str to str
        Detector → its headline setting's name (``thresholds.json``).
    settings : mapping of str to mapping of str to SettingKind
        Detector → its headline setting and the residual band, by name.
    band : str
        The residual band's setting name.
    """

    detectors: tuple[Detector, ...]
    headline: Mapping[str, str]
    settings: Mapping[str, Mapping[str, SettingKind]]
    band: str

    @classmethod
    def read(cls, detector_paths: Sequence[str | Path], thresholds_path: str | Path,
             band: str = RESIDUAL_BAND) -> Headlines:
        """The detectors' files and ``thresholds.json`` (each headline required).

        Raises
        ------
        ThresholdsError
            A detector's headline or ``band`` missing, or ``band`` not a band.
        """
        judged = headlines(detector_paths, thresholds_path, band)
        return cls(tuple(j.detector for j in judged),
                   {j.detector.name: j.setting for j in judged},
                   {j.detector.name: {j.setting: j.test, band: j.band} for j in judged}, band)


@dataclass(frozen=True)
class RecordedRun:
    """A run recorded, and each detector's outcome row of it under its headline setting
    (:data:`mexfdi.campaign.cells.OUTCOME_COLUMNS`; ``judged`` False for a detector the
    campaign does not judge on this case: a fault not among its faults)."""

    run: RunId
    recording: Recording
    rows: Mapping[str, Mapping[str, Any]]


def record_runs(study: Study, heads: Headlines, runs: Sequence[RunId]) -> Iterator[RecordedRun]:
    """Simulate, judge and draw ``runs``: each cell's runs ``campaign.batch_runs`` at a time,
    in the order given within a cell.

    Each detector judges every run under its headline setting and the residual band with
    :func:`mexfdi.campaign.cells.judge_cell`, the campaign's call; the residuals are generated
    from sample 0, which the campaign's resumed ones equal bit for bit.
    """
    size = int(study.cfg["campaign"]["batch_runs"])
    cells: dict[tuple[str, float], list[RunId]] = {}
    for r in runs:
        cells.setdefault((r.case, r.fault_time), []).append(r)
    for todo in cells.values():
        for i in range(0, len(todo), size):
            yield from _record_batch(study, heads, todo[i : i + size])


def _record_batch(study: Study, heads: Headlines, runs: Sequence[RunId]) -> Iterator[RecordedRun]:
    ts, persistence = study.ts, int(study.cfg["tuning"]["persistence"])
    first = runs[0]
    fault = first.fault
    cell = simulate_cell(study, study.scenario("campaign"), fault,
                         first.fault_time if fault else None, [r.run for r in runs])
    sim = cell.sim
    onset = Fault(fault, first.fault_time).onset_sample(ts) if fault else None
    judged = []
    for det in heads.detectors:
        sets = heads.settings[det.name]
        name = heads.headline[det.name]
        res = cell_residuals(det, cell, activity_windows(sets))
        outcomes, _, _ = judge_cell(det, res, sets, ts, persistence)
        rows = outcome_rows(det, cell, {name: outcomes[name]}, 0.0, ts)
        test = sets[name]
        trace = (fault_trace(det, test, res.channels, persistence,
                             Inputs(res.activity, res.mode, res.data), ts)
                 if isinstance(test, FaultTest) else None)
        judged.append((det, res.channels, outcomes[name], rows, trace))
    geometry = Geometry.from_spacecraft(study.spacecraft)
    for i, rid in enumerate(runs):
        n = int(sim.n_valid[i])
        time = sim.time[:n]
        events: list[Event] = []
        if onset is not None:
            events.append(Event(onset * ts, f"fault onset: {fault}", "WARN", "onset"))
        if sim.criterion[i] != "None":
            events.append(Event(float(sim.failure_time[i]),
                                f"failure criterion met: {sim.criterion[i]}", "CRITICAL",
                                "failure"))
        heads_i, res_i, rows_i = [], [], {}
        for det, channels, o, rows, trace in judged:
            covered = fault is None or fault in det.faults
            row = dict(rows[i], judged=covered)
            rows_i[det.name] = row
            panel, band = _headline_panel(det, heads, channels[i, :n],
                                          None if trace is None else _run_trace(trace, i, n))
            heads_i.append(panel)
            res_i.append(band)
            events += fdi_events(det.name, heads.headline[det.name], row, int(o.first_alarm[i]),
                                 panel.diagnosis, onset, ts, float(time[-1]), covered)
        props = {"mexfdi": {"config_hash": study.config_hash, "case": rid.case,
                            "fault_time": f"{rid.fault_time:g}", "run": str(rid.run),
                            "name": rid.name}}
        for det_name, row in rows_i.items():
            props[f"outcome_{det_name}"] = {k: _text(v) for k, v in row.items()}
        data = sim.data[i]
        rec = Recording(
            title=f"mexfdi {rid.name}", time=time, headline=tuple(heads_i),
            residuals=tuple(res_i), telemetry=telemetry_groups(data, n),
            q_true=sim.q_true[i, :n], thruster_on=data[:n, signals.indices("thruster")],
            geometry=geometry, events=tuple(events), properties=props,
        )
        yield RecordedRun(rid, rec, rows_i)


def _text(v: Any) -> str:
    """A row's value as a property: floats by ``repr`` (they read back exactly)."""
    return repr(float(v)) if isinstance(v, float | np.floating) else str(v)


@dataclass(frozen=True)
class _RunTrace:
    statistic: np.ndarray
    threshold: np.ndarray
    decisions: np.ndarray


def _run_trace(tr: FaultTrace, i: int, n: int) -> _RunTrace:
    return _RunTrace(tr.statistic[i, :n], tr.threshold[i, :n], tr.decisions[i, :n])


def _headline_panel(det: Detector, heads: Headlines, channels: np.ndarray,
                    trace: _RunTrace | None) -> tuple[HeadlinePanel, ResidualPanel]:
    """One run's headline panel (``channels``: its directional residuals, (samples, 2k)) and
    its residual panel under the residual band. A fault test's statistic per fault against
    its scheduled threshold with the per-sample decisions; a band's selected directional
    residuals against their one-sided thresholds; any other channel setting draws the
    residual band's (its name says so), its decisions in the events only."""
    name = heads.headline[det.name]
    band: Band = heads.settings[det.name][heads.band]  # type: ignore[assignment]
    res = residual_panel(det.name, channels, det.selected, det.residual_names,
                         det.bank.component_labels, band.lower, band.upper, band.describe(),
                         heads.band)
    setting = heads.settings[det.name][name]
    if trace is not None:
        panel = HeadlinePanel(det.name, name, det.faults, trace.statistic, trace.threshold,
                              det.faults, trace.decisions, setting.describe())
        return panel, res
    drawn = setting if isinstance(setting, Band) else band
    label = name if drawn is setting else f"{name} (drawn: the {heads.band} band)"
    th = np.concatenate((drawn.upper, -drawn.lower))[list(det.selected)]
    panel = HeadlinePanel(det.name, label, tuple(det.residual_names),
                          channels[:, list(det.selected)],
                          np.broadcast_to(th, (channels.shape[0], th.size)), det.faults, None,
                          setting.describe())
    return panel, res


def fdi_events(
    detector: str,
    setting: str,
    row: Mapping[str, Any],
    first_alarm: int,
    diagnosis: np.ndarray | None,
    onset: int | None,
    ts: float,
    t_end: float,
    judged: bool = True,
) -> list[Event]:
    """The events of one detector's outcome on one run: its first alarm, the detection, the
    isolation or the decision, at their times.

    Parameters
    ----------
    detector, setting : str
    row : mapping
        The run's outcome row (:func:`mexfdi.campaign.cells.outcome_rows`).
    first_alarm : int
        First alarm sample (:attr:`mexfdi.detection.judging.Outcome.first_alarm`), −1: none.
    diagnosis : ndarray of int64, shape (samples,), optional
        The per-sample decisions, where traced: a wrong decision is marked where it is taken.
    onset : int or None
        Onset sample; None fault-free.
    ts : float
        Sample time, s.
    t_end : float
        The data's last sample, s: no event after it. The campaign's isolation time counts
        from the sample after the last one whose decision is not the fault; where the last
        valid sample itself names no fault (it alarms no more) while the run's last named
        decision is the fault, that is one sample past the data, and the event is marked at
        the last sample with the campaign's time in its text.
    judged : bool
        False for a detector the campaign does not judge on this fault.

    Returns
    -------
    list of Event
    """
    who = f"{detector} ({setting})"
    note = "" if judged else " [not one of its faults: the campaign does not judge it here]"
    out = []
    onset_s = None if onset is None else onset * ts
    if first_alarm >= 0:
        false = bool(row["false_alarm"]) or onset is None
        out.append(Event(first_alarm * ts, f"{who}: {'false alarm' if false else 'first alarm'}"
                         f"{note}", "WARN", "false_alarm" if false else "alarm", detector))
    if onset_s is not None and bool(row["detected"]):
        dt = float(row["detection_time"])
        out.append(Event(onset_s + dt, f"{who}: fault detected {dt:.1f} s after the onset{note}",
                         "ERROR", "detection", detector))
    decided = str(row["decided_fault"])
    iso = float(row["isolation_time"])
    if onset_s is not None and np.isfinite(iso):
        t = onset_s + iso
        text = f"{who}: isolated {decided} {iso:.1f} s after the onset{note}"
        if t > t_end + 1e-9:
            text += (f" (the campaign's time is past the data's end, {t_end:.1f} s: the last "
                     "sample names no fault; marked at the last sample)")
            t = t_end
        out.append(Event(t, text, "ERROR", "isolation", detector))
    elif decided != "None":
        wrong = "" if onset_s is None or decided == row["fault_case"] else " (wrong)"
        out.append(Event(_decision_time(diagnosis, first_alarm, ts),
                         f"{who}: decided {decided}{wrong}, the run's last decision{note}",
                         "WARN", "decision", detector))
    return out


def _decision_time(diagnosis: np.ndarray | None, first_alarm: int, ts: float) -> float:
    """When the run's last named decision was taken: after the last sample that names
    another fault (from the trace), else the first alarm."""
    if diagnosis is None or not (diagnosis >= 0).any():
        return max(first_alarm, 0) * ts
    d = np.asarray(diagnosis)
    last = d[np.flatnonzero(d >= 0)[-1]]
    other = np.flatnonzero((d >= 0) & (d != last))
    start = other[-1] + 1 if other.size else np.flatnonzero(d == last)[0]
    return float(np.flatnonzero(d[start:] == last)[0] + start) * ts


def write_run(study: Study, detector_paths: Sequence[str], thresholds_path: str, name: str,
              out: Path, band: str = RESIDUAL_BAND) -> RecordedRun:
    """The on-demand stage: run ``name`` (:meth:`RunId.parse`) recorded to ``out``."""
    rid = RunId.parse(name, study.cfg)
    heads = Headlines.read(detector_paths, thresholds_path, band)
    (done,) = record_runs(study, heads, [rid])
    write(out, done.recording, recording_id(study.config_hash, rid.name))
    log.info("%s: %d samples, %d events → %s", rid.name, done.recording.time.size,
             len(done.recording.events), out)
    return done


def write_recordings(study: Study, detector_paths: Sequence[str], thresholds_path: str,
                     band: str, out: Path) -> None:
    """The recordings stage: ``{case}.rrd`` for the fault-free run and run :data:`RUN` of
    every campaign fault case (onset at the first campaign fault time), and
    ``{detector}_residuals.png`` of the selected residuals of all cases against ``band``,
    into ``out``."""
    cfg = study.cfg
    heads = Headlines.read(detector_paths, thresholds_path, band)
    t0 = float(cfg["campaign"]["fault_times"][0])
    runs = [RunId(FAULT_FREE, 0.0, RUN)] + [RunId(f, t0, RUN) for f in cfg["campaign"]["faults"]]
    traces: dict[str, dict[str, tuple]] = {d.name: {} for d in heads.detectors}
    for done in record_runs(study, heads, runs):
        rec, case = done.recording, done.run.case
        t_onset = t0 if done.run.fault else None
        for p in rec.residuals:
            traces[p.detector][case] = (rec.time, p.selected.values, p.threshold, t_onset)
        write(out / f"{case}.rrd", rec, recording_id(study.config_hash, case, RUN))
        log.info("%s: %d samples, %d events → %s", case, rec.time.size, len(rec.events),
                 out / f"{case}.rrd")
    for det in heads.detectors:
        plots.residual_traces(traces[det.name], det.residual_names,
                              f"{det.name} detector: selected residuals, {band} band",
                              out / f"{det.name}_residuals.png")


@dataclass(frozen=True)
class Notable:
    """A campaign run its headline setting got wrong: ``run`` and why (one line a detector)."""

    run: RunId
    reasons: tuple[str, ...]


def notable_runs(rows: Sequence[Mapping[str, Any]], headline: Mapping[str, str]
                 ) -> list[Notable]:
    """The runs that the headline settings ``headline`` (detector → setting) got wrong in
    the campaign outcome ``rows``: a fault-free run with a false alarm, a faulty run missed
    or detected and not isolated as its fault; in the rows' order, a run once with every
    detector's reason."""
    found: dict[RunId, list[str]] = {}
    for r in rows:
        if headline.get(r["detector"]) != r["setting"]:
            continue
        who = f"{r['detector']} ({r['setting']})"
        why = None
        if r["fault_case"] == "None":
            if r["false_alarm"]:
                why = f"{who}: false alarm (decided {r['decided_fault']})"
        elif not r["detected"]:
            why = f"{who}: missed" + (" (dormant: the faulty valve is never commanded)"
                                      if r.get("dormant") else "")
        elif not r["correct_isolation"]:
            why = (f"{who}: detected {float(r['detection_time']):.1f} s after the onset, "
                   f"isolated as {r['decided_fault']}")
            if r["fault_case"] in str(r.get("diagnosis", "")).split("|"):
                # The telemetry reads as both (mexfdi.detection.diagnosis): not a detector error.
                why += f" (diagnosis set {r['diagnosis']}: the telemetry cannot tell them apart)"
        if why is not None:
            found.setdefault(RunId.of_row(r), []).append(why)
    return [Notable(k, tuple(v)) for k, v in found.items()]


def notable_index(notable: Sequence[Notable], headline: Mapping[str, str]) -> str:
    """``notable.md``: one row a notable run, its file and why it is there."""
    settings_text = ", ".join(f"`{d}`: `{s}`" for d, s in headline.items())
    lines = [
        "# Notable campaign runs",
        "",
        f"Every campaign run the headline settings ({settings_text}) got wrong: a fault-free "
        "run with a false alarm, a faulty run missed or not isolated as its fault. Each is "
        "recorded beside this file; `snakemake results/rerun/<run>.rrd` records any other.",
        "",
    ]
    if not notable:
        lines.append("None: the headline settings raised no false alarm and missed or "
                     "wrongly isolated no fault in the campaign.")
        return "\n".join(lines) + "\n"
    lines += ["| run | recording | why |", "| --- | --- | --- |"]
    lines += [f"| `{n.run.name}` | [{n.run.name}.rrd]({n.run.name}.rrd) | "
              f"{'; '.join(n.reasons)} |" for n in notable]
    return "\n".join(lines) + "\n"


def write_notable(study: Study, detector_paths: Sequence[str], thresholds_path: str,
                  outcome_paths: Sequence[str], out: Path, band: str = RESIDUAL_BAND
                  ) -> list[Notable]:
    """The notable-runs stage: every run of :func:`notable_runs` in the campaign's outcome
    files recorded as ``out/{run}.rrd``, and ``out/notable.md``."""
    heads = Headlines.read(detector_paths, thresholds_path, band)
    rows = read_outcomes(outcome_paths, study.cfg, read_thresholds(thresholds_path))
    notable = notable_runs(rows, heads.headline)
    out.mkdir(parents=True, exist_ok=True)
    for done in record_runs(study, heads, [n.run for n in notable]):
        write(out / f"{done.run.name}.rrd", done.recording,
              recording_id(study.config_hash, done.run.name))
    write_text(out / "notable.md", notable_index(notable, heads.headline))
    log.info("%d notable runs → %s", len(notable), out)
    return notable

