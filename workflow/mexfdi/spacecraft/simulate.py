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
from typing import NamedTuple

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
    kernel.run_batch(*_model(sc, scenario, d, fault), out,
                     kernel.States(k_start, state_in, k_save, state_out))
    if resume is not None:
        out.take_before(resume.checkpoints.outputs, rows, k_start, k0)
    ck = (Checkpoints(scenario.name, int(root_seed), runs, tuple(int(k) for k in k_save),
                      state_out, out) if k_save.size else None)
    return out.result(ts, runs, ck)


def _torque_window(sc: Spacecraft) -> int:
    """The kernel's ``fail_window``: samples over which the Torque criterion averages the
    busiest thruster's duty."""
    return round(sc.failure.torque_window_s / sc.ts)


def _model(
    sc: Spacecraft, scenario: Scenario, d: Draws, fault: Fault | None
) -> tuple[_Plant, _Thrusters, _Controller, _Sensors, kernel.Criteria, kernel.FaultCodes]:
    """The records of :func:`mexfdi.spacecraft.kernel.run_batch` before its outputs: plant,
    thrusters, controller, sensors, failure criteria and fault of the runs drawn as ``d``,
    in the kernel's units."""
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
        _Plant(ts=ts, substeps=sc.substeps, J=d.J, Jinv=body.J_eff_inv, delta=fl.delta,
               c1=body._c1, c0=body._c0, engine_torque=d.engine_torque,
               engine_growth=d.engine_growth, burn0=burn0, burn1=burn1),
        _Thrusters(alloc_pos=table.positive, alloc_neg=table.negative,
                   min_on=sc.thrusters.min_on_time_s, tau_nom=tau_nom, tau_on=tau_on),
        _Controller(kp=ctrl.kp, kd=ctrl.kd, ki=ctrl.ki, feedforward=ctrl.feedforward,
                    st_gain=ctrl.star_tracker_gain, rate_src=ctrl.rate_source,
                    est_src=ctrl.estimator_source, saturation=ctrl.saturation, prbs=d.prbs,
                    setpoint=d.setpoint),
        _Sensors(arw=gy.arw, bias_step=bias_walk_step(gy, ts), quantum=gy.quantum,
                 gyro_axes=GYRO_AXES, gyro_bias0=d.gyro_bias, gyro_scale=d.gyro_scale,
                 star_every=max(1, round(st.period_s / ts)), star_noise=st.noise,
                 star_bias=d.star_bias, dist_noise=de.noise, dist_walk=de.bias_walk,
                 noise=d.noise),
        kernel.Criteria(fail_att=fa.attitude,
                        fail_rate=fa.burn_rate if scenario.manoeuvres else fa.rate,
                        fail_rate_burn=fa.burn_rate,
                        fail_rate_persist=round(fa.rate_persistence_s / ts),
                        fail_duty=fa.torque_duty, fail_window=_torque_window(sc)),
        kernel.FaultCodes(*_fault_codes(fault, ts, sc.n_samples), sc.gyro_drift_rate),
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
    """The kernel's fault codes: component, index, mode and onset sample (``N``: never)."""
    if fault is None:
        return kernel.NO_FAULT, 0, 0, N
    comp = kernel.THRUSTER_FAULT if fault.component == "thruster" else kernel.GYRO_FAULT
    return comp, fault.index, _FAULT_MODES[fault.mode], fault.onset_sample(ts)


# The kernel's records: run_batch unpacks each in the order of its fields, which numba's
# cache (keyed by kernel.py) does not see; a change of order is a change of both files.
class _Plant(NamedTuple):
    """The runs' plant (:mod:`~mexfdi.spacecraft.dynamics`), its integration and the main
    engine's torque on it: a record of :func:`~mexfdi.spacecraft.kernel.run_batch`.

    Attributes
    ----------
    ts : float
        Control cycle (sample period), s.
    substeps : int
        RK4 steps per cycle.
    J, Jinv : ndarray, shape (R, 3, 3)
        Each run's inertia, kg·m², and the inverse of its J − ΔΔᵀ, 1/(kg·m²).
    delta : ndarray, shape (3, m)
        Rotational coupling of the flexible modes, kg^0.5·m.
    c1, c0 : ndarray, shape (m,)
        2ζΩ, rad/s, and Ω², rad²/s², of each mode.
    engine_torque, engine_growth : ndarray, shape (R, 3)
        Each run's engine torque at the burn start and its change over the burn (linear in
        time), N·m.
    burn0, burn1 : int
        The burn's first sample and the sample after its last.
    """

    ts: float
    substeps: int
    J: Array
    Jinv: Array
    delta: Array
    c1: Array
    c0: Array
    engine_torque: Array
    engine_growth: Array
    burn0: int
    burn1: int


class _Thrusters(NamedTuple):
    """The thrusters: the flight computer's allocation and the runs' true torques (a record
    of :func:`~mexfdi.spacecraft.kernel.run_batch`).

    Attributes
    ----------
    alloc_pos, alloc_neg : ndarray, shape (3, 8)
        On-time fractions of the cycle for +1 and −1 N·m about each axis, 1/(N·m).
    min_on : float
        The shortest on-time a valve opens for (minimum impulse bit), s.
    tau_nom : ndarray, shape (8, 3)
        Torque of each thruster at full thrust with the nominal geometry, N·m.
    tau_on : ndarray, shape (R, 8, 3)
        Each run's own torque of each thruster at full thrust, N·m.
    """

    alloc_pos: Array
    alloc_neg: Array
    min_on: float
    tau_nom: Array
    tau_on: Array


class _Controller(NamedTuple):
    """The attitude controller (:class:`~mexfdi.spacecraft.params.Controller`) and its
    commands: a record of :func:`~mexfdi.spacecraft.kernel.run_batch`.

    Attributes
    ----------
    kp, kd, ki : ndarray, shape (3,)
        PID gains per axis, N·m/rad, N·m·s/rad and N·m/(rad·s).
    feedforward : bool
        Whether the disturbance estimate is subtracted from the demand.
    st_gain : float
        The estimator's star-tracker correction gain, –.
    rate_src, est_src : int
        Gyros of the rate loop and of the estimator, codes of ``params.GYRO_SOURCES``.
    saturation : int
        Cut of a demand that does not fit in the cycle, a code of
        ``params.SATURATION_MODES``.
    prbs : ndarray, shape (R, N, 3)
        Dither torque added to the demand, N·m.
    setpoint : ndarray, shape (R, N, 4)
        Commanded attitude quaternion (body→inertial, scalar first).
    """

    kp: Array
    kd: Array
    ki: Array
    feedforward: bool
    st_gain: float
    rate_src: int
    est_src: int
    saturation: int
    prbs: Array
    setpoint: Array


class _Sensors(NamedTuple):
    """Gyros, star tracker and disturbance estimate (:mod:`~mexfdi.spacecraft.sensors`): a
    record of :func:`~mexfdi.spacecraft.kernel.run_batch`.

    Attributes
    ----------
    arw : float
        Gyro angle random walk, rad/√s.
    bias_step : float
        1σ of the gyro bias walk's increment per sample, rad/s.
    quantum : float
        Gyro angle quantum, rad (0: none).
    gyro_axes : ndarray of int, shape (6,)
        Body axis of each gyro channel.
    gyro_bias0, gyro_scale : ndarray, shape (R, 6)
        Each run's turn-on gyro bias, rad/s, and scale-factor error, –.
    star_every : int
        Samples between star-tracker fixes.
    star_noise : ndarray, shape (3,)
        Star-tracker noise 1σ per body axis, rad.
    star_bias : ndarray, shape (R, 3)
        Each run's star-tracker bias, rad.
    dist_noise, dist_walk : float
        Disturbance-estimate noise 1σ, N·m, and error random walk, N·m/√s.
    noise : ndarray, shape (R, N, 21)
        Standard normals, columns in ``scenario.NOISE_COLUMNS``.
    """

    arw: float
    bias_step: float
    quantum: float
    gyro_axes: NDArray[np.int64]
    gyro_bias0: Array
    gyro_scale: Array
    star_every: int
    star_noise: Array
    star_bias: Array
    dist_noise: float
    dist_walk: float
    noise: Array


class _Outputs(NamedTuple):
    """The arrays the kernel fills in place for ``R`` runs of ``N`` samples (the record
    ``out`` of :func:`~mexfdi.spacecraft.kernel.run_batch`).

    Attributes
    ----------
    off : ndarray of int, shape (8,)
        Where each group of the telemetry row starts, in the order of :data:`_GROUP_ORDER`.
    data : ndarray, shape (R, N, signals)
        Telemetry, NaN after a run stops.
    q_hist, w_hist : ndarray, shape (R, N, 4) and (R, N, 3)
        True attitude quaternion and body rate (rad/s).
    n_valid, crit : ndarray of int, shape (R,)
        Samples before the stop; index into :data:`CRITERIA` of the criterion met, < 0 if none.
    fail_t, max_dep, max_rate : ndarray, shape (R,)
        Failure time (s), largest depointing (rad) and body rate (rad/s).
    """

    off: NDArray[np.int64]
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
            off=_OFFSETS,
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
