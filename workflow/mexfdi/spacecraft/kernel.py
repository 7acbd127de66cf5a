"""The compiled per-run loop of the simulator.

Runs are independent, so the batch is a loop over runs around a loop over control cycles,
compiled with numba: a run's numbers depend only on its own inputs (batch invariance by
construction), and a run that meets a failure criterion stops there. The equations are those
of :mod:`~mexfdi.spacecraft.dynamics`, :mod:`~mexfdi.spacecraft.thrusters`,
:mod:`~mexfdi.spacecraft.sensors` and :mod:`~mexfdi.spacecraft.quaternion`, whose numpy forms
are the readable reference (``tests/test_spacecraft.py`` checks the two agree). Why compiled:
a cycle is ~100 small-array operations per substep, and numpy's per-call overhead on arrays
of a few elements would make 100 runs × 10000 samples take minutes instead of seconds.
Why the helpers are inlined (``inline="always"``): a compiled call that passes arrays pays for
reference counting and view construction about as much as a derivative's arithmetic, 16 of
them a cycle; inlined, the kernel takes half the time with the same floating-point
operations in the same order (no fastmath), so every number is bit-identical.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mexfdi.spacecraft.thrusters import LSQ_PROPELLANT, LSQ_SWEEPS

# Failure criterion codes (index into simulate.CRITERIA; -1 = none).
_ATTITUDE, _TORQUE, _RATE = 0, 1, 2
# Fault encoding.
NO_FAULT, THRUSTER_FAULT, GYRO_FAULT = 0, 1, 2
OPEN, CLOSED = 0, 1
NULL, DRIFT, CONST = 0, 1, 2
# Saturation modes (params.SATURATION_MODES).
SCALE, CLIP, LEAST_SQUARES = 0, 1, 2
#: Slots of a run's saved state before its arrays: the torque monitor's duty sum, the rate
#: monitor's count, the frozen gyro reading (Const) and the running maxima of depointing and
#: rate. The arrays follow (:func:`_exchange`): the plant state (``n``), the gyro bias walk
#: and quantiser angles (6 + 6), the estimator's last rates (3), quaternion (4) and star fix
#: (4), the PID integrator (3), the disturbance-estimate walk (3), the valves' impulse
#: carries (8) and the torque monitor's window.
_SCALARS = 5
_ARRAYS = 6 + 6 + 3 + 4 + 4 + 3 + 3 + 8

Array = NDArray[np.float64]
Index = NDArray[np.int64]


class Criteria(NamedTuple):
    """The failure criteria (:class:`~mexfdi.spacecraft.params.Failure`) in samples and SI.

    Attributes
    ----------
    fail_att : float
        Depointing limit, rad.
    fail_rate, fail_rate_burn : float
        Body-rate limits of the run outside the burn and during it, rad/s.
    fail_rate_persist : int
        Samples in a row the rate may exceed its limit.
    fail_duty : float
        Limit of the busiest thruster's duty averaged over the window, –.
    fail_window : int
        The torque monitor's window, samples.
    """

    fail_att: float
    fail_rate: float
    fail_rate_burn: float
    fail_rate_persist: int
    fail_duty: float
    fail_window: int


class FaultCodes(NamedTuple):
    """The fault of a batch in the kernel's codes.

    Attributes
    ----------
    f_comp : int
        :data:`NO_FAULT`, :data:`THRUSTER_FAULT` or :data:`GYRO_FAULT`.
    f_idx : int
        The faulty thruster (0…7) or gyro channel (0…5).
    f_mode : int
        :data:`OPEN` or :data:`CLOSED` (thruster); :data:`NULL`, :data:`DRIFT` or
        :data:`CONST` (gyro).
    k_fault : int
        Onset sample (the number of samples: never).
    drift_rate : float
        A drifting gyro channel's rate error per second after the onset, rad/s².
    """

    f_comp: int
    f_idx: int
    f_mode: int
    k_fault: int
    drift_rate: float


class States(NamedTuple):
    """Checkpoints of a batch: where each run starts and the states it saves.

    Run ``r`` starts at sample ``k_start[r]``, from its initial state at 0 and from the state
    ``state_in[r]`` after it (the state saved before that sample of a run of the same
    draws), or is left alone where ``k_start[r] < 0``; its outputs before the start are the
    caller's. Its state before each sample of ``k_save`` that it reaches is saved to
    ``state_out[r, i]``. State rows are :func:`state_size` long (layout: :data:`_SCALARS`).

    Attributes
    ----------
    k_start : ndarray of int, shape (R,)
        Each run's first sample, or −1.
    state_in : ndarray, shape (R, size)
        Each run's state before ``k_start`` (read where ``k_start > 0``).
    k_save : ndarray of int, shape (S,)
        Samples before which the runs save their state, sorted and distinct.
    state_out : ndarray, shape (R, S, size)
        The saved states (left alone where a run stopped before the sample).
    """

    k_start: Index
    state_in: Array
    k_save: Index
    state_out: Array


@njit(cache=True, inline="always")
def plant_states(modes):
    """Length of the plant state: quaternion, body rate, and each flexible mode's
    coordinate and rate (the layout of :mod:`~mexfdi.spacecraft.dynamics`)."""
    return 7 + 2 * modes


def state_size(modes: int, fail_window: int) -> int:
    """Length of a run's saved state (a row of :func:`run_batch`'s ``state_in`` and
    ``state_out``) for a plant of ``modes`` flexible modes and a torque-monitor window of
    ``fail_window`` samples: everything a run carries from one sample to the next."""
    return _SCALARS + plant_states(modes) + _ARRAYS + fail_window


@njit(cache=True, inline="always")
def _exchange(st, save, carried):  # pragma: no cover - compiled
    # The run's carried arrays into (save) or out of its state row ``st``, after the scalars.
    o = _SCALARS
    for a in carried:
        for i in range(a.size):
            if save:
                st[o + i] = a[i]
            else:
                a[i] = st[o + i]
        o += a.size


@njit(cache=True, inline="always")
def _bounded_lsq(tau, tau_sq, demand, frac, resid):  # pragma: no cover - compiled
    """Overwrite ``frac`` (8,) with the on-times minimising ½|Bf − τ_d|² + μ Σf, 0 ≤ f ≤ 1.

    ``tau`` (8, 3): full-cycle torque of each thruster, N·m; ``tau_sq`` (8,): its squared
    norms b_jᵀ b_j (the curvature along f_j); ``demand`` (3,): τ_d, N·m; ``frac`` (8,) holds
    the start (clipped into [0, 1] here); ``resid`` (3,) is scratch.
    Cyclic coordinate descent, :data:`LSQ_SWEEPS` sweeps of the exact one-variable minimum.
    """
    for j in range(8):
        frac[j] = min(max(frac[j], 0.0), 1.0)
    for c in range(3):
        # r = B f − τ_d
        resid[c] = -demand[c]
        for j in range(8):
            resid[c] += tau[j, c] * frac[j]
    for _ in range(LSQ_SWEEPS):
        for j in range(8):
            g = LSQ_PROPELLANT  # ∂/∂f_j = b_jᵀ r + μ
            for c in range(3):
                g += tau[j, c] * resid[c]
            new = min(max(frac[j] - g / tau_sq[j], 0.0), 1.0)  # f_j ← Π[0,1](f_j − g/b_jᵀb_j)
            for c in range(3):
                resid[c] += tau[j, c] * (new - frac[j])  # r ← r + b_j Δf_j
            frac[j] = new


@njit(cache=True, inline="always")
def _qmul(p, q, out):
    # Hamilton product p ⊗ q, scalar first.
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]


@njit(cache=True, inline="always")
def _qexp(v, out):
    # exp of the rotation vector v: [cos(|v|/2), sin(|v|/2) v/|v|].
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    half = 0.5 * a
    s = 0.5 if a < 1e-12 else math.sin(half) / a
    out[0] = math.cos(half)
    out[1] = s * v[0]
    out[2] = s * v[1]
    out[3] = s * v[2]


@njit(cache=True, inline="always")
def _qerr(qr, q, out):
    # δθ = 2 sign(δq0) δq_vec with δq = qr* ⊗ q; returns the total angle 2 acos|δq0|.
    d0 = qr[0] * q[0] + qr[1] * q[1] + qr[2] * q[2] + qr[3] * q[3]
    d1 = qr[0] * q[1] - qr[1] * q[0] - qr[2] * q[3] + qr[3] * q[2]
    d2 = qr[0] * q[2] + qr[1] * q[3] - qr[2] * q[0] - qr[3] * q[1]
    d3 = qr[0] * q[3] - qr[1] * q[2] + qr[2] * q[1] - qr[3] * q[0]
    sg = -2.0 if d0 < 0.0 else 2.0
    out[0] = sg * d1
    out[1] = sg * d2
    out[2] = sg * d3
    return 2.0 * math.acos(min(1.0, abs(d0)))


@njit(cache=True, inline="always")
def _triad(rates, i, src):
    # Body axis i from the six channels: triad A (src 0), the mean of A and B (1), B (2).
    if src == 0:
        return rates[i]
    if src == 1:
        return 0.5 * (rates[i] + rates[3 + i])
    return rates[3 + i]


@njit(cache=True, inline="always")
def _derivative(s, T, J, Jinv, delta, c1, c0, out):
    m = c1.size
    w0, w1, w2 = s[4], s[5], s[6]
    # h = Jω + Δη̇ (total angular momentum, body frame)
    h0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    h1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    h2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    for i in range(m):
        ed = s[7 + m + i]
        h0 += delta[0, i] * ed
        h1 += delta[1, i] * ed
        h2 += delta[2, i] * ed
        # Δ(2ζΩη̇ + Ω²η)
        fi = c1[i] * ed + c0[i] * s[7 + i]
        f0 += delta[0, i] * fi
        f1 += delta[1, i] * fi
        f2 += delta[2, i] * fi
    # rhs = T − ω × h + Δ(2ζΩη̇ + Ω²η)
    r0 = T[0] - (w1 * h2 - w2 * h1) + f0
    r1 = T[1] - (w2 * h0 - w0 * h2) + f1
    r2 = T[2] - (w0 * h1 - w1 * h0) + f2
    # (J − ΔΔᵀ) ω̇ = rhs
    a0 = Jinv[0, 0] * r0 + Jinv[0, 1] * r1 + Jinv[0, 2] * r2
    a1 = Jinv[1, 0] * r0 + Jinv[1, 1] * r1 + Jinv[1, 2] * r2
    a2 = Jinv[2, 0] * r0 + Jinv[2, 1] * r1 + Jinv[2, 2] * r2
    # q̇ = ½ q ⊗ [0, ω]
    out[0] = 0.5 * (-s[1] * w0 - s[2] * w1 - s[3] * w2)
    out[1] = 0.5 * (s[0] * w0 + s[2] * w2 - s[3] * w1)
    out[2] = 0.5 * (s[0] * w1 - s[1] * w2 + s[3] * w0)
    out[3] = 0.5 * (s[0] * w2 + s[1] * w1 - s[2] * w0)
    out[4] = a0
    out[5] = a1
    out[6] = a2
    for i in range(m):
        out[7 + i] = s[7 + m + i]
        # η̈ = −2ζΩη̇ − Ω²η − Δᵀω̇
        out[7 + m + i] = -(c1[i] * s[7 + m + i] + c0[i] * s[7 + i]) - (
            delta[0, i] * a0 + delta[1, i] * a1 + delta[2, i] * a2
        )


@njit(cache=True, inline="always")
def rk4(s, T, h, J, Jinv, delta, c1, c0, k1, k2, k3, k4, tmp):
    """One RK4 step of length ``h`` in place on ``s`` (n,), torque ``T`` (3,) held; ``k1``…
    ``k4``, ``tmp`` (n,) are scratch."""
    n = s.size
    _derivative(s, T, J, Jinv, delta, c1, c0, k1)
    for i in range(n):
        tmp[i] = s[i] + 0.5 * h * k1[i]
    _derivative(tmp, T, J, Jinv, delta, c1, c0, k2)
    for i in range(n):
        tmp[i] = s[i] + 0.5 * h * k2[i]
    _derivative(tmp, T, J, Jinv, delta, c1, c0, k3)
    for i in range(n):
        tmp[i] = s[i] + h * k3[i]
    _derivative(tmp, T, J, Jinv, delta, c1, c0, k4)
    for i in range(n):
        s[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def integrate(s0, torques, h, J, Jinv, delta, c1, c0):
    """Integrate one run under a torque history: ``torques`` (steps, 3), returns (steps+1, n).

    The kernel's plant alone, for tests of the dynamics (conservation laws).
    """
    n = s0.size
    out = np.empty((torques.shape[0] + 1, n))
    s = s0.copy()
    k1, k2, k3, k4, tmp = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    out[0] = s
    for k in range(torques.shape[0]):
        rk4(s, torques[k], h, J, Jinv, delta, c1, c0, k1, k2, k3, k4, tmp)
        out[k + 1] = s
    return out


@njit(cache=True)
def run_batch(
    plant, thrusters, controller, sensors, criteria, fault, out, states
):  # pragma: no cover - compiled; exercised through simulate()
    """Simulate runs ``0…R−1`` of a batch in place (inputs as prepared by ``simulate``).

    Its arguments are records (named tuples, unpacked here in their fields' order): the
    model's ``simulate._Plant``, ``_Thrusters``, ``_Controller`` and ``_Sensors``, the
    :class:`Criteria` and :class:`FaultCodes`, the arrays ``out`` it fills
    (``simulate._Outputs``) and the :class:`States` of checkpointed runs. SI units throughout
    except the telemetry row (deg, deg/s as catalogued). A resumed run is the uninterrupted
    run bit for bit, since it carries the same numbers into the same operations.
    """
    ts, substeps, J, Jinv, delta, c1, c0, engine_torque, engine_growth, burn0, burn1 = plant
    alloc_pos, alloc_neg, min_on, tau_nom, tau_on = thrusters
    kp, kd, ki, feedforward, st_gain, rate_src, est_src, saturation, prbs, setpoint = controller
    (arw, bias_step, quantum, gyro_axes, gyro_bias0, gyro_scale, star_every, star_noise,
     star_bias, dist_noise, dist_walk, noise) = sensors
    fail_att, fail_rate, fail_rate_burn, fail_rate_persist, fail_duty, fail_window = criteria
    f_comp, f_idx, f_mode, k_fault, drift_rate = fault
    off, data, q_hist, w_hist, n_valid, crit, fail_t, max_dep, max_rate = out
    k_start, state_in, k_save, state_out = states
    R, N = noise.shape[0], noise.shape[1]
    m = c1.size
    tau_sq = np.zeros(8)  # b_jᵀ b_j of the least-squares allocation
    for j in range(8):
        for c in range(3):
            tau_sq[j] += tau_nom[j, c] * tau_nom[j, c]
    n = plant_states(m)
    h = ts / substeps
    rad2deg = 180.0 / math.pi
    o_cpse, o_torque, o_thr, o_gyro, o_att, o_quat, o_dist, o_fail = (
        off[0],
        off[1],
        off[2],
        off[3],
        off[4],
        off[5],
        off[6],
        off[7],
    )
    for r in range(R):
        if k_start[r] < 0:
            continue
        s = np.zeros(n)
        s[0] = 1.0
        k1, k2, k3, k4, tmp = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        J_r, Jinv_r = J[r], Jinv[r]  # once per run: a view per substep costs as much as RK4
        bias = gyro_bias0[r].copy()
        angle = np.zeros(6)
        rates = np.zeros(6)
        prev = np.zeros(3)
        q_est = np.array([1.0, 0.0, 0.0, 0.0])
        q_star = np.zeros(4)
        dq = np.zeros(4)
        qtmp = np.zeros(4)
        err = np.zeros(3)
        w_ctrl = np.zeros(3)
        vec = np.zeros(3)
        integ = np.zeros(3)
        demand = np.zeros(3)
        d_est = np.zeros(3)
        dist_err = np.zeros(3)
        frac = np.zeros(8)
        cmd = np.zeros(8)
        carry = np.zeros(8)
        dur = np.zeros(8)
        sub = np.zeros((8, substeps))
        Tsub = np.zeros((substeps, 3))
        frozen = 0.0
        duty_hist = np.zeros(fail_window)  # the torque monitor's window, ring buffer
        duty_sum = 0.0
        resid = np.zeros(3)
        rate_count = 0
        T_eng = np.zeros(3)
        crit[r] = -1
        n_valid[r] = N
        max_dep[r] = 0.0
        max_rate[r] = 0.0
        carried = (s, bias, angle, prev, q_est, q_star, integ, dist_err, carry, duty_hist)
        if k_start[r] > 0:
            st = state_in[r]
            duty_sum, rate_count, frozen = st[0], int(st[1]), st[2]
            max_dep[r], max_rate[r] = st[3], st[4]
            _exchange(st, False, carried)
        i_save = 0
        while i_save < k_save.size and k_save[i_save] < k_start[r]:
            i_save += 1
        for k in range(k_start[r], N):
            if i_save < k_save.size and k_save[i_save] == k:
                st = state_out[r, i_save]
                st[0], st[1], st[2], st[3], st[4] = (duty_sum, rate_count, frozen, max_dep[r],
                                                     max_rate[r])
                _exchange(st, True, carried)
                i_save += 1
            nz = noise[r, k]
            burning = burn0 <= k < burn1
            # The centre of mass migrates as propellant drains: the engine torque changes
            # linearly over the burn, τ_e(t) = τ_e0 + (t − t0)/(t1 − t0) Δτ_e.
            grow = (k - burn0) / max(1, burn1 - burn0)
            for c in range(3):
                T_eng[c] = engine_torque[r, c] + grow * engine_growth[r, c] if burning else 0.0
            # -- sensors: gyro ω_c = (1+s)ω + b + (ARW/√Ts)n, integrating quantiser ----------
            for j in range(6):
                wc = (
                    (1.0 + gyro_scale[r, j]) * s[4 + gyro_axes[j]]
                    + bias[j]
                    + arw / math.sqrt(ts) * nz[j]
                )
                new = angle[j] + wc * ts
                if quantum > 0.0:
                    rates[j] = (
                        (math.floor(new / quantum) - math.floor(angle[j] / quantum)) * quantum / ts
                    )
                else:
                    rates[j] = wc
                angle[j] = new
                bias[j] += bias_step * nz[6 + j]  # bias random walk
            if f_comp == GYRO_FAULT and k >= k_fault:
                if f_mode == NULL:
                    rates[f_idx] = 0.0
                elif f_mode == DRIFT:
                    rates[f_idx] += drift_rate * (k - k_fault) * ts
                else:
                    if k == k_fault:
                        frozen = rates[f_idx]
                    rates[f_idx] = frozen
            if k % star_every == 0:
                # q_st = q ⊗ exp(½(b + n)), sign fixed to q0 ≥ 0
                for i in range(3):
                    vec[i] = star_bias[r, i] + star_noise[i] * nz[12 + i]
                _qexp(vec, dq)
                _qmul(s[0:4], dq, q_star)
                if q_star[0] < 0.0:
                    for i in range(4):
                        q_star[i] = -q_star[i]
            for i in range(3):
                dist_err[i] += dist_walk * math.sqrt(ts) * nz[18 + i]
                d_est[i] = dist_noise * nz[15 + i]
                if burning:
                    d_est[i] += T_eng[i] + dist_err[i]
            # -- on-board estimate: q̂ ← q̂ ⊗ exp(½ ω_{k−1} Ts), star correction ------------
            if k > 0:
                for i in range(3):
                    vec[i] = prev[i] * ts
                _qexp(vec, dq)
                _qmul(q_est, dq, qtmp)
                q_est[:] = qtmp
            if k % star_every == 0:
                _qerr(q_est, q_star, err)
                for i in range(3):
                    vec[i] = st_gain * err[i]
                _qexp(vec, dq)
                _qmul(q_est, dq, qtmp)
                q_est[:] = qtmp
            # Rates of the damping loop and of the estimator's propagation, each from its own
            # source (triad A, triad B or their mean).
            for i in range(3):
                w_ctrl[i] = _triad(rates, i, rate_src)
                prev[i] = _triad(rates, i, est_src)
            qr = setpoint[r, k]
            _qerr(qr, q_est, err)
            # -- PID: τ = −Kp θe − Kd ω − Ki ∫θe + dither − d̂ ---------------------------------
            for i in range(3):
                integ[i] += err[i] * ts
                demand[i] = -kp[i] * err[i] - kd[i] * w_ctrl[i] - ki[i] * integ[i] + prbs[r, k, i]
                if feedforward:
                    demand[i] -= d_est[i]
            # -- allocation f = τ⁺ P + τ⁻ N, scaled into the cycle --------------------------
            peak = 0.0
            for j in range(8):
                f = 0.0
                for i in range(3):
                    if demand[i] > 0.0:
                        f += demand[i] * alloc_pos[i, j]
                    else:
                        f -= demand[i] * alloc_neg[i, j]
                frac[j] = f
                peak = max(peak, f)
            saturated = peak > 1.0
            if saturated and saturation == LEAST_SQUARES:
                # The most torque the thrusters can give toward the demand: the table's
                # pure-axis split wastes authority when one thruster must run flat out.
                _bounded_lsq(tau_nom, tau_sq, demand, frac, resid)
            longest = 0.0
            for j in range(8):
                # Saturation: scale every fraction (keeps the torque direction) or clip each
                # thruster at the whole cycle (keeps the others' share: more torque, skewed).
                if not saturated or saturation == LEAST_SQUARES:
                    want = ts * frac[j]
                elif saturation == CLIP:
                    want = ts * min(frac[j], 1.0)
                else:
                    want = ts * frac[j] / peak
                # An on-time below the minimum impulse bit carries to the next cycle (no dead
                # band in the average impulse); a thruster the demand no longer uses drops it.
                carry[j] = carry[j] + want if want > 0.0 else 0.0
                if carry[j] >= min_on:
                    cmd[j] = min(carry[j], ts)
                    carry[j] -= cmd[j]
                else:
                    cmd[j] = 0.0
                dur[j] = cmd[j]
                longest = max(longest, dur[j])
            delay = 0.5 * (ts - longest)
            # -- valve-open fraction of each substep (exact impulse) ------------------------
            for j in range(8):
                for i in range(substeps):
                    a = max(delay, i * h)
                    b = min(delay + dur[j], (i + 1) * h)
                    sub[j, i] = max(b - a, 0.0) / h
                if f_comp == THRUSTER_FAULT and j == f_idx and k >= k_fault:
                    for i in range(substeps):
                        sub[j, i] = 1.0 if f_mode == OPEN else 0.0
            for i in range(substeps):
                for c in range(3):
                    acc = T_eng[c]
                    for j in range(8):
                        acc += sub[j, i] * tau_on[r, j, c]
                    Tsub[i, c] = acc
            # -- failure criteria on the true state at t_k ----------------------------------
            dep = _qerr(qr, s[0:4], vec)
            rate = math.sqrt(s[4] ** 2 + s[5] ** 2 + s[6] ** 2)
            # Torque monitor: the busiest thruster's duty averaged over the window, not a run of
            # saturated cycles: a growing oscillation loads alternate thrusters part-time.
            slot = k % fail_window
            duty = min(peak, 1.0)
            duty_sum += duty - duty_hist[slot]
            duty_hist[slot] = duty
            # Mode-dependent rate monitor: the burn tolerates the rates of fighting the engine
            # torque, the hold after it does not; both with a persistence count.
            over = rate > (fail_rate_burn if burning else fail_rate)
            rate_count = rate_count + 1 if over else 0
            fa = dep > fail_att
            ft = duty_sum > fail_duty * fail_window
            fr = rate_count > fail_rate_persist
            max_dep[r] = max(max_dep[r], dep)
            max_rate[r] = max(max_rate[r], rate)
            # -- telemetry row k --------------------------------------------------------------
            # Telemetry carries what the flight computer knows: its commands, the valve drive
            # and the torque it expects from them; a stuck valve shows only through the dynamics.
            row = data[r, k]
            for j in range(8):
                row[o_cpse + j] = 1.0 if cmd[j] > 0.0 else 0.0
                row[o_cpse + 8 + j] = cmd[j]
                row[o_thr + j] = 1.0 if dur[j] > 0.0 else 0.0
            row[o_cpse + 16] = delay
            row[o_cpse + 17] = 1.0 if burning else 0.0
            for c in range(3):
                row[o_torque + c] = demand[c]
                acc = 0.0
                for j in range(8):
                    acc += dur[j] / ts * tau_nom[j, c]
                row[o_torque + 3 + c] = acc
                row[o_att + c] = vec[c] * rad2deg
                row[o_dist + c] = d_est[c]
            for j in range(6):
                row[o_gyro + j] = rates[j] * rad2deg
            for i in range(4):
                row[o_quat + i] = q_star[i]
                q_hist[r, k, i] = s[i]
            for i in range(3):
                w_hist[r, k, i] = s[4 + i]
            row[o_fail] = 1.0 if fa else 0.0
            row[o_fail + 1] = 1.0 if ft else 0.0
            row[o_fail + 2] = 1.0 if fr else 0.0
            if fa or ft or fr:
                crit[r] = _ATTITUDE if fa else (_TORQUE if ft else _RATE)
                fail_t[r] = k * ts
                n_valid[r] = k + 1
                break
            # -- plant over the cycle ---------------------------------------------------------
            for i in range(substeps):
                rk4(s, Tsub[i], h, J_r, Jinv_r, delta, c1, c0, k1, k2, k3, k4, tmp)
