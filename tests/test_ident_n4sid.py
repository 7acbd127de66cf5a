"""N4SID / MOESP / CVA: correlation algebra, exact recovery, noisy consistency, sweep."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mexfdi.ident as mi
from mexfdi.ident import n4sid, n4sid_sweep
from mexfdi.ident.initial_state import free_response, initial_state_predict
from mexfdi.ident.subspace import hankel_correlation


def test_hankel_correlation_equals_explicit_product() -> None:
    rng = np.random.default_rng(0)
    z = rng.normal(size=(257, 3))
    for r in (1, 2, 7):
        j = 257 - r + 1
        Hk = np.vstack([z[s : s + j].T for s in range(r)])
        np.testing.assert_allclose(hankel_correlation(z, r), Hk @ Hk.T / j, atol=1e-13)


def _hankel_correlation_numpy(z: np.ndarray, rows: int) -> np.ndarray:
    # The numpy form of the windows (the head and tail sums by np.einsum and np.cumsum):
    # the compiled assembly must give its numbers bit for bit, since the N4SID models feed
    # the detectors and PEM's starts, and PEM's path turns on the last bits.
    N, d = z.shape
    R4 = np.empty((rows, rows, d, d))
    s_all = np.arange(rows)
    for tau in range(rows):
        full = z[: N - tau].T @ z[tau:]
        k = rows - 1 - tau
        head = np.einsum("ta,tb->tab", z[:k], z[tau : tau + k])
        head_cum = np.concatenate([np.zeros((1, d, d)), np.cumsum(head, axis=0)])
        ts = np.arange(N - tau - 1, N - tau - 1 - k, -1)
        tail = np.einsum("ta,tb->tab", z[ts], z[ts + tau])
        tail_cum = np.concatenate([np.zeros((1, d, d)), np.cumsum(tail, axis=0)])
        s = s_all[: rows - tau]
        win = full[None] - head_cum[s] - tail_cum[rows - 1 - s - tau]
        R4[s, s + tau] = win
        if tau:
            R4[s + tau, s] = np.swapaxes(win, 1, 2)
    return R4.transpose(0, 2, 1, 3).reshape(rows * d, rows * d) / (N - rows + 1)


@pytest.mark.parametrize(("N", "d", "rows"), [(257, 3, 1), (257, 3, 7), (40, 7, 40),
                                              (3000, 7, 40), (41, 2, 13)])
def test_hankel_correlation_is_its_numpy_form_bit_for_bit(N: int, d: int, rows: int) -> None:
    z = np.random.default_rng(N + rows).normal(size=(N, d))
    z[5:9, 0] = 0.0  # exact zeros and their signs
    z[11, -1] = -0.0
    got = hankel_correlation(z, rows)
    want = _hankel_correlation_numpy(z, rows)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))


@pytest.fixture(scope="module")
def exact_case(random_system, innovation_data):
    rng = np.random.default_rng(21)
    true = random_system(4, 2, 2, rng)
    u = rng.normal(size=(1500, 2))
    y = innovation_data(true, u, np.zeros((1500, 2)))
    return true, u, y


@pytest.mark.parametrize("weighting", ["N4SID", "MOESP", "CVA"])
@pytest.mark.parametrize("bd", ["moesp", "data"])
def test_exact_recovery_noise_free(exact_case, weighting, bd, poles_close, markov_close) -> None:
    true, u, y = exact_case
    est = n4sid(u, y, 4, block_rows=8, weighting=weighting, bd=bd)
    assert poles_close(est, true) < 1e-9
    assert markov_close(true, est, 30) < 1e-9
    np.testing.assert_allclose(est.simulate(u), y, atol=1e-8 * np.abs(y).max())
    assert est.meta["weighting"] == weighting


def test_singular_values_reveal_order_noise_free(exact_case) -> None:
    _, u, y = exact_case
    # Unweighted: CVA's singular values are canonical correlations, all near 1 without noise.
    sw = n4sid_sweep(u, y, [2, 3, 4, 5], block_rows=8, weighting="N4SID")
    sv = sw.singular_values
    assert sv[3] > 1e-3 * sv[0]
    # The correlation route squares the data, so the "zero" singular values sit at the
    # sqrt(eps) level of the factor rather than eps; still a gap of more than 6 decades.
    assert sv[4] < 1e-6 * sv[0]


def test_feedthrough_recovery(random_system, innovation_data, markov_close) -> None:
    rng = np.random.default_rng(22)
    true = random_system(3, 2, 2, rng, feedthrough=True)
    u = rng.normal(size=(1200, 2))
    y = innovation_data(true, u, np.zeros((1200, 2)))
    est = n4sid(u, y, 3, block_rows=6, feedthrough=True)
    np.testing.assert_allclose(est.D, true.D, atol=1e-9)
    assert markov_close(true, est, 20) < 1e-9


@pytest.fixture(scope="module")
def noisy_case(random_system, innovation_data):
    rng = np.random.default_rng(23)
    true = random_system(4, 2, 2, rng, gain=0.4)
    N = 8000
    u = rng.normal(size=(N, 2))
    e = 0.5 * rng.normal(size=(N, 2))
    y = innovation_data(true, u, e)
    return true, u, y


@pytest.mark.parametrize("weighting", ["N4SID", "MOESP", "CVA"])
def test_noisy_validation_vaf_within_one_point_of_truth(noisy_case, weighting,
                                                        markov_close) -> None:
    true, u, y = noisy_case
    h = 4000
    est = n4sid(u[:h], y[:h], 4, block_rows=10, weighting=weighting)
    uv, yv = u[h:], y[h:]
    x0 = est.estimate_initial_state(uv, yv)
    v_est = mi.vaf(yv, est.predict(uv, yv, x0))
    v_true = mi.vaf(yv, true.predict(uv, yv, true.estimate_initial_state(uv, yv)))
    assert np.all(v_est >= v_true - 1.0), (v_est, v_true)
    assert est.meta["kalman"] == "dare"
    assert np.max(np.abs(est.predictor_poles())) < 1.0
    # the deterministic part is consistent too (Markov parameters are realisation-free;
    # a weakly excited mode makes individual poles a poor yardstick at this noise level)
    assert markov_close(true, est, 20) < 0.05


def test_sweep_models_equal_single_order_fits(noisy_case, markov_close) -> None:
    _, u, y = noisy_case
    sw = n4sid_sweep(u[:3000], y[:3000], 6, block_rows=10)
    assert sw.orders == tuple(range(1, 7))
    for n in (2, 4, 6):
        single = n4sid(u[:3000], y[:3000], n, block_rows=10)
        assert markov_close(single, sw[n], 20) < 1e-10
        np.testing.assert_allclose(np.asarray(sw[n].H), np.asarray(single.H), atol=1e-10)
    # shift invariance: singular values are sorted and shared by all orders
    assert np.all(np.diff(sw.singular_values) <= 0)


def test_meta_records_paths(noisy_case) -> None:
    _, u, y = noisy_case
    est = n4sid(u[:2000], y[:2000], 3, block_rows=8)
    for key in ("method", "order", "block_rows", "weighting", "factor", "kalman", "bd"):
        assert key in est.meta
    assert est.meta["factor"] == "cholesky"


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 400), st.integers(1, 3), st.integers(1, 6), st.integers(0, 10_000))
def test_hankel_correlation_property(extra, d, r, seed) -> None:
    N = r + extra
    z = np.random.default_rng(seed).normal(size=(N, d))
    j = N - r + 1
    Hk = np.vstack([z[s : s + j].T for s in range(r)])
    np.testing.assert_allclose(hankel_correlation(z, r), Hk @ Hk.T / j, atol=1e-12)


# Orders far above the true one fit noise, and some come out unstable: expected here.
@pytest.mark.filterwarnings("ignore::mexfdi.ident.errors.UnstableModelWarning")
@pytest.mark.parametrize(("weighting", "feedthrough"), [("N4SID", False), ("MOESP", True),
                                                        ("CVA", False)])
def test_sweep_entries_equal_single_order_models_tightly(noisy_case, weighting,
                                                         feedthrough) -> None:
    # The sweep shares one QR of Γ_max for A and the projections across orders; every
    # entry must still be the single-order model (same basis, so matrices compare
    # directly), including over-parameterised orders.
    _, u, y = noisy_case
    u, y = u[:2500], y[:2500]
    sw = n4sid_sweep(u, y, 12, block_rows=8, weighting=weighting, feedthrough=feedthrough)
    for n in (1, 3, 4, 7, 12):
        single = n4sid(u, y, n, block_rows=8, weighting=weighting, feedthrough=feedthrough)
        got = sw[n]
        for name in ("A", "B", "C", "D", "H", "x0"):
            ref = np.asarray(getattr(single, name))
            np.testing.assert_allclose(np.asarray(getattr(got, name)), ref,
                                       atol=1e-9 * max(np.abs(ref).max(), 1.0), err_msg=name)
        assert got.meta["kalman"] == single.meta["kalman"]


def test_initial_state_fit_matches_model_method(noisy_case) -> None:
    # The sweep fits x0 with a doubling scan instead of the per-sample predictor loop.
    _, u, y = noisy_case
    est = n4sid(u[:3000], y[:3000], 6, block_rows=10)
    T = 300
    x0 = initial_state_predict(est.A, est.B, est.C, est.D, est.H, u[:T], y[:T])
    np.testing.assert_allclose(x0, est.estimate_initial_state(u[:T], y[:T]), rtol=1e-9,
                               atol=1e-12)


def test_initial_state_normal_equations_match_min_norm_lstsq(noisy_case) -> None:
    # x0 of the predictor by the normal equations (well-conditioned Φ) against the
    # SVD-based least squares of the explicit free-response matrix.
    _, u, y = noisy_case
    sw = n4sid_sweep(u[:3000], y[:3000], 8, block_rows=10)
    T = 400
    for est in sw.models:
        x0 = initial_state_predict(est.A, est.B, est.C, est.D, est.H, u[:T], y[:T])
        zero = est.predict(u[:T], y[:T], np.zeros(est.A.shape[0]))
        F = est.A - est.H @ est.C
        Phi, _ = free_response(est.C, F, T)
        ref, *_ = np.linalg.lstsq(Phi, (y[:T] - zero)[: Phi.shape[0] // est.C.shape[0]]
                                  .reshape(-1), rcond=None)
        np.testing.assert_allclose(x0, ref, rtol=1e-9, atol=1e-12 * max(np.abs(ref).max(), 1))
