"""Recordings of campaign runs under the headline settings, against the campaign's own
outcome files: any run on demand (the library, the CLI and the Snakemake wildcard target),
the notable runs and their index, the events within the data, and one recording opened with
the installed ``rerun``."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from mexfdi import cli, config
from mexfdi.campaign.outcomes import read_outcomes
from mexfdi.campaign.shards import shards
from mexfdi.config import Study
from mexfdi.detection.judging import _outcome
from mexfdi.files import recording as rf
from mexfdi.files.thresholds import read_thresholds, settings
from mexfdi.stages import recordings as rec

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.workflow
#: The outcome columns a recording must carry exactly as the campaign's row.
COMPARED = ("false_alarm", "detected", "detection_time", "decided_fault", "correct_isolation",
            "isolation_time", "failure_criterion", "failure_time", "n_valid", "dormant")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


@pytest.fixture(scope="module")
def campaign(study: Path) -> dict:
    """The finished test study's config, detectors, thresholds and headline outcome rows."""
    res = study / "results"
    cfg = config.load(res / "config.json")
    doc = read_thresholds(res / "tuning" / "thresholds.json")
    headline = {d: e["headline"]["setting"] for d, e in doc.items()}
    rows = read_outcomes([res / "campaign" / f"{s.id}.parquet" for s in shards(cfg)], cfg, doc)
    by_run = {}
    for r in rows:
        if headline[r["detector"]] == r["setting"]:
            by_run[rec.RunId.of_row(r).name, r["detector"]] = r
    dets = [str(res / "design" / f"{d['name']}.json") for d in cfg["design"]["detectors"]]
    return {"cfg": cfg, "res": res, "headline": headline, "rows": rows, "by_run": by_run,
            "detectors": dets, "thresholds": str(res / "tuning" / "thresholds.json")}


def _properties(path: Path) -> dict[str, dict[str, str]]:
    """Recording properties by group, read back from the file."""
    out: dict[str, dict[str, str]] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.entity_path.startswith("/__properties/"):
            continue
        group = chunk.entity_path.rsplit("/", 1)[1]
        for name, values in chunk.to_record_batch().to_pydict().items():
            if name.startswith("rerun."):
                continue
            out.setdefault(group, {})[name.split(":")[-1]] = values[0][0]
    return out


def _events(path: Path) -> list[tuple[float, str]]:
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/events":
            d = chunk.to_record_batch().to_pydict()
            return [(t.total_seconds(), x[0]) for t, x in zip(d["time"], d["TextLog:text"],
                                                                strict=True)]
    return []


def test_every_run_recorded_is_the_campaigns_outcome(campaign: dict) -> None:
    """Every run of the test campaign recorded from the config, seed and thresholds alone:
    each detector's row equals the campaign's shard row under its headline setting, and a
    fault test's per-sample decisions end on the campaign's decided fault."""
    cfg = campaign["cfg"]
    st = Study.of(cfg)
    heads = rec.Headlines.read(campaign["detectors"], campaign["thresholds"])
    runs = sorted({rec.RunId.of_row(r) for r in campaign["rows"]}, key=lambda r: r.name)
    assert len(runs) == cfg["campaign"]["fault_free_runs"] + (
        len(cfg["campaign"]["faults"]) * len(cfg["campaign"]["fault_times"])
        * cfg["campaign"]["runs"])
    compared = 0
    for done in rec.record_runs(st, heads, runs):
        for panel in done.recording.headline:
            row = done.rows[panel.detector]
            theirs = campaign["by_run"].get((done.run.name, panel.detector))
            if not row["judged"]:
                assert theirs is None
                continue
            for col in COMPARED:
                assert _same(row[col], theirs[col]), (done.run.name, panel.detector, col)
            assert panel.setting == campaign["headline"][panel.detector]
            named = panel.diagnosis[panel.diagnosis >= 0]
            last = panel.faults[named[-1]] if named.size else "None"
            assert last == theirs["decided_fault"], (done.run.name, panel.detector)
            # The line at 1 is the threshold: the first alarm is where the ratio crosses it.
            crossed = (panel.ratio > 1.0).any(axis=1)
            if theirs["detected"] or theirs["false_alarm"]:
                assert crossed.any()
            compared += 1
        t_end = float(done.recording.time[-1])
        assert all(e.time_s <= t_end + 1e-9 for e in done.recording.events)
    assert compared >= len(runs)


def test_run_on_demand_by_cli_and_its_file(campaign: dict, tmp_path: Path) -> None:
    """``mexfdi recording-run``: the file's outcome properties and event times are the
    campaign's for that run; a run outside the campaign is a one-line error."""
    name = "Thruster2Open_100_run1"
    out = tmp_path / f"{name}.rrd"
    args = ["recording-run", "--config", str(campaign["res"] / "config.json"),
            "--thresholds", campaign["thresholds"], "--detectors", *campaign["detectors"]]
    assert cli.main([*args, "--run", name, "--out", str(out)]) == 0
    theirs = campaign["by_run"][name, "thruster"]
    props = _properties(out)
    assert props["mexfdi"]["name"] == name
    mine = props["outcome_thruster"]
    assert mine["decided_fault"] == theirs["decided_fault"]
    assert mine["detected"] == str(theirs["detected"])
    for col in ("detection_time", "isolation_time"):
        assert _same(float(mine[col]), theirs[col])
    events = _events(out)
    onset = float(theirs["fault_time"])
    text = dict((x, t) for t, x in events)
    assert text[f"fault onset: {theirs['fault_case']}"] == pytest.approx(onset)
    hit = [t for t, x in events if x.startswith("thruster") and "detected" in x]
    assert hit == [pytest.approx(onset + theirs["detection_time"])]
    for bad in ("Thruster2Open_77_run0", "Thruster2Open_100_run99", "Nope_0_run0",
                "FaultFree_50_run0"):
        assert cli.main([*args, "--run", bad, "--out", str(tmp_path / "x.rrd")]) == 2
    assert not (tmp_path / "x.rrd").exists()


def test_wildcard_target_and_notable_index(
    study: Path, campaign: dict, tmp_path: Path,
    run_snakemake: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    """``results/rerun/{fault_case}_{fault_time}_run{k}.rrd`` on a finished study records
    that run alone; the study's notable folder lists exactly the runs its headline rows got
    wrong (the test study's: none, which the index says)."""
    work = tmp_path / "study"
    shutil.copytree(study, work, symlinks=True)
    target = "results/rerun/Gyro1Null_50_run1.rrd"
    proc = run_snakemake(work, target, "--configfile", str(ROOT / "config" / "test.yaml"),
                         "--rerun-triggers", "mtime")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(r"\brecording_run\b", proc.stderr)
    assert not re.search(r"\bcampaign_batch|\bthresholds_detector\b", proc.stderr)
    mine = _properties(work / target)["outcome_gyro"]
    theirs = campaign["by_run"]["Gyro1Null_50_run1", "gyro"]
    assert mine["decided_fault"] == theirs["decided_fault"]
    assert _same(float(mine["isolation_time"]), theirs["isolation_time"])

    notable = rec.notable_runs(campaign["rows"], campaign["headline"])
    folder = study / "results" / "rerun" / "notable"
    index = (folder / "notable.md").read_text()
    assert sorted(p.stem for p in folder.glob("*.rrd")) == sorted(n.run.name for n in notable)
    if not notable:
        assert "None: the headline settings raised no false alarm" in index
    for n in notable:
        assert f"`{n.run.name}`" in index


def test_notable_runs_of_another_setting_recorded(campaign: dict, tmp_path: Path) -> None:
    """Under the thruster's tuned σ band (false alarms in the test campaign), the notable
    runs are its false alarms, misses and wrong isolations, each recorded with the
    campaign's outcome; the index gives each with its reason."""
    headline = dict(campaign["headline"], thruster="tuned_sigma")
    notable = rec.notable_runs(campaign["rows"], headline)
    want = [r for r in campaign["rows"] if r["detector"] == "thruster"
            and r["setting"] == "tuned_sigma"
            and ((r["fault_case"] == "None" and r["false_alarm"])
                 or (r["fault_case"] != "None" and not r["correct_isolation"]))]
    assert want, "the test campaign's tuned σ band raises false alarms"
    assert {rec.RunId.of_row(r) for r in want} <= {n.run for n in notable}
    index = rec.notable_index(notable, headline)
    for n in notable:
        assert f"[{n.run.name}.rrd]({n.run.name}.rrd)" in index
    fa = next(n for n in notable if n.run.case == rec.FAULT_FREE)
    assert any("thruster (tuned_sigma): false alarm" in x for x in fa.reasons)
    # Recorded with the band as the headline: a channel setting's path.
    st = Study.of(campaign["cfg"])
    heads = rec.Headlines.read(campaign["detectors"], campaign["thresholds"])
    every = read_thresholds(campaign["thresholds"])
    band = rec.Headlines(heads.detectors, headline, {
        d.name: {headline[d.name]: settings(every[d.name])[headline[d.name]],
                 heads.band: heads.settings[d.name][heads.band]} for d in heads.detectors},
        heads.band)
    (done,) = rec.record_runs(st, band, [fa.run])
    row = next(r for r in want if rec.RunId.of_row(r) == fa.run)
    for col in COMPARED:
        assert _same(done.rows["thruster"][col], row[col]), col
    assert any("thruster (tuned_sigma): false alarm" in e.text for e in done.recording.events)
    assert rec.notable_index([], headline).count("None:") == 1


def test_isolation_past_the_data_is_marked_at_its_last_sample() -> None:
    """The campaign's isolation time counts from the sample after the last one whose
    decision is not the fault: a run whose last valid sample names no fault (it no longer
    alarms) while its last named decision is the fault is isolated one sample past the
    data. The event stays within the data (before: logged at onset + that time, 130.3 s
    where Thruster2Closed's data end at 130.2 s)."""
    ts, n, onset = 0.1, 1303, 500
    decisions = np.full((1, n), -1, dtype=np.int64)
    decisions[0, 600:1302] = 1  # the fault, until the last sample names none
    alarms = np.zeros((1, n, 2), dtype=bool)
    alarms[0, 600:1302, 1] = True
    o = _outcome(alarms, decisions, np.ones((1, n), bool), onset, 1, ts)
    t_end = (n - 1) * ts
    assert onset * ts + o.isolation_time[0] > t_end  # the campaign's number, kept
    row = {"false_alarm": bool(o.false_alarm[0]), "detected": bool(o.detected[0]),
           "detection_time": float(o.detection_time[0]), "decided_fault": "Thruster2Closed",
           "isolation_time": float(o.isolation_time[0]), "fault_case": "Thruster2Closed"}
    events = rec.fdi_events("thruster", "fault_cusum", row, int(o.first_alarm[0]),
                            decisions[0], onset, ts, t_end)
    assert events and all(e.time_s <= t_end + 1e-9 for e in events)
    iso = next(e for e in events if e.kind == "isolation")
    assert iso.time_s == pytest.approx(t_end)
    assert f"{o.isolation_time[0]:.1f} s after the onset" in iso.text
    # A recording refuses an event after its data.
    with pytest.raises(ValueError, match="outside the data"):
        rf.Recording("x", np.arange(3) * ts, (), (), (), np.zeros((3, 4)), np.zeros((3, 8)),
                     None, (rf.Event(0.3, "late"),))  # type: ignore[arg-type]


@pytest.mark.skipif(shutil.which("rerun") is None,
                    reason="the rerun CLI is not on PATH (pip install rerun-sdk)")
def test_recording_opened_with_the_installed_rerun(study: Path) -> None:
    """One recording of the study through the installed ``rerun``: ``rrd verify`` passes,
    ``rrd print`` lists the headline, residual, telemetry, marker and event entities, and
    the blueprint read back opens every time series view on the whole run with the ratio's
    range over its threshold 1 and no empty container."""
    path = study / "results" / "rerun" / "Thruster2Open.rrd"
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    ok = subprocess.run(["rerun", "rrd", "verify", str(path)], capture_output=True, text=True,
                        env=env, timeout=120)
    assert ok.returncode == 0, ok.stderr[-2000:]
    printed = subprocess.run(["rerun", "rrd", "print", str(path)], capture_output=True,
                             text=True, env=env, timeout=120)
    assert printed.returncode == 0, printed.stderr[-2000:]
    entities = set(re.findall(r" - (/[^\s]+) - ", printed.stdout))
    for det in ("thruster", "gyro"):
        for leaf in ("ratio", "ratio/threshold", "statistic", "statistic/threshold",
                     "diagnosis"):
            assert f"/fdi/{det}/{leaf}" in entities, (det, leaf)
        assert f"/residuals/{det}/selected" in entities
    assert {"/events", "/markers/onset", "/fdi/thruster/ratio/events/detection",
            "/telemetry/gyro", "/world/spacecraft"} <= entities

    reader = RrdReader(path)
    t_end = None
    for chunk in reader.stream():
        times = chunk.to_record_batch().to_pydict().get("time")
        if chunk.entity_path == "/telemetry/gyro" and times:
            t_end = max(t.total_seconds() for t in times)
    found: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        b = chunk.to_record_batch()
        for name in b.schema.names:
            if ":" in name:
                found.setdefault(name, {})[chunk.entity_path] = b.column(name).to_pylist()[-1]
    kinds = found["ViewBlueprint:class_identifier"]
    series = {e for e, k in kinds.items() if k == ["TimeSeries"]}
    ranges = {e.rsplit("/", 1)[0]: v for e, v in found["VisibleTimeRanges:ranges"].items()}
    axes = {e.rsplit("/", 1)[0]: v for e, v in found["TimeAxis:view_range"].items()}
    whole = {"start": 0, "end": round(t_end * 1e9)}
    assert series and set(ranges) == series == set(axes)
    for view in series:
        assert ranges[view] == [{"timeline": rf.TIMELINE, "range": whole}], view
        assert axes[view] == [whole], view
    origins = found["ViewBlueprint:space_origin"]
    ratio_views = [e for e in series if origins[e][0].endswith("/ratio")]
    assert len(ratio_views) == 2
    y = {e.rsplit("/", 1)[0]: v for e, v in found["ScalarAxis:range"].items()}
    for view in ratio_views:
        lo, hi = y[view][0]
        assert lo < 1.0 < hi <= rf.RATIO_CAP * 1.1
    assert all(c for c in found["ContainerBlueprint:contents"].values())
