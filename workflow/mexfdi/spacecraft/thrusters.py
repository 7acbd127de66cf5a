"""Thruster geometry, torque allocation and pulse-width modulation.

The controller's torque demand is split over the eight on/off thrusters by a table computed
once from the nominal geometry: for each signed body axis, the cheapest non-negative set of
on-time fractions that produces a unit pure torque (a linear programme, minimising total
on-time, i.e. propellant). A demand is the non-negative combination of the six axis
solutions; if any thruster would need more than the whole cycle, the cycle is flagged
saturated and either all fractions are scaled down together (the torque direction is kept),
each is clipped at the whole cycle, or the on-times are re-solved as a bounded least-squares
problem over all eight thrusters, the most torque toward the demand that fits in the cycle
(``controller.saturation``; [2]_).

On-times shorter than the minimum impulse bit are accumulated over cycles rather than
dropped (:func:`modulate`). Pulses are placed inside the control cycle by the propulsion
electronics: all start after a common ``delay`` that centres the longest pulse. Each
integrator substep receives the exact fraction of its length during which each valve is open,
so the impulse of every pulse is integrated exactly, whatever its timing.

References
----------
.. [1] M. J. Sidi, *Spacecraft Dynamics and Control*, Cambridge 1997, §7.7 (thruster
       selection and pulse modulation).
.. [2] O. Härkegård, "Efficient active set algorithms for solving constrained least squares
       problems in aircraft control allocation", Proc. 41st IEEE CDC, 2002 (constrained
       least-squares allocation).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# Sweeps of the bounded least-squares allocation: within 1e-3 N·m of lsq_linear's optimum, and
# more gain nothing. μ (N²·m² per on-time fraction) picks the cheaper of equal-torque solutions.
LSQ_SWEEPS = 200
LSQ_PROPELLANT = 1e-3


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
    torque : ndarray, shape (8, 3)
        Torque of each thruster firing the whole cycle, N·m (the least-squares allocation's
        ``B`` ᵀ).
    """

    positive: Array
    negative: Array
    capacity: Array
    torque: Array


def allocation_table(torque_per_n: Array, force_n: float) -> Allocation:
    """Solve the six axis allocation problems for one (nominal) geometry.

    The simulator asks again for every batch of runs, after the config check asked when the
    config was validated: each geometry is solved once per process (six linear programmes,
    about 10 ms) and its table shared, with read-only arrays.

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
    a = np.ascontiguousarray(torque_per_n, dtype=np.float64)
    return _solved_allocation(a.tobytes(), a.shape, float(force_n))


@functools.lru_cache(maxsize=16)
def _solved_allocation(raw: bytes, shape: tuple[int, ...], force_n: float) -> Allocation:
    # Imported here: only a job that simulates or validates a config solves the programmes,
    # and scipy.optimize takes about 0.35 s to import.
    from scipy.optimize import linprog

    tau = np.frombuffer(raw).reshape(shape) * force_n  # N·m per unit on-time fraction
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
    for arr in (pos, neg, capacity, tau):
        arr.setflags(write=False)
    return Allocation(positive=pos, negative=neg, capacity=capacity, torque=tau)


def split(table: Allocation, demand: Array) -> Array:
    """The table's on-time fractions for a demand, before any saturation: the non-negative
    combination of the six signed-axis solutions.

    Parameters
    ----------
    table : Allocation
    demand : ndarray, shape (..., 3)
        Torque demand, body frame, N·m.

    Returns
    -------
    ndarray, shape (..., 8)
        Fractions of the cycle; above 1 where the demand does not fit.
    """
    return np.maximum(demand, 0.0) @ table.positive + np.maximum(-demand, 0.0) @ table.negative


def allocate(table: Allocation, demand: Array, saturation: str = "scale") -> tuple[Array, Array]:
    """On-time fractions for a torque demand.

    Parameters
    ----------
    table : Allocation
    demand : ndarray, shape (runs, 3)
        Torque demand, body frame, N·m.
    saturation : {"scale", "clip", "least_squares"}
        How a demand that does not fit in the cycle is cut: every fraction scaled down by the
        busiest one (the torque keeps its direction); each thruster clipped at the whole
        cycle (the others keep their share, so more torque, skewed toward them); or the
        on-times minimising ``½|B f − τ| ² + μ Σf`` over ``0 ≤ f ≤ 1`` (the closest torque
        the eight thrusters can give; :func:`bounded_lsq`).

    Returns
    -------
    fractions : ndarray, shape (runs, 8)
        Fraction of the cycle each thruster is on, in [0, 1].
    saturated : ndarray of bool, shape (runs,)
        True where the demand did not fit in the cycle.
    """
    f = split(table, demand)
    peak = f.max(axis=1)
    saturated = peak > 1.0
    if saturation == "clip":
        return np.minimum(f, 1.0), saturated
    if saturation == "least_squares":
        f[saturated] = bounded_lsq(table.torque, demand[saturated], f[saturated])
        return f, saturated
    return f / np.where(saturated, peak, 1.0)[:, None], saturated


def bounded_lsq(torque: Array, demand: Array, start: Array) -> Array:
    """On-times minimising ``½|B f − τ|² + μ Σf`` subject to ``0 ≤ f ≤ 1``, by cyclic
    coordinate descent (the numpy form of the simulator's compiled loop, same sweeps).

    Parameters
    ----------
    torque : ndarray, shape (8, 3)
        Torque of each thruster firing the whole cycle, N·m (``Bᵀ``).
    demand : ndarray, shape (runs, 3)
        τ, N·m.
    start : ndarray, shape (runs, 8)
        Starting on-times (clipped into [0, 1]).

    Returns
    -------
    ndarray, shape (runs, 8)
    """
    f = np.clip(start, 0.0, 1.0)
    resid = f @ torque - demand  # r = B f − τ
    q = np.einsum("jc,jc->j", torque, torque)  # b_jᵀ b_j
    for _ in range(LSQ_SWEEPS):
        for j in range(torque.shape[0]):
            g = resid @ torque[j] + LSQ_PROPELLANT  # ∂/∂f_j = b_jᵀ r + μ
            new = np.clip(f[:, j] - g / q[j], 0.0, 1.0)  # f_j ← Π[0,1](f_j − g/q)
            resid += np.outer(new - f[:, j], torque[j])  # r ← r + b_j Δf_j
            f[:, j] = new
    return f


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
