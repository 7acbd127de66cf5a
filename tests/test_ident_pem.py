"""PEM: never worse than its start, recovers from a perturbed start, exact gradients."""

from __future__ import annotations

import numpy as np
import pytest

import mexfdi.ident as mi
from mexfdi.ident import pem, pem_cost
from mexfdi.ident.prediction_error import (
    _BLOCK,
    _CHUNK,
    _ddlc_basis,
    _Layout,
    _normal_equations,
    _residuals,
)


@pytest.fixture(scope="module")
def case(random_system, innovation_data):
    rng = np.random.default_rng(31)
    true = random_system(3, 2, 2, rng, gain=0.5)
    N = 3000
    u = rng.normal(size=(N, 2))
    y = innovation_data(true, u, 0.4 * rng.normal(size=(N, 2)))
    return true, u, y


def test_pem_never_worse_than_n4sid_start(case) -> None:
    _, u, y = case
    start = mi.n4sid(u, y, 3, block_rows=8)
    est = pem(u, y, start)
    assert est.meta["cost"] <= est.meta["initial_cost"]
    assert est.meta["initial_cost"] == pytest.approx(pem_cost(start, u, y))
    assert est.meta["cost"] == pytest.approx(pem_cost(est, u, y))
    assert np.all(np.diff(est.meta["cost_history"]) < 0)
    assert np.max(np.abs(est.predictor_poles())) < 1.0


def test_pem_recovers_from_perturbed_start(case, markov_close) -> None:
    true, u, y = case
    good = mi.n4sid(u, y, 3, block_rows=8)
    bad = good.replace(A=0.7 * good.A, B=1.5 * good.B, H=0.3 * good.H)
    assert np.max(np.abs(bad.predictor_poles())) < 1.0
    j_bad = pem_cost(bad, u, y)
    est = pem(u, y, bad, max_iter=50)
    j_true = pem_cost(true, u, y)
    assert j_bad > 2 * j_true  # the perturbation is large
    # converges to the ML estimate: no worse than the true parameters on this record (to 0.5%)
    assert est.meta["cost"] <= 1.005 * j_true
    assert markov_close(true, est, 20) < 0.05


def test_pem_from_arx_start(case) -> None:
    _, u, y = case
    a = mi.arx(u, y, 2)
    est = pem(u, y, a)
    assert est.n_states == 4
    assert est.meta["cost"] < pem_cost(a, u, y)
    assert est.meta["init_method"] == "arx"


def test_pem_zero_iterations_returns_start(case) -> None:
    _, u, y = case
    start = mi.n4sid(u, y, 2, block_rows=8)
    est = pem(u, y, start, max_iter=0)
    np.testing.assert_array_equal(est.A, start.A)
    assert est.meta["cost"] == est.meta["initial_cost"]


def test_pem_estimates_feedthrough_when_present(random_system, innovation_data) -> None:
    rng = np.random.default_rng(32)
    true = random_system(2, 1, 1, rng, gain=0.5, feedthrough=True)
    u = rng.normal(size=(2000, 1))
    y = innovation_data(true, u, 0.3 * rng.normal(size=(2000, 1)))
    start = mi.n4sid(u, y, 2, block_rows=6, feedthrough=True)
    est = pem(u, y, start)
    assert est.meta["cost"] <= est.meta["initial_cost"]
    np.testing.assert_allclose(est.D, true.D, atol=0.05)


@pytest.mark.parametrize("with_d", [False, True])
def test_analytic_gradient_matches_finite_differences(with_d, random_system,
                                                      innovation_data) -> None:
    rng = np.random.default_rng(33)
    M = random_system(3, 2, 2, rng, gain=0.4, feedthrough=with_d)
    M = M.replace(x0=rng.normal(size=3))
    u = rng.normal(size=(400, 2))
    y = innovation_data(M, u, 0.5 * rng.normal(size=(400, 2)))
    # evaluate the gradient away from the optimum
    M = M.replace(A=M.A * 0.95, H=M.H * 0.8)
    lay = _Layout(3, 2, 2, with_d)
    p0 = lay.pack(M)
    D0 = np.asarray(M.D)
    Qb = _ddlc_basis(lay, M.A, M.B, M.C, M.H, M.x0)
    assert Qb.shape[1] == lay.size - 9
    E, X = _residuals(M.A, M.B, M.C, M.D, M.H, M.x0, u, y)
    W = np.diag([1.0, 2.0])
    Lw = np.linalg.cholesky(W)
    JtJ, Jte = _normal_equations(lay, Qb, M.A, M.B, M.C, M.D, M.H, M.x0, X, E, u, y, Lw)

    def half_cost(beta: np.ndarray) -> float:
        A, B, C, D, H, x0 = lay.unpack(p0 + Qb @ beta, D0)
        e, _ = _residuals(A, B, C, D, H, x0, u, y)
        return 0.5 * float(np.sum((e @ W) * e))

    h = 1e-6
    fd = np.array([(half_cost(h * ek) - half_cost(-h * ek)) / (2 * h)
                   for ek in np.eye(Qb.shape[1])])
    np.testing.assert_allclose(Jte, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    assert np.all(np.linalg.eigvalsh(JtJ) > 0)  # DDLC removed the similarity null space


def test_pem_on_exact_data_stops_cleanly(random_system, innovation_data) -> None:
    rng = np.random.default_rng(34)
    true = random_system(2, 1, 1, rng)
    u = rng.normal(size=(500, 1))
    y = innovation_data(true, u, np.zeros((500, 1)))
    start = mi.n4sid(u, y, 2, block_rows=5)
    est = pem(u, y, start)
    assert est.meta["cost"] <= est.meta["initial_cost"]
    assert est.meta["stop"] in ("zero-cost", "singular-residual-covariance", "no-decrease",
                                "converged")


def _normal_equations_by_chunk(lay, Qb, M, X, E, u, y, Lw):
    """Reference of :func:`_normal_equations`: the recursion and ψ of a whole chunk at once,
    each product over the chunk (the library's code before the blocking)."""
    n, nl = lay.n, lay.nl
    dA, dB, dC, dD, dH, dx0 = lay.directions(Qb)
    K = Qb.shape[1]
    N, m = u.shape
    dF = dA - dH @ M.C - M.H @ dC
    dBb = dB - dH @ M.D - M.H @ dD
    drive = np.vstack([dF.reshape(K * n, n).T, dBb.reshape(K * n, m).T,
                       dH.reshape(K * n, nl).T])
    out = np.vstack([dC.reshape(K * nl, n).T, dD.reshape(K * nl, m).T])
    Ft = np.ascontiguousarray((M.A - M.H @ M.C).T)
    JtJ, Jte = np.zeros((K, K)), np.zeros(K)
    Z = dx0.copy()
    Ew = E @ Lw
    S = np.hstack([X, u, y])
    for t0 in range(0, N, _CHUNK):
        t1 = min(N, t0 + _CHUNK)
        Fc = (S[t0:t1] @ drive).reshape(t1 - t0, K, n)
        Zc = np.empty((t1 - t0, K, n))
        for t in range(t1 - t0):
            Zc[t] = Z
            Z = Z @ Ft + Fc[t]
        G = (S[t0:t1, : n + m] @ out).reshape(t1 - t0, K, nl)
        psi = -(Zc @ M.C.T + G)
        Mw = (psi @ Lw).transpose(1, 0, 2).reshape(K, (t1 - t0) * nl)
        JtJ += Mw @ Mw.T
        Jte += Mw @ Ew[t0:t1].reshape(-1)
    return JtJ, Jte


@pytest.mark.parametrize(("nl", "with_d", "N"), [
    (1, False, 2 * _CHUNK + _BLOCK + 5),  # l = 1: the sums see ψ Lw in Fortran order
    (2, True, _CHUNK + 3 * _BLOCK),
    (3, False, _BLOCK - 7),
    (2, False, 1),
])
def test_blocked_normal_equations_are_bitwise_the_chunked_ones(nl, with_d, N, random_system,
                                                                innovation_data) -> None:
    # Blocking the recursion within a chunk keeps every BLAS product, so not a bit of the
    # normal equations (and of a PEM model) may change; across chunks and blocks the
    # sensitivities must carry over.
    rng = np.random.default_rng(35)
    M = random_system(3, 2, nl, rng, gain=0.4, feedthrough=with_d)
    M = M.replace(x0=rng.normal(size=3))
    u = rng.normal(size=(N, 2))
    y = innovation_data(M, u, 0.5 * rng.normal(size=(N, nl)))
    M = M.replace(A=M.A * 0.95, H=M.H * 0.8)
    lay = _Layout(3, 2, nl, with_d)
    Qb = _ddlc_basis(lay, M.A, M.B, M.C, M.H, M.x0)
    E, X = _residuals(M.A, M.B, M.C, M.D, M.H, M.x0, u, y)
    Lw = np.linalg.cholesky(np.linalg.inv(E.T @ E / N + np.eye(nl)))
    JtJ, Jte = _normal_equations(lay, Qb, M.A, M.B, M.C, M.D, M.H, M.x0, X, E, u, y, Lw)
    ref_JtJ, ref_Jte = _normal_equations_by_chunk(lay, Qb, M, X, E, u, y, Lw)
    np.testing.assert_array_equal(JtJ, ref_JtJ)
    np.testing.assert_array_equal(Jte, ref_Jte)


@pytest.mark.parametrize(("K", "n"), [(1, 1), (3, 2), (40, 6), (57, 13), (220, 20)])
def test_compiled_sensitivity_block_is_numpys_loop_bit_for_bit(K, n) -> None:
    # The compiled block calls numpy's own dgemm as `z @ Ft` does; a different BLAS build or
    # convention shows in the last bits after a block of 32 chained products.
    from mexfdi import blas
    from mexfdi.ident.prediction_error import _sensitivity_block, _sensitivity_block_numpy

    assert blas.gemm() is not None, "numpy's dgemm is not bound: the compiled block is off"
    rng = np.random.default_rng(K * 100 + n)
    Z0 = rng.standard_normal((33, K, n))
    Ft = rng.standard_normal((n, n)) * 0.9 / np.sqrt(n)
    Fc = rng.standard_normal((40, K, n))[4:36]  # a slice of a larger chunk, as in the PEM
    want, got = Z0.copy(), Z0.copy()
    _sensitivity_block_numpy(want, Ft, Fc)
    _sensitivity_block(blas.gemm(), got, Ft, Fc)
    np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
