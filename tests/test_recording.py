"""Rerun recordings: written by ``mexfdi recordings``, read back with rerun's chunk reader and
compared series by series with the arrays that made them (``.rrd`` files are not
byte-reproducible, so never byte by byte)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import mexfdi.ident as mi
from mexfdi import cli, config, signals
from mexfdi.campaign.cells import simulate_cell, simulate_scenario
from mexfdi.config import Study
from mexfdi.detection import evaluation as ev
from mexfdi.detection.detector import Detector
from mexfdi.detection.judging import judge
from mexfdi.files import recording as rf
from mexfdi.residuals.bankfile import save_bank
from mexfdi.residuals.structured import dedicated_output_bank
from mexfdi.spacecraft import Spacecraft

ROOT = Path(__file__).resolve().parents[1]
N_SAMPLES = 900  # 90 s: the fault of config/test.yaml is at 50 s


def _cfg() -> dict:
    cfg = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    cfg["n_samples"] = N_SAMPLES
    cfg["campaign"]["faults"] = ["Thruster2Open"]
    cfg["campaign"]["fault_times"] = [50.0]
    # The thruster detector alone (a detector with no campaign fault would have empty tables).
    cfg["design"]["detectors"] = [d for d in cfg["design"]["detectors"] if d["name"] == "thruster"]
    cfg["tuning"]["matched"].pop("detectors", None)
    cfg["tables"] = {"lecture": False}
    config.validate(cfg)
    return cfg


def read_back(path: Path) -> dict[str, dict[str, tuple[np.ndarray, list]]]:
    """entity → component → (times in s, values per row), over all chunks, time-sorted;
    static rows get an empty time array."""
    found: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch().to_pydict()
        times = batch.get("time")
        for comp, values in batch.items():
            if comp in ("time", "rerun.controls.RowId"):
                continue
            t = [x.total_seconds() for x in times] if times is not None else []
            entry = found.setdefault(chunk.entity_path, {}).setdefault(comp, [[], []])
            entry[0].extend(t)
            entry[1].extend(values)
    out: dict[str, dict[str, tuple[np.ndarray, list]]] = {}
    for ent, comps in found.items():
        out[ent] = {}
        for comp, (t, v) in comps.items():
            order = np.argsort(t, kind="stable") if t else np.arange(len(v))
            out[ent][comp] = (np.asarray(t)[order] if t else np.zeros(0), [v[i] for i in order])
    return out


def _scalars(series: dict, entity: str) -> tuple[np.ndarray, np.ndarray]:
    t, v = series["/" + entity]["Scalars:scalars"]
    return t, np.asarray(v, dtype=np.float64)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A small thruster detector (DOS bank on an N4SID model), its σ band, and the CLI run."""
    cfg = _cfg()
    st = Study.of(cfg)
    work = tmp_path_factory.mktemp("rerun")
    ident = simulate_scenario(st, "ident")
    ident_fn = lambda u, y, order: mi.n4sid(u, y, order, block_rows=10)  # noqa: E731
    bank = dedicated_output_bank(ident_fn, ident, None, signals.GROUPS["thruster"],
                                 signals.GROUPS["gyro"][:3], 4)
    k = bank.n_components
    det = Detector("thruster", bank, ("Thruster2Open",), (0, k), np.array([[1, 1]], np.int8),
                   ("r1+", "r1−"), 50, 100)
    save_bank(bank, work / "thruster_bank.npz")
    det.save(work / "thruster.json", "thruster_bank.npz")
    free = simulate_scenario(st, "tune")
    band = ev.sigma_band(det.channels(free)[:, det.burn_in :, :k], 3.0)
    (work / "thresholds.json").write_text(
        json.dumps({"thruster": {"settings": {"tuned_sigma": band.to_dict()},
                                 "headline": {"setting": "tuned_sigma"}}})
    )
    (work / "config.json").write_text(json.dumps(cfg))
    out = work / "rerun"
    status = cli.main(["recordings", "--config", str(work / "config.json"), "--thresholds",
                       str(work / "thresholds.json"), "--detectors", str(work / "thruster.json"),
                       "--out-dir", str(out)])
    assert status == 0
    return {"cfg": cfg, "det": Detector.load(work / "thruster.json"), "band": band, "out": out}


def test_files_written(study: dict) -> None:
    names = sorted(p.name for p in study["out"].iterdir() if not p.name.startswith("."))
    assert names == ["FaultFree.rrd", "Thruster2Open.rrd", "thruster_residuals.png"]
    # each with the lineage record of the stage that wrote it
    assert sorted(p.name for p in (study["out"] / ".lineage").iterdir()) == [
        f"{n}.json" for n in names]


def test_series_equal_the_arrays_that_made_them(study: dict) -> None:
    cfg, det, band = study["cfg"], study["det"], study["band"]
    st = Study.of(cfg)
    t_fault = float(cfg["campaign"]["fault_times"][0])
    cell = simulate_cell(st, st.scenario("campaign"), "Thruster2Open", t_fault, [0])
    n = int(cell.sim.n_valid[0])
    data = cell.sim.data[0, :n]
    ch = det.channels(cell.sim.to_telemetry({}))[0, :n]
    k = det.bank.n_components
    series = read_back(study["out"] / "Thruster2Open.rrd")

    t, r = _scalars(series, "residuals/thruster/selected")
    np.testing.assert_allclose(t, cell.sim.time[:n], atol=1e-9)
    np.testing.assert_array_equal(r, ch[:, list(det.selected)])
    t, r = _scalars(series, "residuals/thruster/signed")
    assert r.shape == (n, k)
    np.testing.assert_array_equal(r, ch[:, :k])
    t, up = _scalars(series, "residuals/thruster/signed/upper")
    np.testing.assert_allclose(t, [0.0, cell.sim.time[n - 1]], atol=1e-9)
    np.testing.assert_array_equal(up, np.tile(band.upper, (2, 1)))
    _, lo = _scalars(series, "residuals/thruster/signed/lower")
    np.testing.assert_array_equal(lo, np.tile(band.lower, (2, 1)))
    _, th = _scalars(series, "residuals/thruster/selected/threshold")
    np.testing.assert_array_equal(th[0], [band.upper[0], -band.lower[0]])
    names = series["/residuals/thruster/selected"]["SeriesLines:names"][1][0]
    assert names == list(det.residual_names)
    # The headline here is the band itself: its ratio view is the selected residuals over
    # their one-sided thresholds, with the line at 1.
    t, ratio = _scalars(series, "fdi/thruster/ratio")
    np.testing.assert_allclose(t, cell.sim.time[:n], atol=1e-9)
    np.testing.assert_allclose(ratio, ch[:, list(det.selected)] / th[0], rtol=1e-12)
    _, one = _scalars(series, "fdi/thruster/ratio/threshold")
    np.testing.assert_array_equal(one, [[1.0], [1.0]])

    for group in rf.TELEMETRY_GROUPS:
        t, v = _scalars(series, f"telemetry/{group}")
        assert v.shape == (n, len(signals.GROUPS[group])), group
        np.testing.assert_array_equal(v, data[:, signals.indices(group)])
        labels = series[f"/telemetry/{group}"]["SeriesLines:names"][1][0]
        assert labels == [c.split(".", 1)[1] for c in signals.GROUPS[group]]

    # 3D: the true attitude as xyzw, the thrusters turning red when their valve is open.
    t, q = series["/world/spacecraft"]["Transform3D:quaternion"]
    q = np.asarray([row[0] for row in q])
    assert len(t) == n
    np.testing.assert_allclose(q, cell.sim.q_true[0, :n][:, [1, 2, 3, 0]], rtol=0, atol=1e-7)
    _, colors = series["/world/spacecraft/thrusters"]["Points3D:colors"]
    assert len(colors) == n and all(len(c) == 8 for c in colors)
    red = np.array([[c == rf.rgba(*rf.THRUSTER_ON) for c in row] for row in colors])
    np.testing.assert_array_equal(red, data[:, signals.indices("thruster")] > 0.5)
    sc = Spacecraft.from_config(cfg)
    _, pos = series["/world/spacecraft/thrusters"]["Points3D:positions"]
    np.testing.assert_allclose(np.asarray(pos[0]), sc.thrusters.positions, atol=1e-6)

    # Events: the onset and the detector's outcome, at their times.
    onset = round(t_fault / float(cfg["ts"]))
    o = judge(det, ch[None], band, onset, 0, float(cfg["ts"]), int(cfg["tuning"]["persistence"]))
    t_ev, texts = series["/events"]["TextLog:text"]
    texts = [x[0] for x in texts]
    assert "fault onset: Thruster2Open" in texts
    np.testing.assert_allclose(t_ev[texts.index("fault onset: Thruster2Open")], t_fault)
    if o.detected[0]:
        i = next(i for i, x in enumerate(texts) if "detected" in x)
        np.testing.assert_allclose(t_ev[i], t_fault + o.detection_time[0], atol=1e-9)


def test_recording_ids_are_unique_and_deterministic(study: dict) -> None:
    ids = {p.name: RrdReader(p).recordings()[0].recording_id
           for p in study["out"].glob("*.rrd")}
    assert len(set(ids.values())) == len(ids)
    h = config.config_hash(study["cfg"])
    assert ids["FaultFree.rrd"] == rf.recording_id(h, "FaultFree", 0)
    bp = RrdReader(study["out"] / "FaultFree.rrd").blueprints()
    assert len(bp) == 1


def test_fault_free_has_no_onset(study: dict) -> None:
    series = read_back(study["out"] / "FaultFree.rrd")
    texts = [x[0] for x in series.get("/events", {}).get("TextLog:text", ([], []))[1]]
    assert not any("onset" in x for x in texts)
    _, r = _scalars(series, "residuals/thruster/selected")
    assert r.shape[1] == 2
