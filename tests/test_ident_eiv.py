"""Frisch-scheme EIV: less biased than ARX when the input is measured with noise."""

from __future__ import annotations

import numpy as np
import pytest

import mexfdi.ident as mi
from mexfdi.ident.errors_in_variables import _phi, frisch_locus_point


def _first_order(seed: int, N: int, a: float, b: float, su: float, sy: float):
    rng = np.random.default_rng(seed)
    u0 = rng.normal(size=N)
    y0 = np.zeros(N)
    for t in range(1, N):
        y0[t] = a * y0[t - 1] + b * u0[t - 1]
    return u0 + su * rng.normal(size=N), y0 + sy * rng.normal(size=N), u0, y0


def test_frisch_less_biased_than_arx_with_input_noise() -> None:
    a, b, su, sy = 0.8, 1.0, 0.5, 0.3
    u, y, _, _ = _first_order(41, 20000, a, b, su, sy)
    ls = mi.arx(u, y, 1)
    fr = mi.frisch(u, y, 1)
    # The static part of the LS bias: b is attenuated roughly by σ_u²/(σ_u² + σ_n²) = 0.8
    # (the output noise adds an a-bias that couples in), so ARX is clearly off.
    assert ls.beta[0, 0, 0] < 0.9 * b
    err_ls = np.hypot(ls.alpha[0, 0, 0] - a, ls.beta[0, 0, 0] - b)
    err_fr = np.hypot(fr.alpha[0, 0, 0] - a, fr.beta[0, 0, 0] - b)
    assert err_fr < 0.25 * err_ls, (err_fr, err_ls)
    assert err_fr < 0.03
    # and the noise variances are recovered
    assert fr.meta["input_noise_var"][0][0] == pytest.approx(su**2, rel=0.15)
    assert fr.meta["output_noise_var"][0] == pytest.approx(sy**2, rel=0.25)


def test_frisch_matches_arx_without_noise() -> None:
    u, y, _, _ = _first_order(42, 3000, 0.6, 2.0, 0.0, 0.0)
    fr = mi.frisch(u, y, 1)
    np.testing.assert_allclose([fr.alpha[0, 0, 0], fr.beta[0, 0, 0]], [0.6, 2.0], atol=1e-6)


def test_locus_point_is_singular_and_admissible() -> None:
    u, y, _, _ = _first_order(43, 5000, 0.7, 1.0, 0.4, 0.2)
    P = _phi(y, u[:, None], 2)
    Sigma = P.T @ P / P.shape[0]
    for s in (0.0, 0.05, 0.1):
        th, sy = frisch_locus_point(Sigma, 2, np.array([1.0]), s)
        Sn = Sigma - np.diag([sy] * 3 + [s] * 2)
        ev = np.linalg.eigvalsh(Sn)
        assert ev[0] == pytest.approx(0.0, abs=1e-10 * ev[-1])  # singular
        assert ev[1] > 0  # positive semidefinite
        np.testing.assert_allclose(Sn @ th, 0, atol=1e-9 * np.abs(Sigma).max())


def test_frisch_miso_two_inputs() -> None:
    rng = np.random.default_rng(44)
    N = 30000
    u0 = rng.normal(size=(N, 2))
    y0 = np.zeros(N)
    for t in range(1, N):
        y0[t] = 0.7 * y0[t - 1] + 1.0 * u0[t - 1, 0] - 0.5 * u0[t - 1, 1]
    noise = 0.4  # same noise-to-signal ratio on both inputs: the default ray is exact
    u = u0 + noise * rng.normal(size=(N, 2))
    y = y0 + 0.2 * rng.normal(size=N)
    fr = mi.frisch(u, y, 1)
    ls = mi.arx(u, y, 1)
    true = np.array([0.7, 1.0, -0.5])
    est_fr = np.r_[fr.alpha[0, 0, 0], fr.beta[0, :, 0]]
    est_ls = np.r_[ls.alpha[0, 0, 0], ls.beta[0, :, 0]]
    assert np.linalg.norm(est_fr - true) < 0.3 * np.linalg.norm(est_ls - true)
    assert fr.meta["method"] == "frisch"
    assert mi.eiv is mi.frisch
