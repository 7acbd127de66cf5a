"""``detect`` on logs, against the campaign's own outcomes: every fault case, fault time and
run of the test study exported to MCAP (:func:`mexfdi.stages.detect.export_run`) and judged
gives the campaign's decision, detection and isolation times; a study whose datasets are
files the simulator wrote gives the simulated study's models and thresholds byte for byte."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from mexfdi import config, tsv
from mexfdi.stages.detect import detect_log, export_run, headlines

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.workflow
COMPARED = ("decided_fault", "detected", "false_alarm", "detection_time", "isolation_time",
            "correct_isolation", "diagnosis")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_round_trip_gives_the_campaigns_outcome_for_every_run(study: Path, tmp_path: Path) -> None:
    res = study / "results"
    st = config.study(res / "config.json")
    judged = headlines(sorted(map(str, (res / "design").glob("*[!k].json"))),
                       res / "tuning" / "thresholds.json")
    heads = {j.detector.name: j.setting for j in judged}
    compared = 0
    for shard in sorted((res / "campaign").glob("*.parquet")):
        rows = [r for r in pq.read_table(shard).to_pylist() if heads[r["detector"]] == r["setting"]]
        for run in sorted({r["run"] for r in rows}):
            fault = None if rows[0]["fault_case"] == "None" else rows[0]["fault_case"]
            onset = None if fault is None else rows[0]["fault_time"]
            log = tmp_path / f"{shard.stem}_run{run}.mcap"
            export_run(st, fault, onset, run, log)
            got = detect_log(st, judged, log, fault=fault, onset_s=onset).rows
            for want in (r for r in rows if r["run"] == run):
                mine = got[want["detector"]][0]
                diff = {c: (mine[c], want[c]) for c in COMPARED if not _same(mine[c], want[c])}
                assert not diff, (shard.stem, run, want["detector"], diff)
                compared += 1
    cfg = config.load(res / "config.json")
    # Every run of every fault case at every fault time under each detector of its fault,
    # and every fault-free run under each detector.
    c = cfg["campaign"]
    covering = sum(f in j.detector.faults for f in c["faults"] for j in judged)
    assert compared == (covering * len(c["fault_times"]) * c["runs"]
                        + c["fault_free_runs"] * len(judged))


def test_detect_cli_writes_events_and_exit_status_says_alarm(
    study: Path, tmp_path: Path, subprocess_env: dict[str, str],
) -> None:
    res = study / "results"
    st = config.study(res / "config.json")
    export_run(st, "Thruster2Open", 50.0, 0, tmp_path / "faulty.mcap", tell=False)
    export_run(st, None, None, 0, tmp_path / "quiet.parquet")

    def detect(log: Path, *extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "mexfdi", "detect", "--config", str(res / "config.json"),
             "--thresholds", str(res / "tuning" / "thresholds.json"), "--detectors",
             str(res / "design" / "thruster.json"), str(res / "design" / "gyro.json"),
             "--telemetry", str(log), "--out-dir", str(tmp_path / "detect"), *extra],
            capture_output=True, text=True, env=subprocess_env, timeout=300)

    proc = detect(tmp_path / "faulty.mcap", "--fail-on-alarm")
    assert proc.returncode == 1, proc.stderr
    out = tmp_path / "detect" / "faulty"
    events = tsv.read(out / "events.tsv")
    assert events and events[0]["detector"] == "thruster"
    assert events[0]["decision"] == "Thruster2Open"
    assert float(events[0]["start_s"]) >= 50.0 and float(events[0]["peak_ratio"]) > 1.0
    assert (out / "recording.rrd").stat().st_size > 0
    assert "thruster (fault_cusum) | yes | Thruster2Open" in (out / "summary.md").read_text()
    assert detect(tmp_path / "faulty.mcap").returncode == 0
    assert detect(tmp_path / "quiet.parquet", "--fail-on-alarm").returncode == 0
    assert tsv.read(tmp_path / "detect" / "quiet" / "events.tsv") == []
    bad = detect(tmp_path / "quiet.parquet", "--fault", "Thruster2Open")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "the fault ('Thruster2Open') and its onset (None) go together" in bad.stderr


def test_decisions_are_causal(study: Path, tmp_path: Path) -> None:
    # The log cut right after its first alarm episode began gives the same start: nothing
    # after a sample changes the decision at it.
    res = study / "results"
    st = config.study(res / "config.json")
    judged = headlines([res / "design" / "thruster.json", res / "design" / "gyro.json"],
                       res / "tuning" / "thresholds.json")
    tel = export_run(st, "Gyro1Null", 50.0, 0, tmp_path / "whole.parquet")
    first = detect_log(st, judged, tmp_path / "whole.parquet").episodes[0]
    k = round(first.start_s / st.ts) + 5
    cut = type(tel)(tel.time[:k], tel.data[:, :k], tel.n_valid * 0 + k, tel.metadata)
    from mexfdi.files import telemetry as telemetry_files

    telemetry_files.write(tmp_path / "cut.parquet", cut)
    again = detect_log(st, judged, tmp_path / "cut.parquet").episodes[0]
    assert (again.detector, again.start_s, again.decision) == (
        first.detector, first.start_s, first.decision)


def test_study_from_the_simulators_files_gives_the_same_models_and_thresholds(
    study: Path, tmp_path: Path, run_snakemake: Callable,
) -> None:
    data = study / "results" / "data"
    files = tmp_path / "files.yaml"
    files.write_text(yaml.safe_dump({"datasets": {"source": "files", "files": {
        "ident": str(data / "ident.mcap"), "valid": str(data / "valid.parquet"),
        "tune": str(data / "tune.mcap")}}}))
    work = tmp_path / "work"
    proc = run_snakemake(work, "--configfile", str(ROOT / "config" / "test.yaml"), str(files),
                         "--", "models", "thresholds", "results/provenance.json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    compared = 0
    for pattern in ("models/*.npz", "ident/sweep/*.tsv", "ident/*.tsv", "design/*.npz",
                    "design/*.json", "design/*.tsv", "design/*.md", "tuning/*.json",
                    "tuning/*.tsv"):
        for ours in sorted((study / "results").glob(pattern)):
            theirs = work / "results" / ours.relative_to(study / "results")
            assert theirs.read_bytes() == ours.read_bytes(), theirs
            compared += 1
    assert compared > 10
    prov = yaml.safe_load((work / "results" / "provenance.json").read_text())
    from mexfdi.lineage import sha256_file

    assert prov["inputs"]["tune"] == [{"path": "tune.mcap",
                                       "sha256": sha256_file(data / "tune.mcap")}]


def test_the_detect_target_takes_a_bare_path_and_leaves_the_study_as_it_is(
    study: Path, tmp_path: Path, run_snakemake: Callable,
) -> None:
    # `--config detect=FILE` is the short form of `detect: {telemetry: FILE}`: only the
    # detection runs, the study's jobs stay done.
    import shutil

    work = tmp_path / "study"
    shutil.copytree(study, work, symlinks=True)
    st = config.study(work / "results" / "config.json")
    export_run(st, "Thruster2Open", 50.0, 0, tmp_path / "bench.mcap", tell=False)
    before = {p: p.stat().st_mtime_ns for p in (work / "results").rglob("*") if p.is_file()}
    proc = run_snakemake(work, "detect", "--configfile", str(ROOT / "config" / "test.yaml"),
                         "--config", f"detect={tmp_path / 'bench.mcap'}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())  # the study untouched
    events = tsv.read(work / "results" / "detect" / "bench" / "events.tsv")
    assert events and events[0]["decision"] == "Thruster2Open"
