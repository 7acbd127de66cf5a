"""The batch simulator: closed-loop attitude control of a batch of spacecraft.

One control cycle per sample (``Ts``). At sample ``k`` (time ``t_k = k·Ts``):

1. sensors read the true state at ``t_k`` (gyros, star tracker every ``1/rate`` s, the
   disturbance estimate), with any gyro fault applied;
2. the on-board attitude estimate is propagated with gyro triad A and corrected at
   star-tracker updates;
3. the controller computes the torque demand; the thrusters are selected and modulated;
4. thruster faults override the valves; the plant is integrated over the cycle by
   ``substeps`` RK4 steps, each with the exact average thrust of its substep, plus the
   main-engine torque during the burn;
5. the failure criteria are checked on the true state at ``t_k``: the first one met stops the
   run (its data end at that sample).

Telemetry row ``k`` holds the measurements at ``t_k`` and the commands and thruster states of
cycle ``k``; outputs therefore respond to inputs one sample later.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi import signals, telemetry
from mexfdi.spacecraft import kernel
from mexfdi.spacecraft.dynamics import Body
from mexfdi.spacecraft.faults import Fault
from mexfdi.spacecraft.params import DEG, Spacecraft
from mexfdi.spacecraft.scenario import Draws, Scenario, draw
from mexfdi.spacecraft.sensors import GYRO_AXES, bias_walk_step
from mexfdi.spacecraft.thrusters import Allocation, allocation_table, torque_per_newton

Array = NDArray[np.float64]

#: Failure criteria in the order they are checked (and reported when several fire at once).
CRITERIA = ("Attitude", "Torque", "Rate")
#: The groups of the telemetry row in the order of the kernel's ``off`` slots: the kernel's
#: interface, not a copy of the catalogue's order (the offsets come from the catalogue).
_GROUP_ORDER = (
    "cpse",
    "torque",
    "thruster",
    "gyro",
    "attitude",
    "quaternion",
    "disturbance",
    "failure",
)
_OFFSETS = np.array([signals.indices(g).start for g in _GROUP_ORDER], dtype=np.int64)
_FAULT_MODES = {
    "Open": kernel.OPEN,
    "Closed": kernel.CLOSED,
    "Null": kernel.NULL,
    "Drift": kernel.DRIFT,
    "Const": kernel.CONST,
}


@dataclass(frozen=True)
class SimulationResult:
    """A simulated batch.

    Attributes
    ----------
    time : ndarray, shape (samples,)
        s.
    data : ndarray, shape (runs, samples, signals)
        Telemetry in :data:`mexfdi.signals.COLUMNS` order and units; NaN after a run stops.
    n_valid : ndarray of int, shape (runs,)
        Samples before the run stopped (all of them if no failure criterion was met).
    criterion : tuple of str, length runs
        First failure criterion met (``"Attitude"``, ``"Torque"``, ``"Rate"``) or ``"None"``.
    failure_time : ndarray, shape (runs,)
        s; NaN if none.
    max_depointing_deg : ndarray, shape (runs,)
    max_rate_deg_s : ndarray, shape (runs,)
    q_true : ndarray, shape (runs, samples, 4)
        True attitude (body→inertial, scalar first).
    omega_true : ndarray, shape (runs, samples, 3)
        True body rate, rad/s.
    runs : tuple of int
        Global run indices.
    checkpoints : Checkpoints or None
        The runs' state before the samples ``save_at`` of :func:`simulate`, for fault cases
        of the same runs to resume from.
    """

    time: Array
    data: Array
    n_valid: NDArray[np.int64]
    criterion: tuple[str, ...]
    failure_time: Array
    max_depointing_deg: Array
    max_rate_deg_s: Array
    q_true: Array
    omega_true: Array
    runs: tuple[int, ...]
    checkpoints: Checkpoints | None = None

    def to_telemetry(self, metadata: dict[str, str]) -> telemetry.Telemetry:
        """The telemetry part, for writing: a view of :attr:`data` (already NaN after each
        run's stop and read-only), trimmed to the longest run."""
        keep = int(self.n_valid.max())
        return telemetry.Telemetry(self.time[:keep], self.data[:, :keep], self.n_valid,
                                   dict(metadata))


@dataclass(frozen=True)
class Checkpoints:
    """A fault-free batch's state before some samples, where its fault cases part from it.

    Before its onset a faulty run is the fault-free run of the same draws bit for bit
    (common random numbers: the fault is not part of a run's seed), so a fault case of
    these runs need only simulate from its onset on (:func:`simulate`'s ``resume``).

    Attributes
    ----------
    scenario : str
        The scenario's stream key.
    root_seed : int
    runs : tuple of int
        Global run indices, in the batch's order.
    samples : tuple of int
        Sample indices, ascending.
    state : ndarray, shape (runs, samples, size)
        Each run's state before each sample (:func:`mexfdi.spacecraft.kernel.state_size`
        long); meaningless where the run had stopped.
    outputs : _Outputs
        The fault-free batch's arrays in the kernel's units, for the samples before an onset.
    """

    scenario: str
    root_seed: int
    runs: tuple[int, ...]
    samples: tuple[int, ...]
    state: Array
    outputs: _Outputs


def simulate(
    sc: Spacecraft,
    scenario: Scenario,
    root_seed: int,
    runs: Sequence[int],
    fault: Fault | None = None,
    draws: Draws | None = None,
    *,
    save_at: Sequence[int] = (),
    resume: SimulationResult | None = None,
) -> SimulationResult:
    """Simulate a batch of runs of one scenario, optionally with one fault.

    Parameters
    ----------
    sc : Spacecraft
    scenario : Scenario
    root_seed : int
    runs : sequence of int
        Global run indices; run ``r`` always gets the same random numbers.
    fault : Fault, optional
    draws : Draws, optional
        Pre-computed :func:`~mexfdi.spacecraft.scenario.draw` output for these runs (to share
        one set of draws between fault cases).
    save_at : sequence of int, optional
        Samples before which a fault-free batch saves its runs' state
        (:attr:`SimulationResult.checkpoints`): the onsets of the fault cases to come.
    resume : SimulationResult, optional
        A fault-free batch of the same scenario and root seed holding these runs, with its
        state saved at the fault's onset sample (and simulated on the same spacecraft and
        draws: the caller's part). Each run then starts at the onset from that state and
        takes its samples before it from there, or is copied whole where it had stopped
        before the onset; the result is the batch simulated from sample 0, bit for bit.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        ``save_at`` with a fault or outside the samples; ``resume`` without a fault, of
        another scenario or seed, without these runs or without a state at the onset.
    """
    runs = tuple(int(r) for r in runs)
    if fault is not None:
        fault.check_horizon(sc.ts, sc.n_samples)
    N, ts = sc.n_samples, sc.ts
    size = kernel.state_size(sc.flexible.delta.shape[1], _torque_window(sc))
    k_save = _save_samples(save_at, fault, N)
    if resume is None:
        k_start, state_in = np.zeros(len(runs), dtype=np.int64), np.empty((len(runs), size))
    else:
        rows, k0, k_start, state_in = _resume_points(resume.checkpoints, scenario,
                                                     root_seed, runs, fault, ts)
    d = draws if draws is not None else draw(sc, scenario, root_seed, runs)
    out = _Outputs.empty(len(runs), N)
    state_out = np.full((len(runs), k_save.size, size), np.nan)
    kernel.run_batch(
        *_model_arguments(sc, scenario, d, fault),
        out.data, out.q_hist, out.w_hist, out.n_valid, out.crit, out.fail_t,
        out.max_dep, out.max_rate, k_start, state_in, k_save, state_out,
    )
    if resume is not None:
        out.take_before(resume.checkpoints.outputs, rows, k_start, k0)
    ck = (Checkpoints(scenario.name, int(root_seed), runs, tuple(int(k) for k in k_save),
                      state_out, out) if k_save.size else None)
    return out.result(ts, runs, ck)


def _torque_window(sc: Spacecraft) -> int:
    """The kernel's ``fail_window``: samples over which the Torque criterion averages the
    busiest thruster's duty."""
    return round(sc.failure.torque_window_s / sc.ts)


def _model_arguments(
    sc: Spacecraft, scenario: Scenario, d: Draws, fault: Fault | None
) -> tuple[Any, ...]:
    """The arguments of :func:`mexfdi.spacecraft.kernel.run_batch` before its output arrays:
    plant, thrusters, controller, sensors, disturbances, failure criteria and fault of the
    runs drawn as ``d``, in the kernel's order and units."""
    ts, fl = sc.ts, sc.flexible
    body = Body(d.J, fl.delta, fl.omega, fl.zeta)
    tau_nom, table, tau_on = _thruster_torques(sc, d)
    ctrl, gy, st, de, fa = (
        sc.controller,
        sc.gyro,
        sc.star_tracker,
        sc.disturbance_estimate,
        sc.failure,
    )
    burn0, burn1 = (round(t / ts) for t in scenario.burn)
    return (
        ts, sc.substeps, d.J, body.J_eff_inv, fl.delta, body._c1, body._c0,
        table.positive, table.negative, sc.thrusters.min_on_time_s, tau_nom, tau_on,
        ctrl.kp, ctrl.kd, ctrl.ki, ctrl.feedforward, ctrl.star_tracker_gain,
        ctrl.rate_source, ctrl.estimator_source, ctrl.saturation,
        gy.arw, bias_walk_step(gy, ts), gy.quantum, GYRO_AXES, d.gyro_bias, d.gyro_scale,
        max(1, round(st.period_s / ts)), st.noise, d.star_bias,
        de.noise, de.bias_walk, d.engine_torque, d.engine_growth, burn0, burn1,
        d.noise, d.prbs, d.setpoint,
        fa.attitude, fa.burn_rate if scenario.manoeuvres else fa.rate, fa.burn_rate,
        round(fa.rate_persistence_s / ts), fa.torque_duty, _torque_window(sc),
        *_fault_codes(fault, ts, sc.n_samples), sc.gyro_drift_rate, _OFFSETS,
    )


def batch_rows(batch: Sequence[int], runs: Sequence[int]) -> list[int]:
    """The row of the fault-free ``batch`` (its global run indices) holding each of
    ``runs``, for a fault case of them to resume from.

    Raises
    ------
    ValueError
        A run not in the batch.
    """
    where = {int(r): i for i, r in enumerate(batch)}
    missing = [r for r in runs if int(r) not in where]
    if missing:
        raise ValueError(f"resume: run {missing[0]} is not in the fault-free batch")
    return [where[int(r)] for r in runs]


def _save_samples(save_at: Sequence[int], fault: Fault | None, N: int) -> NDArray[np.int64]:
    """The kernel's ``k_save``: the distinct samples of ``save_at``, ascending."""
    k_save = np.array(sorted({int(k) for k in save_at}), dtype=np.int64)
    if k_save.size and fault is not None:
        raise ValueError(f"save_at: a run with fault {fault.name} is no other case's before "
                         "its onset; only a fault-free batch saves its state")
    if k_save.size and not 0 <= k_save[0] <= k_save[-1] < N:
        raise ValueError(f"save_at: samples must lie in [0, {N}), got {list(save_at)}")
    return k_save


def _resume_points(
    ck: Checkpoints | None, scenario: Scenario, root_seed: int, runs: tuple[int, ...],
    fault: Fault | None, ts: float,
) -> tuple[list[int], int, NDArray[np.int64], Array]:
    """Where a fault case resumed from ``ck`` starts: each run's row in ``ck``, the fault's
    onset sample ``k0``, and the kernel's ``k_start`` and ``state_in`` (``k0`` where the
    fault-free run reached it, −1 where it had stopped before: copied whole)."""
    if fault is None:
        raise ValueError("resume: only a fault case resumes from a fault-free batch")
    if ck is None:
        raise ValueError("resume: the fault-free batch saved no state (simulate it with "
                         "save_at)")
    if (ck.scenario, ck.root_seed) != (scenario.name, int(root_seed)):
        raise ValueError(f"resume: the fault-free batch is of scenario {ck.scenario!r}, seed "
                         f"{ck.root_seed}, not {scenario.name!r}, seed {root_seed}")
    k0 = fault.onset_sample(ts)
    if k0 not in ck.samples:
        raise ValueError(f"resume: no state saved at sample {k0}, the onset of {fault.name} "
                         f"at {fault.onset_s:g} s (saved at {list(ck.samples)})")
    rows = batch_rows(ck.runs, runs)
    k_start = np.where(ck.outputs.n_valid[rows] > k0, k0, -1).astype(np.int64)
    return rows, k0, k_start, ck.state[rows, ck.samples.index(k0)]


def nominal_torques(sc: Spacecraft) -> Array:
    """Torque of each thruster at full thrust with the nominal geometry, shape (8, 3), N·m:
    the flight computer's, from which it allocates and computes ``torque.applied_*``."""
    return (
        torque_per_newton(sc.thrusters.positions, sc.thrusters.directions, sc.center_of_mass)
        * sc.thrusters.force_n
    )


def _thruster_torques(sc: Spacecraft, d: Draws) -> tuple[Array, Allocation, Array]:
    """The controller's and the plant's thruster torques.

    Returns
    -------
    tau_nom : ndarray, shape (8, 3)
        Torque of each thruster at full thrust with the nominal geometry, N·m.
    table : Allocation
        The controller's allocation table, from ``tau_nom``.
    tau_on : ndarray, shape (runs, 8, 3)
        The run's own torque of each thruster (scattered thrust, pointing, centre of mass), N·m.
    """
    tau_nom = nominal_torques(sc)
    table = allocation_table(tau_nom / sc.thrusters.force_n, sc.thrusters.force_n)
    # The controller allocates with the nominal geometry; the plant fires the run's own
    # (scattered thrust, pointing and centre of mass): part of the model-reality mismatch.
    tau_on = (
        torque_per_newton(sc.thrusters.positions, d.directions, d.center_of_mass)
        * d.thrust[:, :, None]
    )
    return tau_nom, table, tau_on


def _fault_codes(fault: Fault | None, ts: float, N: int) -> tuple[int, int, int, int]:
    """The kernel's fault arguments: component, index, mode and onset sample (``N``: never)."""
    if fault is None:
        return kernel.NO_FAULT, 0, 0, N
    comp = kernel.THRUSTER_FAULT if fault.component == "thruster" else kernel.GYRO_FAULT
    return comp, fault.index, _FAULT_MODES[fault.mode], fault.onset_sample(ts)


@dataclass(frozen=True)
class _Outputs:
    """The arrays the kernel fills in place for ``R`` runs of ``N`` samples.

    Attributes
    ----------
    data : ndarray, shape (R, N, signals)
        Telemetry, NaN after a run stops.
    q_hist, w_hist : ndarray, shape (R, N, 4) and (R, N, 3)
        True attitude quaternion and body rate (rad/s).
    n_valid, crit : ndarray of int, shape (R,)
        Samples before the stop; index into :data:`CRITERIA` of the criterion met, < 0 if none.
    fail_t, max_dep, max_rate : ndarray, shape (R,)
        Failure time (s), largest depointing (rad) and body rate (rad/s).
    """

    data: Array
    q_hist: Array
    w_hist: Array
    n_valid: NDArray[np.int64]
    crit: NDArray[np.int64]
    fail_t: Array
    max_dep: Array
    max_rate: Array

    @classmethod
    def empty(cls, R: int, N: int) -> _Outputs:
        # Not NaN-filled: the kernel writes every column of every sample a run reaches, and
        # result() NaNs what follows a stop (a fill of the whole batch is the cost of a copy).
        return cls(
            data=np.empty((R, N, len(signals.COLUMNS))),
            q_hist=np.empty((R, N, 4)),
            w_hist=np.empty((R, N, 3)),
            n_valid=np.zeros(R, dtype=np.int64),
            crit=np.zeros(R, dtype=np.int64),
            fail_t=np.full(R, np.nan),
            max_dep=np.zeros(R),
            max_rate=np.zeros(R),
        )

    def take_before(self, base: _Outputs, rows: Sequence[int], k_start: NDArray[np.int64],
                    k0: int) -> None:
        """Fill what a resumed batch did not simulate from the fault-free batch ``base``,
        whose row ``rows[i]`` is this batch's run ``i``: each run's samples before the onset
        ``k0``, and the whole of a run that had stopped before it (``k_start < 0``)."""
        for i, j in enumerate(rows):
            # A run stopped before k0 is NaN there already, as this batch's result will make it.
            for mine, theirs in ((self.data, base.data), (self.q_hist, base.q_hist),
                                 (self.w_hist, base.w_hist)):
                mine[i, :k0] = theirs[j, :k0]
            if k_start[i] < 0:
                for mine, theirs in ((self.n_valid, base.n_valid), (self.crit, base.crit),
                                     (self.fail_t, base.fail_t), (self.max_dep, base.max_dep),
                                     (self.max_rate, base.max_rate)):
                    mine[i] = theirs[j]

    def result(self, ts: float, runs: tuple[int, ...],
               checkpoints: Checkpoints | None = None) -> SimulationResult:
        """The filled arrays as a result, in the units of :class:`SimulationResult`: NaN
        after each run's stop, and read-only (the telemetry view shares them)."""
        for r, n in enumerate(self.n_valid):
            for a in (self.data, self.q_hist, self.w_hist):
                a[r, n:] = np.nan
        for a in (self.data, self.q_hist, self.w_hist):
            a.setflags(write=False)
        return SimulationResult(
            time=ts * np.arange(self.data.shape[1]),
            data=self.data,
            n_valid=self.n_valid,
            criterion=tuple("None" if c < 0 else CRITERIA[c] for c in self.crit),
            failure_time=self.fail_t,
            max_depointing_deg=self.max_dep / DEG,
            max_rate_deg_s=self.max_rate / DEG,
            q_true=self.q_hist,
            omega_true=self.w_hist,
            runs=runs,
            checkpoints=checkpoints,
        )
