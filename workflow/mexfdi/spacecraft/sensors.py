"""Sensor models: two gyro triads, star tracker, on-board disturbance-torque estimate.

All noise comes in as pre-drawn standard-normal arrays (one stream per run, see
:mod:`mexfdi.spacecraft.scenario`) so that a run's measurements do not depend on the batch
it is simulated in.

References
----------
.. [1] IEEE Std 952-1997, *Specification format guide and test procedure for single-axis
       interferometric fiber optic gyros* (ARW, bias instability, quantisation).
.. [2] F. L. Markley, J. L. Crassidis, *Fundamentals of Spacecraft Attitude Determination
       and Control*, Springer 2014, §4.7 (gyro model), §4.2 (star trackers).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mexfdi.spacecraft import quaternion as quat
from mexfdi.spacecraft.params import Gyro

Array = NDArray[np.float64]

#: Body axis measured by each of the six gyro channels (two co-aligned triads).
GYRO_AXES = np.array([0, 1, 2, 0, 1, 2])


def gyro_rates(
    gyro: Gyro, omega: Array, bias: Array, scale: Array, white: Array, angle: Array, ts: float
) -> tuple[Array, Array]:
    """One sample of the six gyro channels, with an integrating quantiser.

    ``ω_c = (1 + s) ω + b + (ARW/√Ts) n``; the channel accumulates ``θ += ω_c Ts`` and outputs
    whole quanta, ``(⌊θ_k/q⌋ − ⌊θ_{k−1}/q⌋) q / Ts``, so quantisation error does not build up.

    Parameters
    ----------
    gyro : Gyro
    omega : ndarray, shape (runs, 3)
        True body rate, rad/s.
    bias : ndarray, shape (runs, 6)
        Current bias, rad/s.
    scale : ndarray, shape (runs, 6)
        Scale-factor error, –.
    white : ndarray, shape (runs, 6)
        Standard-normal draws for this sample.
    angle : ndarray, shape (runs, 6)
        Accumulated angle of the quantiser, rad.
    ts : float
        s.

    Returns
    -------
    rates : ndarray, shape (runs, 6)
        Measured rates, rad/s.
    angle : ndarray, shape (runs, 6)
        Updated accumulator.
    """
    w = omega[:, GYRO_AXES]
    wc = (1.0 + scale) * w + bias + (gyro.arw / np.sqrt(ts)) * white
    new = angle + wc * ts
    if gyro.quantum > 0.0:
        rates = (np.floor(new / gyro.quantum) - np.floor(angle / gyro.quantum)) * (
            gyro.quantum / ts
        )
    else:
        rates = wc
    return rates, new


def bias_walk_step(gyro: Gyro, ts: float) -> float:
    """Standard deviation of the per-sample bias increment, rad/s.

    Bias instability is modelled as a random walk whose 1σ after one hour equals the
    datasheet figure: increment σ = BI·√(Ts/3600 s).
    """
    return gyro.bias_instability * np.sqrt(ts / 3600.0)


def star_tracker(q_true: Array, bias: Array, noise: Array) -> Array:
    """Measured attitude ``q ⊗ exp(½(b + n))``, sign fixed so that q0 ≥ 0.

    Parameters
    ----------
    q_true : ndarray, shape (runs, 4)
    bias, noise : ndarray, shape (runs, 3)
        Body-frame small rotations, rad.

    Returns
    -------
    ndarray, shape (runs, 4)
    """
    q = quat.multiply(q_true, quat.from_rotation_vector(bias + noise))
    return np.where(q[:, :1] < 0.0, -q, q)
