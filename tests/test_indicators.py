"""Stuck-reading indicators: their definition on hand-made readings, and the residual of a
pair of them through the bank equal to the weighted share computed by hand."""

import numpy as np
import pytest

from mexfdi.residuals import indicators
from mexfdi.residuals.generation import residuals
from mexfdi.residuals.observer import ResidualBank
from mexfdi.residuals.structured import redundancy_observer


def test_indicators_on_hand_made_readings() -> None:
    x = np.array([[0.0, 0.0, 0.1, 0.1, 0.2, np.nan]])
    np.testing.assert_array_equal(indicators.indicator(x, "frozen"), [[0, 1, 0, 1, 0, np.nan]])
    np.testing.assert_array_equal(indicators.indicator(x, "zero"), [[1, 1, 0, 0, 0, np.nan]])
    assert indicators.parse("gyro.g1~frozen") == ("gyro.g1", "frozen")
    assert indicators.parse("gyro.g1") is None and indicators.parse("a~other") is None
    with pytest.raises(ValueError, match="indicator kind"):
        indicators.column("gyro.g1", "stuck")


def test_extend_holds_exactly_the_columns_asked_for() -> None:
    arr = np.arange(12.0).reshape(1, 4, 3)
    index = {"a": 0, "b": 1, "c": 2}
    out, idx = indicators.extend(arr, index, ["a", "b~zero", "z~zero"])
    assert out.shape == (1, 4, 2) and idx == {"a": 0, "b~zero": 1}
    np.testing.assert_array_equal(out[..., 0], arr[..., 0])
    np.testing.assert_array_equal(out[..., 1], indicators.indicator(arr[..., 1], "zero"))
    same, idx = indicators.extend(arr, index, ["a", "c"])
    assert same is arr and idx == index


def test_indicator_redundancy_residual_is_the_weighted_share_of_frozen_samples() -> None:
    # Column a freezes at sample 50; b keeps moving. The residual of the pair is the
    # exponentially weighted mean of frozen(a) − frozen(b), computed here by hand.
    rng = np.random.default_rng(2)
    ts, window = 0.1, 2.0
    a = np.round(rng.standard_normal((3, 200)) * 2.0)
    b = np.round(rng.standard_normal((3, 200)) * 2.0)
    a[:, 50:] = a[:, 50:51]
    data = np.stack([a, b], axis=2)
    obs = redundancy_observer("a~frozen", "b~frozen", window, ts, "d")
    r = residuals(ResidualBank((obs,)), data, ["a", "b"])[..., 0]
    d = indicators.indicator(a, "frozen") - indicators.indicator(b, "frozen")
    lam = np.exp(-ts / window)
    m = np.zeros(3)
    for t in range(200):
        m = lam * m + (1 - lam) * d[:, t]
        np.testing.assert_allclose(r[:, t], m, atol=1e-12)
    # Frozen for good: the share climbs towards 1 − P(b repeats), far above fault-free.
    assert np.all(r[:, -1] > 0.5)


def test_compiled_indicators_equal_the_numpy_reference() -> None:
    # The residual generator computes indicator columns while it gathers the data; through a
    # bank reading a column, its frozen and zero indicators and a second column, the result
    # equals that of the same bank on the columns extend() computes in numpy, bit for bit,
    # with runs that stop early (NaN tails) and readings of exactly 0 and repeats.
    rng = np.random.default_rng(5)
    a = np.round(rng.standard_normal((4, 300)) * 1.5)
    b = np.round(rng.standard_normal((4, 300)) * 1.5)
    a[1, 120:] = 0.0
    a[2, 200:] = a[2, 200]
    a[3, 250:] = np.nan
    b[3, 250:] = np.nan
    data = np.stack([a, b], axis=2)
    bank = ResidualBank((
        redundancy_observer("a~frozen", "b~frozen", 2.0, 0.1, "f"),
        redundancy_observer("a~zero", "b", 2.0, 0.1, "z"),
        redundancy_observer("a", "b~zero", 2.0, 0.1, "y"),
    ))
    ref, idx = indicators.extend(data, {"a": 0, "b": 1}, bank.columns)
    want = residuals(bank, ref, list(idx), n_valid=np.array([300, 300, 300, 250]))
    got = residuals(bank, data, ["a", "b"])
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


def test_sources_orders_by_column_and_drops_what_does_not_resolve() -> None:
    got = indicators.sources({"a": 0, "b": 1}, ["b~zero", "a", "b", "x", "a~frozen", "b"])
    assert got == {"a": (0, indicators.PLAIN), "a~frozen": (0, indicators.FROZEN),
                   "b": (1, indicators.PLAIN), "b~zero": (1, indicators.ZERO)}
