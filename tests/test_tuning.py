"""Tuning: the lexicographic choice, the grids, and seed sets disjoint from every other."""

from __future__ import annotations

import zlib

import numpy as np

from mexfdi import config
from mexfdi.config import Study
from mexfdi.spacecraft import Spacecraft, draw
from mexfdi.spacecraft.scenario import run_seed
from mexfdi.stages.thresholds import CALIBRATION_STREAM, choose, grid


def _row(p, fa, miss, wrong, delay):
    return {"parameter": p, "false_alarm_rate": fa, "missed_fault_rate": miss,
            "wrong_isolation_rate": wrong, "mean_detection_time": delay}


def test_choice_is_lexicographic() -> None:
    rows = [
        _row(1.0, 0.30, 0.00, 0.0, 0.1),  # too many false alarms
        _row(2.0, 0.00, 0.20, 0.1, 2.0),
        _row(2.5, 0.00, 0.10, 0.3, 5.0),  # fewer missed faults wins over wrong isolation
        _row(3.0, 0.00, 0.10, 0.3, 4.0),  # same rates, shorter delay wins
        _row(4.0, 0.00, 0.40, 0.0, 9.0),
    ]
    assert choose(rows, fa_target=0.0) == 3.0
    # With a 0.3 false-alarm budget the most sensitive band is acceptable and misses nothing.
    assert choose(rows, fa_target=0.3) == 1.0
    # NaN (no run detected, so no mean delay) ranks last on that criterion.
    rows.append(_row(3.5, 0.0, 0.10, 0.3, float("nan")))
    assert choose(rows, fa_target=0.0) == 3.0


def test_grid_includes_both_ends() -> None:
    np.testing.assert_allclose(grid([0.0, 1.0, 0.25]), [0.0, 0.25, 0.5, 0.75, 1.0])
    assert grid([1.0, 6.0, 0.1]).size == 51


def test_tuning_seed_sets_are_disjoint_from_every_other() -> None:
    cfg = config.load(config.SCHEMA_PATH.parent / "config.yaml")
    cfg["n_samples"] = 50
    st = Study.of(cfg)
    names = ["ident", "valid", "tune", "campaign"]
    streams = {n: st.scenario(n).name for n in names}
    streams["tune-validation"] = st.scenario("tune", "tune-validation").name
    streams[CALIBRATION_STREAM] = st.scenario("tune", CALIBRATION_STREAM).name
    keys = {n: zlib.crc32(s.encode()) for n, s in streams.items()}
    assert len(set(keys.values())) == len(keys)  # one SeedSequence key per set
    # Different keys give different numbers: no two sets share a run's noise.
    sc = Spacecraft.from_config(cfg)
    first = {n: draw(sc, st.scenario(*((n,) if n in names else ("tune", n))),
                     cfg["seed"], [0]).noise[0, 0, 0] for n in streams}
    assert len(set(first.values())) == len(first)
    # And the tuning runs (first_run on) never coincide with the tune dataset's runs.
    tc = cfg["tuning"]
    dataset_runs = set(range(cfg["scenarios"]["tune"]["runs"]))
    assert dataset_runs.isdisjoint(range(tc["first_run"], tc["first_run"] + tc["runs"]))
    assert (
        run_seed(cfg["seed"], "tune", 0).spawn_key != run_seed(cfg["seed"], "campaign", 0).spawn_key
    )
