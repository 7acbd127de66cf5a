"""Bad input stops with an IdentificationError naming the argument and the value."""

from __future__ import annotations

import numpy as np
import pytest

import mexfdi.ident as mi
from mexfdi.ident import IdentificationError


def _data(N: int = 400, m: int = 2, nl: int = 2, seed: int = 0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(N, m))
    y = np.cumsum(rng.normal(size=(N, nl)), axis=0) * 0.01 + u[:, :1] @ np.ones((1, nl))
    return u, y


ESTIMATORS = {
    "arx": lambda u, y: mi.arx(u, y, 2),
    "arx_sweep": lambda u, y: mi.arx_sweep(u, y, 3),
    "n4sid": lambda u, y: mi.n4sid(u, y, 2, block_rows=5),
    "n4sid_sweep": lambda u, y: mi.n4sid_sweep(u, y, 3, block_rows=5),
    "frisch": lambda u, y: mi.frisch(u, y, 1),
}


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_named(est, bad) -> None:
    u, y = _data()
    u[17, 1] = bad
    with pytest.raises(IdentificationError, match=r"^u: non-finite value .* sample 17, channel 1"):
        est(u, y)


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
def test_non_finite_output_is_named(est) -> None:
    u, y = _data()
    y[3, 0] = np.nan
    with pytest.raises(IdentificationError, match=r"^y: non-finite value nan at sample 3"):
        est(u, y)


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
def test_constant_input_is_named(est) -> None:
    u, y = _data()
    u[:, 1] = 2.5
    with pytest.raises(IdentificationError, match=r"u: input channel 1 is constant \(value 2.5"):
        est(u, y)


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
def test_mismatched_lengths_are_named(est) -> None:
    u, y = _data()
    with pytest.raises(IdentificationError, match=r"u has 399 samples, y has 400"):
        est(u[:-1], y)


@pytest.mark.parametrize("est", ESTIMATORS.values(), ids=ESTIMATORS.keys())
def test_wrong_ndim_is_named(est) -> None:
    u, y = _data()
    pattern = r"^y: expected shape \(samples, channels\), got ndim=3"
    with pytest.raises(IdentificationError, match=pattern):
        est(u, y[:, :, None])


def test_arx_order_too_large_for_data() -> None:
    u, y = _data(N=30)
    with pytest.raises(IdentificationError, match=r"^order: na=8, nb=8, nk=1 needs more than"):
        mi.arx(u, y, 8)
    with pytest.raises(IdentificationError, match=r"^orders: max order 8"):
        mi.arx_sweep(u, y, 8)


def test_n4sid_block_rows_too_large_for_data() -> None:
    u, y = _data(N=100)
    with pytest.raises(IdentificationError, match=r"^block_rows: 20 block rows need"):
        mi.n4sid(u, y, 2, block_rows=20)


def test_n4sid_order_too_large_for_block_rows() -> None:
    u, y = _data()
    with pytest.raises(IdentificationError, match=r"^order: 9 exceeds l·\(block_rows-1\) = 8"):
        mi.n4sid(u, y, 9, block_rows=5)


@pytest.mark.parametrize("order", [0, -1, 2.5, "3", True])
def test_bad_order_value_is_named(order) -> None:
    u, y = _data()
    with pytest.raises(IdentificationError, match=r"^order: "):
        mi.arx(u, y, order)
    with pytest.raises(IdentificationError, match=r"^order: "):
        mi.n4sid(u, y, order, block_rows=5)


def test_unknown_weighting_is_named() -> None:
    u, y = _data()
    with pytest.raises(IdentificationError, match=r"^weighting: .* got 'PO-MOESP'"):
        mi.n4sid(u, y, 2, block_rows=5, weighting="PO-MOESP")


def test_pem_rejects_unstable_predictor() -> None:
    u, y = _data()
    M = mi.n4sid(u, y, 2, block_rows=5)
    bad = M.replace(A=np.eye(2) * 3.0, H=np.zeros((2, 2)))
    with pytest.raises(IdentificationError, match=r"^init: predictor is unstable, spectral radius"):
        mi.pem(u, y, bad)


def test_pem_rejects_mismatched_model() -> None:
    u, y = _data()
    M = mi.n4sid(u[:, :1], y, 2, block_rows=5)
    with pytest.raises(IdentificationError, match=r"^init: model has 1 inputs/2 outputs"):
        mi.pem(u, y, M)


def test_identification_error_is_value_error() -> None:
    assert issubclass(IdentificationError, ValueError)
