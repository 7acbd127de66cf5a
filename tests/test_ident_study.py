"""The models stage on telemetry from a known linear system: it must find the true order and
store what a residual generator needs (signal columns, offsets)."""

from __future__ import annotations

import numpy as np
import pytest

from mexfdi import signals, telemetry
from mexfdi.ident import vaf
from mexfdi.ident.errors import IdentificationError
from mexfdi.signals import columns
from mexfdi.stages.models import ModelSpec, records, sweep, vaf_table


def _known_system(seed: int, n_samples: int = 4000) -> tuple[telemetry.Telemetry, dict]:
    """Telemetry whose gyro channels are a 4th-order innovation model of the thruster ones."""
    rng = np.random.default_rng(20261214)  # one system; ``seed`` draws the record
    n, m, p = 4, 8, 6
    poles = np.array([0.95, 0.8, 0.6, -0.5])
    T = rng.normal(size=(n, n))
    A = T @ np.diag(poles) @ np.linalg.inv(T)
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(p, n))
    H = 0.1 * rng.normal(size=(n, p))
    rng = np.random.default_rng(seed)
    u = (rng.uniform(size=(n_samples, m)) < 0.4).astype(float)
    e = 0.01 * rng.normal(size=(n_samples, p))
    x = np.zeros(n)
    y = np.empty((n_samples, p))
    for t in range(n_samples):
        y[t] = C @ x + e[t]
        x = A @ x + B @ u[t] + H @ e[t]
    y += 3.0  # an offset the stage must remove and remember
    data = np.zeros((1, n_samples, len(signals.COLUMNS)))
    data[0][:, list(signals.indices("thruster"))] = u
    data[0][:, list(signals.indices("gyro"))] = y
    return telemetry.Telemetry.from_arrays(0.1 * np.arange(n_samples), data), {"A": A}


def test_sweep_recovers_the_true_order_and_stores_offsets() -> None:
    ident, truth = _known_system(1)
    valid, _ = _known_system(2)
    spec = ModelSpec("k", "n4sid", ("thruster",), ("gyro",))
    res = sweep(spec, ident, valid, range(1, 9), ts=0.1, block_rows=10, tolerance_pct=0.5)
    assert res.selected == 4
    np.testing.assert_allclose(
        np.sort_complex(res.model.poles()),
        np.sort_complex(np.linalg.eigvals(truth["A"]).astype(complex)),
        atol=5e-3,
    )
    assert res.model.meta["inputs"] == columns(["thruster"])
    assert res.model.meta["outputs"] == columns(["gyro"])
    # The stored offsets make the model a predictor of the raw telemetry.
    u = valid.group("thruster")[0] - np.array(res.model.meta["u_mean"])
    y = valid.group("gyro")[0] - np.array(res.model.meta["y_mean"])
    yhat = res.model.predict(u, y, res.model.estimate_initial_state(u, y))
    assert np.mean(vaf(y[50:], yhat[50:])) > 99.0
    table = vaf_table(res.rows)
    assert len(table) == 1 and table[0]["order"] == 4


def test_arx_sweep_selects_within_tolerance_of_best() -> None:
    ident, _ = _known_system(3)
    valid, _ = _known_system(4)
    res = sweep(
        ModelSpec("a", "arx", ("thruster",), ("gyro",)),
        ident,
        valid,
        range(1, 7),
        ts=0.1,
        select_by="vaf",
        tolerance_pct=0.2,
    )
    scores = {r["order"]: r["vaf_pred_valid_pct"] for r in res.rows}
    assert scores[res.selected] >= max(scores.values()) - 0.2
    assert all(scores[o] < max(scores.values()) - 0.2 for o in scores if o < res.selected)


def test_constant_inputs_are_dropped_and_all_constant_is_an_error() -> None:
    ident, _ = _known_system(5)
    data = ident.data.copy()
    data[0][:, signals.index("thruster.t3")] = 1.0
    t = telemetry.Telemetry.from_arrays(ident.time, data)
    rid, _ = records(ModelSpec("c", "arx", ("thruster",), ("gyro",)), t, t)
    assert "thruster.t3" not in rid.inputs and len(rid.inputs) == 7
    data[0][:, list(signals.indices("thruster"))] = 0.0
    t = telemetry.Telemetry.from_arrays(ident.time, data)
    with pytest.raises(IdentificationError, match="constant"):
        records(ModelSpec("c", "arx", ("thruster",), ("gyro",)), t, t)
