"""Thruster geometry, torque allocation and pulse-width modulation.

The controller's torque demand is split over the eight on/off thrusters by a table computed
once from the nominal geometry: for each signed body axis, the cheapest non-negative set of
on-time fractions that produces a unit pure torque (a linear programme, minimising total
on-time, i.e. propellant). A demand is the non-negative combination of the six axis
solutions; if any thruster would need more than the whole cycle, the cycle is flagged
saturated and either all fractions are scaled down together (the torque direction is kept)
or each is clipped at the whole cycle (``controller.saturation``).

On-times shorter than the minimum impulse bit are accumulated over cycles rather than
dropped (:func:`modulate`). Pulses are placed inside the control cycle by the propulsion
electronics: all start after a common ``delay`` that centres the longest pulse. Each
integrator substep receives the exact fraction of its length during which each valve is open,
so the impulse of every pulse is integrated exactly, whatever its timing.

References
----------
.. [1] M. J. Sidi, *Spacecraft Dynamics and Control*, Cambridge 1997, §7.7 (thruster
       selection and pulse modulation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

Array = NDArray[np.float64]


def torque_per_newton(positions: Array, directions: Array, center_of_mass: Array) -> Array:
    """Torque of each thruster per newton of thrust, ``(p − c) × d`` (N·m/N).

    Parameters
    ----------
    positions : ndarray, shape (..., 8, 3)
        Thruster positions, m.
    directions : ndarray, shape (..., 8, 3)
        Unit force directions.
    center_of_mass : ndarray, shape (..., 3)
        m; broadcast against the thrusters.

    Returns
    -------
    ndarray, shape (..., 8, 3)
    """
    return np.cross(positions - center_of_mass[..., None, :], directions)


@dataclass(frozen=True)
class Allocation:
    """Per-axis allocation table.

    Attributes
    ----------
    positive, negative : ndarray, shape (3, 8)
        Row ``i``: on-time fractions of the cycle that give +1 N·m (resp. −1 N·m) about body
        axis ``i`` as a cycle average, fraction per N·m.
    capacity : ndarray, shape (3, 2)
        Largest pure torque about each axis (+, −) that fits in one cycle, N·m.
    """

    positive: Array
    negative: Array
    capacity: Array


def allocation_table(torque_per_n: Array, force_n: float) -> Allocation:
    """Solve the six axis allocation problems for one (nominal) geometry.

    Parameters
    ----------
    torque_per_n : ndarray, shape (8, 3)
        From :func:`torque_per_newton`.
    force_n : float
        Thrust of one thruster, N.

    Returns
    -------
    Allocation

    Raises
    ------
    ValueError
        If some axis cannot be given a pure torque of either sign (the thrusters do not
        positively span the torque space).
    """
    tau = torque_per_n * force_n  # N·m per unit on-time fraction
    rows = {1.0: np.zeros((3, 8)), -1.0: np.zeros((3, 8))}
    for axis in range(3):
        for sign, table in rows.items():
            target = np.zeros(3)
            target[axis] = sign
            res = linprog(np.ones(8), A_eq=tau.T, b_eq=target, bounds=[(0.0, None)] * 8)
            if res.status != 0:
                raise ValueError(
                    f"thruster layout cannot produce a pure {'+' if sign > 0 else '-'}"
                    f"{'xyz'[axis]} torque: spacecraft.thrusters.units"
                )
            table[axis] = res.x
    pos, neg = rows[1.0], rows[-1.0]
    capacity = np.stack((1.0 / pos.max(axis=1), 1.0 / neg.max(axis=1)), axis=1)
    return Allocation(positive=pos, negative=neg, capacity=capacity)


def allocate(table: Allocation, demand: Array, clip: bool = False) -> tuple[Array, Array]:
    """On-time fractions for a torque demand.

    Parameters
    ----------
    table : Allocation
    demand : ndarray, shape (runs, 3)
        Torque demand, body frame, N·m.
    clip : bool
        How a demand that does not fit in the cycle is cut: every fraction scaled down by the
        busiest one (False: the torque keeps its direction) or each thruster clipped at the
        whole cycle (True: the others keep their share, so more torque, skewed toward them).

    Returns
    -------
    fractions : ndarray, shape (runs, 8)
        Fraction of the cycle each thruster is on, in [0, 1].
    saturated : ndarray of bool, shape (runs,)
        True where the demand did not fit in the cycle and was scaled down.
    """
    f = np.maximum(demand, 0.0) @ table.positive + np.maximum(-demand, 0.0) @ table.negative
    peak = f.max(axis=1)
    saturated = peak > 1.0
    if clip:
        return np.minimum(f, 1.0), saturated
    return f / np.where(saturated, peak, 1.0)[:, None], saturated


@dataclass(frozen=True)
class Pulses:
    """One control cycle's pulse commands.

    Attributes
    ----------
    durations : ndarray, shape (runs, 8)
        On-times sent to the propulsion electronics, s (0 or at least the minimum on-time).
    delay : ndarray, shape (runs,)
        Common start of the pulses after the cycle start, s (centres the longest pulse).
    carry : ndarray, shape (runs, 8)
        On-time demanded but not yet fired, s: the accumulator carried to the next cycle.
    """

    durations: Array
    delay: Array
    carry: Array


def modulate(fractions: Array, carry: Array, ts: float, min_on_time_s: float) -> Pulses:
    """Pulse-width modulation with minimum-impulse-bit accumulation, one control cycle.

    The demanded on-time ``fraction·Ts`` is added to the thruster's accumulator; the
    accumulator fires when it reaches the minimum on-time (capped at the cycle), otherwise it
    waits, so the average impulse follows the demand without a dead band. A thruster the
    demand no longer uses (fraction 0) drops its accumulator, so no stale impulse fires
    against a reversed demand.

    Parameters
    ----------
    fractions : ndarray, shape (runs, 8)
        From :func:`allocate`.
    carry : ndarray, shape (runs, 8)
        Accumulator from the previous cycle, s (zeros at the start).
    ts : float
        Cycle length, s.
    min_on_time_s : float
        Minimum impulse bit / thrust, s.

    Returns
    -------
    Pulses
    """
    want = fractions * ts
    acc = np.where(want > 0.0, carry + want, 0.0)
    durations = np.where(acc >= min_on_time_s, np.minimum(acc, ts), 0.0)
    delay = 0.5 * (ts - durations.max(axis=1))
    return Pulses(durations=durations, delay=delay, carry=acc - durations)


def substep_fractions(delay: Array, durations: Array, ts: float, substeps: int) -> Array:
    """Fraction of each integrator substep during which each valve is open.

    Parameters
    ----------
    delay : ndarray, shape (runs,)
        s.
    durations : ndarray, shape (runs, 8)
        s.
    ts : float
        Cycle length, s.
    substeps : int

    Returns
    -------
    ndarray, shape (runs, 8, substeps)
        Sums over the last axis times ``ts/substeps`` give back ``durations`` exactly.
    """
    h = ts / substeps
    edges = h * np.arange(substeps + 1)
    start = delay[:, None, None]
    stop = start + durations[:, :, None]
    overlap = np.minimum(stop, edges[1:]) - np.maximum(start, edges[:-1])
    return np.maximum(overlap, 0.0) / h
