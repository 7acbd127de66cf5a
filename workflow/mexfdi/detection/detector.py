"""The run-time FDI chain shared by the design, tuning and Monte-Carlo stages.

telemetry → residual bank → *directional* residuals → a threshold setting (a ``th`` or ``σ``
band, CUSUM, χ², the adaptive threshold, the matched test) → alarms → detection and
isolation decisions, per run.

Directional residuals: each signed residual component ``r_i`` is split into ``r_i⁺ = r_i``
and ``r_i⁻ = −r_i``, each with a one-sided band (``r_i⁺`` alarms above the upper bound,
``r_i⁻`` below the lower one). A stuck-open and a stuck-closed thruster push the residual in
opposite directions, so the direction of the excursion is the symptom that tells them apart;
the two-sided band of the lecture is the union of the two.

Isolation uses a symptom memory: the alarm pattern at sample ``t`` is the OR of each
residual's alarms over the last ``window`` samples, so a residual that fired and came back
within its threshold still counts; the decision is the signature row nearest to that pattern
(:func:`mexfdi.detection.isolation.isolate_signature`). The decided fault of a run is its last
decision
that names a fault; the isolation time is the time from the onset after which the decision is
the true fault until the end of the run.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mexfdi.detection import evaluation as ev
from mexfdi.detection import isolation as iso
from mexfdi.detection.adaptive import AdaptiveThreshold, activity
from mexfdi.detection.fault_cusum import FaultCusum
from mexfdi.detection.matched import Matched
from mexfdi.detection.statistical import Chi2, Cusum
from mexfdi.errors import DetectorError
from mexfdi.fileio import write_text
from mexfdi.residuals.bankfile import load_bank
from mexfdi.residuals.generation import Checkpoints, residual_checkpoints, residuals
from mexfdi.residuals.observer import ResidualBank
from mexfdi.spacecraft.faults import Fault, FaultError

Arr = NDArray[np.float64]


def directional(r: Arr) -> Arr:
    """``[r, −r]`` along the last axis: (runs, samples, k) → (runs, samples, 2k)."""
    return np.concatenate((r, -r), axis=-1)


def components(channels: Arr) -> Arr:
    """``r`` of the directional ``[r, −r]``: (runs, samples, 2k) → (runs, samples, k), a view
    (the inverse of :func:`directional`)."""
    return channels[..., : channels.shape[-1] // 2]


def directional_labels(labels: Sequence[str]) -> tuple[str, ...]:
    """``r1 … rk`` → ``r1+ … rk+ r1− … rk−`` (the order of :func:`directional`)."""
    return tuple(f"{x}+" for x in labels) + tuple(f"{x}−" for x in labels)


def directional_band(band: ev.Band) -> ev.Band:
    """One-sided bands of the directional residuals: upper ``[upper, −lower]``, lower −∞."""
    upper = np.concatenate((band.upper, -band.lower))
    return ev.Band(np.full(upper.size, -np.inf), upper, band.kind, band.parameter)


@dataclass(frozen=True)
class Detector:
    """A residual bank with its selected directional residuals and their signature.

    Attributes
    ----------
    name : str
        ``thruster`` or ``gyro`` (one detector per fault family, as in the lecture's tables).
    bank : ResidualBank
    faults : tuple of str
        Rows of ``signature``.
    selected : tuple of int
        Indices into the directional residuals of the bank.
    signature : ndarray of int8, shape (faults, len(selected))
    residual_names : tuple of str
        Names of the selected directional residuals.
    window : int
        Samples of symptom memory.
    burn_in : int
        Samples ignored at the start of a run (observer transient).
    isolation : {"signature", "voting"}
        Signature matching on the symptom memory, or the lecture's voting scheme: the
        selected residual with the largest windowed ``Σ (r/threshold)²`` names the fault.
    """

    name: str
    bank: ResidualBank
    faults: tuple[str, ...]
    selected: tuple[int, ...]
    signature: NDArray[np.int8]
    residual_names: tuple[str, ...]
    window: int
    burn_in: int
    isolation: str = "signature"

    def __post_init__(self) -> None:
        if self.isolation not in iso.ISOLATION_METHODS:
            raise DetectorError(
                f"isolation: expected one of {iso.ISOLATION_METHODS}, got {self.isolation!r}"
            )

    @cached_property
    def signature_table(self) -> NDArray[np.int64] | None:
        """The decision of signature isolation for every alarm pattern of the selected
        residuals (:func:`mexfdi.detection.isolation.signature_table`), None under voting or beyond
        the table's residuals; built once, since every setting of every cell reads it."""
        return iso.signature_table(self.signature) if self.isolation == "signature" else None

    def voting_map(self) -> NDArray[np.int64]:
        """Fault decided when selected residual ``j`` wins the vote: the most specific fault
        whose signature has residual ``j`` (fewest other symptoms), −1 if none has it."""
        sig = self.signature.astype(np.int64)
        weight = np.where(sig == 1, sig.sum(axis=1, keepdims=True), np.iinfo(np.int64).max)
        return np.where(sig.any(axis=0), np.argmin(weight, axis=0), -1).astype(np.int64)

    def channels(self, data: Any, columns: Sequence[str] | None = None, n_valid: Any = None) -> Arr:
        """All directional residuals, (runs, samples, 2·components)."""
        return residuals(self.bank, data, columns, n_valid, directional=True)

    def channel_checkpoints(self, data: Any, save_at: Sequence[int]) -> Checkpoints:
        """:meth:`channels` of fault-free telemetry, the observers' states saved before the
        samples ``save_at`` (:func:`mexfdi.residuals.generation.residual_checkpoints`)."""
        return residual_checkpoints(self.bank, data, save_at, directional=True)

    def activity(self, data: Any, window: int) -> Arr:
        """Input activity of the bank's inputs over ``window`` samples, (runs, samples).

        ``data`` is a :class:`mexfdi.telemetry.Telemetry`; see
        :func:`mexfdi.detection.adaptive.activity`.
        """
        from mexfdi import signals

        cols = [signals.index(c) for c in self.bank.observers[0].inputs]
        return activity(data.data[..., cols], window)

    def save(self, path: str | os.PathLike[str], bank_path: str) -> None:
        """Write the detector description as JSON (the bank is its own ``.npz``)."""
        doc = {
            "format": "mexfdi.detector/1",
            "name": self.name,
            "bank": bank_path,
            "faults": list(self.faults),
            "selected": list(self.selected),
            "signature": self.signature.tolist(),
            "residual_names": list(self.residual_names),
            "window": self.window,
            "burn_in": self.burn_in,
            "isolation": self.isolation,
        }
        write_text(path, json.dumps(doc, indent=1))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Detector:
        """Read a detector JSON and its bank (path relative to the JSON's folder or absolute).

        Raises
        ------
        DetectorError
            Unreadable file, a field missing or of the wrong type, an unknown or repeated
            fault name, ``selected`` outside the bank's directional residuals, ``window`` < 1,
            ``burn_in`` < 0, a signature not of 0/1 of shape (faults, selected); the message
            names the file, the field and the value. The bank's own errors
            (:class:`~mexfdi.residuals.bankfile.ResidualFileError`) pass through.
        """
        doc = _read_detector_file(path)
        where = f"{path}: field"
        if not isinstance(doc["name"], str) or not doc["name"]:
            raise DetectorError(f"{where} 'name' is {doc['name']!r}, expected a non-empty string")
        if not isinstance(doc["bank"], str):
            raise DetectorError(f"{where} 'bank' is {doc['bank']!r}, expected a file name")
        faults = doc["faults"]
        if not (isinstance(faults, list) and faults and all(isinstance(f, str) for f in faults)):
            raise DetectorError(f"{where} 'faults' is {repr(faults)[:60]}, expected fault names")
        for f in faults:
            try:
                Fault(f, 0.0)
            except FaultError as exc:
                raise DetectorError(f"{where} 'faults': {exc}") from exc
        if len(set(faults)) != len(faults):
            raise DetectorError(f"{where} 'faults' repeats a fault: {faults}")
        bank_path = Path(doc["bank"])
        if not bank_path.is_absolute():
            bank_path = Path(path).parent / bank_path
        bank = load_bank(bank_path)
        selected = _ints(where, "selected", doc["selected"], 0, 2 * bank.n_components)
        window = _ints(where, "window", doc["window"], 1)[0]
        burn_in = _ints(where, "burn_in", doc["burn_in"], 0)[0]
        if isinstance(doc["window"], list) or isinstance(doc["burn_in"], list):
            raise DetectorError(f"{where} 'window' and 'burn_in' must be single integers")
        names = doc["residual_names"]
        if not (isinstance(names, list) and len(names) == len(selected)
                and all(isinstance(x, str) for x in names)):
            raise DetectorError(f"{where} 'residual_names' is {repr(names)[:60]}, expected "
                                f"{len(selected)} names (one per selected residual)")
        sig = _signature(where, doc["signature"], (len(faults), len(selected)))
        isolation = doc.get("isolation", "signature")
        if isolation not in iso.ISOLATION_METHODS:
            raise DetectorError(f"{where} 'isolation' is {isolation!r}, expected one of "
                                f"{iso.ISOLATION_METHODS}")
        return cls(doc["name"], bank, tuple(faults), tuple(selected), sig, tuple(names),
                   window, burn_in, isolation)


def _read_detector_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A detector file's object, with every required field present and its format checked."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DetectorError(f"{path}: cannot read detector file: {exc}") from exc
    if not isinstance(doc, dict):
        raise DetectorError(f"{path}: expected a JSON object, got {str(doc)[:60]!r}")
    for key in ("format", "name", "bank", "faults", "selected", "signature", "window",
                "burn_in", "residual_names"):
        if key not in doc:
            raise DetectorError(f"{path}: field {key!r} is missing")
    if doc["format"] != "mexfdi.detector/1":
        raise DetectorError(f"{path}: field 'format' is {doc['format']!r}")
    return doc


def _ints(where: str, key: str, v: Any, lo: int, hi: int | None = None) -> list[int]:
    """Field ``key`` of value ``v``: an integer or a list of integers in ``[lo, hi)``, as a
    list."""
    items = v if isinstance(v, list) else [v]
    if not items or not all(
        isinstance(x, int) and not isinstance(x, bool) and x >= lo
        and (hi is None or x < hi) for x in items
    ):
        rng = f"{lo}..{hi - 1}" if hi is not None else f">= {lo}"
        raise DetectorError(f"{where} {key!r} is {repr(v)[:60]}, expected integers {rng}")
    return items


def _signature(where: str, raw: Any, shape: tuple[int, int]) -> NDArray[np.int8]:
    """The ``signature`` field: rows of 0/1, shape (faults, selected residuals)."""
    if not (isinstance(raw, list) and all(isinstance(r, list) and all(
            x in (0, 1) and not isinstance(x, float) for x in r) for r in raw)):
        raise DetectorError(f"{where} 'signature' is {repr(raw)[:60]}, expected rows of 0/1")
    try:
        sig = np.asarray(raw, dtype=np.int8)
    except ValueError as exc:
        raise DetectorError(f"{where} 'signature': rows of unequal length ({exc})") from exc
    if sig.shape != shape:
        raise DetectorError(f"{where} 'signature' has shape {sig.shape}, expected {shape}")
    return sig


def load_configured(cfg: Mapping[str, Any], path: str | os.PathLike[str]) -> Detector:
    """A detector file, checked against the config's detector of the same name (its faults,
    so no campaign fault is silently left unjudged).

    Raises
    ------
    DetectorError
        :meth:`Detector.load`'s, a name not among ``design.detectors``, or faults other than
        the config's detector's.
    """
    det = Detector.load(path)
    specs = {d["name"]: d for d in cfg["design"]["detectors"]}
    if det.name not in specs:
        raise DetectorError(f"{path}: field 'name' is {det.name!r}, not a detector of the config "
                            f"({', '.join(specs)})")
    want = tuple(specs[det.name]["faults"])
    if det.faults != want:
        raise DetectorError(f"{path}: field 'faults' is {list(det.faults)}, the config's "
                            f"design.detectors {det.name!r} has {list(want)}")
    return det


@dataclass(frozen=True)
class Outcome:
    """Per-run outcome of one (fault case, threshold setting).

    All arrays have shape (runs,). Times in s; NaN where undefined.
    """

    false_alarm: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    detection_time: Arr
    decided: NDArray[np.int64]
    isolation_time: Arr
    first_alarm: NDArray[np.int64]


Setting = ev.Band | Cusum | Chi2 | AdaptiveThreshold | Matched | FaultCusum


def channel_alarms(
    setting: Setting, channels: Arr, activity: Arr | None = None,
    selected: Sequence[int] | None = None, picked: Arr | None = None,
) -> NDArray[np.bool_]:
    """Alarms of the directional residuals under one setting.

    Parameters
    ----------
    setting : Band, Cusum, Chi2 or AdaptiveThreshold
        A fixed band on the components (made one-sided per direction), a two-sided CUSUM per
        component (its two sides are the two directions), the χ² test of the whitened
        residual vector (symptoms: the components beyond 1σ in their direction while it
        alarms), or the activity-adaptive threshold.
    channels : ndarray, shape (runs, samples, 2k)
        Directional residuals ``[r, −r]``.
    activity : ndarray, shape (runs, samples), optional
        Input activity, needed by the adaptive threshold.
    selected : sequence of int, optional
        The directional residuals wanted (default all): the alarms' last axis. A threshold
        per residual and the CUSUM are evaluated on these alone; the χ² test reads every
        component.
    picked : ndarray, shape (runs, samples, len(selected)), optional
        ``channels[..., selected]``, when the caller has it (a cell judged under many
        settings copies it once instead of once per setting).
    """
    sel = list(range(channels.shape[-1])) if selected is None else list(selected)
    k = channels.shape[-1] // 2
    if isinstance(setting, ev.Band):
        db = directional_band(setting)
        return ev.outside(channels[..., sel] if picked is None else picked, db.lower[sel],
                          db.upper[sel])
    if isinstance(setting, Cusum | Chi2):
        return setting.alarms(components(channels), sel)
    if activity is None:
        # The message's "band" is the adaptive threshold (its wording is kept).
        raise DetectorError("adaptive band: the input activity is needed")
    # The bounds of the selected directions only: r_i⁺ below hi_i, r_i⁻ below −lo_i.
    comps = [i % k for i in sel]
    lo, hi = setting.bounds(activity, comps)
    up = np.array([i < k for i in sel])
    upper = np.where(up, hi, -lo)
    return ev.outside(channels[..., sel] if picked is None else picked, -np.inf, upper)


def latch(decisions: NDArray[np.int64], isolation: int, release: int) -> NDArray[np.int64]:
    """Per-sample decisions latched per alarm episode, (runs, samples).

    An episode starts at an alarm and ends once no fault has alarmed for ``release``
    samples. Its decision is the fault named most often in its first ``isolation`` samples
    (ties to the first fault), held until the next episode starts: the closed loop reacts to
    a fault (the controller leans on other thrusters, the observer re-converges) and turns
    the residual away from the fault's own direction within seconds, so the first seconds are
    the evidence; and a false alarm that has cleared does not decide for a fault that comes
    later.

    Parameters
    ----------
    decisions : ndarray of int64, shape (runs, samples)
        The fault of each sample, −1 where none alarms.
    isolation, release : int
        Samples (≥ 1).
    """
    out = decisions.copy()
    n = out.shape[1]
    for r in range(out.shape[0]):
        on = np.flatnonzero(decisions[r] >= 0)
        if not on.size:
            continue
        starts = on[np.concatenate(([True], np.diff(on) > release))]
        ends = np.append(starts[1:], n)
        for a, nxt in zip(starts, ends, strict=True):
            b = min(a + isolation, nxt)
            named = decisions[r, a:b]
            out[r, b:nxt] = int(np.argmax(np.bincount(named[named >= 0])))
    return out


def _test_decisions(
    det: Detector, test: Matched | FaultCusum, channels: Arr, persistence: int,
    mode: NDArray[np.int64] | None, data: Arr | None, ts: float, statistic: Arr | None = None,
) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Per-fault alarms (runs, samples, faults) and per-sample decisions of a test with one
    statistic per fault (the matched test, the actuator-fault CUSUM).

    The tests read every residual component; the decision is the alarming fault of the best
    score (the matched test's: the direction nearest to the weighted residual vector; the
    CUSUM's: the largest log-likelihood ratio), −1 where none alarms, latched per alarm
    episode (:func:`latch`, the release ``det.window``). ``statistic``: the actuator-fault
    CUSUM's statistics of these runs where the caller has them (resumed at the onset).
    """
    if test.faults != det.faults:
        raise DetectorError(
            f"{test.kind} test: faults {list(test.faults)} are not the detector's "
            f"{list(det.faults)}"
        )
    r = components(channels)
    if isinstance(test, Matched):
        g, score = test.test(r)
    elif statistic is not None:
        g = score = statistic
    else:
        if data is None or mode is None:
            raise DetectorError("fault cusum: the telemetry and the flight mode are needed "
                                "(the commanded on-times drive the signatures)")
        g = score = test.statistics(det.bank, r, data, mode, ts)
    alarms = ev.persistent(g > test.thresholds(mode, g.shape[:2]), persistence)
    alarms[:, : det.burn_in] = False
    decisions = _best_alarming(alarms, np.asarray(score, dtype=np.float64))
    return alarms, latch(decisions, test.isolation, det.window)


@njit(cache=True)
def _best_alarming(alarms, score):  # pragma: no cover - compiled
    # Per sample: np.argmax over the faults of the scores with the quiet faults' at −inf,
    # −1 where no fault alarms; numpy's argmax rule (a value not <= the maximum so far takes
    # over, and the first NaN ends the scan). One pass instead of the masked scores, argmax
    # and any over a short last axis, array by array.
    runs, n, f = alarms.shape
    out = np.full((runs, n), -1, dtype=np.int64)
    for r in range(runs):
        for t in range(n):
            hit = False
            for j in range(f):
                if alarms[r, t, j]:
                    hit = True
                    break
            if not hit:
                continue
            best = 0
            top = score[r, t, 0] if alarms[r, t, 0] else -np.inf
            if top == top:
                for j in range(1, f):
                    v = score[r, t, j] if alarms[r, t, j] else -np.inf
                    if not v <= top:
                        best, top = j, v
                        if top != top:
                            break
            out[r, t] = best
    return out


def _signature_outcome(
    raw: NDArray[np.bool_], valid: NDArray[np.bool_], table: NDArray[np.int64], det: Detector,
    onset: int | None, truth: int | None, ts: float, persistence: int,
) -> Outcome:
    """:func:`judge`'s outcome under signature isolation, from the alarms of the selected
    residuals before persistence ``raw`` (runs, samples, selected) and the valid samples
    ``valid`` (runs, samples), in one compiled pass per run (:func:`_signature_pass`); the
    same numbers as persistence, burn-in, symptom memory, :func:`mexfdi.detection.isolation.
    isolate_signature` and the outcome read from them array by array (tested against that
    chain)."""
    if persistence < 1:
        raise ev.EvaluationError(f"persistence: must be >= 1, got {persistence!r}")
    # ``raw`` in its own layout: the alarms of residuals picked by a fancy index are
    # residual-major, and the pass reads them as k sequential streams.
    first, after, decided, last_wrong = _signature_pass(
        np.asarray(raw, dtype=np.bool_), np.ascontiguousarray(valid), table,
        int(persistence), int(det.burn_in), int(det.window),
        -1 if onset is None else int(onset), -1 if truth is None else int(truth))
    return _read_outcome(first, after, decided, last_wrong, onset, truth, ts)


@njit(cache=True)
def _signature_pass(raw, valid, table, persistence, burn_in, window, onset,
                    truth):  # pragma: no cover - compiled
    # Per run, sample by sample: a residual alarms once it has been outside for
    # `persistence` samples (and not in the burn-in); its symptom is an alarm within the
    # last `window` samples; the decision is the table's for the symptom pattern, read on
    # valid samples only. Running counts and a ring buffer of the window instead of the
    # (runs, samples, k) arrays of the numpy chain. Returns per run: the first alarm, the
    # first after the onset sample (-1: none), the fault decided at the last sample that
    # names one, and the last sample after the onset whose decision is not `truth` (onset
    # where none).
    runs, n, k = raw.shape
    first, after = np.empty(runs, dtype=np.int64), np.empty(runs, dtype=np.int64)
    decided, last_wrong = np.empty(runs, dtype=np.int64), np.empty(runs, dtype=np.int64)
    held = np.zeros(k, dtype=np.int64)  # samples outside within the persistence window
    memory = np.zeros(k, dtype=np.int64)  # alarms within the symptom window
    ring = np.zeros((window, k), dtype=np.bool_)
    for r in range(runs):
        first_r = after_r = decided_r = -1
        wrong_r = onset
        held[:] = 0
        memory[:] = 0
        ring[:, :] = False
        busy = 0  # Σ held + Σ memory: 0 when no residual is outside or remembered
        for t in range(n):
            # Quiet sample: nothing outside now, in the persistence window (so the sample
            # leaving it is not outside either) or in the memory (so the ring is all False):
            # every count stays as it is and the symptom pattern is empty.
            quiet = busy == 0
            if quiet:
                for j in range(k):
                    if raw[r, t, j]:
                        quiet = False
                        break
            code = 0
            alarmed = False
            if not quiet:
                slot = t % window
                for j in range(k):
                    step = np.int64(raw[r, t, j])
                    if t >= persistence:
                        step -= raw[r, t - persistence, j]
                    held[j] += step
                    on = held[j] >= persistence and t >= burn_in
                    change = np.int64(on) - ring[slot, j]  # the alarm of t - window leaves
                    memory[j] += change
                    ring[slot, j] = on
                    busy += step + change
                    if memory[j] > 0:
                        code |= 1 << j
                    alarmed = alarmed or on
            if valid[r, t]:
                first_r, after_r, decided_r, wrong_r = _read_sample(
                    t, alarmed, table[code], onset, truth, first_r, after_r, decided_r, wrong_r)
        first[r], after[r], decided[r], last_wrong[r] = first_r, after_r, decided_r, wrong_r
    return first, after, decided, last_wrong


@njit(cache=True, inline="always")
def _read_sample(t, alarmed, d, onset, truth, first, after, decided,
                 last_wrong):  # pragma: no cover - compiled
    # Valid sample t read into a run's outcome so far (alarmed, decision d); scalars, since
    # numba counts a reference per array passed to an inlined helper, per call. The onset
    # sample holds pre-fault data (ev.detect): no detection, no wrong decision there.
    if alarmed:
        if first < 0:
            first = t
        if onset >= 0 and t > onset and after < 0:
            after = t
    if d >= 0:
        decided = d
    if onset >= 0 and truth >= 0 and t > onset and d != truth:
        last_wrong = t
    return first, after, decided, last_wrong


def judge(
    det: Detector,
    channels: Arr,
    setting: Setting,
    onset: int | None,
    truth: int | None,
    ts: float,
    persistence: int = 1,
    activity: Arr | None = None,
    mode: NDArray[np.int64] | None = None,
    data: Arr | None = None,
    picked: Arr | None = None,
    valid: NDArray[np.bool_] | None = None,
    statistic: Arr | None = None,
) -> Outcome:
    """Alarms, detection and isolation for one fault case.

    Parameters
    ----------
    det : Detector
    channels : ndarray, shape (runs, samples, 2·components)
        From :meth:`Detector.channels`.
    setting : Band, Cusum, Chi2, AdaptiveThreshold, Matched or FaultCusum
        The threshold setting (see :func:`channel_alarms`); its alarms are restricted to the
        selected directional residuals, except a matched test's and an actuator-fault
        CUSUM's, which test every component along each fault's signature and decide the
        fault themselves.
    onset : int or None
        Onset sample; None for fault-free runs.
    truth : int or None
        Row of the true fault in ``det.faults``.
    ts : float
    persistence : int
        Consecutive samples outside before an alarm.
    activity : ndarray, shape (runs, samples), optional
        Input activity, for an adaptive threshold.
    mode : ndarray of int, shape (runs, samples), optional
        Flight mode (:meth:`mexfdi.telemetry.Telemetry.flight_mode`), for a matched test
        whose thresholds are scheduled on it, and for an actuator-fault CUSUM.
    data : ndarray, shape (runs, samples, signals), optional
        The telemetry (catalogue order), for an actuator-fault CUSUM: the commanded
        on-times drive its signatures.
    picked : ndarray, shape (runs, samples, len(det.selected)), optional
        ``channels[..., det.selected]`` when the caller has it (:func:`channel_alarms`).
    valid : ndarray of bool, shape (runs, samples), optional
        ``~isnan(channels[..., 0])``, the samples read, when the caller has it (a strided
        pass over ``channels`` that every setting of a cell would repeat).
    statistic : ndarray, shape (runs, samples, faults), optional
        An actuator-fault CUSUM's statistics of these runs, when the caller has them
        (:meth:`mexfdi.detection.fault_cusum.FaultCusum.resumed`).

    Returns
    -------
    Outcome
    """
    if valid is None:
        valid = ~np.isnan(channels[..., 0])
    if isinstance(setting, Matched | FaultCusum):
        alarms, decisions = _test_decisions(det, setting, channels, persistence, mode, data,
                                            ts, statistic)
    else:
        sel = list(det.selected)
        r = channels[..., sel] if picked is None else picked
        raw = channel_alarms(setting, channels, activity, sel, r)
        table = det.signature_table
        if table is not None:
            return _signature_outcome(raw, valid, table, det, onset, truth, ts, persistence)
        alarms = ev.persistent(raw, persistence)
        alarms[:, : det.burn_in] = False
        if det.isolation == "voting":
            # Excursion beyond the threshold in threshold units, so residuals compare; other
            # settings vote on the residual itself where it alarms.
            if isinstance(setting, ev.Band):
                up = directional_band(setting).upper[sel]
                scale = np.where(np.isfinite(up) & (up != 0), np.abs(up), 1.0)
                excess = np.maximum(r / scale - 1.0, 0.0)
            else:
                excess = np.where(alarms, np.abs(r), 0.0)
            decisions = iso.isolate_voting(excess, det.window, det.voting_map(), alarms=alarms)
        else:
            # The symptom memory (module notes): a residual that fired within the window counts.
            memory = ev.trailing_count(alarms, det.window) > 0
            decisions = iso.isolate_signature(memory, det.signature)
    return _outcome(alarms, decisions, valid, onset, truth, ts)


def _outcome(
    alarms: NDArray[np.bool_], decisions: NDArray[np.int64], valid: NDArray[np.bool_],
    onset: int | None, truth: int | None, ts: float,
) -> Outcome:
    """A run's outcome from its per-sample alarms (runs, samples, k) and decisions (runs,
    samples), read on its valid samples ``valid`` (runs, samples) only.

    After a run stops (NaN residuals) the symptom memory and the tests' filters still hold
    evidence from before it, and a decision read there would depend on how long the other
    runs of the array last (the array ends with the longest), so on how the runs were
    batched.
    """
    first, after, decided, last_wrong = _outcome_pass(
        np.asarray(alarms, dtype=np.bool_), np.asarray(decisions, dtype=np.int64),
        np.asarray(valid, dtype=np.bool_), -1 if onset is None else int(onset),
        -1 if truth is None else int(truth))
    return _read_outcome(first, after, decided, last_wrong, onset, truth, ts)


def _read_outcome(
    first: NDArray[np.int64], after: NDArray[np.int64], decided: NDArray[np.int64],
    last_wrong: NDArray[np.int64], onset: int | None, truth: int | None, ts: float,
) -> Outcome:
    """The outcome from a pass's per-run readings (:func:`_signature_pass`,
    :func:`_outcome_pass`): the first alarm and the first after the onset, the last decision
    and the last wrong sample, each an array (runs,)."""
    # ev.detect's reading of the alarms: an alarm at or before the onset is a false one.
    d = ev.detection(first, None if onset is None else after, onset, ts)
    return Outcome(d.false_alarm, d.detected, d.detection_time, decided,
                   _isolation_time(decided, d.detected, last_wrong, onset, truth, ts),
                   d.first_alarm)


@njit(cache=True)
def _outcome_pass(alarms, decisions, valid, onset, truth):  # pragma: no cover - compiled
    # Per run, on its valid samples only (_read_sample): the first sample where any residual
    # alarms and the first after the onset sample (−1: none), the decision at the last
    # sample that names a fault (−1: none), and the last sample after the onset whose
    # decision is not `truth` (the onset where none; −1 for truth or onset: not judged).
    # One pass instead of the masked arrays and numpy's any and argmax over them.
    runs, n, k = alarms.shape
    first, after = np.empty(runs, dtype=np.int64), np.empty(runs, dtype=np.int64)
    decided, last_wrong = np.empty(runs, dtype=np.int64), np.empty(runs, dtype=np.int64)
    for r in range(runs):
        first_r = after_r = decided_r = -1
        wrong_r = onset
        for t in range(n):
            if not valid[r, t]:
                continue
            alarmed = False
            for j in range(k):
                if alarms[r, t, j]:
                    alarmed = True
                    break
            first_r, after_r, decided_r, wrong_r = _read_sample(
                t, alarmed, decisions[r, t], onset, truth, first_r, after_r, decided_r, wrong_r)
        first[r], after[r], decided[r], last_wrong[r] = first_r, after_r, decided_r, wrong_r
    return first, after, decided, last_wrong


def _isolation_time(
    decided: NDArray[np.int64], detected: NDArray[np.bool_], last_wrong: NDArray[np.int64],
    onset: int | None, truth: int | None, ts: float,
) -> Arr:
    """Per run, s: from the onset to the first sample after which the decision is the true
    fault until the end of the valid data (``last_wrong``: the last sample after the onset
    whose decision is not, the onset where none); NaN where the run is not detected, is
    decided otherwise, or is fault-free."""
    if onset is None or truth is None:
        return np.full(decided.shape[0], np.nan)
    ok = (decided == truth) & detected
    return np.where(ok, (last_wrong + 1 - onset) * ts, np.nan)
