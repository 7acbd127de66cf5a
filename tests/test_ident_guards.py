"""The identification API guards its user (issue 33, item 5): unstable models from stable
data are reported, the initial state of a new record is estimated on it, PEM says when it
stopped short, and bad settings are refused naming the argument and what was expected."""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest
from test_ident_daisy import daisy

import mexfdi.ident as mi
from mexfdi.ident import IdentificationError
from mexfdi.ident.errors import UnstableModelError, UnstableModelWarning
from mexfdi.ident.model import run_state_recursion
from mexfdi.ident.subspace import output_grows, stability_guard


def _record(model: mi.StateSpaceModel, N: int, seed: int, x0: np.ndarray,
            noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(N, model.n_inputs))
    e = noise * rng.normal(size=(N, model.n_outputs))
    X = run_state_recursion(model.A, u @ model.B.T + e @ model.H.T, x0)
    return u, X @ model.C.T + u @ model.D.T + e


@pytest.fixture(scope="module")
def system(random_system) -> mi.StateSpaceModel:
    M = random_system(4, 2, 2, np.random.default_rng(33), radius=0.95)
    return M.replace(x0=np.array([1.0, -2.0, 0.5, 3.0]))


# ------------------------------------------------------------------ initial state by default
def test_predict_estimates_the_initial_state_of_the_record_given(system) -> None:
    # A validation record from another initial state than the model's: by default the
    # predictor starts from the state fitted on this record, not from model.x0.
    x0v = np.array([-4.0, 1.0, 2.0, -1.0])
    u, y = _record(system, 300, 1, x0v)
    expected = system.predict(u, y, system.estimate_initial_state(u, y, mode="predict"))
    np.testing.assert_array_equal(system.predict(u, y), expected)
    # noise-free record: the fitted state is the true one, so the prediction is exact
    np.testing.assert_allclose(system.predict(u, y), y, atol=1e-9 * np.abs(y).max())
    assert np.max(np.abs(system.predict(u, y, system.x0) - y)) > 1e-3


def test_simulate_estimates_the_initial_state_from_y_and_starts_at_rest_without(system) -> None:
    x0v = np.array([-4.0, 1.0, 2.0, -1.0])
    u, y = _record(system, 300, 2, x0v)
    np.testing.assert_allclose(system.simulate(u, y=y), y, atol=1e-9 * np.abs(y).max())
    np.testing.assert_array_equal(system.simulate(u), system.simulate(u, np.zeros(4)))
    np.testing.assert_allclose(system.simulate(u, system.x0)[0], system.C @ system.x0)
    with pytest.raises(IdentificationError, match=r"^x0, y: expected at most one"):
        system.simulate(u, system.x0, y=y)


# ------------------------------------------------------------------ stability guard
def _unstable_and_stable(nl: int = 1) -> list[mi.StateSpaceModel]:
    def model(a: float, n: int) -> mi.StateSpaceModel:
        return mi.StateSpaceModel(a * np.eye(n), np.ones((n, 1)), np.ones((nl, n)),
                                  np.zeros((nl, 1)), np.zeros((n, nl)), np.zeros(n),
                                  meta={"method": "n4sid", "weighting": "N4SID",
                                        "block_rows": 10})
    return [model(0.5, 1), model(1.01, 2)]


def test_guard_warns_refuses_or_ignores_an_unstable_model_of_bounded_data() -> None:
    y = np.sin(0.1 * np.arange(1000))[:, None]
    assert not output_grows(y)
    models = _unstable_and_stable()
    with pytest.warns(UnstableModelWarning, match=r"order 2: ρ\(A\) = 1\.01\b") as rec:
        stability_guard(models, y, "warn")
    assert len(rec) == 1 and "order 1" not in str(rec[0].message)
    assert "weighting 'N4SID'" in str(rec[0].message)
    with pytest.raises(UnstableModelError, match=r"^unstable model from output data"):
        stability_guard(models, y, "raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        stability_guard(models, y, "ignore")
        stability_guard(models[:1], y, "raise")  # all stable: nothing to say


def test_guard_is_silent_on_growing_data() -> None:
    # Open-loop data of an unstable plant grow like ρ^t: an unstable model is right there.
    y = (1.01 ** np.arange(1000) * np.sin(0.1 * np.arange(1000)))[:, None]
    assert output_grows(y)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        stability_guard(_unstable_and_stable(), y, "raise")


def test_unstable_option_is_checked() -> None:
    u, y = np.random.default_rng(0).normal(size=(2, 400, 1))
    with pytest.raises(IdentificationError, match=r"^unstable: expected one of .* got 'no'"):
        mi.n4sid(u, y, 2, block_rows=5, unstable="no")


@pytest.fixture(scope="module")
def dryer_halves():
    d = daisy("dryer")
    h = len(d) // 2
    u, y = d[:, [0]] - d[:h, [0]].mean(), d[:, [1]] - d[:h, [1]].mean()
    return u[:h], y[:h]


def test_unweighted_n4sid_on_the_dryer_warns(dryer_halves) -> None:
    # The hair dryer is a stable plant and its record does not grow, yet the unweighted
    # N4SID of order 7 with 20 block rows has ρ(A) = 1.0067 (measured): the guard says so.
    ui, yi = dryer_halves
    with pytest.warns(UnstableModelWarning, match=r"order 7: ρ\(A\) = 1\.00"):
        M = mi.n4sid(ui, yi, 7, block_rows=20, weighting="N4SID")
    assert M.meta["spectral_radius_A"] >= 1.0
    with pytest.raises(UnstableModelError, match=r"weighting 'N4SID'.*order 7"):
        mi.n4sid(ui, yi, 7, block_rows=20, weighting="N4SID", unstable="raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")  # measured ρ(A) < 1


# ------------------------------------------------------------------ PEM's iteration limit
def test_pem_logs_a_stop_at_max_iter(system, caplog) -> None:
    u, y = _record(system.replace(x0=np.zeros(4)), 2000, 3, np.zeros(4), noise=0.1)
    start = mi.n4sid(u, y, 4, block_rows=8)
    with caplog.at_level(logging.WARNING, logger="mexfdi.ident.prediction_error"):
        p = mi.pem(u, y, start, max_iter=1, tol=0.0)
    assert p.meta["stop"] == "max_iter"
    [rec] = [r for r in caplog.records if r.name == "mexfdi.ident.prediction_error"]
    assert rec.levelno == logging.WARNING
    assert "max_iter=1 before converging" in rec.getMessage()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="mexfdi.ident.prediction_error"):
        q = mi.pem(u, y, start, max_iter=200)
    assert q.meta["stop"] != "max_iter"
    assert not [r for r in caplog.records if r.name == "mexfdi.ident.prediction_error"]


# ------------------------------------------------------------------ messages
def _data(N: int = 400):
    rng = np.random.default_rng(7)
    u = rng.normal(size=(N, 3))
    return u, u @ rng.normal(size=(3, 6)) + 0.1 * rng.normal(size=(N, 6))


SWEEPS = {
    "n4sid_sweep": lambda u, y: mi.n4sid_sweep(u, y, [1, 2], block_rows=5),
    "arx_sweep": lambda u, y: mi.arx_sweep(u, y, [1, 2]),
}


@pytest.mark.parametrize("make", SWEEPS.values(), ids=SWEEPS.keys())
def test_sweep_names_an_order_it_did_not_fit(make) -> None:
    u, y = _data()
    sw = make(u, y)
    assert sw[2] is sw.models[1] and sw[2.0] is sw.models[1]
    with pytest.raises(IdentificationError,
                       match=r"^order: 3 was not fitted by this sweep; expected one of \(1, 2\)"):
        sw[3]


ESTIMATORS = {
    "arx": lambda u, y: mi.arx(u, y, 2),
    "n4sid": lambda u, y: mi.n4sid(u, y, 2, block_rows=5),
    "frisch": lambda u, y: mi.frisch(u, y, 1),
}


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
def test_transposed_record_is_named(est) -> None:
    u, y = _data()
    with pytest.raises(IdentificationError,
                       match=r"^u: shape \(3, 400\) has more channels \(400\) than samples "
                             r"\(3\); expected \(samples, inputs\): pass u\.T"):
        est(u.T, y.T)
    with pytest.raises(IdentificationError, match=r"^y: shape \(6, 400\) .* pass y\.T"):
        est(u, y.T)


@pytest.mark.parametrize("flag", ["feedthrough", "estimate_x0"])
@pytest.mark.parametrize("value", ["no", 0, None])
def test_n4sid_flags_must_be_bools(flag, value) -> None:
    u, y = _data()
    with pytest.raises(IdentificationError, match=rf"^{flag}: expected True or False, got "):
        mi.n4sid(u, y, 2, block_rows=5, **{flag: value})


def test_pem_estimate_d_must_be_a_bool_or_none() -> None:
    u, y = _data()
    M = mi.n4sid(u, y, 2, block_rows=5)
    with pytest.raises(IdentificationError, match=r"^estimate_d: expected True or False, got 'no'"):
        mi.pem(u, y, M, estimate_d="no")


def test_integral_float_order_is_that_order() -> None:
    u, y = _data()
    a, b = mi.n4sid(u, y, 7.0, block_rows=5), mi.n4sid(u, y, 7, block_rows=5)
    np.testing.assert_array_equal(a.A, b.A)
    assert a.meta["order"] == 7 and type(a.meta["order"]) is int
    np.testing.assert_array_equal(mi.arx(u, y, np.float64(2.0)).alpha, mi.arx(u, y, 2).alpha)
    assert mi.n4sid_sweep(u, y, [1.0, 2.0], block_rows=5).orders == (1, 2)
    with pytest.raises(IdentificationError, match=r"^order: expected an integer >= 1 .* got 7\.5"):
        mi.n4sid(u, y, 7.5, block_rows=5)
