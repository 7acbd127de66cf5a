"""Scenarios and per-run random draws.

Randomness: one root seed (config ``seed``) and one :class:`numpy.random.SeedSequence` per
(scenario, run) with ``spawn_key = (crc32(scenario), run)``. Every random number of a run is
drawn from its own streams, up front and in a fixed order, so a run's data are identical
whether it is simulated alone, in a batch, or in another shard. The fault case is not part of
the key: run ``r`` of every campaign cell sees the same plant and noise (common random
numbers), so cells differ by their fault only. Distinct scenario names give disjoint streams.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mexfdi.spacecraft import quaternion as quat
from mexfdi.spacecraft.params import DEG, Spacecraft

Array = NDArray[np.float64]

#: Columns of the pre-drawn per-sample noise array, in order.
NOISE_COLUMNS = {
    "gyro_white": slice(0, 6),
    "gyro_walk": slice(6, 12),
    "star": slice(12, 15),
    "dist_white": slice(15, 18),
    "dist_walk": slice(18, 21),
}
_NOISE_WIDTH = 21


@dataclass(frozen=True)
class Scenario:
    """What a batch of runs does.

    Attributes
    ----------
    name : str
        Stream key (``ident``, ``valid``, ``tune``, ``campaign``, …).
    plant : str
        ``"nominal"`` (the identification plant) or ``"scattered"`` (per-run uncertainty).
    burn : tuple of float
        Main-engine burn window [start, stop), s.
    prbs_torque_nm : float
        Amplitude of the pseudo-random binary torque dither added to the demand, N·m.
    prbs_hold_s : float
        Hold time of each dither level, s.
    setpoint_deg : float
        Half-range of the random attitude set-point manoeuvres per axis, deg.
    setpoint_period_s : float
        s between set-point changes.
    """

    name: str
    plant: str
    burn: tuple[float, float]
    prbs_torque_nm: float = 0.0
    prbs_hold_s: float = 0.5
    setpoint_deg: float = 0.0
    setpoint_period_s: float = 100.0

    @property
    def manoeuvres(self) -> bool:
        """The AOCS is commanded to slew or dithered (the identification tests): its rate
        monitor then keeps the burn's limit outside the burn too, since commanded slews
        exceed the inertial-hold limit."""
        return self.setpoint_deg > 0.0 or self.prbs_torque_nm > 0.0

    @classmethod
    def from_config(cls, name: str, cfg: dict[str, Any]) -> Scenario:
        s = cfg["scenarios"][name]
        return cls(
            name=name,
            plant=s["plant"],
            burn=(float(s["burn"][0]), float(s["burn"][1])),
            prbs_torque_nm=float(s["prbs_torque_nm"]),
            prbs_hold_s=float(s["prbs_hold_s"]),
            setpoint_deg=float(s["setpoint_deg"]),
            setpoint_period_s=float(s["setpoint_period_s"]),
        )


def run_seed(root: int, scenario: str, run: int) -> np.random.SeedSequence:
    """The seed sequence of one run of one scenario."""
    return np.random.SeedSequence(root, spawn_key=(zlib.crc32(scenario.encode()), int(run)))


@dataclass(frozen=True)
class Draws:
    """Everything random about a batch of runs, stacked over runs.

    Attributes
    ----------
    J : (runs, 3, 3) inertia, kg·m²
    center_of_mass : (runs, 3) m
    thrust : (runs, 8) N
    directions : (runs, 8, 3) unit force directions
    engine_torque : (runs, 3) burn disturbance torque at the burn start, N·m
    engine_growth : (runs, 3) its change over the burn (centre-of-mass migration), N·m
    gyro_bias : (runs, 6) turn-on bias, rad/s
    gyro_scale : (runs, 6) scale-factor error, –
    star_bias : (runs, 3) rad
    noise : (runs, samples, 21) standard normals, columns in :data:`NOISE_COLUMNS`
    prbs : (runs, samples, 3) dither torque, N·m
    setpoint : (runs, samples, 4) commanded attitude quaternion
    """

    J: Array
    center_of_mass: Array
    thrust: Array
    directions: Array
    engine_torque: Array
    engine_growth: Array
    gyro_bias: Array
    gyro_scale: Array
    star_bias: Array
    noise: Array
    prbs: Array
    setpoint: Array


def _one_run(sc: Spacecraft, scenario: Scenario, seed: np.random.SeedSequence,
             noise: Array) -> dict[str, Array]:
    # Separate child streams, so a draw added to one never shifts another's numbers; the noise
    # goes straight into its row of the batch's ``noise`` (same numbers, no copy per run).
    plant_rng, sensor_rng, noise_rng, excite_rng = (
        np.random.Generator(np.random.PCG64(s)) for s in seed.spawn(4)
    )
    un = sc.uncertainty
    J = sc.inertia.copy()
    com = sc.center_of_mass.copy()
    thrust = np.full(8, sc.thrusters.force_n)
    dirs = sc.thrusters.directions.copy()
    eps = plant_rng.standard_normal(3)
    prod = plant_rng.standard_normal(3)
    com_err = plant_rng.standard_normal(3)
    thrust_err = plant_rng.standard_normal(8)
    mis = plant_rng.standard_normal((8, 3))
    if scenario.plant == "scattered":
        # S J S with S = diag(√(1+ε)) scatters the principal moments and stays positive definite.
        s = np.sqrt(np.maximum(1.0 + un.inertia * eps, 0.5))
        J = s[:, None] * J * s[None, :]
        for (i, j), p in zip(((0, 1), (0, 2), (1, 2)), prod, strict=True):
            J[i, j] += un.products * p
            J[j, i] = J[i, j]
        com = com + un.center_of_mass * com_err
        thrust = thrust * (1.0 + un.thrust * thrust_err)
        dirs = quat.rotate(quat.from_rotation_vector(un.thruster_misalignment * mis), dirs)
    en = sc.engine
    tilt = np.zeros(3)
    offset = np.zeros(3)
    tilt[:2] = (en.tilt_3sigma_rad / 3.0) * plant_rng.standard_normal(2)
    offset[:2] = (en.offset_3sigma_m / 3.0) * plant_rng.standard_normal(2)
    e_dir = quat.rotate(quat.from_rotation_vector(tilt), en.direction)
    force = en.thrust_n * e_dir
    engine_torque = np.cross(en.position + offset - com, force)
    # τ = (p − c) × F, so a migration Δc of the centre of mass changes it by F × Δc.
    engine_growth = np.cross(force, en.com_drift_m)

    gy = sc.gyro
    n = sc.n_samples
    out = {
        "J": J,
        "center_of_mass": com,
        "thrust": thrust,
        "directions": dirs,
        "engine_torque": engine_torque,
        "engine_growth": engine_growth,
        "gyro_bias": gy.bias_sigma * sensor_rng.standard_normal(6),
        "gyro_scale": gy.scale_factor * sensor_rng.standard_normal(6),
        "star_bias": sc.star_tracker.bias * sensor_rng.standard_normal(3),
    }
    noise_rng.standard_normal(out=noise)
    hold = max(1, round(scenario.prbs_hold_s / sc.ts))
    levels = excite_rng.choice(np.array([-1.0, 1.0]), size=(n // hold + 1, 3))
    out["prbs"] = scenario.prbs_torque_nm * np.repeat(levels, hold, axis=0)[:n]
    period = max(1, round(scenario.setpoint_period_s / sc.ts))
    targets = excite_rng.uniform(-1.0, 1.0, size=(n // period + 1, 3)) * (
        scenario.setpoint_deg * DEG
    )
    targets[0] = 0.0  # every run starts on its set-point
    out["setpoint"] = np.repeat(quat.from_rotation_vector(targets), period, axis=0)[:n]
    return out


def draw(sc: Spacecraft, scenario: Scenario, root_seed: int, runs: Sequence[int]) -> Draws:
    """Draw the random quantities of the given runs of a scenario.

    Parameters
    ----------
    sc : Spacecraft
    scenario : Scenario
    root_seed : int
        Config ``seed``.
    runs : sequence of int
        Global run indices (a shard passes its slice of the campaign's runs).

    Returns
    -------
    Draws
    """
    noise = np.empty((len(runs), sc.n_samples, _NOISE_WIDTH))
    per_run = [_one_run(sc, scenario, run_seed(root_seed, scenario.name, r), noise[i])
               for i, r in enumerate(runs)]
    return Draws(**{k: np.stack([d[k] for d in per_run]) for k in per_run[0]}, noise=noise)
