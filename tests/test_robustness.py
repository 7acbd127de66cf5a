"""Robustness to the plant: the scaled configs, and the detectors as tuned judged on the
campaign's runs, which at scale 1 are the campaign's outcomes themselves."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from mexfdi import config, tsv
from mexfdi.config import robustness as rb
from mexfdi.errors import ConfigError
from mexfdi.files.thresholds import read_thresholds, settings

ROOT = Path(__file__).resolve().parents[1]
TEST_CFG = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
#: The outcome of a run, which the robustness at scale 1 must give as the campaign did.
OUTCOME = ("false_alarm", "detected", "detection_time", "decided_fault", "isolation_time",
           "diagnosis", "failure_criterion", "max_depointing", "n_valid")


def test_a_scale_multiplies_every_scatter_and_noise_softens_the_arrays_and_1_is_the_plant() -> None:
    cfg = config.load(ROOT / "config" / "config.yaml")
    assert rb.scaled(cfg, 1.0) == cfg
    two = rb.scaled(cfg, 2.0)
    for path, keys in rb.SCALED.items():
        a, b = cfg, two
        for p in path:
            a, b = a[p], b[p]
        for k in keys:
            assert b[k] == pytest.approx(2.0 * a[k]), (path, k)
    for m0, m2 in zip(cfg["spacecraft"]["flexible"]["modes"],
                      two["spacecraft"]["flexible"]["modes"], strict=True):
        assert m2["frequency_hz"] == pytest.approx(m0["frequency_hz"] * (1 - rb.MODE_SHIFT))
        assert m2["coupling"] == m0["coupling"]
    assert two["seed"] == cfg["seed"] and two["campaign"] == cfg["campaign"]
    config.validate(rb.scaled(cfg, 1.5))  # still a study the simulator can fly; at × 2 the
    # config's 6σ check of the scatter refuses it, and the stage flies the draws themselves
    for bad in (0.0, -1.0, True, "2"):
        with pytest.raises(ConfigError, match=r"robustness\.scales"):
            rb.scaled(cfg, bad)


def test_the_default_fault_time_is_the_campaigns_second_and_others_are_refused() -> None:
    cfg = config.load(ROOT / "config" / "config.yaml")
    assert rb.spec(cfg)["fault_times"] == [cfg["campaign"]["fault_times"][1]]
    with pytest.raises(ConfigError, match=r"robustness.fault_times': 123"):
        rb.spec({**cfg, "robustness": {"fault_times": [123.0]}})


def test_a_detector_entry_of_a_fault_test_alone_reads(study: Path) -> None:
    """A thresholds entry whose only setting carries no per-component field (the
    actuator-fault CUSUM) was an AssertionError; it reads as the same setting."""
    doc = read_thresholds(study / "results" / "tuning" / "thresholds.json")
    entry = doc["thruster"]
    alone = settings({**entry, "settings": {"fault_cusum": entry["settings"]["fault_cusum"]}})
    assert alone["fault_cusum"].to_dict() == settings(entry)["fault_cusum"].to_dict()


@pytest.mark.workflow
def test_robustness_at_scale_1_is_the_campaign_and_a_larger_scale_flies_other_plants(
    study: Path, tmp_path: Path, run_snakemake: Callable
) -> None:
    work = tmp_path / "study"
    shutil.copytree(study, work, symlinks=True)
    proc = run_snakemake(work, "robustness", "--configfile", str(TEST_CFG[1]))
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = work / "results"
    heads = {d: e["headline"]["setting"]
             for d, e in read_thresholds(res / "tuning" / "thresholds.json").items()}
    def key(r: dict) -> tuple:
        t = r["fault_time"]
        return r["detector"], r["fault_case"], -1.0 if t != t else t, r["run"]  # NaN: no fault

    campaign = {key(r): r for p in (res / "campaign").glob("*.parquet")
                for r in pq.read_table(p).to_pylist() if r["setting"] == heads[r["detector"]]}
    one = pq.read_table(res / "robustness" / "scale1.parquet").to_pylist()
    assert one and {r["setting"] for r in one} == set(heads.values())
    for r in one:
        c = campaign[key(r)]
        assert {f: r[f] for f in OUTCOME} == pytest.approx({f: c[f] for f in OUTCOME},
                                                         nan_ok=True), key(r)
    two = {key(r): r for r in pq.read_table(res / "robustness" / "scale2.parquet").to_pylist()}
    assert any(two[key(r)]["max_depointing"] != r["max_depointing"] for r in one)
    rows = tsv.read(res / "tables" / "robustness.tsv")
    assert {r["scale"] for r in rows} == {"1", "1.5", "2"}
    assert "Robustness" in (res / "tables" / "robustness.md").read_text()
