"""PEM: never worse than its start, recovers from a perturbed start, exact gradients."""

from __future__ import annotations

import numpy as np
import pytest

import mexfdi.ident as mi
from mexfdi.ident import pem, pem_cost
from mexfdi.ident.linalg import modal_form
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
    JtJ, Jte = _normal_equations(lay, Qb, M, X, E, u, y, Lw)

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
    """Reference of :func:`_normal_equations`: the recursion in the model's own state
    coordinates, ``∂x̂(t+1) = F ∂x̂(t) + f(t)`` sample by sample, and ψ and the sums of a
    whole chunk at once."""
    n, nl = lay.n, lay.nl
    dA, dB, dC, dD, dH, dx0 = lay.directions(Qb)
    K = Qb.shape[1]
    N, m = u.shape
    dF = dA - dH @ M.C - M.H @ dC
    dBb = dB - dH @ M.D - M.H @ dD
    drive = np.vstack([dF.reshape(K * n, n).T, dBb.reshape(K * n, m).T,
                       dH.reshape(K * n, nl).T])
    out = np.vstack([dC.reshape(K * nl, n).T, dD.reshape(K * nl, m).T])
    Ft = (M.A - M.H @ M.C).T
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


def _sensitivity_case(nl, with_d, N, random_system, innovation_data, seed=35):
    rng = np.random.default_rng(seed)
    M = random_system(3, 2, nl, rng, gain=0.4, feedthrough=with_d)
    M = M.replace(x0=rng.normal(size=3))
    u = rng.normal(size=(N, 2))
    y = innovation_data(M, u, 0.5 * rng.normal(size=(N, nl)))
    M = M.replace(A=M.A * 0.95, H=M.H * 0.8)
    lay = _Layout(3, 2, nl, with_d)
    Qb = _ddlc_basis(lay, M.A, M.B, M.C, M.H, M.x0)
    E, X = _residuals(M.A, M.B, M.C, M.D, M.H, M.x0, u, y)
    Lw = np.linalg.cholesky(np.linalg.inv(E.T @ E / N + np.eye(nl)))
    return lay, Qb, M, X, E, u, y, Lw


@pytest.mark.parametrize("modal", [True, False])
@pytest.mark.parametrize(("nl", "with_d", "N"), [
    (1, False, 2 * _CHUNK + _BLOCK + 5),
    (2, True, _CHUNK + 3 * _BLOCK),
    (3, False, _BLOCK - 7),
    (2, False, 1),
])
def test_normal_equations_are_the_reference_recursions(modal, nl, with_d, N, random_system,
                                                       innovation_data, monkeypatch) -> None:
    # The modal recursion (and the dense one it falls back to) with V, V⁻¹ and Lw folded
    # into the products are the plain recursion in the model's coordinates, to rounding;
    # across chunks and blocks the sensitivities must carry over.
    from mexfdi.ident import prediction_error

    lay, Qb, M, X, E, u, y, Lw = _sensitivity_case(nl, with_d, N, random_system,
                                                   innovation_data)
    if not modal:
        monkeypatch.setattr(prediction_error, "modal_form", lambda F: None)
    JtJ, Jte = _normal_equations(lay, Qb, M, X, E, u, y, Lw)
    ref_JtJ, ref_Jte = _normal_equations_by_chunk(lay, Qb, M, X, E, u, y, Lw)
    np.testing.assert_allclose(JtJ, ref_JtJ, rtol=0, atol=1e-12 * np.abs(ref_JtJ).max())
    np.testing.assert_allclose(Jte, ref_Jte, rtol=0, atol=1e-12 * np.abs(ref_Jte).max())


def test_normal_equations_of_a_nilpotent_predictor_fall_back_to_the_dense_recursion(
        case) -> None:
    # An ARX start has A - HC nilpotent (a Jordan block at 0): no modal basis exists, and
    # the normal equations are the reference's all the same.
    _, u, y = case
    M = mi.arx(u, y, 2).to_statespace_model()
    assert modal_form(M.A - M.H @ M.C) is None
    lay = _Layout(M.n_states, 2, 2, False)
    Qb = _ddlc_basis(lay, M.A, M.B, M.C, M.H, M.x0)
    E, X = _residuals(M.A, M.B, M.C, M.D, M.H, M.x0, u, y)
    Lw = np.linalg.cholesky(np.linalg.inv(E.T @ E / len(u)))
    JtJ, Jte = _normal_equations(lay, Qb, M, X, E, u, y, Lw)
    ref_JtJ, ref_Jte = _normal_equations_by_chunk(lay, Qb, M, X, E, u, y, Lw)
    np.testing.assert_allclose(JtJ, ref_JtJ, rtol=0, atol=1e-12 * np.abs(ref_JtJ).max())
    np.testing.assert_allclose(Jte, ref_Jte, rtol=0, atol=1e-12 * np.abs(ref_Jte).max())


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


@pytest.mark.parametrize(("K", "n", "nl"), [(1, 1, 1), (3, 2, 2), (40, 6, 3), (57, 13, 1),
                                            (220, 20, 3)])
def test_compiled_recursions_are_their_numpy_loops_bit_for_bit(K, n, nl) -> None:
    # Each compiled loop runs where its numpy loop would and must round as it does: the
    # dense one calls numpy's own dgemm as `F @ z` does (a different BLAS build or
    # convention shows in the last bits after a block of chained products), the modal one
    # and ψ keep numpy's order of operations.
    from mexfdi import blas
    from mexfdi.ident import prediction_error as pe

    assert blas.gemm() is not None, "numpy's dgemm is not bound: the compiled block is off"
    rng = np.random.default_rng(K * 100 + n)
    Z0 = rng.standard_normal((40, n, K))[4:37]  # a slice of a larger chunk, as in the PEM
    F = rng.standard_normal((n, n)) * 0.9 / np.sqrt(n)
    want, got = Z0.copy(), Z0.copy()
    pe._dense_block_numpy(want, F)
    pe._dense_block(blas.gemm(), got, F)
    assert _bits(got) == _bits(want)
    modal = modal_form(F)
    assert modal is not None
    want, got = Z0.copy(), Z0.copy()
    pe._modal_block_numpy(want, modal.diag, modal.off, modal.partner)
    pe._modal_block(got, modal.diag, modal.off, modal.partner)
    assert _bits(got) == _bits(want)
    CVw = rng.standard_normal((nl, n))
    Y0 = rng.standard_normal((32, nl, K))
    want, got = Y0.copy(), Y0.copy()
    pe._weighted_psi_numpy(Z0[:32], CVw, want)
    pe._weighted_psi(Z0[:32], CVw, got)
    assert _bits(got) == _bits(want)


def _tangent_by_loop(lay, A, B, C, H, x0):
    """The similarity tangent's columns one ``E_ij`` at a time (its definition)."""
    n, s = lay.n, lay.slices
    T = np.zeros((lay.size, n * n))
    for i in range(n):
        for j in range(n):
            E = np.zeros((n, n))
            E[i, j] = 1.0
            col = T[:, i * n + j]
            col[s["A"]] = (E @ A - A @ E).ravel()
            col[s["B"]] = (E @ B).ravel()
            col[s["C"]] = (-C @ E).ravel()
            col[s["H"]] = (E @ H).ravel()
            col[s["x0"]] = E @ x0
    return T


@pytest.mark.parametrize(("n", "m", "nl", "with_d"), [(1, 1, 1, False), (3, 2, 2, True),
                                                      (7, 4, 3, False)])
def test_ddlc_basis_spans_the_complement_of_the_similarity_tangent(n, m, nl, with_d,
                                                                  monkeypatch) -> None:
    from mexfdi.ident import prediction_error as pe

    rng = np.random.default_rng(n)
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    C, H, x0 = rng.normal(size=(nl, n)), rng.normal(size=(n, nl)), rng.normal(size=n)
    A[0, -1] = -0.0  # zeros of either sign in the model
    lay = _Layout(n, m, nl, with_d)
    T = _tangent_by_loop(lay, A, B, C, H, x0)
    Qb = _ddlc_basis(lay, A, B, C, H, x0)
    assert Qb.shape == (lay.size, lay.size - n * n)
    np.testing.assert_allclose(Qb.T @ Qb, np.eye(Qb.shape[1]), atol=1e-13)
    np.testing.assert_allclose(Qb.T @ T, 0.0, atol=1e-13 * np.abs(T).max())
    # The Kronecker form is the loop's tangent bit for bit, zeros +0 as in the loop: the
    # sign of a zero steers the reflectors, hence the basis and the Marquardt path.
    seen = {}
    real_qr = pe.sla.qr

    def spy(a, **kw):
        seen["T"] = a.copy()
        return real_qr(a, **kw)

    monkeypatch.setattr(pe.sla, "qr", spy)
    _ddlc_basis(lay, A, B, C, H, x0)
    assert _bits(seen["T"]) == _bits(T)


def test_modal_form_is_a_similarity_to_its_block_diagonal() -> None:
    rng = np.random.default_rng(41)
    r, th = 0.8, 0.7
    rot = r * np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    lam = np.zeros((4, 4))
    lam[:2, :2], lam[2, 2], lam[3, 3] = rot, -0.5, 0.3
    V0 = rng.normal(size=(4, 4))
    F = V0 @ lam @ np.linalg.inv(V0)
    mf = modal_form(F)
    assert mf is not None
    L = mf.block_diagonal()
    np.testing.assert_allclose(F @ mf.V, mf.V @ L, atol=1e-13)
    np.testing.assert_allclose(mf.V_inv @ mf.V, np.eye(4), atol=1e-12)
    # the blocks are the eigenvalues: a pair a ± ib as [[a, b], [-b, a]], the reals alone
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(L)),
                               np.sort_complex(np.linalg.eigvals(lam)), atol=1e-12)
    pair = mf.partner != np.arange(4)
    assert pair.sum() == 2
    np.testing.assert_allclose(mf.diag[pair], r * np.cos(th))
    np.testing.assert_allclose(np.sort(mf.off[pair]), [-r * np.sin(th), r * np.sin(th)])


@pytest.mark.parametrize("F", [
    np.array([[0.5, 1.0], [0.0, 0.5]]),  # Jordan block: defective
    np.diag(np.ones(3), 1),  # nilpotent, as an ARX predictor
    np.array([[0.5, 1.0], [1e-14, 0.5]]),  # all but defective: V is near singular
])
def test_modal_form_refuses_a_near_defective_matrix(F) -> None:
    assert modal_form(F) is None
