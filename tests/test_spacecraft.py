"""Independent verification of the spacecraft simulator (``mexfdi.spacecraft``).

What is verified, and against what:

- **Plant** (``kernel.integrate``, the compiled RK4 loop the simulator runs): the conservation
  laws of a torque-free body, computed here from first principles and not with the package's
  helpers: kinetic energy and inertial angular momentum ``R(q)(Jω + Δη̇)`` of the rigid and of
  the flexible body, quaternion norm (never renormalised), the energy balance of the damped
  modes; the 4th order of the integrator (halving the step divides the error by 2⁴); the
  free–free frequency of a flexible mode against the analytic constrained/unconstrained
  relation; the kinematic convention (Hamilton, scalar first, body→inertial,
  ``q̇ = ½ q ⊗ [0, ω]``) against a closed-form rotation.
- **Two forms of the same equations**: the kernel's derivative, RK4 step and quaternion
  helpers against the readable numpy reference (``dynamics``, ``quaternion``); the kernel's
  modulation, gyro and star-tracker outputs against ``thrusters`` and ``sensors``.
- **Thrusters**: torque directions against our own ``(p − c) × d``; pure-axis allocation;
  exact per-substep impulse against exact rational arithmetic; minimum on-time; the angular
  momentum a pulse gives the plant against torque × duration.
- **Faults**: bitwise identity with the fault-free run (common random numbers) before the
  onset, the signature of each of the seven lecture faults, the stuck valve's impulse on the
  plant.
- **Closed loop, determinism, batch invariance, failure criteria** (recomputed from the true
  state), **sensor statistics** (chi-square bounds), **bad configurations** (library and CLI).

Tolerances are stated and justified where they are used.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import subprocess
import sys
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import stats
from scipy.integrate import cumulative_simpson
from scipy.linalg import eigh

from mexfdi import config, signals
from mexfdi.spacecraft import (
    CRITERIA,
    LECTURE_FAULTS,
    Fault,
    Scenario,
    Spacecraft,
    draw,
    dynamics,
    kernel,
    sensors,
    simulate,
)
from mexfdi.spacecraft import quaternion as quat
from mexfdi.spacecraft import thrusters as thr
from mexfdi.spacecraft.params import Gyro

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "config.yaml"
EPS = np.finfo(float).eps
ARCSEC = np.pi / (180.0 * 3600.0)  # own constant, not the package's
ONSET_S = 50.0  # fault onset of the short campaign runs


# --------------------------------------------------------------------------------------------
# Helpers: configs, independent algebra, the plant alone
# --------------------------------------------------------------------------------------------


@functools.cache
def _base() -> dict[str, Any]:
    return config.load(CONFIG)


def make_config(mutate: Callable[[dict[str, Any]], Any] | None = None) -> dict[str, Any]:
    """A validated deep copy of config/config.yaml, edited by ``mutate``."""
    cfg = copy.deepcopy(_base())
    if mutate is not None:
        mutate(cfg)
    config.validate(cfg)
    return cfg


def short(cfg: dict[str, Any]) -> None:
    """150 s horizon (1500 samples), faults at 50 s; the campaign burn covers all of it."""
    cfg["n_samples"] = 1500
    cfg["campaign"]["fault_times"] = [ONSET_S]
    cfg["design"]["onset_s"] = ONSET_S


def hamilton(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product from its vector definition (p0q0 − p·q, p0 q + q0 p + p × q)."""
    p0, pv = p[..., :1], p[..., 1:]
    q0, qv = q[..., :1], q[..., 1:]
    return np.concatenate(
        (p0 * q0 - np.sum(pv * qv, -1, keepdims=True), p0 * qv + q0 * pv + np.cross(pv, qv)), -1
    )


def sandwich(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊗ [0, v] ⊗ q*``: body vector → inertial frame."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return hamilton(hamilton(q, np.concatenate((np.zeros((*v.shape[:-1], 1)), v), -1)), conj)[
        ..., 1:
    ]


def unit_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def plant(
    J: np.ndarray,
    s0: np.ndarray,
    h: float,
    steps: int,
    delta: np.ndarray | None = None,
    omega: np.ndarray | None = None,
    zeta: np.ndarray | None = None,
    torques: np.ndarray | None = None,
) -> np.ndarray:
    """Integrate the kernel's plant alone; returns (steps + 1, n) states."""
    delta = np.zeros((3, 0)) if delta is None else np.ascontiguousarray(delta, dtype=float)
    m = delta.shape[1]
    omega = np.zeros(m) if omega is None else np.asarray(omega, dtype=float)
    zeta = np.zeros(m) if zeta is None else np.asarray(zeta, dtype=float)
    torques = np.zeros((steps, 3)) if torques is None else np.ascontiguousarray(torques)
    Jinv = np.linalg.inv(J - delta @ delta.T)
    return kernel.integrate(
        np.ascontiguousarray(s0, dtype=float), torques, h, np.ascontiguousarray(J), Jinv,
        delta, 2.0 * zeta * omega, omega**2,
    )


def state(w0: Any, eta0: Any = (), etad0: Any = ()) -> np.ndarray:
    """``[1, 0, 0, 0, ω, η, η̇]``."""
    return np.concatenate(([1.0, 0.0, 0.0, 0.0], w0, eta0, etad0)).astype(float)


def energy(out: np.ndarray, J: np.ndarray, delta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """½ωᵀJω + ωᵀΔη̇ + ½η̇ᵀη̇ + ½ηᵀΩ²η, per row."""
    m = delta.shape[1]
    w, eta, etad = out[:, 4:7], out[:, 7 : 7 + m], out[:, 7 + m :]
    return (
        0.5 * np.einsum("ki,ij,kj->k", w, J, w)
        + np.einsum("ki,ij,kj->k", w, delta, etad)
        + 0.5 * np.sum(etad**2, 1)
        + 0.5 * np.sum(omega**2 * eta**2, 1)
    )


def momentum_inertial(out: np.ndarray, J: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """R(q)(Jω + Δη̇), per row, with our own sandwich product."""
    m = delta.shape[1]
    h_body = out[:, 4:7] @ J.T + out[:, 7 + m :] @ delta.T
    return sandwich(out[:, :4], h_body)


def col(data: np.ndarray, name: str) -> np.ndarray:
    return data[..., signals.index(name)]


def group(data: np.ndarray, name: str) -> np.ndarray:
    r = signals.indices(name)
    return data[..., r.start : r.stop]


@pytest.fixture(scope="module")
def base_sc() -> Spacecraft:
    return Spacecraft.from_config(make_config())


# --------------------------------------------------------------------------------------------
# Quaternion convention and the two forms of the quaternion helpers
# --------------------------------------------------------------------------------------------


def test_quaternion_helpers_agree_with_definitions() -> None:
    rng = np.random.default_rng(1)
    p, q = unit_quaternions(rng, 200), unit_quaternions(rng, 200)
    v = rng.standard_normal((200, 3))
    # Round-off of a handful of products of unit numbers: 1e-15 is ~5 ulp.
    np.testing.assert_allclose(quat.multiply(p, q), hamilton(p, q), atol=1e-15)
    np.testing.assert_allclose(quat.rotate(q, v), sandwich(q, v), atol=1e-14)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", quat.to_matrix(q), v), sandwich(q, v),
                               atol=1e-14)
    out = np.empty(4)
    err = np.empty(3)
    for k in range(20):
        kernel._qmul(p[k], q[k], out)
        np.testing.assert_allclose(out, hamilton(p[k], q[k]), atol=1e-15)
        phi = rng.standard_normal(3) * 10.0 ** rng.uniform(-14, 0)
        kernel._qexp(phi, out)
        np.testing.assert_allclose(out, quat.from_rotation_vector(phi), atol=1e-15)
        angle = kernel._qerr(p[k], q[k], err)
        np.testing.assert_allclose(err, quat.error_angles(p[k], q[k]), atol=1e-15)
        # acos near 1 amplifies round-off of δq0 (≈1e-16) to ≈1e-8 rad at worst.
        np.testing.assert_allclose(angle, quat.angle_between(p[k], q[k]), atol=1e-7)
    # Rotation by θ about e: error_angles = 2 sin(θ/2) e, angle_between = θ.
    e = np.array([1.0, 2.0, -2.0]) / 3.0
    q_rot = quat.from_rotation_vector(0.7 * e)
    np.testing.assert_allclose(quat.error_angles(np.array([1.0, 0, 0, 0]), q_rot),
                               2 * np.sin(0.35) * e, atol=1e-15)
    np.testing.assert_allclose(quat.angle_between(np.array([1.0, 0, 0, 0]), q_rot), 0.7,
                               atol=1e-15)


def test_kinematics_convention_body_rate_right_multiplication() -> None:
    # Spherical inertia: ω stays constant, so q(t) = q0 ⊗ exp(ω t) in closed form, with body
    # rates composing on the right. The body x axis of a spin about body z turns towards +y.
    J = 500.0 * np.eye(3)
    q0 = quat.from_rotation_vector(np.array([0.3, -0.2, 0.5]))
    w = np.array([0.02, -0.05, 0.08])
    h, steps = 0.025, 4000
    s0 = state(w)
    s0[:4] = q0
    out = plant(J, s0, h, steps)
    T = h * steps
    exact = hamilton(q0, quat.from_rotation_vector(w * T))
    # RK4 on q̇ = ½Ωq with |ω|h/2 ≈ 1.2e-3: global error ≈ T·|ω|⁵h⁴/... < 1e-12; 1e-11 margin.
    np.testing.assert_allclose(out[-1, :4], exact, atol=1e-11)
    spin = plant(J, state([0.0, 0.0, 0.1]), h, 400)  # 0.1 rad/s for 10 s = 1 rad about z
    np.testing.assert_allclose(sandwich(spin[-1, :4], np.array([1.0, 0, 0])),
                               [np.cos(1.0), np.sin(1.0), 0.0], atol=1e-12)


# --------------------------------------------------------------------------------------------
# 1. Torque-free rigid body
# --------------------------------------------------------------------------------------------


def test_rigid_body_torque_free_conservation(base_sc: Spacecraft) -> None:
    J = base_sc.inertia  # full tensor with products of inertia
    assert np.count_nonzero(J - np.diag(np.diag(J))) == 6
    w0 = np.array([0.1, -0.15, 0.2])  # rad/s, tumbling: the asymmetric body nutates
    h, steps = 0.025, 40000  # the simulator's substep, 1000 s
    out = plant(J, state(w0), h, steps)
    E = energy(out, J, np.zeros((3, 0)), np.zeros(0))
    H = momentum_inertial(out, J, np.zeros((3, 0)))
    # The body really tumbles: body rates change by O(1), so conservation is not trivial.
    assert np.ptp(out[:, 4:7], axis=0).min() > 0.05
    # RK4 errors at this step, from the Richardson estimate of the runs at 2h (err(2h)/16):
    # energy ≈ 3e-13, |ΔH|/|H| ≈ 8e-12, norm ≈ 6e-13; round-off over 4e4 steps ≲ 4e4·ε ≈ 1e-11.
    # A wrong term of the Euler equation or kinematics gives errors of order 1e-3…1.
    assert np.abs(E / E[0] - 1.0).max() < 1e-11
    assert np.abs(H - H[0]).max() / np.linalg.norm(H[0]) < 1e-10
    # No renormalisation: RK4 shrinks |q| by (|ω|h/2)⁶/144 per step (≈1e-17 here) + round-off.
    assert np.abs(np.linalg.norm(out[:, :4], axis=1) - 1.0).max() < 1e-11


def test_rigid_body_rk4_is_fourth_order(base_sc: Spacecraft) -> None:
    J = base_sc.inertia
    w0 = np.array([0.1, -0.15, 0.2])
    T = 200.0
    ref = plant(J, state(w0), T / 64000, 64000)[-1]  # h = 3.1 ms: error ≈ 16⁻⁴ of the h=0.05 one
    errs, energy_errs = [], []
    for h in (0.1, 0.05):
        out = plant(J, state(w0), h, round(T / h))
        errs.append(np.linalg.norm(out[-1] - ref))
        E = energy(out, J, np.zeros((3, 0)), np.zeros(0))
        energy_errs.append(np.abs(E - E[0]).max())
    # Global error ∝ h⁴: halving h divides it by 16 (measured 16.1). A 3rd- or 5th-order
    # method would give 8 or 32.
    assert 15.0 < errs[0] / errs[1] < 17.5
    # The energy error ratio tends to 16 too, with an O(h) correction from the next term
    # (measured ≈ 18.6 at these steps); the band still excludes 8 and 32.
    assert 13.0 < energy_errs[0] / energy_errs[1] < 24.0


# --------------------------------------------------------------------------------------------
# 2. Flexible body: conservation and dissipation
# --------------------------------------------------------------------------------------------


def _flex_initial() -> np.ndarray:
    rng = np.random.default_rng(7)
    return state([0.05, -0.08, 0.1], 0.01 * rng.standard_normal(6), 0.01 * rng.standard_normal(6))


def _rk4_modal_loss(base_sc: Spacecraft, s0: np.ndarray, h: float, steps: int) -> float:
    """RK4's own energy loss on the flexible run, predicted from its stability polynomial.

    RK4 multiplies an undamped oscillator's energy by |R(iωh)|² = 1 − (ωh)⁶/72 + (ωh)⁸/576
    per step. Decomposing the initial state on the free–free modes of the linearised plant
    (mass [[J, Δ], [Δᵀ, I]], stiffness diag(0, Ω²), M-orthonormal shapes φ_i, modal energy
    E_i = ½(φ_iᵀMv)² + ½ω_i²(φ_iᵀMx)²) gives the loss Σ E_i (1 − |R(iω_i h)|^(2·steps)), as a
    fraction of the initial energy. The rigid part's own RK4 error is ~1e-13.
    """
    fl = base_sc.flexible
    m = fl.omega.size
    M = np.block([[base_sc.inertia, fl.delta], [fl.delta.T, np.eye(m)]])
    K = np.diag(np.concatenate((np.zeros(3), fl.omega**2)))
    w2, phi = eigh(K, M)
    w2, phi = w2[3:], phi[:, 3:]  # drop the three rigid (zero-frequency) modes
    x = np.concatenate((np.zeros(3), s0[7 : 7 + m]))
    v = np.concatenate((s0[4:7], s0[7 + m :]))
    e_i = 0.5 * (phi.T @ M @ v) ** 2 + 0.5 * w2 * (phi.T @ M @ x) ** 2
    y = np.sqrt(w2) * h
    loss = e_i * (1.0 - (1.0 - y**6 / 72 + y**8 / 576) ** steps)
    return float(loss.sum() / energy(s0[None], base_sc.inertia, fl.delta, fl.omega)[0])


@pytest.mark.parametrize(("h", "steps"), [(0.005, 20000), (0.025, 4000)])
def test_flexible_undamped_conserves_energy_and_momentum(
    base_sc: Spacecraft, h: float, steps: int
) -> None:
    fl = base_sc.flexible
    assert fl.omega.size == 6
    J = base_sc.inertia
    s0 = _flex_initial()
    # 100 s; h = 25 ms is the simulator's substep (ωh = 0.39 for the torsion mode).
    out = plant(J, s0, h, steps, fl.delta, fl.omega, np.zeros(6))
    E = energy(out, J, fl.delta, fl.omega)
    H = momentum_inertial(out, J, fl.delta)
    # The exact flow conserves E. The only change is RK4's known numerical dissipation of the
    # modes (1.3e-7 at 5 ms, 3.7e-4 at 25 ms), predicted independently; measured agreement
    # 0.2–0.5 % (the gyroscopic coupling to the 0.1 rad/s tumble is not in the linear
    # prediction): 2 %. A wrong term in the equations changes E by ~0.2 (e.g. inv(J) in place
    # of inv(J − ΔΔᵀ)).
    loss = _rk4_modal_loss(base_sc, s0, h, steps)
    assert E[-1] / E[0] - 1.0 == pytest.approx(-loss, rel=0.02)
    assert np.all(np.diff(E) <= 16 * EPS * E[0])  # RK4 only ever removes energy here
    # Angular momentum is conserved by the exact flow; RK4 error O(h⁴) ≈ 2e-14 at 5 ms (1e-10
    # at 25 ms, Richardson), round-off ≲ steps·ε ≈ 4e-12.
    assert np.abs(H - H[0]).max() / np.linalg.norm(H[0]) < (1e-11 if h < 0.01 else 1e-9)
    assert np.abs(np.linalg.norm(out[:, :4], axis=1) - 1.0).max() < 1e-10
    # The modes really exchange momentum with the body (not a decoupled run).
    assert np.ptp(out[:, 4:7] @ J.T, axis=0).max() > 1e-3 * np.linalg.norm(H[0])


def test_flexible_damped_energy_balance(base_sc: Spacecraft) -> None:
    fl = base_sc.flexible
    J = base_sc.inertia
    s0 = _flex_initial()
    h, steps = 0.005, 20000
    out = plant(J, s0, h, steps, fl.delta, fl.omega, fl.zeta)
    E = energy(out, J, fl.delta, fl.omega)
    H = momentum_inertial(out, J, fl.delta)
    # dE/dt = −Σ 2ζΩ η̇² ≤ 0: monotonic decrease, up to the round-off of evaluating E (~10 ε E).
    assert np.all(np.diff(E) <= 16 * EPS * E[0])
    assert E[-1] < E[0] * (1 - 1e-4)  # and it does dissipate (ζ = 0.5 %, 100 s)
    # Energy balance E(t) − E(0) = −∫ Σ 2ζΩη̇² dt, the integral by Simpson's rule (error
    # O(h⁴) ≈ 1e-12 relative).
    m = fl.omega.size
    power = np.sum(2 * fl.zeta * fl.omega * out[:, 7 + m :] ** 2, 1)
    dissipated = cumulative_simpson(power, dx=h, initial=0.0)
    balance = np.abs(E - E[0] + dissipated).max() / E[0]
    # RK4's own dissipation is at most that of the undamped run (1.3e-7, predicted above).
    assert balance < 2.0 * _rk4_modal_loss(base_sc, s0, h, steps) + 1e-10
    assert balance < 1e-3 * dissipated[-1] / E[0]  # the balance is far tighter than the effect
    # Internal damping cannot change the total angular momentum.
    assert np.abs(H - H[0]).max() / np.linalg.norm(H[0]) < 1e-11


# --------------------------------------------------------------------------------------------
# 3. Kernel derivative ≡ numpy reference
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("coupling", ["config", "random", "rigid"])
def test_kernel_derivative_matches_numpy_reference(base_sc: Spacecraft, coupling: str) -> None:
    rng = np.random.default_rng({"config": 1, "random": 2, "rigid": 3}[coupling])
    J = base_sc.inertia
    if coupling == "config":
        delta, omega, zeta = base_sc.flexible.delta, base_sc.flexible.omega, base_sc.flexible.zeta
    elif coupling == "random":
        delta = 4.0 * rng.standard_normal((3, 4))
        omega, zeta = rng.uniform(1.0, 20.0, 4), rng.uniform(0.0, 0.1, 4)
    else:
        delta, omega, zeta = np.zeros((3, 0)), np.zeros(0), np.zeros(0)
    delta = np.ascontiguousarray(delta)
    m = omega.size
    body = dynamics.Body(J[None], delta, omega, zeta)
    Jinv = np.linalg.inv(J - delta @ delta.T)
    out = np.empty(7 + 2 * m)
    for _ in range(25):
        s = np.concatenate((unit_quaternions(rng, 1)[0], 0.2 * rng.standard_normal(3),
                            0.05 * rng.standard_normal(2 * m)))
        T = 5.0 * rng.standard_normal(3)
        kernel._derivative(s, T, J, Jinv, delta, 2 * zeta * omega, omega**2, out)
        ref = dynamics.derivative(body, s[None], T[None])[0]
        # Same algebra, different summation order: differences are a few ulp of the largest
        # term (|ω × h| ≈ 40 N·m) times cond(J − ΔΔᵀ) ≈ 3, divided by J: ≪ 1e-13 absolute.
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-13)
        # One RK4 step of each form.
        h = 0.025
        k_step = plant(J, s, h, 1, delta, omega, zeta, T[None])[-1]
        np.testing.assert_allclose(k_step, dynamics.rk4_step(body, s[None], T[None], h)[0],
                                   rtol=1e-12, atol=1e-14)
        # The package's conserved quantities are the ones derived here.
        np.testing.assert_allclose(dynamics.kinetic_energy(body, s[None]),
                                   energy(s[None], J, delta, omega), rtol=1e-13)
        np.testing.assert_allclose(dynamics.angular_momentum_inertial(body, s[None]),
                                   momentum_inertial(s[None], J, delta), rtol=1e-13, atol=1e-13)


# --------------------------------------------------------------------------------------------
# 4. Independent reference: free–free frequency of a coupled mode
# --------------------------------------------------------------------------------------------


def test_single_axis_free_free_frequency() -> None:
    # One axis (z, principal, J = 930 kg·m²) coupled to one clamped mode (δ = 17 kg^0.5·m,
    # Ω = 2π·0.5 rad/s, ζ = 0). With ω and h = Jω + δη̇ both along z, ω × h = 0 exactly, so the
    # single-axis equations are exact (no linearisation needed):
    #     J ω̇ + δ η̈ = 0                    (1)  → ω̇ = −δ η̈ / J
    #     η̈ + Ω² η + δ ω̇ = 0               (2)  → η̈ (1 − δ²/J) + Ω² η = 0
    # so the unconstrained (free–free) frequency is ω_f = Ω √(J / (J − δ²)), and from (1) with
    # h = 0 at rest: ω = −δ η̇ / J. From η(0) = η0, η̇(0) = 0: η = η0 cos ω_f t.
    Jz, d, Om = 930.0, 17.0, 2 * np.pi * 0.5
    J = np.diag([830.0, 300.0, Jz])
    w_f = Om * np.sqrt(Jz / (Jz - d**2))
    assert w_f / Om > 1.2  # the clamped frequency would be a gross failure
    eta0, h, steps = 1e-3, 0.005, 12000  # 60 s, 36 periods
    out = plant(J, state([0, 0, 0], [eta0], [0.0]), h, steps,
                np.array([[0.0], [0.0], [d]]), np.array([Om]), np.zeros(1))
    t = h * np.arange(steps + 1)
    eta = out[:, 7]
    # Frequency from the zero crossings (linear interpolation, error O(h³) at a crossing).
    i = np.flatnonzero(np.sign(eta[:-1]) != np.sign(eta[1:]))
    tc = t[i] - eta[i] * h / (eta[i + 1] - eta[i])
    half_period = np.polyfit(np.arange(tc.size), tc, 1)[0]
    # RK4 phase error (ω_f h)⁵/120 per step ≈ 2e-11 → 1e-9 relative; interpolation ~1e-9.
    assert abs(np.pi / half_period / w_f - 1.0) < 1e-6
    # Whole trajectory against the closed form (RK4 global error ≈ 3e-7 of η0 after 60 s).
    np.testing.assert_allclose(eta, eta0 * np.cos(w_f * t), atol=1e-6 * eta0)
    np.testing.assert_allclose(out[:, 6], -d * out[:, 8] / Jz, atol=1e-15)
    assert np.all(out[:, 4:6] == 0.0)


# --------------------------------------------------------------------------------------------
# 5. Thrusters
# --------------------------------------------------------------------------------------------


def test_least_squares_allocation_meets_the_bounded_optimum(base_sc: Spacecraft) -> None:
    """Saturated demands: the coordinate-descent allocation against scipy's bounded least
    squares (an independent active-set solver), the compiled loop against the numpy form,
    and the case it exists for, a stuck-open thruster 2 during the burn."""
    from scipy.optimize import lsq_linear

    from mexfdi.spacecraft.kernel import _bounded_lsq

    tau = thr.torque_per_newton(base_sc.thrusters.positions, base_sc.thrusters.directions,
                                base_sc.center_of_mass) * base_sc.thrusters.force_n
    table = thr.allocation_table(tau / base_sc.thrusters.force_n, base_sc.thrusters.force_n)
    rng = np.random.default_rng(5)
    demand = rng.standard_normal((300, 3)) * np.array([8.0, 15.0, 12.0])
    f, sat = thr.allocate(table, demand, "least_squares")
    assert sat.sum() > 50 and (~sat).sum() > 50
    assert np.all((f >= 0.0) & (f <= 1.0))
    # Where the demand fits, the table's pure-axis split, untouched.
    np.testing.assert_array_equal(f[~sat], thr.allocate(table, demand[~sat])[0])
    err = np.linalg.norm(f @ tau - demand, axis=1)
    for i in np.flatnonzero(sat):
        best = lsq_linear(tau.T, demand[i], bounds=(0.0, 1.0), tol=1e-12)
        assert err[i] <= np.linalg.norm(tau.T @ best.x - demand[i]) + 1e-3
    frac, resid = np.empty(8), np.empty(3)
    tau_sq = np.einsum("jc,jc->j", tau, tau)
    for i in np.flatnonzero(sat)[:20]:
        frac[:] = thr.split(table, demand[i])
        _bounded_lsq(tau, tau_sq, demand[i], frac, resid)
        np.testing.assert_allclose(frac, f[i], rtol=0, atol=1e-12)
    # Thruster 2 stuck open with 1 N·m of engine torque about x and y: the table needs
    # thruster 5 beyond the whole cycle; the eight thrusters together still hold it exactly
    # (4 of them, two at full cycle; found by linprog during the design).
    need = -tau[1] - np.array([1.0, 1.0, 0.0])
    clip, sat1 = thr.allocate(table, need[None], "clip")
    assert sat1[0] and np.linalg.norm(clip[0] @ tau - need) > 0.5  # clipped: 0.9 N·m short
    held, _ = thr.allocate(table, need[None], "least_squares")
    assert np.linalg.norm(held[0] @ tau - need) < 1e-3


def test_thruster_torque_geometry() -> None:
    sc_cfg = _base()["spacecraft"]
    c = np.asarray(sc_cfg["center_of_mass"], dtype=float)
    expected = []
    for u in sc_cfg["thrusters"]["units"]:
        p = np.asarray(u["position"], dtype=float) - c
        d = np.asarray(u["direction"], dtype=float)
        d = d / np.sqrt(d @ d)
        expected.append([p[1] * d[2] - p[2] * d[1], p[2] * d[0] - p[0] * d[2],
                         p[0] * d[1] - p[1] * d[0]])
    sc = Spacecraft.from_config(make_config())
    got = thr.torque_per_newton(sc.thrusters.positions, sc.thrusters.directions,
                                sc.center_of_mass)
    np.testing.assert_allclose(got, expected, atol=1e-15)
    assert np.all(np.linalg.norm(got, axis=1) > 0.3)  # every thruster has a lever arm


def test_allocation_table_is_solved_once_per_geometry(base_sc: Spacecraft) -> None:
    tpn = thr.torque_per_newton(base_sc.thrusters.positions, base_sc.thrusters.directions,
                                base_sc.center_of_mass)
    a = thr.allocation_table(tpn, base_sc.thrusters.force_n)
    b = thr.allocation_table(tpn.copy(order="F"), base_sc.thrusters.force_n)
    assert a is b  # the same geometry in another layout: the shared table
    with pytest.raises(ValueError, match="read-only"):
        a.positive[0, 0] = 1.0
    # Another geometry or thrust is solved afresh.
    c = thr.allocation_table(tpn, 2.0 * base_sc.thrusters.force_n)
    assert c is not a
    np.testing.assert_allclose(c.capacity, 2.0 * a.capacity, rtol=1e-9)
    np.testing.assert_array_equal(c.torque, tpn * (2.0 * base_sc.thrusters.force_n))
    with pytest.raises(ValueError, match="cannot produce"):
        thr.allocation_table(np.abs(tpn), base_sc.thrusters.force_n)


def test_allocation_gives_pure_torques(base_sc: Spacecraft) -> None:
    tau = thr.torque_per_newton(base_sc.thrusters.positions, base_sc.thrusters.directions,
                                base_sc.center_of_mass) * base_sc.thrusters.force_n
    table = thr.allocation_table(tau / base_sc.thrusters.force_n, base_sc.thrusters.force_n)
    for sign, rows in ((1.0, table.positive), (-1.0, table.negative)):
        # HiGHS solves the equality constraints to ~1e-9 (its feasibility tolerance).
        np.testing.assert_allclose(rows @ tau, sign * np.eye(3), atol=1e-9)
        assert np.all(rows >= -1e-12)
    for i in range(3):
        for s, rows in ((0, table.positive), (1, table.negative)):
            # The capacity is the largest pure torque whose busiest thruster fits in the cycle.
            assert table.capacity[i, s] * rows[i].max() == pytest.approx(1.0, rel=1e-12)
            e = np.zeros((1, 3))
            e[0, i] = (1 if s == 0 else -1) * 0.999 * table.capacity[i, s]
            f, sat = thr.allocate(table, e)
            assert not sat[0] and 0.0 <= f.min() and f.max() <= 1.0
            np.testing.assert_allclose(f @ tau, e, atol=1e-8)
    rng = np.random.default_rng(3)
    demand = rng.standard_normal((2000, 3)) * np.array([6.0, 12.0, 9.0])
    f, sat = thr.allocate(table, demand)
    assert sat.any() and (~sat).any()
    assert np.all((f >= -1e-12) & (f <= 1.0 + 1e-15))
    torque = f @ tau
    np.testing.assert_allclose(torque[~sat], demand[~sat], atol=1e-8)
    # Saturated: scaled down together, direction kept.
    cosine = np.sum(torque[sat] * demand[sat], 1) / (
        np.linalg.norm(torque[sat], axis=1) * np.linalg.norm(demand[sat], axis=1))
    np.testing.assert_allclose(cosine, 1.0, atol=1e-12)
    assert np.all(np.linalg.norm(torque[sat], axis=1) < np.linalg.norm(demand[sat], axis=1))


def test_substep_fractions_deliver_exact_impulse(base_sc: Spacecraft) -> None:
    ts, n_sub = base_sc.ts, base_sc.substeps
    h = ts / n_sub
    rng = np.random.default_rng(5)
    runs = 300
    durations = rng.uniform(0.0, ts, (runs, 8)) * (rng.uniform(size=(runs, 8)) < 0.8)
    durations[:, 0] = rng.uniform(0.0, ts, runs)
    delay = rng.uniform(0.0, 1.0, runs) * (ts - durations.max(axis=1))  # arbitrary, unaligned
    sub = thr.substep_fractions(delay, durations, ts, n_sub)
    assert np.all((sub >= 0.0) & (sub <= 1.0 + 1e-15))
    # Sum × h gives the duration back: a few ulp of ts (ulp(0.1) = 1.4e-17).
    np.testing.assert_allclose(sub.sum(axis=2) * h, durations, rtol=0, atol=1e-15)
    # Each fraction against exact rational arithmetic on the same float inputs.
    H = Fraction(ts) / n_sub
    for r in range(0, runs, 30):
        a = Fraction(delay[r])
        for j in range(8):
            b = a + Fraction(durations[r, j])
            for i in range(n_sub):
                exact = max(min(b, (i + 1) * H) - max(a, i * H), Fraction(0)) / H
                assert abs(sub[r, j, i] - float(exact)) < 1e-14


def test_minimum_on_time(base_sc: Spacecraft) -> None:
    ts, t_min = base_sc.ts, base_sc.thrusters.min_on_time_s
    assert t_min == pytest.approx(0.04 / 10.0)  # minimum impulse bit / thrust
    d = np.array([[t_min * (1 - 1e-9), t_min * (1 + 1e-9), 0.0, 0.05, 0.0, 0.0, 0.0, 0.0]])
    p = thr.modulate(d / ts, np.zeros((1, 8)), ts, t_min)
    np.testing.assert_array_equal(p.durations[0, [0, 2]], 0.0)
    np.testing.assert_allclose(p.durations[0, [1, 3]], d[0, [1, 3]], rtol=1e-15)
    assert p.delay[0] == pytest.approx(0.5 * (ts - 0.05), abs=1e-17)  # centres the longest pulse
    # The short pulse is carried, not lost: it fires next cycle with the next demand added.
    np.testing.assert_allclose(p.carry[0, 0], d[0, 0], rtol=1e-15)
    q = thr.modulate(d / ts, p.carry, ts, t_min)
    np.testing.assert_allclose(q.durations[0, 0], 2 * d[0, 0], rtol=1e-15)
    # A thruster the demand stops using drops its accumulator.
    z = thr.modulate(np.zeros((1, 8)), p.carry, ts, t_min)
    np.testing.assert_array_equal(z.carry, 0.0)


def test_accumulated_impulse_follows_a_small_demand(base_sc: Spacecraft) -> None:
    """A constant demand below the minimum impulse bit is delivered on average, exactly."""
    ts, t_min = base_sc.ts, base_sc.thrusters.min_on_time_s
    f = np.full((1, 8), 0.3 * t_min / ts)  # 30 % of the minimum on-time per cycle
    carry = np.zeros((1, 8))
    fired = 0.0
    cycles = 1000
    for _ in range(cycles):
        p = thr.modulate(f, carry, ts, t_min)
        carry = p.carry
        fired += p.durations[0, 0]
    # Demanded on-time = fired + what is still in the accumulator (impulse is conserved).
    np.testing.assert_allclose(fired + carry[0, 0], cycles * f[0, 0] * ts, rtol=1e-12)
    assert carry[0, 0] < t_min


def test_single_pulse_angular_impulse(base_sc: Spacecraft) -> None:
    """ΔH of the plant after one pulse = torque × duration, whatever the pulse timing."""
    ts, n_sub = base_sc.ts, base_sc.substeps
    tau = thr.torque_per_newton(base_sc.thrusters.positions, base_sc.thrusters.directions,
                                base_sc.center_of_mass) * base_sc.thrusters.force_n
    dur = np.zeros((1, 8))
    dur[0, 2] = 0.0421  # thruster 3, 42.1 ms
    for scale, delay in ((1e6, 0.0137), (1e6, 0.0291), (1.0, 0.0137)):
        J = scale * base_sc.inertia
        sub = thr.substep_fractions(np.array([delay]), dur, ts, n_sub)[0]  # (8, substeps)
        torques = sub.T @ tau  # (substeps, 3), torque held over each RK4 substep
        out = plant(J, state([0, 0, 0]), ts / n_sub, n_sub, torques=torques)
        dH = momentum_inertial(out[-1:], J, np.zeros((3, 0)))[0]
        expected = tau[2] * dur[0, 2]
        # dH_I/dt = R(q)T: the torque turns with the body, by at most the attitude change θ
        # during the cycle; for a body at rest RK4 is exact on the linear part. With J×1e6,
        # θ ≈ 1e-10 and the check is to round-off; with the real J, tolerance θ (≈ 6e-5).
        theta = np.linalg.norm(quat.error_angles(out[0, :4], out[-1, :4]))  # small angles
        assert np.linalg.norm(dH - expected) <= (theta + 1e-12) * np.linalg.norm(expected)
        assert theta < 1e-3


def _ident_short() -> tuple[Spacecraft, Any, dict[str, Any]]:
    cfg = make_config(short)
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("ident", cfg)
    return sc, scen, cfg


def test_kernel_modulation_matches_thrusters_module() -> None:
    sc, scen, cfg = _ident_short()
    scen = dataclasses.replace(scen, burn=(20.0, 130.0))  # hold, burn, hold
    res = simulate(sc, scen, cfg["seed"], [0])
    data = res.data[0]
    ts = sc.ts
    tau_nom = thr.torque_per_newton(sc.thrusters.positions, sc.thrusters.directions,
                                    sc.center_of_mass) * sc.thrusters.force_n
    table = thr.allocation_table(tau_nom / sc.thrusters.force_n, sc.thrusters.force_n)
    f, _ = thr.allocate(table, group(data, "torque")[:, :3], cfg["controller"]["saturation"])
    cmd = np.stack([col(data, f"cpse.duration{k}") for k in range(1, 9)], 1)
    flags = np.stack([col(data, f"cpse.flag{k}") for k in range(1, 9)], 1)
    valves = group(data, "thruster")
    # Replay the numpy modulator over the recorded demands, accumulator included.
    carry = np.zeros((1, 8))
    dur = np.empty_like(cmd)
    delay = np.empty(sc.n_samples)
    for k in range(sc.n_samples):
        p = thr.modulate(f[k : k + 1], carry, ts, sc.thrusters.min_on_time_s)
        carry, dur[k], delay[k] = p.carry, p.durations[0], p.delay[0]
    # Same arithmetic in another order: a few ulp of ts.
    np.testing.assert_allclose(cmd, dur, rtol=0, atol=1e-15)
    np.testing.assert_allclose(col(data, "cpse.delay"), delay, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(flags, cmd > 0)
    np.testing.assert_array_equal(valves, flags)  # the valve drive is the command
    assert (cmd[cmd > 0] >= sc.thrusters.min_on_time_s * (1 - 1e-12)).all()
    small = (f * ts > 0) & (f * ts < sc.thrusters.min_on_time_s)
    assert small.any()  # the accumulator is exercised
    np.testing.assert_allclose(group(data, "torque")[:, 3:], (dur / ts) @ tau_nom, atol=1e-12)
    k = np.arange(sc.n_samples)
    np.testing.assert_array_equal(col(data, "cpse.mode"), (k >= 200) & (k < 1300))


# --------------------------------------------------------------------------------------------
# 6. Faults
# --------------------------------------------------------------------------------------------

RUNS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def campaign_short() -> dict[str, Any]:
    cfg = make_config(short)
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    d = draw(sc, scen, cfg["seed"], RUNS)
    out: dict[str, Any] = {"cfg": cfg, "sc": sc, "scen": scen, "draws": d}
    out["None"] = simulate(sc, scen, cfg["seed"], RUNS, draws=d)
    for name in LECTURE_FAULTS:
        out[name] = simulate(sc, scen, cfg["seed"], RUNS, Fault(name, ONSET_S), draws=d)
    return out


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


@pytest.mark.parametrize("name", LECTURE_FAULTS)
def test_fault_identical_before_onset(campaign_short: dict[str, Any], name: str) -> None:
    ok, bad = campaign_short["None"], campaign_short[name]
    k0 = Fault(name, ONSET_S).onset_sample(campaign_short["sc"].ts)
    assert k0 == 500
    # Common random numbers: same plant and noise, so bitwise equal before the onset.
    assert _same(bad.data[:, :k0], ok.data[:, :k0])
    # The state at t_k0 precedes the fault's action.
    assert _same(bad.q_true[:, : k0 + 1], ok.q_true[:, : k0 + 1])
    assert _same(bad.omega_true[:, : k0 + 1], ok.omega_true[:, : k0 + 1])
    row_ok, row_bad = ok.data[:, k0], bad.data[:, k0]
    if name.startswith("Thruster"):
        # The flight computer's telemetry of cycle k0 (commands, valve drive, expected torque)
        # and the measurements at t_k0 do not see a stuck valve (catalogue: "a stuck valve
        # does not show"); it shows through the dynamics from k0 + 1.
        assert _same(row_bad, row_ok)
    else:
        # Gyro faults change only the faulty channel at k0; triad B, star tracker, true
        # depointing and disturbance estimate are untouched before the plant reacts.
        for g in ("attitude", "quaternion", "disturbance"):
            assert _same(group(row_bad, g), group(row_ok, g))
        for k in (2, 3, 4, 5, 6):
            assert _same(col(row_bad, f"gyro.g{k}"), col(row_ok, f"gyro.g{k}"))
    # And the fault does act: the runs differ from the onset on.
    assert not _same(bad.data[:, k0:], ok.data[:, k0:])


def tight_attitude(cfg: dict[str, Any]) -> None:
    """The short runs under a 0.01° depointing limit: of runs 0–7, fault-free, 1 stops at
    sample 56, 3 at 1472, 5 never, the others between (checked where it matters)."""
    short(cfg)
    cfg["failure"]["attitude_deg"] = 0.01


#: Onsets about the fault-free stops of the tight runs: the sample run 1 stops at (5.6 s),
#: the one after it (5.7 s), and two that most runs never reach.
RESUME_ONSETS_S = (5.6, 5.7, 30.0, 100.0)


@functools.cache
def _tight_batch() -> tuple[dict[str, Any], Any, Any, Any]:
    cfg = make_config(tight_attitude)
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    d = draw(sc, scen, cfg["seed"], range(8))
    onsets = [Fault("Gyro1Null", t).onset_sample(sc.ts) for t in RESUME_ONSETS_S]
    free = simulate(sc, scen, cfg["seed"], range(8), draws=d, save_at=onsets)
    return cfg, sc, scen, free


def test_saving_state_changes_no_run() -> None:
    cfg, sc, scen, free = _tight_batch()
    plain = simulate(sc, scen, cfg["seed"], range(8))
    for i in range(8):
        for x, y in zip(_run_fields(free, i), _run_fields(plain, i), strict=True):
            assert _same(x, y)
    assert free.criterion == plain.criterion
    assert plain.checkpoints is None
    assert free.checkpoints.samples == (56, 57, 300, 1000)
    assert free.checkpoints.state.shape[:2] == (8, 4)
    # The tight limit stops run 1 at sample 56 and lets run 5 fly (what the next test needs).
    assert free.n_valid[1] == 57 and free.n_valid[5] == 1500


@pytest.mark.parametrize("onset_s", RESUME_ONSETS_S)
@pytest.mark.parametrize("name", LECTURE_FAULTS)
def test_resumed_fault_case_is_the_whole_run(name: str, onset_s: float) -> None:
    """A fault case resumed at its onset from the fault-free batch's saved state equals the
    case simulated from sample 0, bit for bit: runs that pass the onset (resumed), runs that
    stopped just before it (copied whole) or on its sample, on a subset of the batch's runs
    in another order."""
    cfg, sc, scen, free = _tight_batch()
    runs = [7, 3, 1, 5]
    fault = Fault(name, onset_s)
    whole = simulate(sc, scen, cfg["seed"], runs, fault)
    resumed = simulate(sc, scen, cfg["seed"], runs, fault, resume=free)
    for i in range(len(runs)):
        for x, y in zip(_run_fields(resumed, i), _run_fields(whole, i), strict=True):
            assert _same(x, y)
    assert resumed.criterion == whole.criterion
    k0 = fault.onset_sample(sc.ts)
    stopped = free.n_valid[runs] <= k0
    assert stopped.any() == (k0 >= 57) and not stopped.all()


def test_resume_errors_name_what_is_missing() -> None:
    cfg, sc, scen, free = _tight_batch()
    seed = cfg["seed"]
    with pytest.raises(ValueError, match="no state saved at sample 400"):
        simulate(sc, scen, seed, [0], Fault("Gyro1Null", 40.0), resume=free)
    with pytest.raises(ValueError, match="run 9 is not in the fault-free batch"):
        simulate(sc, scen, seed, [9], Fault("Gyro1Null", 30.0), resume=free)
    with pytest.raises(ValueError, match="scenario 'campaign', seed"):
        simulate(sc, dataclasses.replace(scen, name="other"), seed, [0],
                 Fault("Gyro1Null", 30.0), resume=free)
    with pytest.raises(ValueError, match="only a fault case resumes"):
        simulate(sc, scen, seed, [0], resume=free)
    with pytest.raises(ValueError, match="saved no state"):
        simulate(sc, scen, seed, [0], Fault("Gyro1Null", 30.0),
                 resume=simulate(sc, scen, seed, [0]))
    with pytest.raises(ValueError, match="only a fault-free batch saves"):
        simulate(sc, scen, seed, [0], Fault("Gyro1Null", 30.0), save_at=[300])
    with pytest.raises(ValueError, match=r"save_at: samples must lie in \[0, 1500\)"):
        simulate(sc, scen, seed, [0], save_at=[1500])


@pytest.mark.parametrize("name", [f for f in LECTURE_FAULTS if f.startswith("Thruster")])
def test_thruster_fault_impulse_on_plant(name: str) -> None:
    """The stuck valve's extra (Open) or missing (Closed) impulse over the onset cycle."""
    cfg = make_config(lambda c: (short(c), c["spacecraft"]["flexible"].update(enabled=False)))
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    d = draw(sc, scen, cfg["seed"], RUNS)
    ok = simulate(sc, scen, cfg["seed"], RUNS, draws=d)
    bad = simulate(sc, scen, cfg["seed"], RUNS, Fault(name, ONSET_S), draws=d)
    fault = Fault(name, ONSET_S)
    k0, j, ts = fault.onset_sample(sc.ts), fault.index, sc.ts
    # The plant fires the run's own (scattered) thrusters.
    tau_on = thr.torque_per_newton(sc.thrusters.positions, d.directions, d.center_of_mass)
    tau_on = tau_on * d.thrust[:, :, None]
    driven = 0
    for r in range(len(RUNS)):
        on = col(ok.data[r, k0], f"thruster.t{j + 1}") == 1.0
        dur = col(ok.data[r, k0], f"cpse.duration{j + 1}") if on else 0.0
        driven += on
        extra = (ts - dur) if fault.mode == "Open" else -dur
        expected = sandwich(ok.q_true[r, k0], tau_on[r, j] * extra)

        def h_inertial(res: Any, r: int = r) -> np.ndarray:
            return sandwich(res.q_true[r, k0 + 1], d.J[r] @ res.omega_true[r, k0 + 1])

        dH = h_inertial(bad) - h_inertial(ok)
        # Both runs start the cycle in the same state; the difference is the faulty valve's
        # angular impulse, turned by the attitude change over the cycle (|ω|·Ts ≈ 1e-4 rad):
        # 1e-3 relative leaves a margin of 10. A wrong thruster, the nominal instead of the
        # scattered thrust (3 %), or a lost substep (25 %) would all fail.
        if extra == 0.0:
            np.testing.assert_array_equal(dH, 0.0)
        else:
            assert np.linalg.norm(dH - expected) < 1e-3 * np.linalg.norm(expected)
    if fault.mode == "Closed":
        assert driven >= 1  # at least one run had the valve driven at the onset


def test_gyro1_null_and_const_signatures(campaign_short: dict[str, Any]) -> None:
    ok, k0 = campaign_short["None"], 500
    g_ok = col(ok.data, "gyro.g1")
    null, const = campaign_short["Gyro1Null"], campaign_short["Gyro1Const"]
    for r in range(len(RUNS)):
        n = null.n_valid[r]
        assert np.all(col(null.data[r, k0:n], "gyro.g1") == 0.0)
        assert np.any(g_ok[r, k0:n] != 0.0)  # the healthy channel does not read 0
        n = const.n_valid[r]
        g = col(const.data[r], "gyro.g1")
        assert g[k0] == g_ok[r, k0]  # frozen at its own onset reading
        assert np.all(g[k0:n] == g[k0])
        assert np.ptp(g_ok[r, k0:n]) > 0.0


def test_gyro1_drift_signature(campaign_short: dict[str, Any]) -> None:
    ok, bad, k0 = campaign_short["None"], campaign_short["Gyro1Drift"], 500
    rate = campaign_short["cfg"]["faults"]["gyro_drift_deg_s_per_s"]
    t = bad.time
    for r in range(len(RUNS)):
        n = bad.n_valid[r]
        assert n > k0 + 500
        assert col(bad.data[r, k0], "gyro.g1") == col(ok.data[r, k0], "gyro.g1")  # zero at onset
        # Closed loop changes the true rate after onset, but triad B (g4) measures the same
        # axis: g1 − g4 is the drift + the difference of the two channels' errors.
        diff = col(bad.data[r], "gyro.g1") - col(bad.data[r], "gyro.g4")
        for sl, expected in ((slice(k0, n), rate), (slice(0, k0), 0.0)):
            x = t[sl] - t[sl].mean()
            slope, icpt = np.polyfit(x, diff[sl], 1)
            resid = diff[sl] - (slope * x + icpt)
            # OLS standard error from the residuals (quantisation 2.8e-3 deg/s + ARW noise
            # dominate); 5σ.
            se = resid.std(ddof=2) / np.sqrt(np.sum(x**2))
            assert abs(slope - expected) < 5 * se
            assert se < 0.01 * rate  # the test resolves the drift to better than 1 %


# --------------------------------------------------------------------------------------------
# 7. Fault-free closed loop, full horizon with the burn
# --------------------------------------------------------------------------------------------


def test_fault_free_closed_loop_full_burn() -> None:
    cfg = make_config()
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    assert sc.flexible.omega.size == 6
    runs = (0, 1, 2)
    d = draw(sc, scen, cfg["seed"], runs)
    res = simulate(sc, scen, cfg["seed"], runs, draws=d)
    limit = cfg["failure"]["attitude_deg"]
    assert res.criterion == ("None",) * len(runs)
    np.testing.assert_array_equal(res.n_valid, sc.n_samples)
    assert np.all(np.isfinite(res.data))
    assert np.all(np.isnan(res.failure_time))
    assert np.all(group(res.data, "failure") == 0.0)
    dep = np.degrees(quat.angle_between(d.setpoint, res.q_true))
    assert dep.max() < limit and res.max_depointing_deg.max() < limit
    assert res.max_rate_deg_s.max() < cfg["failure"]["rate_deg_s"]  # the hold-mode limit
    b1 = round(scen.burn[1] / sc.ts)
    last = slice(b1 - 2000, b1)  # the last 200 s of the burn
    mean_dep = dep[:, last].mean(axis=1)
    # Measured 0.004–0.007° (runs 0–2): the integral removes the residual of the feed-forward
    # (engine torque estimate error, a 0.002 N·m/√s random walk). Floor 0.05° = 2.5 % of the
    # 2° limit, a factor 7 over the worst measured run.
    assert mean_dep.max() < 0.05
    # Negative control: without integral action the same runs hold the standing error
    # τ_err/kp of the feed-forward residual: measured 1.4–2.5 × the above per run, 1.8 × on
    # average (kp = J ωn², the integral time 150 s is slow against the 200 s window, so the
    # integrator removes about half of it): the check above does see the integrator.
    no_i = make_config(lambda c: c["controller"].update(integral_time_s=1e9))
    res_p = simulate(Spacecraft.from_config(no_i), scen, cfg["seed"], runs, draws=d)
    dep_p = np.degrees(quat.angle_between(d.setpoint, res_p.q_true))[:, last]
    assert np.all(dep_p.mean(axis=1) > mean_dep)
    assert dep_p.mean() > 1.5 * mean_dep.mean()


# --------------------------------------------------------------------------------------------
# 8. Determinism and batch invariance
# --------------------------------------------------------------------------------------------


def _run_fields(res: Any, i: int) -> list[np.ndarray]:
    return [res.data[i], res.q_true[i], res.omega_true[i],
            np.array([res.n_valid[i], res.failure_time[i], res.max_depointing_deg[i],
                      res.max_rate_deg_s[i]])]


@pytest.mark.parametrize("fault", [None, "Thruster2Open"])
def test_determinism_and_batch_invariance(fault: str | None) -> None:
    cfg = make_config(short)
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    f = Fault(fault, ONSET_S) if fault else None

    def sim(runs: list[int]) -> Any:
        return simulate(sc, scen, cfg["seed"], runs, f)

    a, b = sim([0, 1, 2, 3]), sim([0, 1, 2, 3])
    for i in range(4):
        for x, y in zip(_run_fields(a, i), _run_fields(b, i), strict=True):
            assert _same(x, y)
    assert a.criterion == b.criterion
    for runs in ([3], [3, 1, 0, 2], [2, 3]):
        c = sim(runs)
        i = runs.index(3)
        for x, y in zip(_run_fields(c, i), _run_fields(a, 3), strict=True):
            assert _same(x, y)
        assert c.criterion[i] == a.criterion[3]
    # Different runs are different (the streams are distinct).
    assert not _same(a.data[0], a.data[1])


def test_noise_is_each_runs_third_child_stream() -> None:
    # The batch's noise array is filled in place run by run; each row must be what the run's
    # own noise stream (the third child of its seed) gives as a fresh array.
    from mexfdi.spacecraft.scenario import run_seed

    cfg = make_config(short)
    sc = Spacecraft.from_config(cfg)
    scen = Scenario.from_config("campaign", cfg)
    runs = [5, 0, 9]
    d = draw(sc, scen, cfg["seed"], runs)
    assert d.noise.shape == (3, sc.n_samples, 21)  # the columns of NOISE_COLUMNS
    for i, r in enumerate(runs):
        child = run_seed(cfg["seed"], scen.name, r).spawn(4)[2]
        want = np.random.Generator(np.random.PCG64(child)).standard_normal(d.noise.shape[1:])
        np.testing.assert_array_equal(d.noise[i], want)


# --------------------------------------------------------------------------------------------
# 9. Failure criteria
# --------------------------------------------------------------------------------------------


def test_stuck_open_thruster_stops_run(campaign_short: dict[str, Any]) -> None:
    res, sc, d = campaign_short["Thruster2Open"], campaign_short["sc"], campaign_short["draws"]
    fa = campaign_short["cfg"]["failure"]
    table = thr.allocation_table(
        thr.torque_per_newton(sc.thrusters.positions, sc.thrusters.directions,
                              sc.center_of_mass), sc.thrusters.force_n)
    window = round(fa["torque_window_s"] / sc.ts)
    stopped = 0
    for r in range(len(RUNS)):
        crit = res.criterion[r]
        if crit == "None":
            continue
        stopped += 1
        assert crit in CRITERIA
        k_f = round(float(res.failure_time[r]) / sc.ts)
        assert res.failure_time[r] == pytest.approx(k_f * sc.ts, abs=1e-9)
        assert res.n_valid[r] == k_f + 1
        assert np.all(np.isfinite(res.data[r, : k_f + 1]))
        assert np.all(np.isnan(res.data[r, k_f + 1 :]))
        assert np.all(np.isnan(res.q_true[r, k_f + 1 :]))
        flags = group(res.data[r, : k_f + 1], "failure")
        assert col(res.data[r, k_f], f"failure.{crit.lower()}") == 1.0
        assert np.all(flags[:k_f] == 0.0)
        # Independent recomputation from the true state and the set-point.
        dep = np.degrees(quat.angle_between(d.setpoint[r, : k_f + 1], res.q_true[r, : k_f + 1]))
        rate = np.degrees(np.linalg.norm(res.omega_true[r, : k_f + 1], axis=1))
        # acos near 1: ~1e-8 rad of round-off at worst.
        assert res.max_depointing_deg[r] == pytest.approx(dep.max(), abs=1e-6)
        assert res.max_rate_deg_s[r] == pytest.approx(rate.max(), rel=1e-12)
        burning = col(res.data[r, : k_f + 1], "cpse.mode") == 1.0
        att_met = dep > fa["attitude_deg"]
        # Mode-dependent rate limit, met when exceeded for longer than the persistence.
        over = rate > np.where(burning, fa["burn_rate_deg_s"], fa["rate_deg_s"])
        rate_met = _held(over) * sc.ts > fa["rate_persistence_s"] + 1e-9
        # Torque: the busiest thruster's duty under the nominal allocation table, from the
        # telemetered demand, capped at 1 and averaged over the window (zeros before t = 0).
        peak = thr.split(table, group(res.data[r, : k_f + 1], "torque")[:, :3]).max(axis=1)
        mean = np.convolve(np.minimum(peak, 1.0), np.ones(window))[: k_f + 1] / window
        # A running sum against a convolution: compared with 1e-9 of slack either way.
        met = np.stack((att_met, mean > fa["torque_duty"] + 1e-9, rate_met))
        assert not met[:, :k_f].any()  # nothing met before the stop
        at_stop = (att_met[k_f], mean[k_f] > fa["torque_duty"] - 1e-9, rate_met[k_f])
        assert ("Attitude", "Torque", "Rate")[at_stop.index(True)] == crit
    assert stopped >= 2  # the open thruster during the burn is a failure case


def _held(flag: np.ndarray) -> np.ndarray:
    """Consecutive samples a flag has been set, per sample (0 where it is clear)."""
    run = np.zeros(flag.size)
    for k in range(flag.size):
        run[k] = (run[k - 1] + 1 if k else 1) if flag[k] else 0
    return run


def test_engine_torque_grows_with_the_centre_of_mass_migration() -> None:
    """τ_e = (p − c(t)) × F with c moving linearly over the burn: a hand calculation."""

    def quiet(c: dict[str, Any]) -> None:
        short(c)
        en = c["spacecraft"]["engine"]
        en.update(tilt_3sigma_deg=0.0, offset_3sigma_m=0.0, position=[0.0, 0.0, -0.8],
                  direction=[0.0, 0.0, 1.0], com_drift_m=[0.012, 0.006, 0.0])
        c["spacecraft"]["center_of_mass"] = [0.0, 0.0, -0.1]
        c["sensors"]["disturbance_estimate"].update(noise_nm=0.0, bias_walk_nm_per_sqrt_s=0.0)

    cfg = make_config(quiet)
    sc = Spacecraft.from_config(cfg)
    scen = dataclasses.replace(Scenario.from_config("ident", cfg), burn=(20.0, 120.0))
    res = simulate(sc, scen, cfg["seed"], [0])
    est = group(res.data[0], "disturbance")  # noise-free: the true engine torque
    # Nozzle on the thrust axis through the centre of mass: no torque at the start; then
    # F × Δc·(t − t0)/(t1 − t0) with F = 414 N ẑ, Δc = (12, 6, 0) mm: (−2.484, 4.968, 0) N·m.
    k = np.arange(sc.n_samples)
    frac = np.where((k >= 200) & (k < 1200), (k - 200) / 1000.0, np.nan)
    expected = frac[:, None] * np.array([-414.0 * 0.006, 414.0 * 0.012, 0.0])
    burn = np.isfinite(frac)
    np.testing.assert_allclose(est[burn], expected[burn], atol=1e-12)
    assert res.criterion == ("None",)
    np.testing.assert_array_equal(est[~burn], 0.0)


@pytest.mark.parametrize(("duty", "fails"), [(0.8, True), (0.97, False)])
def test_stuck_open_thruster_torque_monitor_against_allocation(duty: float, fails: bool) -> None:
    """A stuck-open thruster must be countered by the others: the allocation table gives the
    busiest thruster's steady duty, which decides the Torque monitor.

    Nominal plant, no burn, rate monitor out of the way: thruster 4 stuck open needs
    −τ₄ from the nominal allocation, whose busiest thruster runs at p = 0.92 of the cycle
    (hand computed below from the table), against ≈ 0 before the onset. The window's mean
    duty then climbs as p·t/W and crosses a limit d < p at t = W·d/p after the onset (26 s
    for d = 0.8, W = 30 s); with a 0.97 limit it never does and the run is held for good.
    """

    def hold(c: dict[str, Any]) -> None:
        short(c)
        c["failure"].update(torque_duty=duty, torque_window_s=30.0, rate_deg_s=10.0,
                            burn_rate_deg_s=10.0)

    cfg = make_config(hold)
    sc = Spacecraft.from_config(cfg)
    tau = thr.torque_per_newton(sc.thrusters.positions, sc.thrusters.directions,
                                sc.center_of_mass) * sc.thrusters.force_n
    table = thr.allocation_table(tau / sc.thrusters.force_n, sc.thrusters.force_n)
    need = -tau[3]
    peak = thr.split(table, need).max()
    assert 0.8 < peak < 0.97  # the layout's authority over a stuck thruster 4
    scen = dataclasses.replace(Scenario.from_config("ident", cfg), burn=(0.0, 0.0),
                               prbs_torque_nm=0.0, setpoint_deg=0.0)
    res = simulate(sc, scen, cfg["seed"], [0], Fault("Thruster4Open", ONSET_S))
    if fails:
        assert res.criterion == ("Torque",)
        # W·d/p, within the transient of the integrator settling onto −τ₄ (1/ωn ≈ 0.7 s)
        # and the pre-onset dither of the duty (a few hundredths of the cycle).
        assert res.failure_time[0] - ONSET_S == pytest.approx(30.0 * duty / peak, abs=1.5)
    else:
        assert res.criterion == ("None",)


# --------------------------------------------------------------------------------------------
# 10. Sensors
# --------------------------------------------------------------------------------------------


def test_gyro_quantiser_and_kernel_sensors_match_reference() -> None:
    sc, scen, cfg = _ident_short()
    res = simulate(sc, scen, cfg["seed"], [0])
    d = draw(sc, scen, cfg["seed"], [0])
    g = np.radians(group(res.data[0], "gyro"))
    # Every reading is a whole number of quanta per sample (1″/0.1 s).
    counts = g * sc.ts / sc.gyro.quantum
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.abs(counts).max() >= 2
    # Kernel's gyro and star tracker against the numpy sensor models, fed the same true state
    # and the same pre-drawn noise.
    bias, angle = d.gyro_bias.copy(), np.zeros((1, 6))
    step = sensors.bias_walk_step(sc.gyro, sc.ts)
    every = round(sc.star_tracker.period_s / sc.ts)
    q_meas = group(res.data[0], "quaternion")
    for k in range(sc.n_samples):
        nz = d.noise[:, k]
        rates, angle = sensors.gyro_rates(sc.gyro, res.omega_true[:, k], bias, d.gyro_scale,
                                          nz[:, 0:6], angle, sc.ts)
        # Same operations in the same order; deg↔rad conversion costs an ulp.
        np.testing.assert_allclose(rates[0], g[k], rtol=1e-15, atol=1e-20)
        bias = bias + step * nz[:, 6:12]
        if k % every == 0:
            q = sensors.star_tracker(res.q_true[:, k], d.star_bias,
                                     sc.star_tracker.noise * nz[:, 12:15])
            np.testing.assert_allclose(q[0], q_meas[k], atol=1e-15)
        else:
            np.testing.assert_array_equal(q_meas[k], q_meas[k - 1])  # held between updates


def test_integrating_quantiser_no_accumulated_error() -> None:
    quantum = 1.0 * ARCSEC
    gyro = Gyro(arw=0.0, bias_instability=0.0, bias_sigma=0.0, scale_factor=0.0,
                quantum=quantum)
    ts, n = 0.1, 20000
    w_true = np.array([[1.234567e-3, -4.321e-5, 0.0123]])  # rad/s, not multiples of q/ts
    w = np.tile(w_true, 2)  # channels 1–6 measure body x, y, z, x, y, z
    omega = w_true
    angle = np.full((1, 6), 0.3 * quantum)
    zeros = np.zeros((1, 6))
    out = np.empty((n, 6))
    for k in range(n):
        out[k], angle = sensors.gyro_rates(gyro, omega, zeros, zeros, zeros, angle, ts)
    lsb = quantum / ts
    counts = out / lsb
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    # Each sample is one of the two neighbouring quanta of the true rate...
    assert np.all(np.abs(out - w) < lsb * (1 + 1e-9))
    # ...and the mean over N samples is off by less than one quantum in total, q/(N·Ts),
    # whereas a truncating (non-integrating) quantiser would be off by up to q/Ts.
    assert np.all(np.abs(out.mean(axis=0) - w[0]) <= lsb / n * (1 + 1e-6))


def test_star_tracker_noise_statistics() -> None:
    cfg = _base()
    st = cfg["sensors"]["star_tracker"]
    sigma = np.full(3, st["cross_boresight_arcsec"] * ARCSEC)
    sigma[st["boresight_axis"]] = st["about_boresight_arcsec"] * ARCSEC
    sc = Spacecraft.from_config(make_config())
    np.testing.assert_allclose(sc.star_tracker.noise, sigma, rtol=1e-15)
    rng = np.random.default_rng(11)
    n = 20000
    q_true = unit_quaternions(rng, n)
    bias = np.tile(np.array([2.0, -5.0, 9.0]) * ARCSEC, (n, 1))
    q = sensors.star_tracker(q_true, bias, sigma * rng.standard_normal((n, 3)))
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    # Error about each body axis; 2 sin(θ/2) ≈ θ to θ³/24 ≈ 1e-13 relative at 30″.
    err = quat.error_angles(q_true, q)
    _check_gaussian(err - bias, sigma, dof=n - 1)
    assert np.all(np.abs(err.mean(0) - bias[0]) < 5 * sigma / np.sqrt(n))


def _check_gaussian(e: np.ndarray, sigma: np.ndarray, dof: int) -> None:
    # (dof)·s²/σ² ~ χ²(dof): two-sided 99.9 % bounds per axis.
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof)
    s2 = np.sum((e - e.mean(0)) ** 2, axis=0)
    assert np.all((lo < s2 / sigma**2) & (s2 / sigma**2 < hi)), (np.sqrt(s2 / dof), sigma)


def test_star_tracker_noise_through_simulator(campaign_short: dict[str, Any]) -> None:
    sc, res, d = campaign_short["sc"], campaign_short["None"], campaign_short["draws"]
    every = round(sc.star_tracker.period_s / sc.ts)
    q_meas = group(res.data, "quaternion")[:, ::every]
    err = quat.error_angles(res.q_true[:, ::every], q_meas)  # (runs, updates, 3)
    np.testing.assert_allclose(err.mean(1), d.star_bias, atol=5 * sc.star_tracker.noise.max()
                               / np.sqrt(err.shape[1]))
    e = err - d.star_bias[:, None, :]
    _check_gaussian(e.reshape(-1, 3), sc.star_tracker.noise, dof=e.shape[0] * e.shape[1] - 1)


# --------------------------------------------------------------------------------------------
# 11. Bad configurations
# --------------------------------------------------------------------------------------------


def _bad_inertia(c: dict[str, Any]) -> None:
    c["spacecraft"]["inertia"] = [[830.0, 900.0, 0.0], [900.0, 300.0, 0.0], [0.0, 0.0, 930.0]]


BAD = {
    "unknown fault": (lambda c: c["campaign"].update(faults=["Thruster2Open", "Thruster9Jammed"]),
                      "campaign.faults", "Thruster9Jammed"),
    "fault past horizon": (lambda c: c["campaign"].update(fault_times=[100.0, 1000.0]),
                           "campaign.fault_times", "1000"),
    "ts zero": (lambda c: c.update(ts=0.0), "'ts'", "0.0"),
    "ts negative": (lambda c: c.update(ts=-0.1), "'ts'", "-0.1"),
    "inertia not PD": (_bad_inertia, "spacecraft.inertia", "900.0"),
    "missing key": (lambda c: c["spacecraft"]["thrusters"].pop("force_n"),
                    "spacecraft.thrusters.force_n", "missing"),
    "redundancy column": (lambda c: c["design"]["detectors"][1].update(
        redundancy=[["gyro.g1", "gyro.g7"]]), "design.detectors.1.redundancy.0", "gyro.g7"),
    "redundancy self pair": (lambda c: c["design"]["detectors"][1].update(
        redundancy=[["gyro.g1", "gyro.g1"]]), "design.detectors.1.redundancy.0", "gyro.g1"),
    "matched detector name": (lambda c: c["tuning"]["matched"]["detectors"].update(gyr={}),
                              "tuning.matched.detectors.gyr", "gyro"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_config_names_key_and_value(case: str) -> None:
    mutate, key, value = BAD[case]
    with pytest.raises(config.ConfigError) as exc:
        make_config(mutate)
    assert key in str(exc.value) and value in str(exc.value)


@pytest.mark.parametrize("case", ["missing key", "inertia not PD"])
def test_cli_rejects_bad_config(tmp_path: Path, case: str) -> None:
    mutate, key, _ = BAD[case]
    cfg = copy.deepcopy(_base())
    mutate(cfg)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    outs = [tmp_path / "x.parquet", tmp_path / "x.mcap"]
    p = subprocess.run(
        [sys.executable, "-m", "mexfdi", "datasets", "--config", str(bad), "--scenario", "ident",
         "--out", *map(str, outs)],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )
    assert p.returncode == 2, p.stderr  # the CLI's documented status for bad input
    assert key in p.stderr and "Traceback" not in p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.yaml"]  # nothing left behind


# --- Regression tests of defects found in review --------------------------------------


def _all_thrusters_along_z(c: dict[str, Any]) -> None:
    for u in c["spacecraft"]["thrusters"]["units"]:
        u["direction"] = [0.0, 0.0, 1.0]  # no z torque possible: every force is parallel to z


def test_thruster_layout_without_pure_torque_is_config_error() -> None:
    with pytest.raises(config.ConfigError, match=r"spacecraft\.thrusters"):
        make_config(_all_thrusters_along_z)


@pytest.mark.parametrize("mutate", [
    lambda c: c.update(ts=float("nan")),
    lambda c: c["campaign"].update(fault_times=[float("inf")]),
    lambda c: c["spacecraft"].update(center_of_mass=[float("nan"), 0.0, 0.0]),
], ids=["ts-nan", "fault-time-inf", "com-nan"])
def test_non_finite_config_value_is_config_error(mutate: Callable[[dict[str, Any]], Any]) -> None:
    with pytest.raises(config.ConfigError):
        make_config(mutate)


def test_fault_onset_sample_is_at_or_after_onset() -> None:
    ts = 0.1
    for onset in (50.04, 0.04, 12.349):
        k = Fault("Gyro1Null", onset).onset_sample(ts)
        assert k * ts >= onset - 1e-9 * ts
        assert (k - 1) * ts < onset
