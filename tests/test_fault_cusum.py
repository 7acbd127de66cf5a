"""The actuator-fault CUSUM against algebra: the fault's input change from the commands, its
signature as the residual of the model's own plant, the compiled recursion against its numpy
reference, the log-likelihood ratio's exact climb on a noise-free fault, and the nuisances it
must not integrate."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from mexfdi import signals
from mexfdi.detection.actuator_signature import SignatureSystem, input_change
from mexfdi.detection.fault_cusum import (
    FaultCusum,
    FaultCusumError,
    FaultCusumSpec,
    _cusum,
    cusum_reference,
    rest_state,
    state_size,
)
from mexfdi.detection.matched import weighted_mean
from mexfdi.detection.phase_whitening import bins, whiten_by_bin
from mexfdi.detection.schedule import ModeSchedule
from mexfdi.detection.setting_fields import SettingFieldError
from mexfdi.residuals.generation import residuals
from mexfdi.residuals.observer import Observer, ResidualBank
from mexfdi.spacecraft.faults import Fault

TS = 0.1
TORQUES = ("torque.applied_x", "torque.applied_y", "torque.applied_z")
GYROS = ("gyro.g1", "gyro.g2", "gyro.g3")


def _telemetry(runs: int, samples: int) -> np.ndarray:
    return np.zeros((runs, samples, len(signals.COLUMNS)))


def _command(data: np.ndarray, thruster: int, on_time: np.ndarray) -> None:
    """Thruster ``thruster``'s commanded on-times (runs, samples) and its flags."""
    data[..., signals.index(f"cpse.duration{thruster}")] = on_time
    data[..., signals.index(f"cpse.flag{thruster}")] = on_time > 0
    data[..., signals.index(f"thruster.t{thruster}")] = on_time > 0


def test_input_change_is_the_command_the_valve_ignores() -> None:
    data = _telemetry(1, 5)
    d = np.array([[0.0, 0.02, 0.1, 0.05, 0.0]])
    _command(data, 2, d)
    tau = np.array([1.0, -2.0, 3.0])
    cols = (*TORQUES, "thruster.t2", "cpse.duration2", "gyro.g1", "thruster.t4")
    closed = input_change("Thruster2Closed", cols, data, tau, TS)
    opened = input_change("Thruster2Open", cols, data, tau, TS)
    # torque.applied = Σ_j d_j/Ts τ_j: a closed valve removes d/Ts τ, an open one adds (1 − d/Ts) τ
    np.testing.assert_allclose(closed[0, :, :3], -(d[0] / TS)[:, None] * tau)
    np.testing.assert_allclose(opened[0, :, :3], (1 - d[0] / TS)[:, None] * tau)
    np.testing.assert_array_equal(closed[0, :, 3], -(d[0] > 0).astype(float))
    np.testing.assert_array_equal(opened[0, :, 3], 1 - (d[0] > 0).astype(float))
    np.testing.assert_allclose(opened[0, :, 4], TS - d[0])
    np.testing.assert_array_equal(closed[..., 5:], 0.0)  # other sensors, other thrusters
    stopped = data.copy()
    stopped[0, 3:] = np.nan  # the run stops after sample 2
    assert not input_change("Thruster2Open", cols, stopped, tau, TS)[0, 3:].any()
    # Faulty or not, the true on-time is the recorded one plus the change: 0 or the cycle.
    np.testing.assert_allclose(d + closed[..., 4], 0.0)
    np.testing.assert_allclose(d + opened[..., 4], TS)


def _input_change_numpy(fault, inputs, x, tau, ts):
    # input_change as numpy column arrays, the definition its one compiled pass must keep
    f = Fault(fault, 0.0)
    opened, out = f.mode == "Open", np.zeros((*x.shape[:2], len(inputs)))
    recorded = x[..., signals.index(f"cpse.duration{f.index + 1}")]
    duty = np.nan_to_num(recorded) / ts
    for i, col in enumerate(inputs):
        if col not in f.input_columns:
            continue
        if col.startswith("torque.applied_"):
            out[..., i] = float(tau["xyz".index(col[-1])]) * (1.0 - duty if opened else -duty)
        else:
            v = np.nan_to_num(x[..., signals.index(col)])
            full = ts if col.startswith("cpse.duration") else 1.0
            out[..., i] = full - v if opened else -v
    out[np.isnan(recorded)] = 0.0
    return out


@pytest.mark.parametrize("fault", ["Thruster2Open", "Thruster2Closed", "Thruster4Open",
                                   "Thruster4Closed"])
def test_input_change_is_its_numpy_definition_bit_for_bit(fault) -> None:
    # Random commands with a stopped run, NaN, ±inf and −0.0 in the recorded columns.
    rng = np.random.default_rng(12)
    data = rng.standard_normal((4, 300, len(signals.COLUMNS)))
    for k in (2, 4):
        d = signals.index(f"cpse.duration{k}")
        data[..., d] = np.abs(data[..., d]) * 0.05
        data[0, 5, d], data[1, 6, d], data[2, 7, d] = np.inf, -np.inf, -0.0
    cols = (*TORQUES, "thruster.t2", "cpse.duration2", "cpse.flag4", "gyro.g1", "thruster.t4",
            "cpse.duration4")
    for c in cols:
        j = signals.index(c)
        data[3, 9, j], data[3, 11, j], data[3, 12, j], data[2, 13, j] = (np.nan, np.inf,
                                                                         -np.inf, -0.0)
        data[:, 250:260, j] = 0.0  # a valve off between pulses: −0.0 where it is negated
    data[1, 200:] = np.nan
    tau = np.array([0.3, -0.2, 0.0])
    with np.errstate(over="ignore", invalid="ignore"):
        want = _input_change_numpy(fault, cols, data, tau, TS)
        got = input_change(fault, cols, data, tau, TS)
    assert got.tobytes() == want.tobytes()
    assert np.isinf(want).any() and np.signbit(want[want == 0.0]).any()


def test_input_change_refuses_what_it_cannot_judge() -> None:
    data = _telemetry(1, 3)
    with pytest.raises(FaultCusumError, match="no input of the bank carries Thruster4Open"):
        input_change("Thruster4Open", ("thruster.t2", "gyro.g1"), data, np.ones(3), TS)
    with pytest.raises(FaultCusumError, match="not an actuator fault"):
        input_change("Gyro1Null", TORQUES, data, np.ones(3), TS)


def _model(seed: int = 0) -> tuple[Observer, ResidualBank]:
    """A stable three-state innovation model from the applied torque to three gyros."""
    rng = np.random.default_rng(seed)
    A = np.diag([0.95, 0.8, 0.5]) + 0.05 * rng.standard_normal((3, 3))
    B, C = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
    D = 0.1 * rng.standard_normal((3, 3))
    # H placing the observer's poles: A − HC = F, stable whatever the draw
    F = np.diag([0.6, 0.4, 0.2]) + 0.02 * rng.standard_normal((3, 3))
    H = (A - F) @ np.linalg.inv(C)
    obs = Observer("r1", A, B, C, D, H, np.eye(3), TORQUES, GYROS, np.zeros(3), np.zeros(3),
                   ts=TS)
    return obs, ResidualBank((obs,))


def _plant(obs: Observer, u: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The innovation model as the plant: x⁺ = Ax + Bu + He, y = Cx + Du + e (x0 = 0)."""
    x = np.zeros((u.shape[0], obs.A.shape[0]))
    y = np.empty((*u.shape[:2], obs.C.shape[0]))
    for t in range(u.shape[1]):
        y[:, t] = x @ obs.C.T + u[:, t] @ obs.D.T + e[:, t]
        x = x @ obs.A.T + u[:, t] @ obs.B.T + e[:, t] @ obs.H.T
    return y


def _faulty_run(obs: Observer, runs: int, samples: int, onset: int, noise: float, seed: int):
    """Telemetry of thruster 2 commanded at random from the onset on, stuck closed there, on
    the model's own plant; returns (data, r, Δu, τ)."""
    rng = np.random.default_rng(seed)
    tau = np.array([2.0, -1.0, 0.5])
    d = np.where(rng.random((runs, samples)) < 0.3, rng.uniform(0.004, TS, (runs, samples)), 0.0)
    d[:, :onset] = 0.0  # not commanded before the onset: no earlier onset fits the data
    data = _telemetry(runs, samples)
    _command(data, 2, d)
    other = rng.normal(0.0, 1.0, (runs, samples, 3))  # the other thrusters' torque
    applied = other + (d / TS)[..., None] * tau
    du = input_change("Thruster2Closed", TORQUES, data, tau, TS)
    y = _plant(obs, applied + du, noise * rng.standard_normal((runs, samples, 3)))
    data[..., [signals.index(c) for c in TORQUES]] = applied
    data[..., [signals.index(c) for c in GYROS]] = y
    r = residuals(ResidualBank((obs,)), data, signals.COLUMNS)
    return data, r, du, tau


def test_signature_is_the_residual_the_fault_causes_on_the_models_own_plant() -> None:
    obs, bank = _model()
    _, r, du, _ = _faulty_run(obs, 3, 200, 50, noise=0.0, seed=1)
    psi = SignatureSystem.of(bank).response(du)
    assert np.abs(psi[:, 50:]).max() > 1.0
    np.testing.assert_allclose(r, psi, atol=1e-10)


def test_signature_system_stacks_observers_on_the_union_of_their_inputs() -> None:
    obs, _ = _model()
    other = obs.replace(name="r2", inputs=("torque.applied_y", "torque.applied_z",
                                           "torque.applied_x"), outputs=("gyro.g4", "gyro.g5",
                                                                         "gyro.g6"))
    bank = ResidualBank((obs, other))
    sysm = SignatureSystem.of(bank)
    assert sysm.inputs == TORQUES
    du = np.random.default_rng(2).standard_normal((2, 40, 3))
    psi = sysm.response(du)
    np.testing.assert_allclose(psi[..., :3], SignatureSystem.of(ResidualBank((obs,)))
                               .response(du), atol=1e-12)
    np.testing.assert_allclose(psi[..., 3:], SignatureSystem.of(ResidualBank((other,)))
                               .response(du[..., [1, 2, 0]]), atol=1e-12)


def _setting(bank: ResidualBank, tau: np.ndarray, bias_window: float = 20.0,
             start: int = 0) -> FaultCusum:
    k = bank.n_components
    return FaultCusum(("Thruster2Closed",), tau[None], (0,), (0,), np.zeros((2, k)),
                      np.concatenate([np.eye(k)] * 2), bias_window, start,
                      ModeSchedule.constant([1.0]), 1.25, float(np.log(1e5)), 10)


def test_cusum_climbs_by_half_the_filtered_signature_energy_on_an_exact_fault() -> None:
    # Noise-free, the residual is the signature itself: every increment is ½|ψ̃|², with ψ̃ the
    # signature less its weighted mean up to the sample before (Wald's drift under H₁).
    obs, bank = _model()
    data, r, du, tau = _faulty_run(obs, 2, 300, 80, noise=0.0, seed=3)
    test = _setting(bank, tau)
    g = test.statistics(bank, r, data, np.zeros(r.shape[:2], int), TS)[..., 0]
    psi = SignatureSystem.of(bank).response(du)
    m = weighted_mean(psi, test.lam)
    prior = np.concatenate([np.zeros_like(m[:, :1]), m[:, :-1]], axis=1)
    expected = 0.5 * np.cumsum(((psi - prior) ** 2).sum(axis=2), axis=1)
    np.testing.assert_allclose(g, expected, rtol=1e-9, atol=1e-9)
    assert np.all(g[:, :80] == 0.0) and np.all(g[:, -1] > 100.0)


def _cusum_from_rest(z, du, valid, binned, Ws, Ao, Bo, Co, Do, lam, start):
    """The compiled recursion of every run from rest at sample 0, saving nothing."""
    runs, ns, k = z.shape[0], Ao.shape[0], z.shape[2]
    return _cusum(z, du, valid, binned, Ws, Ao, Bo, Co, Do, lam, start,
                  np.zeros(runs, dtype=np.int64), rest_state(runs, ns, k),
                  np.zeros(0, dtype=np.int64), np.empty((runs, 0, state_size(ns, k))))


def test_compiled_recursion_matches_the_numpy_reference() -> None:
    _, bank = _model(4)
    rng = np.random.default_rng(5)
    runs, n, k = 3, 120, 3
    z = rng.standard_normal((runs, n, k))
    du = np.where(rng.random((runs, n, 3)) < 0.2, rng.standard_normal((runs, n, 3)), 0.0)
    valid = np.ones((runs, n), bool)
    valid[1, 90:] = False  # a run that stops
    binned = rng.integers(0, 3, (runs, n))
    Ws = np.linalg.cholesky(np.linalg.inv(np.cov(rng.standard_normal((3, 50, k))
                                                 .reshape(3, -1, k)[0].T)))[None].repeat(3, 0)
    Ws = Ws * np.array([1.0, 0.5, 2.0])[:, None, None]
    sysm = SignatureSystem.of(bank)
    # z aligned with the signatures now and then, so that the statistic leaves zero
    z[:, 30:60] += 3.0 * sysm.response(du)[:, 30:60]
    args = (z, du, valid, binned, Ws, sysm.Ao, sysm.Bo, sysm.Co, sysm.Do, 0.9, 5)
    fast = _cusum_from_rest(*args)
    ref = cusum_reference(z, du, valid, binned, Ws, sysm, 0.9, 5)
    assert np.nanmax(ref) > 1.0
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    assert np.isnan(fast[1, 90:]).all()



def _cusum_one_sum_at_a_time(z, du, valid, binned, Ws, Ao, Bo, Co, Do, lam, start):
    """The recursion in plain Python floats, every sample through every step and every
    product summed over its terms in order, one output after another: the rounding the
    compiled loop must keep bit for bit (it interleaves the sums and skips samples at rest)."""
    runs, n, k = z.shape
    ns, m = Ao.shape[0], du.shape[2]
    g = np.full((runs, n), np.nan)
    for r in range(runs):
        e, mz, mp, s = [0.0] * ns, [0.0] * k, [0.0] * k, 0.0
        for t in range(n):
            if not valid[r, t]:
                continue
            if t < start:
                mz = [lam * mz[j] + (1.0 - lam) * float(z[r, t, j]) for j in range(k)]
                g[r, t] = 0.0
                continue
            q = []
            for j in range(k):
                acc = 0.0
                for i in range(ns):
                    acc += float(Co[j, i]) * e[i]
                for i in range(m):
                    acc += float(Do[j, i]) * float(du[r, t, i])
                q.append(acc)
            W = Ws[binned[r, t]]
            inc = 0.0
            for j in range(k):
                p = 0.0
                for i in range(k):
                    p += float(W[j, i]) * q[i]
                zt, pt = float(z[r, t, j]) - mz[j], p - mp[j]
                inc += pt * zt - 0.5 * pt * pt
                mz[j] = lam * mz[j] + (1.0 - lam) * float(z[r, t, j])
                mp[j] = lam * mp[j] + (1.0 - lam) * p
            s += inc
            fresh = s <= 0.0
            if fresh:
                s, mp = 0.0, [0.0] * k
            en = []
            for i in range(ns):
                acc = 0.0
                if not fresh:
                    for c in range(ns):
                        acc += float(Ao[i, c]) * e[c]
                for c in range(m):
                    acc += float(Bo[i, c]) * float(du[r, t, c])
                en.append(acc)
            e = en
            g[r, t] = s
    return g


@pytest.mark.parametrize("pulses", [0.1, 0.95])  # stuck closed: sparse; stuck open: dense
def test_compiled_recursion_keeps_every_sums_rounding(pulses) -> None:
    # A feedthrough D, signed zeros in the input change, a run that stops and one that starts
    # invalid, long stretches at rest and restarts: the compiled loop must give the bits of
    # the one-sum-at-a-time recursion (the campaign's tables depend on them).
    rng = np.random.default_rng(int(pulses * 100))
    runs, n, k, ns, m = 3, 400, 3, 5, 4
    Ao = rng.standard_normal((ns, ns))
    Ao *= 0.9 / np.abs(np.linalg.eigvals(Ao)).max()
    Bo, Co = rng.standard_normal((ns, m)), rng.standard_normal((k, ns))
    Do = rng.standard_normal((k, m)) * (rng.random((k, m)) < 0.5)
    Ws = rng.standard_normal((4, k, k))
    binned = rng.integers(0, 4, (runs, n))
    du = np.where(rng.random((runs, n, 1)) < pulses, rng.standard_normal((runs, n, m)), 0.0)
    du[rng.random((runs, n)) < 0.05, 1] = -0.0
    du[:, 150:220] = 0.0  # a quiet stretch: the test comes to rest
    z = rng.standard_normal((runs, n, k))
    z[:, 250:300] += 2.0 * du[:, 250:300, :k]  # evidence: the statistic leaves zero
    valid = np.ones((runs, n), bool)
    valid[1, 320:] = False
    valid[2, :7] = False
    args = (z, du, valid, binned, Ws, Ao, Bo, Co, Do, 0.95, 10)
    got, want = _cusum_from_rest(*args), _cusum_one_sum_at_a_time(*args)
    assert np.nanmax(want) > 1.0 and np.sum(want[:, 10:] == 0.0) > 50
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))

def test_a_bias_along_the_signature_is_not_integrated() -> None:
    # Thruster 2 on all through, a fault-free residual biased by 0.8 of the steady signature:
    # without the bias removal the log-likelihood ratio climbs without bound; with it, the
    # statistic stops at what the transient of the first bias-window added.
    _, bank = _model(6)
    runs, n = 1, 3000
    tau = np.array([2.0, -1.0, 0.5])
    data = _telemetry(runs, n)
    _command(data, 2, np.full((runs, n), 0.05))
    du = input_change("Thruster2Closed", TORQUES, data, tau, TS)
    r = 0.8 * SignatureSystem.of(bank).response(du)[:, -1:].repeat(n, axis=1)
    mode = np.zeros((runs, n), int)
    drifting = _setting(bank, tau, bias_window=1e12).statistics(bank, r, data, mode, TS)
    kept = _setting(bank, tau, bias_window=20.0).statistics(bank, r, data, mode, TS)
    half = n // 2
    assert drifting[0, -1, 0] - drifting[0, half, 0] > 1000.0  # grows with time
    assert kept[0, -1, 0] == pytest.approx(kept[0, half, 0], abs=1e-9)  # flat once settled


def test_fit_whitens_each_flight_phase_and_floors_the_thresholds() -> None:
    _, bank = _model(7)
    rng = np.random.default_rng(8)
    runs, n = 20, 400
    mode = np.zeros((runs, n), int)
    mode[:, 200:] = 1
    scale = np.where(mode == 1, 5.0, 1.0)[..., None]
    scale[:, 200:220] = 40.0  # the first 2 s of mode 1 ring
    r = scale * rng.standard_normal((runs, n, 3)) + np.where(mode == 1, 3.0, 0.0)[..., None]
    data = _telemetry(runs, n)
    _command(data, 2, np.where(rng.random((runs, n)) < 0.1, 0.01, 0.0))
    spec = FaultCusumSpec(bias_window=20.0, edges=(0, 20), margin=1.25, arl=1e5, lag=2,
                          start=10, isolation=5)
    test = FaultCusum.fit(("Thruster2Closed",), np.array([[2.0, -1.0, 0.5]]), bank, r, data,
                          mode, TS, spec)
    assert test.modes == (0, 1) and test.edges == (0, 20)
    b = bins(mode, test.edges, test.modes)
    Ws = test.whitenings()
    for key in (1, 2, 3):  # mode 0 after its first 2 s, mode 1 ringing, mode 1 settled
        sel = (b == key) & (np.arange(n) >= 10)
        z = (r[sel] - test.mean[key]) @ Ws[key].T
        np.testing.assert_allclose(np.cov(z.T), np.eye(3), atol=1e-9)
    # A mode the tuning never saw: every mode pooled (the last bin).
    assert bins(np.full((1, 3), 7), test.edges, test.modes).tolist() == [[4, 4, 4]]
    np.testing.assert_allclose(test.mean[-1], r[:, 10:].reshape(-1, 3).mean(axis=0))
    h = test.thresholds(mode, mode.shape)
    assert np.all(h >= np.log(1e5))
    g = test.statistics(bank, r, data, mode, TS)
    assert not np.any(g[:, 10:] > h[:, 10:])  # no fault-free run crosses its own envelope


def test_setting_round_trips_and_names_a_damaged_field() -> None:
    obs, bank = _model()
    data, r, _, tau = _faulty_run(obs, 2, 120, 40, noise=0.1, seed=9)
    test = _setting(bank, tau, start=3)
    doc = json.loads(json.dumps(test.to_dict()))
    back = FaultCusum.from_dict(doc, 3)
    mode = np.zeros(r.shape[:2], int)
    np.testing.assert_array_equal(back.statistics(bank, r, data, mode, TS),
                                  test.statistics(bank, r, data, mode, TS))
    with pytest.raises(FaultCusumError, match="field 'W'"):
        FaultCusum.from_dict({**doc, "W": doc["W"][:-1]}, 3)
    with pytest.raises(SettingFieldError, match="field 'tau'"):
        FaultCusum.from_dict({**doc, "tau": [["2", 1, 0]]}, 3)
    with pytest.raises(SettingFieldError, match="field 'start'"):
        FaultCusum.from_dict({**doc, "start": -1}, 3)
    with pytest.raises(FaultCusumError, match="Gyro1Null is not an actuator fault"):
        FaultCusum.from_dict({**doc, "faults": ["Gyro1Null"]}, 3)


def _two_fault_setting(bank: ResidualBank, tau: np.ndarray) -> FaultCusum:
    """Thruster 2 stuck closed and open, whitened in two modes of two time bins each."""
    k, bins_ = bank.n_components, 2 * 2 + 1
    W = np.concatenate([np.eye(k) * (0.5 + 0.25 * b) for b in range(bins_)])
    mean = 0.01 * np.arange(bins_ * k, dtype=float).reshape(bins_, k)
    return FaultCusum(("Thruster2Closed", "Thruster2Open"), np.stack([tau, tau]), (0, 1),
                      (0, 50), mean, W, 20.0, 5, ModeSchedule.constant([1.0, 1.0]), 1.25,
                      float(np.log(1e5)), 10)


@pytest.mark.parametrize("onset", [60, 120, 399])
def test_resumed_statistics_are_the_whole_runs(onset) -> None:
    # A fault case's runs are the fault-free ones before the onset: the statistics resumed
    # there from the saved recursions, with the fault-free ones before it, are those of the
    # whole record bit for bit. Runs stop before, on and after the onset; the case holds a
    # reordered subset of the fault-free runs; modes change within the runs.
    obs, bank = _model(7)
    data, r, _, tau = _faulty_run(obs, 4, 400, 0, noise=0.3, seed=8)
    mode = np.zeros(r.shape[:2], dtype=np.int64)
    mode[:, 150:] = 1
    for run, stop in ((1, 90), (2, 120)):
        data[run, stop:], r[run, stop:] = np.nan, np.nan
    test = _two_fault_setting(bank, tau)
    base = test.checkpoints(bank, r, data, mode, TS, save_at=[399, 60, 120, 60])
    np.testing.assert_array_equal(base.save_at, [60, 120, 399])
    whole_free = test.statistics(bank, r, data, mode, TS)
    assert base.g.tobytes() == whole_free.tobytes()  # saving changes nothing
    rows = np.array([3, 1, 2])
    rng = np.random.default_rng(9)
    fd, fr, fm = data[rows].copy(), r[rows].copy(), mode[rows].copy()
    # after the onset: other commands, another residual and flight mode
    d = signals.index("cpse.duration2")
    fd[:, onset:, d] = np.where(np.isnan(fd[:, onset:, d]), np.nan,
                                rng.uniform(0.0, TS, fd[:, onset:, d].shape))
    fr[:, onset:] += 0.5 * rng.standard_normal(fr[:, onset:].shape)
    fm[:, onset:] = 1 - fm[:, onset:]
    want = test.statistics(bank, fr, fd, fm, TS)
    got = test.resumed(base, fr, fd, fm, TS, onset, rows)
    assert np.nanmax(want[:, onset:]) > 1.0 or onset == 399
    assert got.tobytes() == want.tobytes()


def test_resumed_statistics_name_what_is_missing() -> None:
    obs, bank = _model(7)
    data, r, _, tau = _faulty_run(obs, 2, 100, 0, noise=0.3, seed=8)
    mode = np.zeros(r.shape[:2], dtype=np.int64)
    test = _two_fault_setting(bank, tau)
    base = test.checkpoints(bank, r, data, mode, TS, save_at=[30])
    with pytest.raises(FaultCusumError,
                       match=r"no state saved at the onset sample 40 \(saved at \[30\]"):
        test.resumed(base, r, data, mode, TS, 40, [0, 1])
    other = _two_fault_setting(bank, tau)
    with pytest.raises(FaultCusumError, match="checkpoints of another setting"):
        other.resumed(base, r, data, mode, TS, 30, [0, 1])
    with pytest.raises(FaultCusumError, match="negative sample -1"):
        test.checkpoints(bank, r, data, mode, TS, save_at=[-1, 30])
    # one saved state per run, read unchecked by the compiled recursion
    for rows in ([0], [0, 1, 1], [0, 2], [-1, 0]):
        with pytest.raises(FaultCusumError, match=r"rows: one run of the fault-free batch "
                                                  r"per run of the residuals \(2\), got "):
            test.resumed(base, r, data, mode, TS, 30, rows)


def test_whitening_by_bin_is_the_masked_products_bit_for_bit() -> None:
    # The statistics depend on the whitened residuals' bits: gathered by a counting sort,
    # each bin's product must see the operands of the boolean mask of that bin. Residual
    # components that are a view (a bank's directional channels), a run that stops (NaN),
    # an empty bin and a long stretch in one bin.
    rng = np.random.default_rng(8)
    runs, n, k, nb = 4, 700, 5, 6
    r = rng.standard_normal((runs, n, k + 2))[..., 1:-1]
    r[2, 650:] = np.nan
    binned = rng.integers(0, nb - 1, (runs, n))
    binned[1, 100:300] = 3
    mean, Ws = rng.standard_normal((nb, k)), rng.standard_normal((nb, k, k))
    want = np.empty_like(r)
    for b in np.unique(binned):
        at = binned == b
        want[at] = (r[at] - mean[b]) @ Ws[b].T
    got = whiten_by_bin(r, binned, mean, Ws)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))
    with pytest.raises(FaultCusumError, match=re.escape("bins in 0..5, got 0..6")):
        whiten_by_bin(r, np.where(binned == 3, 6, binned), mean, Ws)

