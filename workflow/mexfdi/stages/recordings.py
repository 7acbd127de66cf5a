"""Rerun recordings of one run of one fault case: residuals against their bands, the FDI
events, telemetry, and the spacecraft's attitude in 3D.

A :class:`Recording` holds plain numpy arrays; :func:`write` logs them to a ``.rrd`` file in
batches (``send_columns``, one call per entity) on a ``time`` timeline (a duration, s), with a
blueprint (:func:`blueprint`) that puts the residuals on top, the telemetry below and the 3D
view beside them.

Entity layout (one wide entity per signal group, several series each)::

    residuals/<detector>/selected            Scalars (samples, s)  selected directional residuals
    residuals/<detector>/selected/threshold  Scalars (2, s)        their one-sided thresholds
    residuals/<detector>/signed              Scalars (samples, k)  signed residual components
    residuals/<detector>/signed/upper        Scalars (2, k)        two-sided band, upper bound
    residuals/<detector>/signed/lower        Scalars (2, k)        two-sided band, lower bound
    telemetry/<group>                        Scalars (samples, m)  gyro, quaternion, thruster, …
    events                                   TextLog               onset, alarms, decisions
    world/spacecraft                         Transform3D           true attitude (body → inertial)
    world/spacecraft/{bus,wings,thrusters}   Boxes3D, Points3D, Arrows3D in the body frame

Bands are constant over a run, so each band series has two rows: the first and the last time.

The recordings stage (:func:`write_recordings`) simulates run 0 of every fault case and a
fault-free run, judges it with each detector under one threshold setting, and writes one
recording per case and a PNG of each detector's residual traces.
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi import signals
from mexfdi.campaign.cells import simulate_cell
from mexfdi.config import Study
from mexfdi.detection.detector import Detector
from mexfdi.detection.judging import judge
from mexfdi.detection.setting import Inputs
from mexfdi.fileio import atomic_path
from mexfdi.files import plots
from mexfdi.files.thresholds import read_thresholds, settings
from mexfdi.spacecraft import Fault

Arr = NDArray[np.float64]
log = logging.getLogger(__name__)

#: Telemetry groups a recording shows, in panel order.
TELEMETRY_GROUPS = ("gyro", "quaternion", "thruster", "disturbance", "attitude")
#: Name of the timeline (a duration in seconds from the start of the run).
TIMELINE = "time"
APPLICATION_ID = "mexfdi"
_PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
], dtype=np.uint8)


@dataclass(frozen=True)
class SignalGroup:
    """Several series logged as one entity.

    Attributes
    ----------
    entity : str
        Entity path, e.g. ``telemetry/gyro``.
    values : ndarray, shape (samples, m)
        One column per series, in the unit ``unit``.
    names : tuple of str, length m
        Legend names.
    unit : str
    """

    entity: str
    values: Arr
    names: tuple[str, ...]
    unit: str = ""

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != len(self.names):
            raise ValueError(
                f"{self.entity}: values of shape {v.shape} do not match {len(self.names)} names"
            )
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "names", tuple(self.names))


@dataclass(frozen=True)
class ResidualPanel:
    """Residuals of one detector with their bands.

    Attributes
    ----------
    detector : str
    selected : SignalGroup
        The selected directional residuals, (samples, s); they alarm above ``threshold``.
    threshold : ndarray, shape (s,)
        One-sided thresholds of the selected directional residuals, residual units.
    signed : SignalGroup
        Every signed residual component of the bank, (samples, k).
    lower, upper : ndarray, shape (k,)
        The two-sided band of the signed components.
    band_text : str
        Which band (e.g. the lecture's sentence for a σ band).
    """

    detector: str
    selected: SignalGroup
    threshold: Arr
    signed: SignalGroup
    lower: Arr
    upper: Arr
    band_text: str = ""


@dataclass(frozen=True)
class Event:
    """A point event on the timeline: ``time_s`` (s), ``text``, ``level`` (a Rerun
    ``TextLogLevel``: ``INFO``, ``WARN``, ``ERROR``, …)."""

    time_s: float
    text: str
    level: str = "INFO"


@dataclass(frozen=True)
class Geometry:
    """What the 3D view draws, body frame, m.

    Attributes
    ----------
    thruster_positions : ndarray, shape (8, 3)
    thruster_directions : ndarray, shape (8, 3)
        Unit direction of each thruster's force on the spacecraft.
    bus_half_size : ndarray, shape (3,)
    wing_span_m, wing_chord_m : float
        Each solar wing is a flat box along ±y from the bus side (display only).
    """

    thruster_positions: Arr
    thruster_directions: Arr
    bus_half_size: Arr
    wing_span_m: float = 5.0
    wing_chord_m: float = 2.2

    @classmethod
    def from_spacecraft(cls, sc: Any, wing_span_m: float = 5.0, wing_chord_m: float = 2.2
                        ) -> Geometry:
        """From a :class:`mexfdi.spacecraft.Spacecraft`: thrusters as configured, the bus the
        bounding box of the thrusters (they sit on its corners). The wings' size is not part of
        the simulator's parameters: the defaults give two 11 m² wings (docs/spacecraft.md)."""
        pos = np.asarray(sc.thrusters.positions, dtype=np.float64)
        return cls(pos, np.asarray(sc.thrusters.directions, dtype=np.float64),
                   np.abs(pos).max(axis=0), wing_span_m, wing_chord_m)

    def wings(self) -> tuple[Arr, Arr]:
        """Centres (2, 3) and half sizes (2, 3) of the +y and −y wing boxes."""
        hy = float(self.bus_half_size[1]) + 0.5 * self.wing_span_m
        centres = np.array([[0.0, hy, 0.0], [0.0, -hy, 0.0]])
        half = np.tile([0.5 * self.wing_chord_m, 0.5 * self.wing_span_m, 0.02], (2, 1))
        return centres, half


@dataclass(frozen=True)
class Recording:
    """Everything one ``.rrd`` file shows.

    Attributes
    ----------
    title : str
        Recording name shown by the viewer.
    time : ndarray, shape (samples,)
        s from the start of the run.
    residuals : tuple of ResidualPanel
    telemetry : tuple of SignalGroup
        Each (samples, m).
    q_true : ndarray, shape (samples, 4)
        True attitude quaternion, scalar first, body → inertial.
    thruster_on : ndarray, shape (samples, 8)
        1 where the valve is driven open (the thrusters turn red in the 3D view).
    geometry : Geometry
    events : tuple of Event
    properties : mapping of str to str
        Extra recording properties (config hash, case, run, …).
    """

    title: str
    time: Arr
    residuals: tuple[ResidualPanel, ...]
    telemetry: tuple[SignalGroup, ...]
    q_true: Arr
    thruster_on: Arr
    geometry: Geometry
    events: tuple[Event, ...] = ()
    properties: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = np.asarray(self.time).shape[0]
        groups = [*self.telemetry] + [g for p in self.residuals for g in (p.selected, p.signed)]
        for g in groups:
            if g.values.shape[0] != n:
                raise ValueError(f"{g.entity}: {g.values.shape[0]} samples, time has {n}")
        for name, a, width in (("q_true", self.q_true, 4), ("thruster_on", self.thruster_on, 8)):
            if np.shape(a) != (n, width):
                raise ValueError(f"{name}: shape {np.shape(a)}, expected ({n}, {width})")


#: Colours of a thruster in the 3D view, valve open / closed (RGB).
THRUSTER_ON = (230, 40, 40)
THRUSTER_OFF = (90, 90, 90)


def rgba(r: int, g: int, b: int, a: int = 255) -> int:
    """An RGB(A) colour as Rerun stores it: one ``0xRRGGBBAA`` integer."""
    return (r << 24) | (g << 16) | (b << 8) | a


def recording_id(*parts: object) -> str:
    """A recording id derived from ``parts`` (e.g. config hash, case, run): a UUID5, so the
    same study gives the same id and two files of one study never share one."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "mexfdi/" + "/".join(str(p) for p in parts)))


def time_index(time: Arr) -> NDArray[np.timedelta64]:
    """Times in s → ``timedelta64[ns]`` (rounded to the nanosecond), the timeline's values."""
    return (
        np.round(np.asarray(time, dtype=np.float64) * 1e9)
        .astype(np.int64)
        .astype("timedelta64[ns]")
    )


def telemetry_groups(
    data: Arr, n_valid: int | None = None, groups: Sequence[str] = TELEMETRY_GROUPS
) -> tuple[SignalGroup, ...]:
    """Wide signal groups of one run's telemetry.

    Parameters
    ----------
    data : ndarray, shape (samples, signals)
        One run, in :data:`mexfdi.signals.COLUMNS` order and units.
    n_valid : int, optional
        Keep the first ``n_valid`` samples (all by default).
    groups : sequence of str

    Returns
    -------
    tuple of SignalGroup
        Entity ``telemetry/<group>``, one series per signal, named by signal.
    """
    n = data.shape[0] if n_valid is None else int(n_valid)
    out = []
    for g in groups:
        idx = signals.indices(g)
        sigs = [signals.signal(c) for c in signals.GROUPS[g]]
        units = sorted({s.unit for s in sigs})
        out.append(SignalGroup(f"telemetry/{g}", data[:n, idx], tuple(s.name for s in sigs),
                               ", ".join(units)))
    return tuple(out)


def residual_panel(
    detector: str,
    channels: Arr,
    selected: Sequence[int],
    selected_names: Sequence[str],
    component_names: Sequence[str],
    lower: Arr,
    upper: Arr,
    band_text: str = "",
) -> ResidualPanel:
    """The residual panel of one detector for one run.

    Parameters
    ----------
    detector : str
    channels : ndarray, shape (samples, 2k)
        Directional residuals ``[r, −r]`` (:meth:`mexfdi.detection.detector.Detector.channels` of
        one run).
    selected : sequence of int
        Indices into ``channels`` of the detector's selected residuals.
    selected_names, component_names : sequence of str
        Names of the selected residuals (length s) and of the k signed components.
    lower, upper : ndarray, shape (k,)
        Two-sided band on the signed components, residual units.
    band_text : str

    Returns
    -------
    ResidualPanel
        The selected residuals' thresholds are those of the directional band: ``upper`` for
        ``r⁺``, ``−lower`` for ``r⁻``.
    """
    k = channels.shape[1] // 2
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.shape != (k,) or upper.shape != (k,):
        raise ValueError(f"band of shape {lower.shape}/{upper.shape} for {k} components")
    sel = list(selected)
    threshold = np.concatenate((upper, -lower))[sel]
    base = f"residuals/{detector}"
    return ResidualPanel(
        detector,
        SignalGroup(f"{base}/selected", channels[:, sel], tuple(selected_names)),
        threshold,
        SignalGroup(f"{base}/signed", channels[:, :k], tuple(component_names)),
        lower,
        upper,
        band_text,
    )


def fdi_events(
    detector: str,
    faults: Sequence[str],
    false_alarm: bool,
    first_alarm: int,
    detection_time: float,
    decided: int,
    isolation_time: float,
    onset_s: float | None,
    ts: float,
) -> tuple[Event, ...]:
    """Timeline events of one detector's outcome on one run (one row of a
    :class:`mexfdi.detection.judging.Outcome`).

    Parameters
    ----------
    detector : str
    faults : sequence of str
        The detector's fault names (``decided`` indexes them; −1 is no decision).
    false_alarm : bool
    first_alarm : int
        First alarm sample (−1: none).
    detection_time, isolation_time : float
        s from the onset; NaN if not detected / not isolated correctly.
    decided : int
    onset_s : float or None
        Fault onset, s; None for a fault-free run.
    ts : float
        Sample time, s.

    Returns
    -------
    tuple of Event
    """
    out = []
    if first_alarm >= 0 and (false_alarm or onset_s is None):
        out.append(Event(first_alarm * ts, f"{detector}: false alarm", "WARN"))
    if onset_s is not None and np.isfinite(detection_time):
        out.append(Event(onset_s + detection_time, f"{detector}: fault detected "
                         f"({detection_time:.1f} s after the onset)", "ERROR"))
    name = faults[decided] if decided >= 0 else "None"
    if onset_s is not None and np.isfinite(isolation_time):
        out.append(Event(onset_s + isolation_time, f"{detector}: isolated {name} "
                         f"({isolation_time:.1f} s after the onset)", "ERROR"))
    elif decided >= 0:
        text = f"{detector}: decided {name} (the run's last decision)"
        out.append(Event(first_alarm * ts if first_alarm >= 0 else 0.0, text, "WARN"))
    return tuple(out)


def _colors(m: int) -> NDArray[np.uint8]:
    return _PALETTE[np.arange(m) % len(_PALETTE)]


def blueprint(rec: Recording) -> Any:
    """Residuals with their bands on top (one tab pair per detector), the telemetry below,
    the 3D attitude and the event log on the right."""
    import rerun.blueprint as rrb

    res = [
        rrb.Tabs(
            rrb.TimeSeriesView(origin=p.selected.entity, name=f"{p.detector}: selected residuals"),
            rrb.TimeSeriesView(origin=p.signed.entity, name=f"{p.detector}: signed components"),
        )
        for p in rec.residuals
    ]
    tel = [rrb.TimeSeriesView(origin=g.entity, name=f"{g.entity.split('/')[-1]} [{g.unit}]")
           for g in rec.telemetry]
    left = rrb.Vertical(rrb.Horizontal(*res), rrb.Grid(*tel), row_shares=[3, 2])
    right = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name="attitude (true)"),
        rrb.TextLogView(origin="events", name="FDI events"),
        row_shares=[3, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 1]), collapse_panels=False)


def _series(stream: Any, t: NDArray[np.timedelta64], g: SignalGroup, width: float = 1.5,
            colors: NDArray[np.uint8] | None = None) -> None:
    import rerun as rr

    m = len(g.names)
    stream.log(g.entity, rr.SeriesLines(names=list(g.names), widths=[width] * m,
                                        colors=_colors(m) if colors is None else colors),
               static=True)
    stream.send_columns(g.entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                        columns=rr.Scalars.columns(scalars=g.values))


def band_groups(p: ResidualPanel) -> tuple[SignalGroup, ...]:
    """The band series of a panel: two rows each (logged at the first and the last time)."""
    th = np.tile(p.threshold, (2, 1))
    up, lo = np.tile(p.upper, (2, 1)), np.tile(p.lower, (2, 1))
    return (
        SignalGroup(f"{p.selected.entity}/threshold", th,
                    tuple(f"{n} threshold" for n in p.selected.names)),
        SignalGroup(f"{p.signed.entity}/upper", up, tuple(f"{n} upper" for n in p.signed.names)),
        SignalGroup(f"{p.signed.entity}/lower", lo, tuple(f"{n} lower" for n in p.signed.names)),
    )


def log_recording(stream: Any, rec: Recording) -> None:
    """Log every entity of ``rec`` to a Rerun ``RecordingStream`` (batched, ``send_columns``)."""
    import rerun as rr

    t = time_index(rec.time)
    ends = time_index(np.array([rec.time[0], rec.time[-1]]) if len(rec.time) else np.zeros(2))
    for p in rec.residuals:
        _series(stream, t, p.selected)
        _series(stream, t, p.signed)
        th, up, lo = band_groups(p)
        _series(stream, ends, th, 1.0, _colors(len(p.selected.names)))
        _series(stream, ends, up, 1.0, _colors(len(p.signed.names)))
        _series(stream, ends, lo, 1.0, _colors(len(p.signed.names)))
    for g in rec.telemetry:
        _series(stream, t, g)
    if rec.events:
        ev = sorted(rec.events, key=lambda e: e.time_s)
        stream.send_columns("events", indexes=[rr.TimeColumn(TIMELINE, duration=time_index(
            np.array([e.time_s for e in ev])))], columns=rr.TextLog.columns(
            text=[e.text for e in ev], level=[e.level for e in ev]))
    # 3D: inertial frame, the body frame rotated by the true attitude, the bus, wings, thrusters.
    g = rec.geometry
    stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    stream.log("world", rr.TransformAxes3D(axis_length=4.0), static=True)
    stream.log("world/spacecraft", rr.TransformAxes3D(axis_length=2.5), static=True)
    q = np.asarray(rec.q_true, dtype=np.float64)[:, [1, 2, 3, 0]]  # scalar first → xyzw
    stream.send_columns("world/spacecraft", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                        columns=rr.Transform3D.columns(quaternion=q))
    bus = rr.Boxes3D(
        half_sizes=[g.bus_half_size], colors=[(200, 170, 60)], fill_mode="solid", labels=["bus"]
    )
    stream.log("world/spacecraft/bus", bus, static=True)
    centres, half = g.wings()
    stream.log("world/spacecraft/wings", rr.Boxes3D(centers=centres, half_sizes=half,
               colors=[(40, 70, 160)] * 2, fill_mode="solid", labels=["+Y wing", "−Y wing"]),
               static=True)
    n_thr = g.thruster_positions.shape[0]
    stream.log("world/spacecraft/thrusters", rr.Points3D(g.thruster_positions, radii=0.08,
               labels=[f"T{i + 1}" for i in range(n_thr)]), static=True)
    stream.log("world/spacecraft/thrusters/force", rr.Arrows3D(
        origins=g.thruster_positions, vectors=0.4 * g.thruster_directions,
        colors=[(120, 120, 120)] * n_thr), static=True)
    on = np.nan_to_num(np.asarray(rec.thruster_on, dtype=np.float64)) > 0.5
    colors = np.where(
        on[..., None], np.array(THRUSTER_ON, np.uint8), np.array(THRUSTER_OFF, np.uint8)
    ).reshape(-1, 3)
    stream.send_columns(
        "world/spacecraft/thrusters",
        indexes=[rr.TimeColumn(TIMELINE, duration=t)],
        columns=rr.Points3D.columns(colors=colors).partition([n_thr] * len(t)),
    )


def write(path: str | os.PathLike[str], rec: Recording, rec_id: str,
          application_id: str = APPLICATION_ID) -> None:
    """Write ``rec`` as a ``.rrd`` file (atomically: temporary file + rename) with its
    blueprint as the default. No viewer is started."""
    import rerun as rr

    with atomic_path(path) as tmp:
        stream = rr.RecordingStream(application_id, recording_id=rec_id)
        stream.save(tmp, default_blueprint=blueprint(rec))
        stream.send_recording_name(rec.title)
        if rec.properties:
            stream.send_property("mexfdi", rr.AnyValues(**{k: str(v) for k, v in
                                                           rec.properties.items()}))
        log_recording(stream, rec)
        stream.flush()
        stream.disconnect()
        del stream


#: The run of every fault case that the recordings show.
RUN = 0


def write_recordings(study: Study, detector_paths: Sequence[str],
                     thresholds_path: str, setting: str, out: Path) -> None:
    """The recordings stage: ``{case}.rrd`` for the fault-free run and run :data:`RUN` of
    every campaign fault case (onset at the first campaign fault time), judged by every
    detector under ``setting``, and ``{detector}_residuals.png`` of the selected residuals of
    all cases, into ``out``."""
    detectors = [Detector.load(p) for p in detector_paths]
    thresholds = read_thresholds(thresholds_path, {d.name: [setting] for d in detectors},
                                 {d.name: d.bank.n_components for d in detectors},
                                 headline=False)
    bands = {d.name: settings(thresholds[d.name])[setting] for d in detectors}
    cfg = study.cfg
    geometry = Geometry.from_spacecraft(study.spacecraft)
    times = cfg["campaign"].get("fault_times") or [cfg["design"]["onset_s"]]
    traces: dict[str, dict[str, tuple]] = {d.name: {} for d in detectors}
    ts = study.ts
    for case in ["FaultFree", *cfg["campaign"]["faults"]]:
        fault = None if case == "FaultFree" else case
        rec = _case_recording(study, detectors, bands, setting, fault, float(times[0]), geometry)
        t_onset = Fault(fault, float(times[0])).onset_sample(ts) * ts if fault else None
        for det, panel in zip(detectors, rec.residuals, strict=True):
            traces[det.name][case] = (rec.time, panel.selected.values, panel.threshold, t_onset)
        write(out / f"{case}.rrd", rec, recording_id(study.config_hash, case, RUN))
        log.info("%s: %d samples, %d events → %s", case, rec.time.size, len(rec.events),
                 out / f"{case}.rrd")
    for det in detectors:
        plots.residual_traces(traces[det.name], det.residual_names,
                              f"{det.name} detector: selected residuals, {setting} band",
                              out / f"{det.name}_residuals.png")


def _case_recording(study: Study, detectors: Sequence[Detector],
                    bands: Mapping[str, Any], setting: str, fault: str | None, t_fault: float,
                    geometry: Geometry) -> Recording:
    """Simulate and judge run :data:`RUN` of one case (``fault`` None: fault-free); the
    recording's residual panels are the detectors', in their order."""
    ts = study.ts
    case = fault or "FaultFree"
    cell = simulate_cell(study, study.scenario("campaign"), fault,
                         t_fault if fault else None, [RUN])
    sim, n = cell.sim, int(cell.sim.n_valid[0])
    tel = sim.to_telemetry({})
    onset = Fault(fault, t_fault).onset_sample(ts) if fault else None
    t_onset = onset * ts if onset is not None else None
    panels, events = [], []
    if fault:
        events.append(Event(onset * ts, f"fault onset: {fault}", "WARN"))
    if sim.criterion[0] != "None":
        events.append(Event(float(sim.failure_time[0]),
                            f"failure criterion met: {sim.criterion[0]}", "CRITICAL"))
    for det in detectors:
        band = bands[det.name]
        ch = det.channels(tel)
        truth = det.faults.index(fault) if fault in det.faults else None
        o = judge(det, ch, band, onset, truth, ts, int(study.cfg["tuning"]["persistence"]),
                  Inputs(mode=tel.flight_mode()))
        panel = residual_panel(det.name, ch[0, :n], det.selected, det.residual_names,
                               det.bank.component_labels, band.lower, band.upper,
                               band.describe())
        panels.append(panel)
        events += fdi_events(det.name, det.faults, bool(o.false_alarm[0]),
                             int(o.first_alarm[0]), float(o.detection_time[0]),
                             int(o.decided[0]), float(o.isolation_time[0]), t_onset, ts)
    data = sim.data[0]
    return Recording(
        title=f"mexfdi {case} (run {RUN})", time=sim.time[:n], residuals=tuple(panels),
        telemetry=telemetry_groups(data, n), q_true=sim.q_true[0, :n],
        thruster_on=data[:n, signals.indices("thruster")], geometry=geometry,
        events=tuple(events),
        properties={"config_hash": study.config_hash, "case": case, "run": str(RUN),
                    "setting": setting},
    )
