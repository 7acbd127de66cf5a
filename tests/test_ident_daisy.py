"""Real plants from DaISy (``../shared/data/daisy``; see its README for the column maps).

The records are not shipped with the project: DaISy states no licence that allows passing them on
(``docs/identification.md``, "Test data"), so these tests skip, saying so, where the folder
is missing.

Protocol for every record: remove the means of the first half from the whole record,
identify on the first half, validate on the second half (never seen by the estimator).
"Prediction" VAF uses the one-step predictor, "simulation" VAF the free run; the initial
state of the validation half is fitted by least squares in both cases (it is not a model
parameter). Floors were set after measuring (values in the comments, this machine, numpy
2.4 / scipy 1.17) with a margin of about 1–3 points: large enough for rounding and BLAS
differences, small enough that a real regression (e.g. a wrong B/D step or a biased
Kalman gain, both of which cost 5–100 points here during development) fails.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mexfdi.ident as mi

DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "daisy"


def daisy(name: str) -> np.ndarray:
    """Load a DaISy record, or skip the test saying where it was looked for and why."""
    path = DATA_DIR / f"{name}.dat"
    if not path.is_file():
        pytest.skip(f"DaISy file {name}.dat not found in ../shared/data/daisy (repo-relative); "
                    "not shipped: no licence to redistribute it, see docs/identification.md")
    return np.loadtxt(path)


def _split(u: np.ndarray, y: np.ndarray):
    h = len(y) // 2
    u = u - u[:h].mean(axis=0)
    y = y - y[:h].mean(axis=0)
    return u[:h], y[:h], u[h:], y[h:]


def _pred(M, u, y):
    return mi.vaf(y, M.predict(u, y, M.estimate_initial_state(u, y, mode="predict")))


def _sim(M, u, y):
    return mi.vaf(y, M.simulate(u, M.estimate_initial_state(u, y, mode="simulate")))


@pytest.fixture(scope="module")
def dryer():
    d = daisy("dryer")
    return _split(d[:, [0]], d[:, [1]])


def test_dryer_order4_arx_and_n4sid(dryer) -> None:
    ui, yi, uv, yv = dryer
    a = mi.arx(ui, yi, 4)
    s = mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")
    # measured: ARX sim 99.31, N4SID sim 99.24, both predictors 99.80
    assert _sim(a.to_statespace_model(), uv, yv)[0] > 98.0
    assert _sim(s, uv, yv)[0] > 98.0
    assert _pred(a.to_statespace_model(), uv, yv)[0] > 99.5
    assert _pred(s, uv, yv)[0] > 99.5


def test_dryer_pem_keeps_quality(dryer) -> None:
    ui, yi, uv, yv = dryer
    s = mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")
    p = mi.pem(ui, yi, s)
    assert p.meta["cost"] <= p.meta["initial_cost"]
    assert _pred(p, uv, yv)[0] > 99.5  # measured 99.80


@pytest.fixture(scope="module")
def robot():
    d = daisy("robot_arm")
    return _split(d[:, [0]], d[:, [1]])


def test_robot_arm_orders_4_and_6(robot) -> None:
    ui, yi, uv, yv = robot
    # SLICOT reports order 4 good enough with 20 block rows (MOESP-type weighting) and
    # order 6 slightly better. measured: MOESP-4 sim 98.35; N4SID-4 sim 79.4,
    # N4SID-6 sim 96.4 (the unweighted N4SID needs the extra pair of states here).
    m4 = mi.n4sid(ui, yi, 4, block_rows=20, weighting="MOESP")
    n4 = mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")
    n6 = mi.n4sid(ui, yi, 6, block_rows=20, weighting="N4SID")
    assert _sim(m4, uv, yv)[0] > 96.0
    assert _sim(n6, uv, yv)[0] > 94.0
    assert _sim(n6, uv, yv)[0] > _sim(n4, uv, yv)[0] + 10.0


def test_robot_arm_default_weighting_needs_no_extra_states(robot) -> None:
    # The default weighting (CVA, docs/identification.md "Default weighting") reaches at
    # order 4 what the unweighted N4SID needs order 6 for. measured: CVA-4 sim 98.35.
    ui, yi, uv, yv = robot
    c4 = mi.n4sid(ui, yi, 4, block_rows=20)
    assert c4.meta["weighting"] == "CVA"
    assert _sim(c4, uv, yv)[0] > 96.0


def test_robot_arm_pem_refines_n4sid(robot) -> None:
    ui, yi, uv, yv = robot
    s = mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")
    # Run to the minimum: at the default 20 iterations the search may still be moving, and
    # where it stops then depends on the machine's rounding.
    p = mi.pem(ui, yi, s, max_iter=50)
    assert p.meta["stop"] == "converged"
    assert p.meta["cost"] < p.meta["initial_cost"] / 10  # measured 0.00372 -> 0.000137
    # measured: prediction 94.9 -> 99.8 (the criterion PEM minimises), simulation
    # 78.2 -> 91.8 at the minimum (24 iterations). The free run is not what PEM fits: an
    # earlier machine read 79.4 -> 95.0 after 20 unconverged iterations.
    assert _pred(p, uv, yv)[0] > 99.0
    sim = _sim(p, uv, yv)[0]
    assert sim > _sim(s, uv, yv)[0] + 10.0
    assert sim > 90.0


@pytest.fixture(scope="module")
def cd_player():
    d = daisy("CD_player_arm")
    return _split(d[:, :2], d[:, 2:4])


def test_cd_player_arm_closed_loop(cd_player) -> None:
    ui, yi, uv, yv = cd_player
    # Closed-loop data: equation-error ARX is consistent, subspace is biased and PEM
    # repairs most of it. measured (outputs 1, 2): ARX-4 prediction 99.15 / 98.31;
    # N4SID-4 prediction 95.5 / 93.5, simulation 86.9 / 90.9; PEM prediction 98.8 / 97.8.
    a = mi.arx(ui, yi, 4).to_statespace_model()
    s = mi.n4sid(ui, yi, 4, block_rows=20, weighting="N4SID")
    p = mi.pem(ui, yi, s)
    assert np.all(_pred(a, uv, yv) > 97.0)
    assert np.all(_pred(s, uv, yv) > 91.0)
    assert np.all(_sim(s, uv, yv) > 84.0)
    assert np.all(_pred(p, uv, yv) > 96.0)
    assert p.meta["cost"] < p.meta["initial_cost"]


def test_destill_noise_free_series_is_exact_arx() -> None:
    d = daisy("destill")
    u, y = d[:, 1:6], d[:, 21:24]  # noise-free series, columns 2-6 and 22-24 (1-based)
    a3 = mi.arx(u, y, 3)
    r3 = y[3:] - a3.predict(u, y)[3:]
    # The file keeps 5 significant digits (e.g. 6.0031, 1.1933e-01): a rounding unit of
    # 5e-5 on the largest outputs, so a residual of a few units is the exact-fit level.
    # measured: max |residual| 9.1e-5 at order 3, against 0.62 at order 2.
    assert np.max(np.abs(r3)) < 5e-4
    a2 = mi.arx(u, y, 2)
    assert np.max(np.abs(y[2:] - a2.predict(u, y)[2:])) > 0.1
    np.testing.assert_array_less(100 - mi.vaf(y[3:], a3.predict(u, y)[3:]), 1e-6)
