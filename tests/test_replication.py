"""The replication: replicas at seeds drawn from the root seed, each the very study a user would
run at that seed, and the table of their headline rates with the unseen plants' false
alarms."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from mexfdi import config, tsv
from mexfdi.config import replication
from mexfdi.config.study import canonical
from mexfdi.spacecraft.scenario import run_seed

ROOT = Path(__file__).resolve().parents[1]
TEST_CFG = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")


def test_replica_seeds_are_drawn_from_the_root_seed_and_distinct() -> None:
    cfg = config.load(*TEST_CFG)
    cfg["replication"] = {"seeds": 5, "unseen_runs": 10}
    seeds = replication.seeds(cfg)
    assert len(seeds) == len(set(seeds)) == 5 and cfg["seed"] not in seeds
    assert seeds == replication.seeds(copy.deepcopy(cfg))  # a function of the root seed
    # The first seeds of a count are the seeds of a smaller count: adding replicas keeps them.
    assert replication.seeds({**cfg, "replication": {"seeds": 2}}) == seeds[:2]
    assert replication.seeds({**cfg, "seed": cfg["seed"] + 1}) != seeds
    assert seeds[0] == int(run_seed(cfg["seed"], replication.SEED_STREAM, 0).generate_state(1)[0])
    # Without the section, the documented defaults.
    bare = {k: v for k, v in cfg.items() if k != "replication"}
    assert len(replication.seeds(bare)) == replication.DEFAULTS["seeds"]


def test_a_replica_is_the_config_at_its_seed_with_no_replicas_and_no_lecture_tables() -> None:
    cfg = config.load(*TEST_CFG)
    rep = replication.replica(cfg, 12345)
    assert rep["seed"] == 12345 and rep["replication"]["seeds"] == 0
    assert rep["tables"]["lecture"] is False and replication.seeds(rep) == ()
    assert {k: v for k, v in rep.items() if k not in ("seed", "replication", "tables")} == {
        k: v for k, v in cfg.items() if k not in ("seed", "replication", "tables")}
    config.validate(rep)  # a valid study of its own


def test_unseen_runs_are_dealt_into_campaign_sized_jobs() -> None:
    cfg = config.load(ROOT / "config" / "config.yaml")
    chunks = replication.unseen_chunks(cfg)
    size = cfg["campaign"]["shard_size"] * cfg["campaign"]["shards_per_job"]
    assert [r for c in chunks for r in c] == list(range(replication.DEFAULTS["unseen_runs"]))
    assert all(len(c) <= size for c in chunks)


@pytest.mark.workflow
def test_replication_target_runs_each_replica_as_its_own_study(
    tmp_path: Path, run_snakemake: Callable
) -> None:
    """``snakemake replication`` on the test config: each replica's files are the very files
    of the study run on its own at the replica's seed (its thresholds, bit for bit), and the
    table holds every replica's headline cells and its unseen plants' false alarms."""
    work = tmp_path / "rep"
    proc = run_snakemake(work, "replication", "--configfile", str(TEST_CFG[1]))
    assert proc.returncode == 0, proc.stderr[-3000:]
    cfg = config.load(*TEST_CFG)
    seeds = replication.seeds(cfg)
    assert len(seeds) == cfg["replication"]["seeds"]
    one = work / "results" / "replication" / f"seed{seeds[0]}" / "results"
    assert json.loads((one / "config.json").read_text()) == json.loads(
        canonical(replication.replica(cfg, seeds[0])))

    # The same study, run on its own at that seed.
    alone = tmp_path / "alone"
    extra = tmp_path / "seed.yaml"
    extra.write_text(yaml.safe_dump({"seed": seeds[0], "tables": {"lecture": False},
                                     "replication": {"seeds": 0}}))
    proc = run_snakemake(alone, "results/tuning/thresholds.json", "--configfile",
                         str(TEST_CFG[1]), str(extra))
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("tuning/thresholds.json", "design/gyro.json", "data/tune.parquet"):
        assert (one / name).read_bytes() == (alone / "results" / name).read_bytes(), name

    rows = tsv.read(work / "results" / "tables" / "replication.tsv")
    dets = [d["name"] for d in cfg["design"]["detectors"]]
    cells = len(cfg["campaign"]["fault_times"])
    for s in seeds:
        for d in dets:
            mine = [r for r in rows if r["seed"] == str(s) and r["detector"] == d]
            faults = [f for f in cfg["campaign"]["faults"]
                      if f in next(x["faults"] for x in cfg["design"]["detectors"]
                                   if x["name"] == d)]
            assert sum(r["cell"] == "campaign" for r in mine) == len(faults) * cells
            (unseen,) = [r for r in mine if r["cell"] == "unseen"]
            assert unseen["fault_free_runs"] == str(cfg["replication"]["unseen_runs"])
    # The unseen plants' false alarms are the judged runs' own, counted.
    judged = pq.read_table(next((work / "results" / "replication" / "unseen").glob(
        "*.parquet"))).to_pylist()
    for r in (r for r in rows if r["cell"] == "unseen"):
        mine = [j for j in judged if j["seed"] == int(r["seed"]) and j["detector"] == r["detector"]]
        assert float(r["false_alarm_rate"]) == pytest.approx(
            sum(j["false_alarm"] for j in mine) / len(mine), abs=5e-4)
    assert "Replication" in (work / "results" / "tables" / "replication.md").read_text()


def test_a_replication_table_of_mismatched_inputs_is_refused(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mexfdi", "replication", "--seeds", "1", "2", "--headline",
         str(tmp_path / "seed1" / "results" / "tables" / "gyro_headline.tsv"), "--unseen",
         str(tmp_path / "u.parquet"), "--unseen-runs", "4", "--out-dir", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert not (tmp_path / "replication.tsv").exists()
