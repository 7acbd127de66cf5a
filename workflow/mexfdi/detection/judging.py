"""Judging a detector's residuals under one threshold setting: alarms → detection and
isolation decisions → each run's outcome.

A channel setting (:class:`~mexfdi.detection.setting.ChannelSetting`) alarms per
directional residual, and the detector's isolation names the fault. Isolation uses a symptom
memory: the alarm pattern at sample ``t`` is the OR of each residual's alarms over the last
``window`` samples, so a residual that fired and came back within its threshold still counts;
the decision is the signature row nearest to that pattern
(:func:`mexfdi.detection.isolation.isolate_signature`). A fault test
(:class:`~mexfdi.detection.setting.FaultTest`) decides the fault itself, the alarming fault of
the best score, latched per alarm episode (:func:`latch`).

The decided fault of a run is its last decision that names a fault; the isolation time is the
time from the onset after which the decision is the true fault until the end of the run. Its
diagnosis set is the decided fault and any fault the telemetry cannot tell from it
(:mod:`mexfdi.detection.diagnosis`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mexfdi.detection import evaluation as ev
from mexfdi.detection import isolation as iso
from mexfdi.detection.detector import Detector
from mexfdi.detection.diagnosis import diagnosis_sets, singletons
from mexfdi.detection.directional import components
from mexfdi.detection.setting import ChannelSetting, FaultTest, Inputs
from mexfdi.errors import DetectorError

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Outcome:
    """Per-run outcome of one (fault case, threshold setting).

    All arrays have shape (runs,). Times in s; NaN where undefined. ``diagnosis``: the
    faults consistent with the evidence, a bit mask over the detector's faults
    (:mod:`mexfdi.detection.diagnosis`; the decided fault alone where the judging had no
    telemetry).
    """

    false_alarm: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    detection_time: Arr
    decided: NDArray[np.int64]
    isolation_time: Arr
    first_alarm: NDArray[np.int64]
    diagnosis: NDArray[np.int64]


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


def judge(
    det: Detector, channels: Arr, setting: ChannelSetting | FaultTest, onset: int | None,
    truth: int | None, ts: float, persistence: int = 1, inputs: Inputs | None = None,
) -> Outcome:
    """Alarms, detection and isolation for one fault case.

    Parameters
    ----------
    det : Detector
    channels : ndarray, shape (runs, samples, 2·components)
        From :meth:`Detector.channels`.
    setting : ChannelSetting or FaultTest
        A channel setting's alarms are those of the selected directional residuals; a fault
        test reads every component and decides the fault itself.
    onset : int or None
        Onset sample; None for fault-free runs.
    truth : int or None
        Row of the true fault in ``det.faults``.
    ts : float
    persistence : int
        Consecutive samples outside before an alarm.
    inputs : Inputs, optional
        What the setting reads besides the residuals (activity, flight mode, telemetry), and
        what a caller judging many settings on one cell computed once.

    Returns
    -------
    Outcome
    """
    inputs = Inputs() if inputs is None else inputs
    valid = ~np.isnan(channels[..., 0]) if inputs.valid is None else inputs.valid
    o = _judge(det, channels, setting, onset, truth, ts, persistence, inputs, valid)
    # The alarm the decision rests on: the first after the onset where there is one.
    start = np.where(o.detected, -1 if onset is None else onset
                     + np.round(np.nan_to_num(o.detection_time) / ts).astype(np.int64),
                     o.first_alarm)
    return replace(o, diagnosis=diagnosis_sets(det.faults, o.decided, start, inputs.data,
                                               valid, det.window))


def _judge(
    det: Detector, channels: Arr, setting: ChannelSetting | FaultTest, onset: int | None,
    truth: int | None, ts: float, persistence: int, inputs: Inputs, valid: NDArray[np.bool_],
) -> Outcome:
    """:func:`judge`'s outcome before its diagnosis sets."""
    if isinstance(setting, FaultTest):
        tr = fault_trace(det, setting, channels, persistence, inputs, ts)
        return _outcome(tr.alarms, tr.decisions, valid, onset, truth, ts)
    sel = list(det.selected)
    raw = setting.channel_alarms(channels, sel, inputs)
    table = det.signature_table
    if table is not None:
        return _signature_outcome(raw, valid, table, det, onset, truth, ts, persistence)
    alarms = ev.persistent(raw, persistence)
    alarms[:, : det.burn_in] = False
    if det.isolation == "voting":
        r = channels[..., sel] if inputs.picked is None else inputs.picked
        decisions = iso.isolate_voting(setting.vote_excess(r, alarms, sel), det.window,
                                       det.voting_map(), alarms=alarms)
    else:
        # The symptom memory (module notes): a residual that fired within the window counts.
        memory = ev.trailing_count(alarms, det.window) > 0
        decisions = iso.isolate_signature(memory, det.signature)
    return _outcome(alarms, decisions, valid, onset, truth, ts)


@dataclass(frozen=True)
class FaultTrace:
    """A fault test's per-sample chain on a batch of runs, the arrays :func:`judge` reads
    its outcome from (the recordings draw them).

    Attributes
    ----------
    statistic : ndarray, shape (runs, samples, faults)
        ``g``, the test's statistic per fault.
    threshold : ndarray, shape (runs, samples, faults)
        Its scheduled threshold along the runs' flight modes.
    alarms : ndarray of bool, shape (runs, samples, faults)
        ``g > threshold`` held for the persistence, none in the burn-in.
    decisions : ndarray of int64, shape (runs, samples)
        Row of the decided fault in the detector's faults, −1 for none, latched per alarm
        episode (:func:`latch`).
    """

    statistic: Arr
    threshold: Arr
    alarms: NDArray[np.bool_]
    decisions: NDArray[np.int64]


def fault_trace(
    det: Detector, test: FaultTest, channels: Arr, persistence: int, inputs: Inputs, ts: float,
) -> FaultTrace:
    """Per-fault statistics, thresholds and alarms, and per-sample decisions of a fault test:
    the alarming fault of the best score, −1 where none alarms, latched per alarm episode
    (:func:`latch`, the release ``det.window``).

    Parameters
    ----------
    det : Detector
    test : FaultTest
    channels : ndarray, shape (runs, samples, 2·components)
    persistence : int
        Consecutive samples beyond the threshold before an alarm.
    inputs : Inputs
    ts : float
        Sample time, s.
    """
    if test.faults != det.faults:
        raise DetectorError(
            f"{test.kind} test: faults {list(test.faults)} are not the detector's "
            f"{list(det.faults)}"
        )
    g, score = test.fault_statistics(det.bank, components(channels), inputs, ts)
    h = test.thresholds(inputs.mode, g.shape[:2])
    alarms = ev.persistent(g > h, persistence)
    alarms[:, : det.burn_in] = False
    decisions = _best_alarming(alarms, np.asarray(score, dtype=np.float64))
    return FaultTrace(g, h, alarms, latch(decisions, test.isolation, det.window))


@njit(cache=True)
def _best_alarming(alarms, score):  # pragma: no cover - compiled
    """Per sample: np.argmax over the faults of the scores with the quiet faults' at −inf, −1
    where no fault alarms; numpy's argmax rule (a value not <= the maximum so far takes over,
    and the first NaN ends the scan). One pass instead of the masked scores, argmax and any
    over a short last axis, array by array."""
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
    """Per run, sample by sample: a residual alarms once it has been outside for `persistence`
    samples (and not in the burn-in); its symptom is an alarm within the last `window` samples;
    the decision is the table's for the symptom pattern, read on valid samples only. Running
    counts and a ring buffer of the window instead of the (runs, samples, k) arrays of the
    numpy chain. Returns per run: the first alarm, the first after the onset sample (-1: none),
    the fault decided at the last sample that names one, and the last sample after the onset
    whose decision is not `truth` (onset where none)."""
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
                   d.first_alarm, singletons(decided))


@njit(cache=True)
def _outcome_pass(alarms, decisions, valid, onset, truth):  # pragma: no cover - compiled
    """Per run, on its valid samples only (_read_sample): the first sample where any residual
    alarms and the first after the onset sample (−1: none), the decision at the last sample
    that names a fault (−1: none), and the last sample after the onset whose decision is not
    `truth` (the onset where none; −1 for truth or onset: not judged). One pass instead of the
    masked arrays and numpy's any and argmax over them."""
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
