"""End-to-end: the Snakemake workflow on config/test.yaml, in a scratch directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mexfdi import config, telemetry
from mexfdi.datasets import simulate_scenario

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.workflow


def _env() -> dict[str, str]:
    # The rules call `python -m mexfdi`: put this interpreter first on PATH.
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _snakemake(workdir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(workdir),
        "-c2", *args,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("study")
    proc = _snakemake(work, "datasets", "--configfile", str(ROOT / "config" / "test.yaml"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return work


def test_datasets_written_and_equal_to_direct_simulation(study: Path) -> None:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    for scenario in ("ident", "valid", "tune"):
        pq = telemetry.read(study / "results" / "data" / f"{scenario}.parquet")
        mc = telemetry.read(study / "results" / "data" / f"{scenario}.mcap")
        assert pq.equals(mc)
        assert pq.metadata["config_hash"] == config.config_hash(cfg)
        assert pq.metadata["scenario"] == scenario
        # The workflow's files hold exactly what the library computes from the same config.
        direct = simulate_scenario(cfg, scenario)
        assert np.array_equal(pq.data, direct.data, equal_nan=True)
        assert pq.runs == cfg["scenarios"][scenario]["runs"]
    for log in ("ident", "valid", "tune"):
        assert (study / "results" / "logs" / "datasets" / f"{log}.log").stat().st_size > 0
        assert (study / "results" / "benchmarks" / "datasets" / f"{log}.tsv").exists()


def test_bad_config_stops_the_workflow_and_writes_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"campaign": {"faults": ["Thruster9Stuck"]}}))
    proc = _snakemake(tmp_path, "datasets", "--configfile", str(bad))
    assert proc.returncode != 0
    assert "campaign.faults" in proc.stderr and "Thruster9Stuck" in proc.stderr
    assert not (tmp_path / "results").exists()


def test_bad_ts_names_key_and_value(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("ts: -0.1\n")
    proc = _snakemake(tmp_path, "datasets", "--configfile", str(bad))
    assert proc.returncode != 0
    assert "ts" in proc.stderr and "-0.1" in proc.stderr
    assert not (tmp_path / "results").exists()


def test_cli_help_lists_the_stages() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mexfdi", "--help"], capture_output=True, text=True, check=True
    )
    assert "datasets" in proc.stdout and "config" in proc.stdout
