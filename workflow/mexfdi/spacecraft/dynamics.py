"""Rigid body with flexible solar-array modes: equations of motion and their integrator.

The hybrid-coordinates model (Likins; Hughes 1986, §12) couples the body rate ``ω`` (rad/s,
body frame) to modal coordinates ``η`` (kg^0.5·m) of the arrays, clamped at the root:

.. math::

    J \\dot ω + Δ \\ddot η = T - ω × (J ω + Δ \\dot η)

    \\ddot η + 2 ζ Ω \\dot η + Ω^2 η + Δ^T \\dot ω = 0

with ``J`` the inertia tensor (kg·m², about the centre of mass), ``Δ`` (3, modes) the rotational
coupling (participation) matrix (kg^0.5·m), ``Ω`` and ``ζ`` the clamped-mode angular
frequencies (rad/s) and damping ratios, and ``T`` the external torque (N·m). Eliminating
``η̈`` gives ``(J - ΔΔ^T) ω̇ = T - ω × h + Δ (2ζΩ η̇ + Ω² η)`` with ``h = Jω + Δη̇`` the
total angular momentum in the body frame. With ``Δ = 0`` the modes decouple and the plant is
the rigid body (6 states, 7 with the redundant quaternion component); with three modes per
wing it is of 18th order, as in the lecture.

State layout, shape (runs, 7 + 2·modes): ``[q0..q3, ωx, ωy, ωz, η_1..η_m, η̇_1..η̇_m]``.

References
----------
.. [1] P. C. Hughes, *Spacecraft Attitude Dynamics*, Wiley 1986, ch. 12.
.. [2] F. L. Markley, J. L. Crassidis, *Fundamentals of Spacecraft Attitude Determination
       and Control*, Springer 2014, §3.3 (Euler's equation), §2.9 (quaternion kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _cofactors3(M: Array) -> tuple[Array, Array]:
    """The transposed cofactor matrix (adjugate) and the determinant of a stack of 3×3
    matrices, shape (..., 3, 3) and (...,), each entry one fixed sequence of products and
    sums."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    adj = np.stack([
        np.stack([e * i - f * h, c * h - b * i, b * f - c * e], axis=-1),
        np.stack([f * g - d * i, a * i - c * g, c * d - a * f], axis=-1),
        np.stack([d * h - e * g, b * g - a * h, a * e - b * d], axis=-1),
    ], axis=-2)
    det = a * adj[..., 0, 0] + b * adj[..., 1, 0] + c * adj[..., 2, 0]  # expansion by row 0
    return adj, det


def inverse3(M: Array) -> Array:
    """Inverse of each 3×3 matrix of a stack, ``adj(M) / det(M)``.

    Written out rather than through LAPACK, whose result depends on the BLAS kernel the host
    picks; for the well-conditioned inertias here it agrees with ``numpy.linalg.inv`` to a
    few ulp.

    Parameters
    ----------
    M : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    adj, det = _cofactors3(M)
    return adj / det[..., None, None]


def positive_definite3(M: Array) -> NDArray[np.bool_]:
    """Whether each symmetric 3×3 matrix of a stack is positive definite (Sylvester's
    criterion: its leading principal minors are positive), shape (...,)."""
    _, det = _cofactors3(M)
    m2 = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
    return (M[..., 0, 0] > 0.0) & (m2 > 0.0) & (det > 0.0)


@dataclass(frozen=True)
class Body:
    """Mass properties of a batch of spacecraft (one per run).

    Attributes
    ----------
    J : ndarray, shape (runs, 3, 3)
        Inertia tensor about the centre of mass, body frame, kg·m².
    delta : ndarray, shape (3, modes)
        Rotational coupling of the flexible modes, kg^0.5·m.
    omega : ndarray, shape (modes,)
        Clamped-mode angular frequencies, rad/s.
    zeta : ndarray, shape (modes,)
        Modal damping ratios, –.
    """

    J: Array
    delta: Array
    omega: Array
    zeta: Array

    def __post_init__(self) -> None:
        # ΔΔᵀ and the inverse written out, not BLAS/LAPACK: their bits depend on no kernel.
        J_eff = self.J - (self.delta[:, None, :] * self.delta[None, :, :]).sum(axis=-1)
        if not positive_definite3(J_eff).all():
            raise ValueError(
                "J - delta·deltaᵀ is not positive definite: the flexible-mode coupling exceeds "
                "the inertia it couples to"
            )
        # Cached inverse of the constrained inertia: the only matrix the step inverts.
        object.__setattr__(self, "J_eff_inv", inverse3(J_eff))
        object.__setattr__(self, "_c1", 2.0 * self.zeta * self.omega)
        object.__setattr__(self, "_c0", self.omega**2)

    @property
    def modes(self) -> int:
        return int(self.omega.size)

    @property
    def runs(self) -> int:
        return int(self.J.shape[0])


def _cross(a: Array, b: Array) -> Array:
    # Explicit components: np.cross is several times slower on (runs, 3) arrays.
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


def derivative(body: Body, s: Array, T: Array) -> Array:
    """Time derivative of the state.

    Parameters
    ----------
    body : Body
    s : ndarray, shape (runs, 7 + 2·modes)
        State (layout in the module docstring).
    T : ndarray, shape (runs, 3)
        External torque in the body frame, N·m.

    Returns
    -------
    ndarray, shape (runs, 7 + 2·modes)
    """
    m = body.modes
    q = s[:, 0:4]
    w = s[:, 4:7]
    eta = s[:, 7 : 7 + m]
    eta_d = s[:, 7 + m :]
    h = np.einsum("rij,rj->ri", body.J, w) + eta_d @ body.delta.T  # h = Jω + Δη̇
    f_flex = body._c1 * eta_d + body._c0 * eta  # 2ζΩη̇ + Ω²η
    rhs = T - _cross(w, h) + f_flex @ body.delta.T
    w_dot = np.einsum("rij,rj->ri", body.J_eff_inv, rhs)  # (J − ΔΔᵀ) ω̇ = rhs
    eta_dd = -f_flex - w_dot @ body.delta  # η̈ = −2ζΩη̇ − Ω²η − Δᵀω̇
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    q_dot = 0.5 * np.stack(  # q̇ = ½ q ⊗ [0, ω]
        (
            -q1 * wx - q2 * wy - q3 * wz,
            q0 * wx + q2 * wz - q3 * wy,
            q0 * wy - q1 * wz + q3 * wx,
            q0 * wz + q1 * wy - q2 * wx,
        ),
        axis=1,
    )
    return np.concatenate((q_dot, w_dot, eta_d, eta_dd), axis=1)


def rk4_step(body: Body, s: Array, T: Array, h: float) -> Array:
    """One classical Runge–Kutta step of length ``h`` (s) with the torque held constant.

    Holding ``T`` over the step is exact for the thrusters: the modulator supplies, per
    substep, the average force over that substep, so the impulse of every pulse is
    integrated exactly whatever its timing (see :mod:`mexfdi.spacecraft.thrusters`).

    Parameters
    ----------
    body : Body
    s : ndarray, shape (runs, 7 + 2·modes)
    T : ndarray, shape (runs, 3)
        Torque, N·m, constant over the step.
    h : float
        Step, s.

    Returns
    -------
    ndarray, shape (runs, 7 + 2·modes)
    """
    k1 = derivative(body, s, T)
    k2 = derivative(body, s + (0.5 * h) * k1, T)
    k3 = derivative(body, s + (0.5 * h) * k2, T)
    k4 = derivative(body, s + h * k3, T)
    return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def angular_momentum_inertial(body: Body, s: Array) -> Array:
    """Total angular momentum in the inertial frame, ``R(q)(Jω + Δη̇)`` (N·m·s), shape (runs, 3).

    Conserved when no external torque acts, whatever the modal damping.
    """
    from mexfdi.spacecraft.quaternion import rotate

    m = body.modes
    h = np.einsum("rij,rj->ri", body.J, s[:, 4:7]) + s[:, 7 + m :] @ body.delta.T
    return rotate(s[:, 0:4], h)


def kinetic_energy(body: Body, s: Array) -> Array:
    """Mechanical energy ``½ωᵀJω + ωᵀΔη̇ + ½η̇ᵀη̇ + ½ηᵀΩ²η`` (J), shape (runs,).

    Conserved without external torque and with zero modal damping.
    """
    m = body.modes
    w = s[:, 4:7]
    eta = s[:, 7 : 7 + m]
    eta_d = s[:, 7 + m :]
    Jw = np.einsum("rij,rj->ri", body.J, w)
    return (
        0.5 * np.sum(w * Jw, axis=1)
        + np.sum(w * (eta_d @ body.delta.T), axis=1)
        + 0.5 * (np.sum(eta_d**2, axis=1) + np.sum(body._c0 * eta**2, axis=1))
    )
