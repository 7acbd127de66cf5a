"""Rerun recordings (``.rrd``): what one file shows, how it is logged and its blueprint.

A :class:`Recording` holds plain numpy arrays; :func:`write` logs them to a ``.rrd`` file in
batches (``send_columns``, one call per entity) on a ``time`` timeline (a duration, s), with a
blueprint (:mod:`mexfdi.files.recording_layout`) that opens on the whole run: each detector's
headline test on top (the statistic over its threshold, the diagnosis, the events marked), its
residuals in the tabs behind, the telemetry below and the 3D view and the event log beside
them. What a recording shows of a run is the stage's (:mod:`mexfdi.stages.recordings`).

Entity layout (one wide entity per signal group, several series each)::

    fdi/<detector>/ratio                     Scalars (samples, f)  statistic / threshold, per fault
    fdi/<detector>/ratio/threshold           Scalars (2, 1)        the threshold, 1
    fdi/<detector>/ratio/events/<kind>       Scalars (e, 1)        the detector's events, at 1
    fdi/<detector>/statistic                 Scalars (samples, f)  the statistic g per fault
    fdi/<detector>/statistic/threshold       Scalars (samples, f)  its scheduled threshold h
    fdi/<detector>/diagnosis                 Scalars (samples, f)  a lane per fault, up if decided
    markers/<kind>                           Scalars (e, 1)        run events (onset, failure), at 1
    residuals/<detector>/selected            Scalars (samples, s)  selected directional residuals
    residuals/<detector>/selected/threshold  Scalars (2, s)        their one-sided thresholds
    residuals/<detector>/signed              Scalars (samples, k)  signed residual components
    residuals/<detector>/signed/upper        Scalars (2, k)        two-sided band, upper bound
    residuals/<detector>/signed/lower        Scalars (2, k)        two-sided band, lower bound
    telemetry/<group>                        Scalars (samples, m)  gyro, quaternion, thruster, …
    events                                   TextLog               every event, its time and text
    world/spacecraft                         Transform3D           true attitude (body → inertial)
    world/spacecraft/{bus,wings,thrusters}   Boxes3D, Points3D, Arrows3D in the body frame

Constant series (bands, the ratio's threshold) have two rows: the first and the last time.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi import signals
from mexfdi.fileio import atomic_path
from mexfdi.files.recording_layout import TIMELINE, blueprint

Arr = NDArray[np.float64]

#: Telemetry groups a recording shows, in panel order.
TELEMETRY_GROUPS = ("gyro", "quaternion", "thruster", "disturbance", "attitude")
APPLICATION_ID = "mexfdi"
_PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
], dtype=np.uint8)
#: Thresholds: light grey and thicker than the series, readable on the viewer's dark and
#: light themes and in no series' palette colour.
THRESHOLD_COLOR = (200, 200, 200)
THRESHOLD_WIDTH = 3.0
SERIES_WIDTH = 1.5
#: Colours of a thruster in the 3D view, valve open / closed (RGB).
THRUSTER_ON = (230, 40, 40)
THRUSTER_OFF = (90, 90, 90)
#: The ratio view's y range stops at this many thresholds (module notes of HeadlinePanel).
RATIO_CAP = 5.0
#: Marker shape and colour of each event kind on the plots.
MARKERS = {
    "onset": ("Diamond", (255, 160, 0)),
    "alarm": ("Up", (255, 230, 0)),
    "false_alarm": ("Down", (255, 80, 200)),
    "detection": ("Cross", (255, 40, 40)),
    "isolation": ("Circle", (40, 220, 90)),
    "decision": ("Square", (160, 120, 255)),
    "failure": ("Asterisk", (255, 255, 255)),
}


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
    """Residuals of one detector with a band of one setting.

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
    setting : str
        The band's setting name.
    """

    detector: str
    selected: SignalGroup
    threshold: Arr
    signed: SignalGroup
    lower: Arr
    upper: Arr
    band_text: str = ""
    setting: str = ""


@dataclass(frozen=True)
class HeadlinePanel:
    """A detector's headline test on one run: its statistic against its scheduled
    threshold, and its diagnosis.

    The view draws the ratio statistic / threshold against the line 1: the schedule moves
    the threshold with the flight mode and the time in it, and the faults' thresholds differ
    in size, so the ratio puts every crossing on one line, the fault-free margin and the
    alarm read on one axis, and a threshold never shrinks to zero under a fault's growth.
    The y range stops at :data:`RATIO_CAP` thresholds (the viewer zooms out to the rest): a
    fault that drives the statistic to a hundred thresholds would flatten the fault-free
    part otherwise. The statistic and threshold themselves, in the test's units, are the
    tab behind.

    Attributes
    ----------
    detector, setting : str
    names : tuple of str, length f
        Series names: the faults of a fault test, the selected residuals of a band.
    statistic, threshold : ndarray, shape (samples, f)
        The test's statistic and its threshold at each sample (threshold > 0).
    faults : tuple of str
        The detector's faults, the rows ``diagnosis`` names.
    diagnosis : ndarray of int64, shape (samples,), optional
        The decided fault at each sample (a row of ``faults``, −1 none); None where the
        setting's decision is not traced per sample.
    text : str
        The setting's sentence.
    """

    detector: str
    setting: str
    names: tuple[str, ...]
    statistic: Arr
    threshold: Arr
    faults: tuple[str, ...]
    diagnosis: NDArray[np.int64] | None = None
    text: str = ""

    def __post_init__(self) -> None:
        g, h = np.asarray(self.statistic, float), np.asarray(self.threshold, float)
        if g.ndim != 2 or g.shape != h.shape or g.shape[1] != len(self.names):
            raise ValueError(f"{self.detector}: statistic {g.shape}, threshold {h.shape} for "
                             f"{len(self.names)} series")
        if self.diagnosis is not None and np.shape(self.diagnosis) != (g.shape[0],):
            raise ValueError(f"{self.detector}: diagnosis of shape {np.shape(self.diagnosis)}")
        object.__setattr__(self, "statistic", g)
        object.__setattr__(self, "threshold", h)

    @property
    def ratio(self) -> Arr:
        """Statistic / threshold, (samples, f): alarms above 1."""
        return self.statistic / self.threshold

    def ratio_range(self) -> tuple[float, float]:
        """The ratio view's y range: the data's, the line 1 inside, at most
        :data:`RATIO_CAP` above and one threshold below 0."""
        r = self.ratio[np.isfinite(self.ratio)]
        lo = float(min(0.0, max(r.min(), -1.0))) if r.size else 0.0
        hi = float(min(max(r.max(), 1.5), RATIO_CAP)) if r.size else 1.5
        return lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)

    def lanes(self) -> Arr:
        """The diagnosis as one lane per fault, (samples, faults): fault ``j``'s lane is at
        ``j`` and rises to ``j + 0.8`` while ``j`` is the decision."""
        d = np.asarray(self.diagnosis)
        j = np.arange(len(self.faults))
        return j + 0.8 * (d[:, None] == j)


@dataclass(frozen=True)
class Event:
    """A point event on the timeline.

    Attributes
    ----------
    time_s : float
        s from the start of the run, never after the data's last sample.
    text : str
    level : str
        A Rerun ``TextLogLevel``: ``INFO``, ``WARN``, ``ERROR``, ``CRITICAL``.
    kind : str
        A key of :data:`MARKERS`, the marker drawn at ``time_s``.
    detector : str, optional
        The detector whose headline view marks it; None for a run's event (onset, failure),
        which every headline view marks.
    """

    time_s: float
    text: str
    level: str = "INFO"
    kind: str = "decision"
    detector: str | None = None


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
    headline : tuple of HeadlinePanel
        One per detector, the detectors' order.
    residuals : tuple of ResidualPanel
        One per detector, the same order.
    telemetry : tuple of SignalGroup
        Each (samples, m).
    q_true : ndarray, shape (samples, 4)
        True attitude quaternion, scalar first, body → inertial.
    thruster_on : ndarray, shape (samples, 8)
        1 where the valve is driven open (the thrusters turn red in the 3D view).
    geometry : Geometry
    events : tuple of Event
    properties : mapping of str to mapping of str to str
        Recording properties by group (``mexfdi``: config hash, case, run; one group per
        detector: its campaign outcome row).
    """

    title: str
    time: Arr
    headline: tuple[HeadlinePanel, ...]
    residuals: tuple[ResidualPanel, ...]
    telemetry: tuple[SignalGroup, ...]
    q_true: Arr
    thruster_on: Arr
    geometry: Geometry
    events: tuple[Event, ...] = ()
    properties: Mapping[str, Mapping[str, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = np.asarray(self.time).shape[0]
        groups = [*self.telemetry] + [g for p in self.residuals for g in (p.selected, p.signed)]
        for g in groups:
            if g.values.shape[0] != n:
                raise ValueError(f"{g.entity}: {g.values.shape[0]} samples, time has {n}")
        for p in self.headline:
            if p.statistic.shape[0] != n:
                raise ValueError(f"{p.detector}: headline of {p.statistic.shape[0]} samples, "
                                 f"time has {n}")
        for name, a, width in (("q_true", self.q_true, 4), ("thruster_on", self.thruster_on, 8)):
            if np.shape(a) != (n, width):
                raise ValueError(f"{name}: shape {np.shape(a)}, expected ({n}, {width})")
        end = float(self.time[-1]) if n else 0.0
        for e in self.events:
            if not 0.0 <= e.time_s <= end + 1e-9:
                raise ValueError(f"event {e.text!r} at {e.time_s} s: outside the data "
                                 f"(0 to {end} s)")
            if e.kind not in MARKERS:
                raise ValueError(f"event {e.text!r}: kind {e.kind!r} not one of {list(MARKERS)}")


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
    setting: str = "",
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
    band_text, setting : str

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
        setting,
    )


def _colors(m: int) -> NDArray[np.uint8]:
    return _PALETTE[np.arange(m) % len(_PALETTE)]


def _grey(m: int) -> NDArray[np.uint8]:
    return np.tile(np.array(THRESHOLD_COLOR, np.uint8), (m, 1))


def _series(stream: Any, t: NDArray[np.timedelta64], g: SignalGroup,
            width: float = SERIES_WIDTH, colors: NDArray[np.uint8] | None = None) -> None:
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


def headline_groups(h: HeadlinePanel) -> dict[str, SignalGroup]:
    """The series of a headline panel by role: ``ratio``, ``one`` (the ratio's threshold,
    two rows), ``statistic``, ``threshold`` and, with a diagnosis, ``diagnosis``."""
    base = f"fdi/{h.detector}"
    out = {
        "ratio": SignalGroup(f"{base}/ratio", h.ratio, h.names),
        "one": SignalGroup(f"{base}/ratio/threshold", np.ones((2, 1)), ("threshold",)),
        "statistic": SignalGroup(f"{base}/statistic", h.statistic, h.names),
        "threshold": SignalGroup(f"{base}/statistic/threshold", h.threshold,
                                 tuple(f"{n} threshold" for n in h.names)),
    }
    if h.diagnosis is not None:
        out["diagnosis"] = SignalGroup(f"{base}/diagnosis", h.lanes(), h.faults)
    return out


def marker_entity(e: Event) -> str:
    """Where an event's marker is logged: under its detector's ratio view, or with the run's
    markers that every ratio view shows."""
    return f"markers/{e.kind}" if e.detector is None else f"fdi/{e.detector}/ratio/events/{e.kind}"


def _markers(stream: Any, events: Sequence[Event]) -> None:
    import rerun as rr

    by: dict[str, list[Event]] = {}
    for e in events:
        by.setdefault(marker_entity(e), []).append(e)
    for entity, evs in by.items():
        kind = evs[0].kind
        shape, color = MARKERS[kind]
        stream.log(entity, rr.SeriesPoints(names=[kind.replace("_", " ")], markers=[shape],
                                           colors=[color], marker_sizes=[6.0]), static=True)
        stream.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=time_index(
            np.array([e.time_s for e in evs])))], columns=rr.Scalars.columns(
            scalars=np.ones((len(evs), 1))))


def log_recording(stream: Any, rec: Recording) -> None:
    """Log every entity of ``rec`` to a Rerun ``RecordingStream`` (batched, ``send_columns``)."""
    import rerun as rr

    t = time_index(rec.time)
    ends = time_index(np.array([rec.time[0], rec.time[-1]]) if len(rec.time) else np.zeros(2))
    for h in rec.headline:
        g = headline_groups(h)
        _series(stream, t, g["ratio"])
        _series(stream, ends, g["one"], THRESHOLD_WIDTH, _grey(1))
        _series(stream, t, g["statistic"])
        _series(stream, t, g["threshold"], THRESHOLD_WIDTH, _grey(len(h.names)))
        if "diagnosis" in g:
            _series(stream, t, g["diagnosis"], 2.5)
    for p in rec.residuals:
        _series(stream, t, p.selected)
        _series(stream, t, p.signed)
        th, up, lo = band_groups(p)
        _series(stream, ends, th, THRESHOLD_WIDTH, _grey(len(p.selected.names)))
        _series(stream, ends, up, THRESHOLD_WIDTH, _grey(len(p.signed.names)))
        _series(stream, ends, lo, THRESHOLD_WIDTH, _grey(len(p.signed.names)))
    for g in rec.telemetry:
        _series(stream, t, g)
    if rec.events:
        ev = sorted(rec.events, key=lambda e: e.time_s)
        stream.send_columns("events", indexes=[rr.TimeColumn(TIMELINE, duration=time_index(
            np.array([e.time_s for e in ev])))], columns=rr.TextLog.columns(
            text=[e.text for e in ev], level=[e.level for e in ev]))
        _markers(stream, ev)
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
        for group, values in rec.properties.items():
            stream.send_property(group, rr.AnyValues(**{k: str(v) for k, v in values.items()}))
        log_recording(stream, rec)
        stream.flush()
        stream.disconnect()
        del stream
