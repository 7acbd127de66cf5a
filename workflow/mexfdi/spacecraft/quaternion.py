"""Quaternion algebra, vectorised over leading axes.

Convention (used everywhere in :mod:`mexfdi`): Hamilton product, scalar first,
``q = [q0, q1, q2, q3]``, and ``q`` maps body-frame vectors to the inertial frame,
``v_I = q ⊗ [0, v_B] ⊗ q*``. The kinematics are ``q̇ = ½ q ⊗ [0, ω_B]`` with ``ω_B``
the body angular rate (rad/s).

References
----------
.. [1] J. Solà, "Quaternion kinematics for the error-state Kalman filter", 2017, §2–3
       (Hamilton convention).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def multiply(p: Array, q: Array) -> Array:
    """Hamilton product ``p ⊗ q``.

    Parameters
    ----------
    p, q : ndarray, shape (..., 4)
        Scalar-first quaternions; leading axes broadcast.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    p0, p1, p2, p3 = np.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack(
        (
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ),
        axis=-1,
    )


def conjugate(q: Array) -> Array:
    """Conjugate ``q*`` (the inverse of a unit quaternion), shape (..., 4)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q: Array, v: Array) -> Array:
    """Rotate body vectors to the inertial frame, ``v_I = q ⊗ v_B ⊗ q*``.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        Unit quaternions.
    v : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    # Rodrigues form of the sandwich product: cheaper than two Hamilton products.
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def from_rotation_vector(phi: Array) -> Array:
    """Unit quaternion of the rotation by ``|phi|`` rad about ``phi/|phi|``.

    Parameters
    ----------
    phi : ndarray, shape (..., 3)
        Rotation vectors, rad.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x)/x written through np.sinc keeps the small-angle limit exact.
    scale = 0.5 * np.sinc(half / np.pi)
    return np.concatenate((np.cos(half), scale * phi), axis=-1)


def error_angles(q_ref: Array, q: Array) -> Array:
    """Small-angle error vector of ``q`` relative to ``q_ref``, in the reference body frame.

    ``δq = q_ref* ⊗ q``, ``δθ = 2·sign(δq0)·δq_vec`` (rad): for a rotation by θ about a unit
    axis e it equals ``2 sin(θ/2) e``, exact to first order and sign-unambiguous (the
    shorter of the two rotations).

    Parameters
    ----------
    q_ref, q : ndarray, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3)
        Error angles, rad.
    """
    dq = multiply(conjugate(q_ref), q)
    sign = np.where(dq[..., :1] < 0.0, -1.0, 1.0)
    return 2.0 * sign * dq[..., 1:]


def angle_between(q_ref: Array, q: Array) -> Array:
    """Total rotation angle between two attitudes, ``2·acos(|δq0|)`` in rad, shape (...)."""
    dq0 = np.abs(np.sum(q_ref * q, axis=-1))
    return 2.0 * np.arccos(np.clip(dq0, 0.0, 1.0))


def to_matrix(q: Array) -> Array:
    """Direction cosine matrix ``R`` with ``v_I = R v_B``, shape (..., 3, 3)."""
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack(
        (
            np.stack(
                (1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)), -1
            ),
            np.stack(
                (2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)), -1
            ),
            np.stack(
                (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)), -1
            ),
        ),
        axis=-2,
    )
