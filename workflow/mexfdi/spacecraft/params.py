"""Plant, sensor, controller and failure parameters, built once from the validated config.

Units are SI except where the field name says otherwise (``*_deg``, ``*_arcsec``, …): the
names carry the unit so that a config value cannot be read in the wrong one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

ARCSEC = np.pi / (180.0 * 3600.0)  # rad per arcsecond
DEG = np.pi / 180.0
#: Where a control function reads the body rates: triad A, the mean of the two co-aligned
#: triads, or triad B (codes of the compiled kernel).
GYRO_SOURCES = {"A": 0, "mean": 1, "B": 2}
# How a torque demand that does not fit in the cycle is cut (kernel codes).
SATURATION_MODES = {"scale": 0, "clip": 1, "least_squares": 2}


@dataclass(frozen=True)
class Flexible:
    """Flexible solar-array modes: coupling ``delta`` (3, modes), kg^0.5·m; ``omega`` (modes,),
    rad/s; ``zeta`` (modes,), –. Zero modes when disabled."""

    delta: Array
    omega: Array
    zeta: Array

    @classmethod
    def from_config(cls, flex: Mapping[str, Any]) -> Flexible:
        """From ``spacecraft.flexible``."""
        modes = flex["modes"] if flex["enabled"] else []
        return cls(
            delta=np.array([m["coupling"] for m in modes], dtype=float).reshape(-1, 3).T.copy(),
            omega=2.0 * np.pi * np.array([m["frequency_hz"] for m in modes], dtype=float),
            zeta=np.array([m["damping"] for m in modes], dtype=float),
        )


@dataclass(frozen=True)
class Thrusters:
    """Attitude thrusters: ``positions`` (8, 3) m from the bus centre, ``directions`` (8, 3)
    unit force directions, ``force_n`` N, ``min_on_time_s`` = minimum impulse bit / force."""

    positions: Array
    directions: Array
    force_n: float
    min_on_time_s: float

    @classmethod
    def from_config(cls, th: Mapping[str, Any]) -> Thrusters:
        """From ``spacecraft.thrusters``; directions normalised."""
        units = th["units"]
        dirs = np.array([u["direction"] for u in units], dtype=float)
        return cls(
            positions=np.array([u["position"] for u in units], dtype=float),
            directions=dirs / np.linalg.norm(dirs, axis=1, keepdims=True),
            force_n=float(th["force_n"]),
            min_on_time_s=float(th["min_impulse_bit_ns"]) / float(th["force_n"]),
        )


@dataclass(frozen=True)
class Engine:
    """Main engine: thrust (N), nozzle position (3,) m, nominal force direction (3,),
    misalignment 3σ (tilt in rad, lateral offset in m), and the migration of the centre of
    mass over the burn as propellant drains (3,) m."""

    thrust_n: float
    position: Array
    direction: Array
    tilt_3sigma_rad: float
    offset_3sigma_m: float
    com_drift_m: Array

    @classmethod
    def from_config(cls, en: Mapping[str, Any]) -> Engine:
        """From ``spacecraft.engine``; direction normalised, tilt in rad."""
        e_dir = np.asarray(en["direction"], dtype=float)
        return cls(
            thrust_n=float(en["thrust_n"]),
            position=np.asarray(en["position"], dtype=float),
            direction=e_dir / np.linalg.norm(e_dir),
            tilt_3sigma_rad=float(en["tilt_3sigma_deg"]) * DEG,
            offset_3sigma_m=float(en["offset_3sigma_m"]),
            com_drift_m=np.asarray(en["com_drift_m"], dtype=float),
        )


@dataclass(frozen=True)
class Gyro:
    """Gyro error model in SI: ARW (rad/√s), bias instability (rad/s, the 1σ of the bias
    random walk after one hour), turn-on bias 1σ (rad/s), scale factor (–), quantum (rad)."""

    arw: float
    bias_instability: float
    bias_sigma: float
    scale_factor: float
    quantum: float

    @classmethod
    def from_config(cls, g: Mapping[str, Any]) -> Gyro:
        """From ``sensors.gyro``, in SI."""
        return cls(
            # ARW °/√h → rad/√s; bias instability °/h → rad/s.
            arw=float(g["arw_deg_per_sqrt_h"]) * DEG / 60.0,
            bias_instability=float(g["bias_instability_deg_per_h"]) * DEG / 3600.0,
            bias_sigma=float(g["bias_sigma_deg_per_h"]) * DEG / 3600.0,
            scale_factor=float(g["scale_factor_ppm"]) * 1e-6,
            quantum=float(g["quantisation_arcsec"]) * ARCSEC,
        )


@dataclass(frozen=True)
class StarTracker:
    """Star tracker: update period (s), 1σ noise (rad) per body axis, slow bias 1σ (rad)."""

    period_s: float
    noise: Array
    bias: float

    @classmethod
    def from_config(cls, st: Mapping[str, Any]) -> StarTracker:
        """From ``sensors.star_tracker``: the boresight axis gets its own noise."""
        noise = np.full(3, float(st["cross_boresight_arcsec"]) * ARCSEC)
        noise[int(st["boresight_axis"])] = float(st["about_boresight_arcsec"]) * ARCSEC
        return cls(
            period_s=1.0 / float(st["rate_hz"]), noise=noise, bias=float(st["bias_arcsec"]) * ARCSEC
        )


@dataclass(frozen=True)
class DisturbanceEstimate:
    """On-board estimate of the engine torque: white noise 1σ (N·m), error random walk
    (N·m/√s)."""

    noise: float
    bias_walk: float

    @classmethod
    def from_config(cls, de: Mapping[str, Any]) -> DisturbanceEstimate:
        """From ``sensors.disturbance_estimate``."""
        return cls(noise=float(de["noise_nm"]), bias_walk=float(de["bias_walk_nm_per_sqrt_s"]))


@dataclass(frozen=True)
class Controller:
    """PID on the quaternion error with rate feedback; gains per axis from the nominal inertia.

    ``rate_source`` / ``estimator_source``: the gyro rates of the rate-damping loop / of the
    attitude estimator's propagation, a code of :data:`GYRO_SOURCES`.
    ``saturation``: how a demand that does not fit in the cycle is cut, a code of
    :data:`SATURATION_MODES` (see :func:`~mexfdi.spacecraft.thrusters.allocate`)."""

    kp: Array
    kd: Array
    ki: Array
    feedforward: bool
    star_tracker_gain: float
    rate_source: int
    estimator_source: int
    saturation: int

    @classmethod
    def from_config(cls, co: Mapping[str, Any], J: Array) -> Controller:
        """From ``controller``, gains scaled by the diagonal of the nominal inertia ``J``
        (3, 3), kg·m²."""
        # Per body axis: the stiffest loop on the axis least coupled to the arrays' modes.
        wn = np.asarray(co["bandwidth_rad_s"], dtype=float)
        zeta = float(co["damping"])
        Jd = np.diag(J)
        kp = Jd * wn**2
        return cls(
            kp=kp,
            kd=2.0 * zeta * wn * Jd,
            ki=kp / float(co["integral_time_s"]),
            feedforward=bool(co["disturbance_feedforward"]),
            star_tracker_gain=float(co["star_tracker_gain"]),
            rate_source=GYRO_SOURCES[co["rate_gyros"]],
            estimator_source=GYRO_SOURCES[co["estimator_gyros"]],
            saturation=SATURATION_MODES[co["saturation"]],
        )


@dataclass(frozen=True)
class Uncertainty:
    """1σ per-run scatter: principal inertia (fraction), products of inertia (kg·m²), thrust
    (fraction), thruster pointing (rad), centre of mass (m)."""

    inertia: float
    products: float
    thrust: float
    thruster_misalignment: float
    center_of_mass: float

    @classmethod
    def from_config(cls, un: Mapping[str, Any]) -> Uncertainty:
        """From ``uncertainty``: percentages as fractions, degrees as rad."""
        return cls(
            inertia=float(un["inertia_pct"]) / 100.0,
            products=float(un["products_nm2"]),
            thrust=float(un["thrust_pct"]) / 100.0,
            thruster_misalignment=float(un["thruster_misalignment_deg"]) * DEG,
            center_of_mass=float(un["center_of_mass_m"]),
        )


@dataclass(frozen=True)
class Failure:
    """Safe-mode triggers: depointing (rad); body rate (rad/s) in inertial hold (``rate``) and
    during the burn or commanded manoeuvres (``burn_rate``), held for longer than
    ``rate_persistence_s``; the busiest thruster's demanded on-time fraction (capped at 1:
    the demand does not fit in the cycle), averaged over the last ``torque_window_s``, above
    ``torque_duty``."""

    attitude: float
    rate: float
    burn_rate: float
    rate_persistence_s: float
    torque_duty: float
    torque_window_s: float

    @classmethod
    def from_config(cls, fa: Mapping[str, Any]) -> Failure:
        """From ``failure``, angles and rates in rad."""
        return cls(
            attitude=float(fa["attitude_deg"]) * DEG,
            rate=float(fa["rate_deg_s"]) * DEG,
            burn_rate=float(fa["burn_rate_deg_s"]) * DEG,
            rate_persistence_s=float(fa["rate_persistence_s"]),
            torque_duty=float(fa["torque_duty"]),
            torque_window_s=float(fa["torque_window_s"]),
        )


@dataclass(frozen=True)
class Spacecraft:
    """Everything the simulator needs that does not change from run to run."""

    ts: float
    n_samples: int
    substeps: int
    inertia: Array
    center_of_mass: Array
    flexible: Flexible
    thrusters: Thrusters
    engine: Engine
    gyro: Gyro
    star_tracker: StarTracker
    disturbance_estimate: DisturbanceEstimate
    controller: Controller
    uncertainty: Uncertainty
    failure: Failure
    gyro_drift_rate: float  # rad/s per s

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> Spacecraft:
        """Build from a config dictionary already validated against ``config/schema.yaml``."""
        sc = cfg["spacecraft"]
        J = np.asarray(sc["inertia"], dtype=float)
        return cls(
            ts=float(cfg["ts"]),
            n_samples=int(cfg["n_samples"]),
            substeps=int(sc["integrator"]["substeps"]),
            inertia=J,
            center_of_mass=np.asarray(sc["center_of_mass"], dtype=float),
            flexible=Flexible.from_config(sc["flexible"]),
            thrusters=Thrusters.from_config(sc["thrusters"]),
            engine=Engine.from_config(sc["engine"]),
            gyro=Gyro.from_config(cfg["sensors"]["gyro"]),
            star_tracker=StarTracker.from_config(cfg["sensors"]["star_tracker"]),
            disturbance_estimate=DisturbanceEstimate.from_config(
                cfg["sensors"]["disturbance_estimate"]
            ),
            controller=Controller.from_config(cfg["controller"], J),
            uncertainty=Uncertainty.from_config(cfg["uncertainty"]),
            failure=Failure.from_config(cfg["failure"]),
            gyro_drift_rate=float(cfg["faults"]["gyro_drift_deg_s_per_s"]) * DEG,
        )
