"""ARX: exact recovery, the QR order sweep, and the canonical state-space form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mexfdi.ident as mi
from mexfdi.ident import ArxModel, arx, arx_observability_form, arx_observer_form, arx_sweep


def _true_arx(rng: np.random.Generator, nl: int = 2, m: int = 2, n: int = 2, nk: int = 1):
    """Random ARX model whose companion matrix has spectral radius 0.9."""
    while True:
        alpha = rng.normal(size=(nl, nl, n)) * 0.4
        beta = rng.normal(size=(nl, m, n))
        M = ArxModel(alpha, beta, nk=nk)
        if np.max(np.abs(M.poles())) < 0.9:
            return M


def _arx_sim(M: ArxModel, u: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Direct difference-equation simulation, independent of the state-space code."""
    N, nl = e.shape
    y = np.zeros((N, nl))
    for t in range(N):
        acc = e[t].copy()
        for k in range(1, M.na + 1):
            if t - k >= 0:
                acc += M.alpha[:, :, k - 1] @ y[t - k]
        for k in range(M.nb):
            lag = M.nk + k
            if t - lag >= 0:
                acc += M.beta[:, :, k] @ u[t - lag]
        y[t] = acc
    return y


def _block_companion_poles(M: ArxModel) -> np.ndarray:
    nl, n = M.n_outputs, M.na
    A = np.zeros((nl * n, nl * n))
    A[:nl] = np.hstack([M.alpha[:, :, k] for k in range(n)])
    A[nl:, :-nl] = np.eye(nl * (n - 1))
    return np.linalg.eigvals(A)


def _impulse(M: ArxModel, k: int) -> np.ndarray:
    out = np.zeros((k, M.n_outputs, M.n_inputs))
    for j in range(M.n_inputs):
        u = np.zeros((k, M.n_inputs))
        u[0, j] = 1.0
        out[:, :, j] = _arx_sim(M, u, np.zeros((k, M.n_outputs)))
    return out


def test_exact_recovery_noise_free_mimo(poles_close) -> None:
    rng = np.random.default_rng(10)
    true = _true_arx(rng)  # 4 states, 2 inputs, 2 outputs
    u = rng.normal(size=(600, 2))
    y = _arx_sim(true, u, np.zeros((600, 2)))
    est = arx(u, y, 2)
    np.testing.assert_allclose(est.alpha, true.alpha, atol=1e-11)
    np.testing.assert_allclose(est.beta, true.beta, atol=1e-11)
    # realisation-independent checks against quantities computed without the library
    p_true = _block_companion_poles(true)
    assert poles_close(est, type("P", (), {"poles": lambda self: p_true})()) < 1e-9
    np.testing.assert_allclose(est.markov(15), _impulse(true, 15), atol=1e-10)
    assert np.max(np.abs(est.noise_cov)) < 1e-24


@pytest.mark.parametrize("nk", [0, 2, 3])
def test_delay_and_feedthrough_recovery(nk: int) -> None:
    rng = np.random.default_rng(11 + nk)
    true = _true_arx(rng, nl=1, m=2, n=3, nk=nk)
    u = rng.normal(size=(400, 2))
    y = _arx_sim(true, u, np.zeros((400, 1)))
    est = arx(u, y, 3, nk=nk)
    np.testing.assert_allclose(est.beta, true.beta, atol=1e-10)
    np.testing.assert_allclose(est.markov(12), _impulse(true, 12), atol=1e-10)
    if nk == 0:
        np.testing.assert_allclose(est.D, true.beta[:, :, 0], atol=1e-10)
    else:
        assert np.all(est.D == 0)
        np.testing.assert_allclose(est.markov(nk)[:nk], 0, atol=1e-10)


def test_sweep_matches_single_fits_on_common_samples() -> None:
    rng = np.random.default_rng(12)
    true = _true_arx(rng)
    u = rng.normal(size=(800, 2))
    y = _arx_sim(true, u, 0.3 * rng.normal(size=(800, 2)))
    sw = arx_sweep(u, y, 6)
    assert sw.orders == (1, 2, 3, 4, 5, 6)
    assert np.all(np.diff(sw.loss) <= 1e-15)  # nested least squares: loss never increases
    for n in sw.orders:
        # the sweep uses samples t >= 6; arx on data shifted by 6 - n uses the same rows
        single = arx(u[6 - n :], y[6 - n :], n)
        np.testing.assert_allclose(sw[n].alpha, single.alpha, atol=1e-10)
        np.testing.assert_allclose(sw[n].beta, single.beta, atol=1e-10)
        np.testing.assert_allclose(sw[n].noise_cov, single.noise_cov, rtol=1e-9)


def test_sweep_with_feedthrough() -> None:
    rng = np.random.default_rng(13)
    true = _true_arx(rng, nl=2, m=1, n=2, nk=0)
    u = rng.normal(size=(300, 1))
    y = _arx_sim(true, u, np.zeros((300, 2)))
    sw = arx_sweep(u, y, [2, 3], nk=0)
    np.testing.assert_allclose(sw[2].beta, true.beta, atol=1e-10)
    np.testing.assert_allclose(sw[3].markov(10), _impulse(true, 10), atol=1e-9)


def test_noisy_validation_vaf_close_to_true_predictor() -> None:
    rng = np.random.default_rng(14)
    true = _true_arx(rng, nl=2, m=2, n=3)
    u = rng.normal(size=(6000, 2))
    y = _arx_sim(true, u, 0.5 * rng.normal(size=(6000, 2)))
    est = arx(u[:3000], y[:3000], 3)
    uv, yv = u[3000:], y[3000:]
    v_est = mi.vaf(yv[3:], est.predict(uv, yv)[3:])
    v_true = mi.vaf(yv[3:], true.predict(uv, yv)[3:])
    assert np.all(v_est >= v_true - 1.0), (v_est, v_true)


# ----------------------------------------------------------------- canonical form
def test_canonical_form_same_response_as_arx() -> None:
    rng = np.random.default_rng(15)
    M = _true_arx(rng, nl=3, m=2, n=3)
    ss = M.to_statespace_model()
    assert ss.n_states == 9
    np.testing.assert_allclose(ss.markov(20), _impulse(M, 20), atol=1e-11)
    u = rng.normal(size=(200, 2))
    y = _arx_sim(M, u, rng.normal(size=(200, 3)))
    # zero pre-sample values of the ARX predictor are the canonical form's zero state
    np.testing.assert_allclose(ss.predict(u, y, ss.x0), M.predict(u, y), atol=1e-10)
    np.testing.assert_allclose(ss.simulate(u), _arx_sim(M, u, np.zeros((200, 3))), atol=1e-10)
    # python-control sees the same system
    assert np.allclose(np.sort_complex(M.to_statespace().poles()), np.sort_complex(M.poles()))


def test_canonical_predictor_is_deadbeat() -> None:
    rng = np.random.default_rng(16)
    M = _true_arx(rng, nl=2, m=1, n=4)
    for form in (arx_observer_form, arx_observability_form):
        A, _, C, _, H = form(M.alpha, M.beta, 1)
        F = A - H @ C
        # nilpotent: (A - HC)^n = 0 exactly in structure, to rounding in value
        np.testing.assert_allclose(np.linalg.matrix_power(F, 4), 0, atol=1e-10)


def test_canonical_structure_matches_slide() -> None:
    rng = np.random.default_rng(17)
    M = _true_arx(rng, nl=2, m=2, n=3)
    A, _, C, _, _ = arx_observability_form(M.alpha, M.beta, 1)
    n = 3
    for i in range(2):
        for r in range(n - 1):
            row = np.zeros(6)
            row[i * n + r + 1] = 1.0
            np.testing.assert_array_equal(A[i * n + r], row)  # companion shift rows
        for j in range(2):
            # last row of A_ij: alpha_ij from the oldest lag to the newest (slide α_ij1..)
            np.testing.assert_allclose(A[i * n + n - 1, j * n : (j + 1) * n],
                                       M.alpha[i, j, ::-1], atol=1e-12)
    np.testing.assert_array_equal(C, [[1, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]])


def test_slide_b_equals_m_inverse_bbar_siso() -> None:
    # Slide: B = M⁻¹ B̄, M Hankel of the companion coefficients with ones on the
    # anti-diagonal. With α_j (slide) = a_{n+1-j} (ours) and B̄ = [b_n .. b_1].
    rng = np.random.default_rng(18)
    n = 4
    M = _true_arx(rng, nl=1, m=1, n=n)
    a = M.alpha[0, 0]
    b = M.beta[0, 0]
    slide_alpha = {j: a[n - j] for j in range(1, n + 1)}
    Mh = np.zeros((n, n))
    for r in range(n):
        for c in range(n):
            if r + c == n - 1:
                Mh[r, c] = 1.0
            elif r + c + 2 <= n:
                Mh[r, c] = -slide_alpha[r + c + 2]
    bbar = b[::-1]
    A, B, _, _, _ = arx_observability_form(M.alpha, M.beta, 1)
    np.testing.assert_allclose(B[:, 0], np.linalg.solve(Mh, bbar), atol=1e-12)
    np.testing.assert_allclose(A[-1], [slide_alpha[j] for j in range(1, n + 1)], atol=1e-12)


def test_arx_model_exposes_innovation_form(markov_close) -> None:
    rng = np.random.default_rng(19)
    M = _true_arx(rng)
    for name in ("A", "B", "C", "D", "H"):
        assert isinstance(getattr(M, name), np.ndarray)
    assert markov_close(M.to_statespace_model(), M) == 0.0
    assert M.n_params == 2 * (2 * 2 + 2 * 2)


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 3), st.integers(1, 2), st.integers(1, 3), st.integers(0, 3),
    st.integers(0, 2), st.integers(0, 10_000),
)
def test_canonical_form_property(nl, m, na, nb_extra, nk, seed) -> None:
    # Any ARX structure (na != nb, delays, feedthrough) has the same impulse response and
    # one-step predictor as its observability-form realisation.
    rng = np.random.default_rng(seed)
    nb = 1 + nb_extra
    M = ArxModel(0.3 * rng.normal(size=(nl, nl, na)), rng.normal(size=(nl, m, nb)), nk=nk)
    ss = M.to_statespace_model()
    np.testing.assert_allclose(ss.markov(12), _impulse(M, 12), atol=1e-8)
    u = rng.normal(size=(40, m))
    y = rng.normal(size=(40, nl))
    np.testing.assert_allclose(ss.predict(u, y, ss.x0), M.predict(u, y), atol=1e-8)
