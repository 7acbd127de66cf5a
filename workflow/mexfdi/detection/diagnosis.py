"""Diagnosis sets: the faults consistent with a run's evidence, beside the one decided.

A detector decides one fault. Where the telemetry cannot tell two faults apart, the
decision between them is a guess, and what the data support is the set of both: the
lecture's single-run tables say so as "Not Isolable" with the fault it is confused with.

Some sensor faults fix what their channel reads whatever the plant does
(:attr:`~mexfdi.spacecraft.faults.Fault.reading`): a ``Null`` channel reads exactly 0, a
``Const`` one holds its reading at the onset. Such a fault is consistent with a run when its
channel reads exactly so at every valid sample from the alarm the decision rests on to the
end of the run, and a fault whose reading follows the plant (``Drift``) only by the
detector's statistics. The set of a run is its decided fault and, when that is a fault of a
channel, every fault of the detector on the same channel whose exact reading holds; the
empty set where nothing was decided. A reading of exactly 0 holds both the ``Null`` and the
``Const`` pattern: a channel frozen at a reading of 0 reads bit for bit as a null one
(:class:`~mexfdi.spacecraft.faults.ReadingTwin`), and no detector can tell them apart. The
set reads the telemetry up to the end of the run only, as the decision does.

The sets are bit masks over the detector's faults (bit ``i``: ``faults[i]``), one integer per
run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mexfdi import signals
from mexfdi.spacecraft.faults import Fault, reading_twins

Mask = NDArray[np.bool_]
Ints = NDArray[np.int64]


def singletons(decided: Ints) -> Ints:
    """The set of the decided fault alone, (runs,): ``1 << decided``, 0 where none (−1)."""
    d = np.asarray(decided, dtype=np.int64)
    return np.where(d >= 0, np.left_shift(1, np.maximum(d, 0)), 0).astype(np.int64)


def diagnosis_sets(
    faults: Sequence[str], decided: Ints, start: Ints, data: NDArray[np.float64] | None,
    valid: Mask, min_samples: int = 1,
) -> Ints:
    """Per run, the faults consistent with the evidence (module notes), as bit masks.

    Parameters
    ----------
    faults : sequence of str
        The detector's faults, in the order of ``decided``.
    decided : ndarray of int64, shape (runs,)
        Index of the decided fault, −1 where none.
    start : ndarray of int64, shape (runs,)
        Sample of the alarm the decision rests on (−1 where none).
    data : ndarray, shape (runs, samples, signals), optional
        The runs' telemetry in the :mod:`mexfdi.signals` layout; without it, the decided
        fault alone.
    valid : ndarray of bool, shape (runs, samples)
        The samples the decision read.
    min_samples : int
        Valid samples from ``start`` on that an exact reading must hold for (≥ 1): fewer
        say nothing of a reading.

    Returns
    -------
    ndarray of int64, shape (runs,)
    """
    sets = singletons(decided)
    if data is None:
        return sets
    parsed = [Fault(f, 0.0) for f in faults]
    channels = dict.fromkeys(f.channel for f in parsed if f.reading is not None)
    if not channels:  # a detector of no such fault (the thrusters'): no scan
        return sets
    n = valid.shape[1]
    counted = (np.arange(n)[None, :] >= np.asarray(start)[:, None]) & valid
    enough = counted.sum(axis=1) >= max(1, int(min_samples))
    for channel in channels:
        x = data[:, :n, signals.index(channel)]
        # Each run's reading at its first counted sample, against which "frozen" is read.
        first = x[np.arange(x.shape[0]), np.argmax(counted, axis=1)]
        holds = {
            "zero": ~np.any(counted & (x != 0.0), axis=1),
            "frozen": ~np.any(counted & (x != first[:, None]), axis=1),
        }
        on_channel = np.isin(decided, [i for i, f in enumerate(parsed) if f.channel == channel])
        for i, f in enumerate(parsed):
            if f.channel == channel and f.reading is not None:
                sets = np.where(on_channel & enough & holds[f.reading], sets | (1 << i), sets)
    return sets.astype(np.int64)


def names(faults: Sequence[str], mask: int) -> tuple[str, ...]:
    """The faults of a set, in the detector's order."""
    return tuple(f for i, f in enumerate(faults) if mask >> i & 1)


def distinguishable(faults: Sequence[str], fault: str | None, data: NDArray[np.float64],
                    onset: int | None) -> Mask:
    """Per run of one fault case, whether its telemetry differs from every other fault's of
    ``faults``: False for a run of a :class:`~mexfdi.spacecraft.faults.ReadingTwin`'s
    ``Const`` whose channel read exactly 0 at the onset (it then reads as the ``Null``
    twin). Read from the truth (the fault and its onset): the bound an isolation can reach,
    not a decision.

    Parameters
    ----------
    faults : sequence of str
        The detector's faults.
    fault : str or None
        The runs' fault case (None: fault-free, every run counts as distinguishable).
    data : ndarray, shape (runs, samples, signals)
    onset : int or None
        Onset sample.
    """
    out = np.ones(data.shape[0], dtype=bool)
    for twin in reading_twins(list(faults)):
        if fault == twin.const and onset is not None:
            out &= data[:, onset, signals.index(twin.channel)] != 0.0
    return out
