"""The config's rules that the plant decides: a positive-definite inertia, a thruster layout
that can produce every torque, a sample time the attitude loop and the integrator can run at,
fault times inside the horizon and on the sample grid, burns inside the run; and the check of
a simulation that still diverged."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from mexfdi import signals
from mexfdi.errors import ConfigError
from mexfdi.spacecraft.faults import Fault, FaultError
from mexfdi.spacecraft.params import Flexible, Thrusters
from mexfdi.spacecraft.thrusters import allocation_table, torque_per_newton
from mexfdi.telemetry import first_offence

#: RK4's stability limit on the imaginary axis, |h·λ| ≤ 2√2.
RK4_LIMIT = 2.0 * np.sqrt(2.0)


def _eigvalsh(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric matrix; NaN where they cannot be computed (overflow)."""
    try:
        return np.linalg.eigvalsh(M)
    except ValueError:  # LinAlgError included: non-finite entries after an overflow
        return np.full(M.shape[0], np.nan)


def _check_inertia(cfg: Mapping[str, Any]) -> None:
    """A physical inertia: symmetric, positive definite, and the arrays' couplings below it."""
    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    if not np.allclose(J, J.T):
        raise ConfigError(f"config key 'spacecraft.inertia': value {J.tolist()} is not symmetric")
    eig = _eigvalsh(J)
    if not eig.min() > 0.0:
        raise ConfigError(
            f"config key 'spacecraft.inertia': value {J.tolist()} is not positive definite "
            f"(eigenvalues {np.round(eig, 3).tolist()} kg·m²)"
        )
    # Triangle inequality of principal moments: a physical body cannot violate it.
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
        raise ConfigError(
            f"config key 'spacecraft.inertia': principal moments {np.round(eig, 3).tolist()} "
            "violate the triangle inequality (no physical body has them)"
        )
    delta = Flexible.from_config(cfg["spacecraft"]["flexible"]).delta
    if delta.size and not _eigvalsh(J - delta @ delta.T).min() > 0.0:
        raise ConfigError(
            "config key 'spacecraft.flexible.modes': the couplings exceed the inertia "
            "(J − ΔΔᵀ is not positive definite)"
        )


def _check_direction(key: str, value: Any) -> None:
    """A direction the plant can normalise (as :mod:`mexfdi.spacecraft.params` does): its norm
    neither zero (nor so small that it underflows) nor so large that it overflows, either of
    which leaves the unit vector NaN or zero."""
    with np.errstate(all="ignore"):
        norm = float(np.linalg.norm(np.asarray(value, dtype=float)))
    if norm == 0.0:
        short = " (too short to normalise: its norm underflows)" if any(value) else ""
        raise ConfigError(f"config key {key!r}: value {value} is zero{short}")
    if not math.isfinite(norm):
        raise ConfigError(f"config key {key!r}: value {value} is too long to normalise (its "
                          "norm overflows); give the direction with components near 1")


#: How far out a scattered plant must stay physical, σ: a standard normal draw beyond it is
#: about one in 10⁹, against a study's thousands of plants.
SCATTER_SIGMA = 6.0


def _scattered_margin(J: np.ndarray, delta: np.ndarray, inertia: float,
                      products: float) -> float:
    """Smallest eigenvalue of ``J − ΔΔᵀ`` over the scattered plants :data:`SCATTER_SIGMA` out:
    every principal moment scaled by ``√max(1 ± kσ, 0.5)`` on each side and every product
    shifted by ``±kσ``, as :mod:`mexfdi.spacecraft.scenario` draws them (the corners: the
    smallest eigenvalue is concave in the products)."""
    k, worst = SCATTER_SIGMA, math.inf
    coupled = delta @ delta.T if delta.size else np.zeros((3, 3))
    for signs in itertools.product((-1.0, 1.0), repeat=3):
        s = np.sqrt(np.maximum(1.0 + k * inertia * np.array(signs), 0.5))
        Js = s[:, None] * J * s[None, :]
        for shifts in itertools.product((-1.0, 1.0), repeat=3):
            P = np.zeros((3, 3))
            for (i, j), d in zip(((0, 1), (0, 2), (1, 2)), shifts, strict=True):
                P[i, j] = P[j, i] = k * products * d
            worst = min(worst, float(_eigvalsh(Js + P - coupled).min()))
    return worst


def _check_scatter(cfg: Mapping[str, Any]) -> None:
    """The scattered plants (``uncertainty``) stay physical out to :data:`SCATTER_SIGMA`: the
    simulator stops at a draw whose ``J − ΔΔᵀ`` is not positive definite."""
    scattered = sorted(n for n, s in cfg["scenarios"].items() if s["plant"] == "scattered")
    if not scattered:
        return
    un = cfg["uncertainty"]
    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    delta = Flexible.from_config(cfg["spacecraft"]["flexible"]).delta
    inertia, products = float(un["inertia_pct"]) / 100.0, float(un["products_nm2"])
    worst = _scattered_margin(J, delta, inertia, products)
    if worst > 0.0:
        return
    key = ("uncertainty.products_nm2" if not _scattered_margin(J, delta, 0.0, products) > 0.0
           else "uncertainty.inertia_pct")
    other = ("uncertainty.inertia_pct", "uncertainty.products_nm2")[key.endswith("pct")]
    raise ConfigError(
        f"config key {key!r}: value {un[key.split('.')[1]]!r} with {other} "
        f"{un[other.split('.')[1]]!r} scatters the plants of scenarios {', '.join(scattered)} "
        f"out of physics: {SCATTER_SIGMA:g}σ out, J − ΔΔᵀ (spacecraft.inertia less "
        f"spacecraft.flexible.modes' couplings) is not positive definite (smallest eigenvalue "
        f"{worst:.3g} kg·m²) and the simulation of such a draw stops; lower the scatter"
    )


def _check_thrusters(cfg: Mapping[str, Any]) -> None:
    """Thruster and engine directions not zero, and a layout that can produce every torque."""
    for i, u in enumerate(cfg["spacecraft"]["thrusters"]["units"]):
        _check_direction(f"spacecraft.thrusters.units.{i}.direction", u["direction"])
    _check_direction("spacecraft.engine.direction", cfg["spacecraft"]["engine"]["direction"])
    th = cfg["spacecraft"]["thrusters"]
    thrusters = Thrusters.from_config(th)
    try:
        allocation_table(
            torque_per_newton(
                thrusters.positions,
                thrusters.directions,
                np.asarray(cfg["spacecraft"]["center_of_mass"], dtype=float),
            ),
            thrusters.force_n,
        )
    except ValueError as exc:
        raise ConfigError(
            f"config key 'spacecraft.thrusters.units' (with spacecraft.thrusters.force_n "
            f"{th['force_n']!r} and spacecraft.center_of_mass "
            f"{cfg['spacecraft']['center_of_mass']!r}): {exc}"
        ) from exc


def _check_faults(cfg: Mapping[str, Any]) -> None:
    """The campaign's faults are known, their times inside the horizon."""
    ts, n = float(cfg["ts"]), int(cfg["n_samples"])
    horizon = ts * n
    for name in cfg["campaign"]["faults"]:
        try:
            Fault(name, 0.0)
        except FaultError as exc:
            raise ConfigError(f"config key 'campaign.faults': {exc}") from exc
    for t in cfg["campaign"]["fault_times"]:
        try:
            Fault(cfg["campaign"]["faults"][0], float(t)).check_horizon(ts, n)
        except FaultError as exc:
            raise ConfigError(
                f"config key 'campaign.fault_times': value {t} is past the horizon {horizon:g} s "
                f"(n_samples × ts)"
            ) from exc


def _check_burns(cfg: Mapping[str, Any]) -> None:
    for name, sc in cfg["scenarios"].items():
        b0, b1 = sc["burn"]
        if b1 < b0:
            raise ConfigError(
                f"config key 'scenarios.{name}.burn': value {sc['burn']} ends before it starts"
            )


def loop_spectral_radius(bandwidth: float, damping: float, integral_time: float,
                         ts: float) -> float:
    """Spectral radius of one axis of the attitude loop sampled at ``ts``.

    The model of the flight software's loop on a rigid axis: the torque demand held over the
    control cycle, the attitude sampled at the cycle start, the rate from the gyro's angle
    increment over the last cycle (the integrating gyro), a PID with ``ω_n``, ``ζ`` and the
    integral time as in :meth:`mexfdi.spacecraft.Spacecraft.from_config` (gains per unit
    inertia). Below 1 the sampled loop is stable; at 1 or above every run diverges.
    """
    w, z, T = float(bandwidth), float(damping), float(ts)
    kp, kd, ki = w * w, 2.0 * z * w, w * w / float(integral_time)
    # State [θ_k, ω_k, θ_{k−1}, ∫θ]; u_k = −kp θ_k − kd (θ_k − θ_{k−1})/T − ki ∫θ.
    A = np.array([[1.0, T, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0],
                  [T, 0.0, 0.0, 1.0]])
    B = np.array([[T * T / 2.0], [T], [0.0], [0.0]])
    K = np.array([[kp + kd / T, 0.0, -kd / T, ki]])
    with np.errstate(all="ignore"):
        M = A - B @ K
    if not np.isfinite(M).all():
        return math.inf
    try:
        return float(np.max(np.abs(np.linalg.eigvals(M))))
    except np.linalg.LinAlgError:
        return math.inf


def fastest_mode_rad_s(cfg: Mapping[str, Any]) -> float:
    """Highest natural frequency of the free spacecraft with its flexible arrays, rad/s.

    The clamped modes stiffen when the body is free to counter-rotate: the frequencies are
    those of ``K v = ω² M v`` with ``M = [[J, Δ], [Δᵀ, I]]``, ``K = diag(0, Ω²)``. Zero for a
    rigid body.
    """
    fl = Flexible.from_config(cfg["spacecraft"]["flexible"])
    if fl.omega.size == 0:
        return 0.0
    from scipy.linalg import eigh

    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    k = fl.omega.size
    M = np.block([[J, fl.delta], [fl.delta.T, np.eye(k)]])
    Kmat = np.zeros((3 + k, 3 + k))
    Kmat[3:, 3:] = np.diag(fl.omega**2)
    try:
        with np.errstate(all="ignore"):
            lam = eigh(Kmat, M, eigvals_only=True)
    except (ValueError, np.linalg.LinAlgError):  # overflow to non-finite entries
        return math.inf
    top = float(lam.max())
    return math.inf if math.isnan(top) else math.sqrt(max(top, 0.0))


def _check_sample_time(cfg: Mapping[str, Any]) -> None:
    """The attitude loop and the integrator must be stable at ``ts`` (else the simulation
    fails every run or yields NaN)."""
    ts = float(cfg["ts"])
    co = cfg["controller"]
    for axis, w in zip("xyz", co["bandwidth_rad_s"], strict=True):
        rho = loop_spectral_radius(w, co["damping"], co["integral_time_s"], ts)
        if not rho < 1.0:
            raise ConfigError(
                f"config key 'ts': value {ts!r} is too long a control cycle for the {axis} "
                f"axis (controller.bandwidth_rad_s {w!r}, controller.damping "
                f"{co['damping']!r}, controller.integral_time_s {co['integral_time_s']!r}): "
                f"the sampled attitude loop is unstable (spectral radius {rho:.3g} ≥ 1, "
                f"ω_n·ts = {w * ts:.3g}); shorten ts or lower the bandwidth"
            )
    substeps = int(cfg["spacecraft"]["integrator"]["substeps"])
    w_max = fastest_mode_rad_s(cfg)
    h = ts / substeps
    if not h * w_max <= RK4_LIMIT:
        modes = cfg["spacecraft"]["flexible"]["modes"]
        i = int(np.argmax([m["frequency_hz"] for m in modes]))
        raise ConfigError(
            f"config key 'ts': value {ts!r} with spacecraft.integrator.substeps {substeps} "
            f"gives RK4 steps of {h:.3g} s, too long for the fastest flexible mode "
            f"({w_max:.3g} rad/s free, spacecraft.flexible.modes.{i}.frequency_hz "
            f"{modes[i]['frequency_hz']!r} clamped, with spacecraft.flexible.modes' couplings "
            f"and spacecraft.inertia): h·ω = {h * w_max:.3g} > 2√2 and the integration diverges; "
            f"raise spacecraft.integrator.substeps to at least "
            f"{math.ceil(ts * w_max / RK4_LIMIT) if math.isfinite(w_max) else 'more'} or "
            "shorten ts"
        )


def _check_fault_times(cfg: Mapping[str, Any]) -> None:
    """Fault times are distinct in the shard ids (``{t:g}``) and on the sample grid."""
    ts = float(cfg["ts"])
    seen_id: dict[str, float] = {}
    seen_k: dict[int, float] = {}
    for t in cfg["campaign"]["fault_times"]:
        tid = f"{float(t):g}"
        if tid in seen_id:
            raise ConfigError(
                f"config key 'campaign.fault_times': values {seen_id[tid]!r} and {t!r} share "
                f"the shard id time {tid!r} (fault times must differ in their first six "
                "significant digits)"
            )
        seen_id[tid] = t
        k = Fault("Gyro1Null", float(t)).onset_sample(ts)
        if k in seen_k:
            raise ConfigError(
                f"config key 'campaign.fault_times': values {seen_k[k]!r} and {t!r} fall on "
                f"the same sample {k} (ts = {ts!r} s): they are one experiment"
            )
        seen_k[k] = t


def check_simulation(cfg: Mapping[str, Any], data: np.ndarray, n_valid: np.ndarray,
                     what: str) -> None:
    """Stop with the config keys that drive a simulation when its valid part is not finite.

    A defence behind :func:`validate`'s bound on ``ts``: whatever slips past it diverges with
    a message naming ``ts`` and the keys of the loop and the integrator, not a telemetry
    column.

    Parameters
    ----------
    cfg : mapping
        The configuration simulated.
    data : ndarray, shape (runs, samples, signals)
        Simulated telemetry (NaN after a run stops).
    n_valid : ndarray of int, shape (runs,)
    what : str
        What was simulated, for the message (e.g. ``"scenario 'ident'"``).

    Raises
    ------
    ConfigError
    """
    hit = first_offence(data, np.asarray(n_valid))
    if hit is None:
        return
    r, k, j = hit
    co = cfg["controller"]
    raise ConfigError(
        f"{what}: the simulation diverged ({signals.COLUMNS[j]} = {data[r, k, j]} at run {r}, "
        f"sample {k}); the config keys that drive it: 'ts' (value {cfg['ts']!r}), "
        f"'spacecraft.integrator.substeps' ({cfg['spacecraft']['integrator']['substeps']!r}), "
        f"'controller.bandwidth_rad_s' ({co['bandwidth_rad_s']!r}), 'controller.damping' "
        f"({co['damping']!r}), 'spacecraft.flexible.modes'"
    )
