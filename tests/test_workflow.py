"""End-to-end: the Snakemake workflow on config/test.yaml, in a scratch directory."""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import yaml
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet

from mexfdi import cli, config, signals, tsv
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import Study
from mexfdi.detection.detector import Detector
from mexfdi.files import checksums, lecture
from mexfdi.files import telemetry as telemetry_files
from mexfdi.ident import StateSpaceModel
from mexfdi.stages.design import SIGNATURE_COLUMNS
from mexfdi.stages.thresholds import choose

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.workflow


def test_datasets_written_and_equal_to_direct_simulation(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    st = Study.of(cfg)
    for scenario in ("ident", "valid", "tune"):
        pq = telemetry_files.read(study / "results" / "data" / f"{scenario}.parquet")
        mc = telemetry_files.read(study / "results" / "data" / f"{scenario}.mcap")
        assert pq.equals(mc)
        assert pq.metadata["config_hash"] == config.config_hash(cfg)
        assert pq.metadata["scenario"] == scenario
        # The workflow's files hold exactly what the library computes from the same config.
        direct = simulate_scenario(st, scenario)
        assert np.array_equal(pq.data, direct.data, equal_nan=True)
        assert pq.runs == cfg["scenarios"][scenario]["runs"]
    for log in ("ident", "valid", "tune"):
        assert (study / "results" / "logs" / "datasets" / f"{log}.log").stat().st_size > 0
        assert (study / "results" / "benchmarks" / "datasets" / f"{log}.tsv").exists()


def test_models_tables_and_files(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    res = study / "results"
    with open(res / "ident" / "vaf_table.tsv") as f:
        table = list(csv.DictReader(f, delimiter="\t"))
    with open(res / "ident" / "order_sweep.tsv") as f:
        sweep = list(csv.DictReader(f, delimiter="\t"))
    lecture_cols = list(tsv.read(lecture.LECTURE_DIR / "vaf_order_selection.tsv")[0])
    assert list(table[0])[: len(lecture_cols)] == lecture_cols
    names = [m["name"] for m in cfg["ident"]["models"]]
    assert [r["model"] for r in table] == names
    for r in table:
        rows = [s for s in sweep if s["model"] == r["model"]]
        chosen = [s for s in rows if s["selected"] == "1"]
        assert len(chosen) == 1 and chosen[0]["order"] == r["order"]
        # The selection rule: the smallest order within the tolerance of the best PPCRE.
        best = max(float(s["ppcre_valid_pct"]) for s in rows)
        ok = [
            int(s["order"])
            for s in rows
            if float(s["ppcre_valid_pct"]) >= best - cfg["ident"]["tolerance_pct"]
        ]
        assert int(r["order"]) == min(ok)
        model = StateSpaceModel.load(res / "models" / f"{r['model']}.npz")
        assert model.n_states == int(r["order"]) or model.meta["method"] in ("arx", "eiv")
        assert model.meta["outputs"] == signals.columns(
            next(m for m in cfg["ident"]["models"] if m["name"] == r["model"])["outputs"]
        )
        sys_ = model.to_statespace()
        assert sys_.dt == cfg["ts"]
        assert np.all(np.abs(np.linalg.eigvals(model.A - model.H @ model.C)) < 1.0)
        for plot in ("vaf", "sv"):
            assert (res / "ident" / f"{r['model']}_{plot}.png").stat().st_size > 1000


def test_design_detectors_and_signatures(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    res = study / "results" / "design"
    rows = tsv.read(res / "signatures.tsv")
    assert tuple(rows[0]) == SIGNATURE_COLUMNS
    for spec in cfg["design"]["detectors"]:
        det = Detector.load(res / f"{spec['name']}.json")
        assert det.faults == tuple(spec["faults"])
        simulated = [r for r in rows
                     if r["detector"] == spec["name"] and r["source"] == "simulated"]
        assert list(dict.fromkeys(r["fault_case"] for r in simulated)) == spec["faults"]
        # The chosen residuals' signature is the simulated signature's columns in the table.
        for j, name in enumerate(det.residual_names):
            col = {r["fault_case"]: int(r["responds"]) for r in simulated if r["residual"] == name}
            assert [col[f] for f in det.faults] == det.signature[:, j].tolist()
        assert det.bank.observers
    text = (res / "isolability.md").read_text()
    assert all(f"`{d['name']}`" in text for d in cfg["design"]["detectors"])


def test_thresholds_is_the_merge_of_one_part_per_detector(study: Path, tmp_path: Path) -> None:
    res = study / "results" / "tuning"
    doc = json.loads((res / "thresholds.json").read_text())
    parts = sorted(res.glob("*_thresholds.json"))
    assert {p.name for p in parts} == {f"{d}_thresholds.json" for d in doc}
    for p in parts:
        (det, entry), = json.loads(p.read_text()).items()
        assert doc[det] == entry
    # A detector in two parts is an error naming it, and nothing is written.
    out = tmp_path / "thresholds.json"
    assert cli.main(["merge-thresholds", "--parts", str(parts[0]), str(parts[0]),
                     "--out", str(out)]) == 2
    assert not out.exists()


def test_thresholds_tuned_on_held_out_runs(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    res = study / "results" / "tuning"
    doc = json.loads((res / "thresholds.json").read_text())
    for spec in cfg["design"]["detectors"]:
        entry = doc[spec["name"]]
        for kind in ("sigma", "th"):
            with open(res / f"{spec['name']}_{kind}_tradeoff.tsv") as f:
                rows = [
                    {k: float(v) for k, v in r.items()} for r in csv.DictReader(f, delimiter="\t")
                ]
            tuned = entry["tuned"][kind]
            assert tuned["parameter"] == choose(rows, cfg["tuning"]["false_alarm_target"])
            # Bands nest as the parameter grows, so alarms can only disappear: the false-alarm
            # rate cannot rise and the missed-fault rate cannot fall.
            fa = [r["false_alarm_rate"] for r in rows]
            miss = [r["missed_fault_rate"] for r in rows]
            assert all(a >= b for a, b in itertools.pairwise(fa))
            assert all(a <= b for a, b in itertools.pairwise(miss))
            assert set(tuned["validation"]) >= {"false_alarm_rate", "missed_fault_rate"}
            assert (res / f"{spec['name']}_{kind}.png").stat().st_size > 1000
        assert entry["tuned"]["th"]["text"].startswith("Maximum threshold is")
        assert entry["tuned"]["sigma"]["text"].startswith("Standard deviation parameter")
        fixed = cfg["tuning"]["fixed"][spec["name"]]
        assert {f"sigma{p:g}" for p in fixed["sigma"]} <= set(entry["settings"])


def _table(path: Path, drop: tuple[str, ...] = ()) -> list[list[str]]:
    with open(path) as f:
        rows = list(csv.reader(f, delimiter="\t"))
    keep = [i for i, c in enumerate(rows[0]) if c not in drop]
    return [[r[i] for i in keep] for r in rows]


def test_tables_have_the_lectures_ids_columns_and_row_order(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    out = study / "results" / "tables"
    for spec in lecture.manifest():
        theirs = lecture.rows(spec)
        rows = _table(out / f"{spec.id}.tsv")
        # The lecture's columns first, but its CPU time (in timing/cpu_time.tsv).
        want = [c for c in theirs[0] if c != "mean_cpu_time_s"]
        assert rows[0][: len(want)] == want
        faults = next(d["faults"] for d in cfg["design"]["detectors"] if d["name"] == spec.detector)
        cells = [(f, t) for f in cfg["campaign"]["faults"] if f in faults
                 for t in cfg["campaign"]["fault_times"]]
        ours = [(r[0], float(r[1])) for r in rows[1:]]
        assert sorted(ours) == sorted(cells)
        # Rows the lecture has come first, in the lecture's order.
        lect = [(r["fault_case"], float(r["fault_time"])) for r in theirs]
        shared = [c for c in ours if c in lect]
        assert ours[: len(shared)] == shared == [c for c in lect if c in ours]
        for ext in ("md", "tex"):
            assert (out / f"{spec.id}.{ext}").stat().st_size > 0
        assert "ours / lecture" in (out / f"{spec.id}_vs_lecture.md").read_text()
        if spec.kind == "monte_carlo":
            assert "timing/cpu_time.md" in (out / f"{spec.id}.md").read_text()
            for r in rows[1:]:
                assert int(r[rows[0].index("monte_carlo_runs")]) == cfg["campaign"]["runs"]


def test_tables_without_the_lectures(
    study: Path, tmp_path: Path, run_snakemake: Callable
) -> None:
    # tables.lecture: false, the detectors renamed: the tables stage writes ours only, from
    # the study's outcomes, and the dry run expects exactly those files.
    from mexfdi import cli

    cfg = config.load(study / "results" / "config.json")
    cfg["tables"] = {"lecture": False}
    src = tmp_path / "config.json"
    src.write_text(json.dumps(cfg))
    out = tmp_path / "tables"
    outcomes = sorted(str(p) for p in (study / "results" / "campaign").glob("*.parquet"))
    timing = ["--timing", *sorted(str(p) for p in
                                  (study / "results" / "timing" / "campaign").glob("*.parquet")),
              "--timing-dir", str(tmp_path / "timing")]
    status = cli.main(["tables", "--config", str(src), "--outcomes", *outcomes, "--thresholds",
                       str(study / "results" / "tuning" / "thresholds.json"),
                       "--out-dir", str(out), *timing])
    assert status == 0
    written = {p.name for p in out.iterdir()}
    assert not any(f"{spec.id}.tsv" in written for spec in lecture.manifest())
    assert not any(name.endswith("_vs_lecture.md") for name in written)
    ours = {f"{d['name']}_{s}.tsv" for d in cfg["design"]["detectors"]
            for s in lecture.our_settings(d["faults"])}
    assert ours | {"failures.tsv"} <= written
    for d in cfg["design"]["detectors"]:
        assert (out / f"{d['name']}_headline.md").read_text() == (
            study / "results" / "tables" / f"{d['name']}_headline.md"
        ).read_text()
    # Without the lecture's tables, their fixed settings need not be in the thresholds file.
    doc = json.loads((study / "results" / "tuning" / "thresholds.json").read_text())
    ours = {*lecture.our_settings(["Thruster2Open"]),
            doc["thruster"]["headline"]["setting"], doc["gyro"]["headline"]["setting"]}
    for entry in doc.values():
        entry["settings"] = {k: v for k, v in entry["settings"].items() if k in ours}
    lean = tmp_path / "thresholds.json"
    lean.write_text(json.dumps(doc))
    shards = tmp_path / "campaign"
    shards.mkdir()
    for p in outcomes:  # the campaign such a thresholds file gives: ours only
        t = pq.read_table(p)
        keep = pc.is_in(t["setting"], value_set=pa.array(sorted(ours)))
        pq.write_table(t.filter(keep), shards / Path(p).name, write_page_checksum=True)
    assert cli.main(["tables", "--config", str(src), "--outcomes",
                     *sorted(str(p) for p in shards.iterdir()), "--thresholds", str(lean),
                     "--out-dir", str(tmp_path / "lean"), *timing]) == 0
    off = tmp_path / "off.yaml"
    off.write_text("tables: {lecture: false}\n")
    proc = run_snakemake(tmp_path, "-n", "--configfile", str(ROOT / "config" / "test.yaml"),
                      str(off))
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = proc.stdout + proc.stderr
    assert "_vs_lecture.md" not in text and "thruster_headline.md" in text


def test_cpu_time_table_beside_the_lectures(study: Path) -> None:
    cfg = config.load(study / "results" / "config.json")
    timing = study / "results" / "timing"
    rows = tsv.read(timing / "cpu_time.tsv")
    cells = {(d["name"], f, float(t)) for d in cfg["design"]["detectors"] for f in d["faults"]
             if f in cfg["campaign"]["faults"] for t in cfg["campaign"]["fault_times"]}
    assert {(r["detector"], r["fault_case"], float(r["fault_time"])) for r in rows} == cells
    assert all(float(r["mean_cpu_time_s"]) > 0 for r in rows)
    text = (timing / "cpu_time.md").read_text()
    assert "The Monte Carlo simulation took:" in text and "lecture 21 / 22 / 25 / 26" in text


def test_tables_reproducible_across_shards_and_jobs(
    study: Path, cluster_config_study: Path
) -> None:
    # The cluster config's shards (a cell each instead of a run each) and jobs (one shard
    # each instead of fifteen): the same tables.
    assert len(list((cluster_config_study / "results" / "campaign").glob("*.parquet"))) < len(
        list((study / "results" / "campaign").glob("*.parquet"))
    )
    # Every table, its Markdown and LaTeX included, to the byte (the measured CPU and wall
    # times are in timing/, not in the tables).
    assert _tables(study) == _tables(cluster_config_study)


def test_cluster_executor_gives_the_local_tables(
    study: Path, tmp_path: Path, subprocess_env: dict[str, str]
) -> None:
    if os.environ.get("MEXFDI_REQUIRE_SLURM") == "1":
        pytest.skip("a SLURM cluster is up (MEXFDI_REQUIRE_SLURM=1): tests/test_slurm.py runs "
                    "the study through a real scheduler instead of this stand-in")
    # The profile names its submit script relative to the project root, where users run it;
    # with another working directory the script is given by its full path.
    profile = ROOT / "workflow" / "profiles" / "local-cluster"
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(tmp_path),
        "--profile", str(profile),
        "--cluster-generic-submit-cmd", f"bash {profile / 'submit.sh'}",
        "--configfile", str(ROOT / "config" / "test.yaml"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=subprocess_env, timeout=900,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    submitted = (tmp_path / ".snakemake" / "local-cluster-jobs.log").read_text().splitlines()
    assert len(submitted) >= len(list((tmp_path / "results" / "campaign").glob("*.parquet")))
    assert _tables(study) == _tables(tmp_path)


def _tables(work: Path) -> dict[str, str]:
    """The checksums of every table file of a study."""
    got = {k: v for k, v in checksums.digest(work / "results").items()
           if k.startswith("tables/")}
    assert len(got) > 40
    return got


def test_bad_config_stops_the_workflow_and_writes_nothing(
    tmp_path: Path, run_snakemake: Callable
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"campaign": {"faults": ["Thruster9Stuck"]}}))
    proc = run_snakemake(tmp_path, "datasets", "--configfile", str(bad))
    assert proc.returncode != 0
    assert "campaign.faults" in proc.stderr and "Thruster9Stuck" in proc.stderr
    assert not (tmp_path / "results").exists()


def test_bad_ts_names_key_and_value(tmp_path: Path, run_snakemake: Callable) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("ts: -0.1\n")
    proc = run_snakemake(tmp_path, "datasets", "--configfile", str(bad))
    assert proc.returncode != 0
    assert "ts" in proc.stderr and "-0.1" in proc.stderr
    assert not (tmp_path / "results").exists()


def test_cli_help_lists_the_stages() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mexfdi", "--help"], capture_output=True, text=True, check=True
    )
    assert "datasets" in proc.stdout and "config" in proc.stdout


def test_conda_env_mirrors_the_dependencies() -> None:
    # Every rule's conda: environment holds pyproject.toml's dependencies (conda-forge's names
    # where they differ), each pinned inside pyproject's bounds (tests/test_lock.py checks that
    # the pins are requirements.lock's), and not the project, which the jobs import from the
    # workflow's tree.
    conda_names = {"control": "python-control", "matplotlib": "matplotlib-base",
                   "snakemake": "snakemake-minimal"}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    want = {"python": SpecifierSet(project["requires-python"])}
    for dep in project["dependencies"]:
        req = Requirement(dep)
        want[conda_names.get(req.name, req.name)] = req.specifier
    env = yaml.safe_load((ROOT / "envs" / "mexfdi.yaml").read_text())["dependencies"]
    pip = next(d["pip"] for d in env if isinstance(d, dict))
    pinned = dict(re.fullmatch(r"([\w.-]+)==?([\w.]+)", d).groups()
                  for d in [*env, *pip] if isinstance(d, str) and d != "pip")
    assert pinned.keys() == want.keys()
    for name, version in pinned.items():
        assert want[name].contains(version, prereleases=True), (name, version, str(want[name]))
