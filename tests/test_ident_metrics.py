"""VAF, PPCRE, AIC/FPE, whiteness and order selection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mexfdi.ident import (
    IdentificationError,
    aic,
    fpe,
    loss_det,
    ppcre,
    select_order,
    vaf,
    whiteness_test,
)


def test_vaf_reference_values() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(size=(1000, 2))
    np.testing.assert_allclose(vaf(y, y), [100.0, 100.0])
    np.testing.assert_allclose(vaf(y, np.tile(y.mean(0), (1000, 1))), [0.0, 0.0], atol=1e-12)
    # error with a quarter of the variance -> 75 %, per output
    yhat = y + np.c_[0.5 * y[:, 0], np.zeros(1000)]
    np.testing.assert_allclose(vaf(y, yhat), [75.0, 100.0])


def test_vaf_is_variance_based_not_std_based() -> None:
    y = np.sin(np.linspace(0, 20, 500))
    yhat = 0.9 * y  # error std = 0.1 std(y)
    assert vaf(y, yhat)[0] == pytest.approx(99.0)  # variance form; std form would be 90


def test_vaf_shape_mismatch() -> None:
    with pytest.raises(IdentificationError, match=r"y and yhat: expected equal shapes"):
        vaf(np.zeros((5, 2)), np.zeros((5, 1)))


def test_ppcre_definition() -> None:
    rng = np.random.default_rng(1)
    y = np.cumsum(rng.normal(size=(500, 2)), axis=0)
    naive = np.vstack([y[:1], y[:-1]])
    assert ppcre(y, naive) == pytest.approx(0.0, abs=1e-10)
    assert ppcre(y, y) == pytest.approx(100.0)
    # halving the naive errors on both outputs: J ratio 1/16 on 2 outputs -> 75 %
    assert ppcre(y, y - 0.5 * (y - naive)) == pytest.approx(75.0)


def test_aic_fpe_formulas() -> None:
    rng = np.random.default_rng(2)
    e = rng.normal(size=(400, 2)) * [1.0, 2.0]
    S = e.T @ e / 400
    assert loss_det(e) == pytest.approx(np.linalg.det(S))
    assert aic(e, 10) == pytest.approx(400 * np.log(np.linalg.det(S)) + 20)
    assert fpe(e, 10) == pytest.approx(np.linalg.det(S) * (1 + 10 / 400) / (1 - 10 / 400))
    assert fpe(e, 400) == np.inf


def test_whiteness_accepts_white_and_rejects_coloured() -> None:
    rng = np.random.default_rng(3)
    w = rng.normal(size=(5000, 1))
    res = whiteness_test(w, lags=20)
    assert res.white[0] and res.p_value[0] > 0.05
    ar = np.empty(5000)
    ar[0] = 0
    for t in range(1, 5000):
        ar[t] = 0.3 * ar[t - 1] + w[t, 0]
    res2 = whiteness_test(ar, lags=20)
    assert not res2.white[0]
    assert res2.autocorrelation[1, 0] == pytest.approx(0.3, abs=0.05)
    assert res2.statistic[0] > res2.threshold


def test_select_order_examples() -> None:
    assert select_order({1: 50.0, 2: 80.0, 3: 89.5, 4: 90.0, 5: 89.9}, tol=1.0) == 3
    assert select_order({1: 50.0, 2: 80.0, 3: 89.5, 4: 90.0}, tol=0.0) == 4
    assert select_order({2: [90.0, 70.0], 3: [80.0, 81.0]}, tol=0.4) == 3  # means 80, 80.5
    assert select_order({1: float("nan"), 2: 10.0}) == 2
    with pytest.raises(IdentificationError, match="tol"):
        select_order({1: 1.0}, tol=-1)


@settings(max_examples=60, deadline=None)
@given(
    st.dictionaries(st.integers(1, 40), st.floats(-100, 100), min_size=1, max_size=15),
    st.floats(0, 20),
)
def test_select_order_property(scores, tol) -> None:
    n = select_order(scores, tol=tol)
    best = max(scores.values())
    assert scores[n] >= best - tol
    assert all(scores[o] < best - tol for o in scores if o < n)
