"""Monte-Carlo cells: the dormant-run truth against the plant itself."""

from __future__ import annotations

import copy
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from mexfdi import config
from mexfdi.campaign.cells import cell_draws, dormant, first_action, simulate_cell
from mexfdi.config import Study


def test_dormant_runs_are_exactly_the_runs_the_fault_never_touched() -> None:
    """A stuck-closed valve that is never commanded after the onset changes nothing: with
    common random numbers the faulty run equals the fault-free run bit for bit. Dormant must
    be exactly those runs (thruster 3 fires rarely after the burn: a fault 5 s before the
    end of the run is often never commanded)."""
    cfg = copy.deepcopy(config.load("config/config.yaml"))
    st = Study.of(cfg)
    scen = st.scenario("campaign")
    runs = range(6)
    free = simulate_cell(st, scen, None, None, runs)
    ts = float(cfg["ts"])
    seen = set()
    for fault in ("Thruster3Closed", "Thruster2Closed", "Thruster2Open"):
        cell = simulate_cell(st, scen, fault, 995.0, runs)
        asleep = dormant(cell, ts)
        same = np.array([np.array_equal(cell.sim.data[i], free.sim.data[i], equal_nan=True)
                         for i in range(len(runs))])
        np.testing.assert_array_equal(asleep, same)
        seen |= set(asleep.tolist())
    assert seen == {True, False}  # both kinds of run occur
    assert not dormant(free, ts).any()


def test_fault_cases_sharing_one_draw_of_their_runs_simulate_as_if_drawn_alone() -> None:
    # The campaign draws a batch of runs once for every shard of a job and the tuning once
    # for every fault cell: each cell must be the cell simulated from its own draws, bit for
    # bit, and the draws must come out as they went in (the simulator only reads them).
    cfg = copy.deepcopy(config.load("config/config.yaml"))
    cfg["n_samples"] = 3000
    st = Study.of(cfg)
    scen = st.scenario("campaign")
    runs = (3, 4, 7)
    shared = cell_draws(st, scen, runs)
    before = {f.name: getattr(shared, f.name).copy() for f in fields(shared)}
    for fault, t in ((None, None), ("Thruster2Open", 100.0), ("Gyro1Drift", 50.0),
                     ("Thruster4Closed", 200.0)):
        alone = simulate_cell(st, scen, fault, t, runs)
        together = simulate_cell(st, scen, fault, t, runs, shared)
        for f in fields(alone.sim):
            a, b = getattr(alone.sim, f.name), getattr(together.sim, f.name)
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (fault, f.name)
    for name, value in before.items():
        assert value.tobytes() == getattr(shared, name).tobytes(), name


def test_a_closed_valve_first_acts_when_first_commanded() -> None:
    """Common random numbers again: a faulty run equals the fault-free run up to the sample
    where the stuck-closed valve is first commanded after the onset (the plant differs from
    the next sample on), and a stuck-open valve acts at its onset."""
    cfg = copy.deepcopy(config.load("config/config.yaml"))
    st = Study.of(cfg)
    scen = st.scenario("campaign")
    runs = range(4)
    ts = float(cfg["ts"])
    free = simulate_cell(st, scen, None, None, runs)
    cell = simulate_cell(st, scen, "Thruster4Closed", 750.0, runs)
    first = first_action(cell, ts)
    k0 = round(750.0 / ts)
    acted = first >= 0
    assert acted.any()
    for i in np.flatnonzero(acted):
        j = int(first[i])
        assert j >= k0
        np.testing.assert_array_equal(cell.sim.data[i, : j + 1], free.sim.data[i, : j + 1])
        assert not np.array_equal(cell.sim.data[i, : j + 2], free.sim.data[i, : j + 2],
                                  equal_nan=True)
    np.testing.assert_array_equal(~acted, dormant(cell, ts))
    opened = simulate_cell(st, scen, "Thruster4Open", 750.0, runs)
    np.testing.assert_array_equal(first_action(opened, ts), np.full(4, k0))
    assert (first_action(free, ts) == -1).all()


def test_an_unknown_shard_is_a_config_error_from_the_cli(tmp_path, capsys) -> None:
    # It was a plain ValueError: a traceback from `mexfdi campaign-shard --shard typo`.
    from mexfdi import cli, config

    root = Path(__file__).resolve().parents[1]
    cfg = config.load(root / "config" / "config.yaml", root / "config" / "test.yaml")
    config.write_resolved(cfg, tmp_path / "config.json")
    status = cli.main(["campaign-shard", "--config", str(tmp_path / "config.json"), "--shard",
                       "Thruster9Open_100_0", "--thresholds", str(tmp_path / "t.json"),
                       "--detectors", str(tmp_path / "d.json"), "--out",
                       str(tmp_path / "o.parquet"), "--timing", str(tmp_path / "t.parquet")])
    assert status == 2
    assert "shard 'Thruster9Open_100_0' is not part" in capsys.readouterr().err


def test_jobs_deal_every_shard_once_in_jobs_of_at_most_shards_per_job() -> None:
    from mexfdi import config
    from mexfdi.campaign.shards import jobs, shards

    root = Path(__file__).resolve().parents[1]
    cfg = config.load(root / "config" / "config.yaml")
    every = [s.id for s in shards(cfg)]
    for per in (1, 4, 5, len(every), len(every) + 3):
        cfg["campaign"]["shards_per_job"] = per
        js = jobs(cfg)
        dealt = [s.id for j in js for s in j.shards]
        assert sorted(dealt) == sorted(every) and len(set(dealt)) == len(every)
        assert max(len(j.shards) for j in js) <= per
        assert len(js) == -(-len(every) // per)
        # The fault-free shards are judged by both detectors (twice the weight of a faulty
        # one): dealt heaviest first, the jobs' weights differ by at most one shard's.
        free = sum(i.startswith("None_") for i in every)
        assert sum(j.weight for j in js) == 100 * (len(every) + free)
        if len(js) > 1:
            assert max(j.weight for j in js) - min(j.weight for j in js) <= 200
            # ... and no job holds one fault's four cells.
            for j in js:
                cases = [s.case for s in j.shards if s.case != "None"]
                assert all(cases.count(c) < 4 for c in cases)


def test_a_job_with_a_bad_shard_writes_none_of_its_files(tmp_path, capsys) -> None:
    from mexfdi import cli, config

    root = Path(__file__).resolve().parents[1]
    cfg = config.load(root / "config" / "config.yaml", root / "config" / "test.yaml")
    config.write_resolved(cfg, tmp_path / "config.json")
    base = ["campaign-shard", "--config", str(tmp_path / "config.json"), "--thresholds",
            str(tmp_path / "t.json"), "--detectors", str(tmp_path / "d.json")]
    outs = [str(tmp_path / "a.parquet"), str(tmp_path / "b.parquet")]
    timing = [str(tmp_path / "ta.parquet"), str(tmp_path / "tb.parquet")]
    status = cli.main([*base, "--shard", "None_0_0", "Thruster9Open_100_0", "--out", *outs,
                       "--timing", *timing])
    assert status == 2
    assert "shard 'Thruster9Open_100_0' is not part" in capsys.readouterr().err
    status = cli.main([*base, "--shard", "None_0_0", "None_0_1", "--out", outs[0], "--timing",
                       *timing])
    assert status == 2
    assert "2 shards for 1 outcome and 2 timing files" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.parquet"))


def test_a_jobs_faulty_shards_resumed_from_one_fault_free_base_judge_as_alone(
        study, monkeypatch) -> None:
    """A fat job's faulty shards start at their onsets from a fault-free base simulated for
    them (their onsets sum past a run), or from its fault-free shard's cell, and so do their
    residuals and actuator-fault CUSUMs; a thin job simulates its one shard from sample 0.
    Every outcome row is the same but the CPU time."""
    from mexfdi import config as cfgmod
    from mexfdi.campaign.shards import FAULT_FREE, _fault_free_base, run_shards
    from mexfdi.campaign.shards import shards as campaign_shards
    from mexfdi.detection.detector import load_configured
    from mexfdi.detection.fault_cusum import FaultCusum
    from mexfdi.files.thresholds import read_thresholds

    resumed = []
    real = FaultCusum.resumed

    def counted(self, base, r, data, mode, ts, onset, rows):
        resumed.append(onset)
        return real(self, base, r, data, mode, ts, onset, rows)

    monkeypatch.setattr(FaultCusum, "resumed", counted)

    res = study / "results"
    cfg = cfgmod.load(res / "config.json")
    st = Study.of(cfg)
    dets = [load_configured(cfg, res / "design" / f"{d['name']}.json")
            for d in cfg["design"]["detectors"]]
    doc = read_thresholds(res / "tuning" / "thresholds.json")
    every = [s for s in campaign_shards(cfg) if s.chunk == 0]
    faulty = [s for s in every if s.case != FAULT_FREE]
    scen = st.scenario("campaign")
    draws = cell_draws(st, scen, every[0].runs)
    # The paths exercised: a base for the faulty shards alone, none for a thin job.
    assert _fault_free_base(st, scen, faulty, every[0].runs, draws) is not None
    assert _fault_free_base(st, scen, faulty[-1:], every[0].runs, draws) is None

    def rows(part):
        # repr: NaN (an undetected run's times) equals NaN, and -0.0 is not 0.0.
        return [{k: repr(v) for k, v in r.items() if k != "cpu_time_s"} for r in part]

    for job in (faulty, every):
        resumed.clear()
        together = run_shards(st, dets, doc, job)
        if job is every:
            # with the fault-free shard as the base, every thruster shard's CUSUM resumed
            # (the thin jobs below resume none)
            assert len(resumed) == sum(s.case.startswith("Thruster") for s in job) > 0
        for sh, (part, _) in zip(job, together, strict=True):
            (alone, _), = run_shards(st, dets, doc, [sh])
            assert rows(part) == rows(alone), sh.id


def test_tuning_cells_resumed_from_the_fault_free_cell_are_the_cells_from_sample_0(study) -> None:
    """The thresholds stage simulates its held-out fault cells from the fault-free cell's
    saved state, their residuals from its saved observer states and their actuator-fault
    CUSUMs from its saved recursions: each cell, its residuals, its activity and its outcomes
    are those computed from sample 0, bit for bit."""
    from mexfdi import config as cfgmod
    from mexfdi.campaign.cells import cell_residuals, judge_cell
    from mexfdi.detection.detector import load_configured
    from mexfdi.detection.fault_cusum import FaultCusum
    from mexfdi.files.thresholds import read_thresholds, settings
    from mexfdi.spacecraft.faults import all_actuator
    from mexfdi.stages import thresholds as tuning

    res = study / "results"
    cfg = cfgmod.load(res / "config.json")
    st = Study.of(cfg)
    tc, ts = cfg["tuning"], float(cfg["ts"])
    first, n, n_free = int(tc["first_run"]), int(tc["runs"]), int(tc["fault_free_runs"])
    scen = st.scenario("tune")
    windows = [round(float(tc["adaptive"]["window_s"]) / ts)]
    for d in cfg["design"]["detectors"]:
        det = load_configured(cfg, res / "design" / f"{d['name']}.json")
        cases = [(f, t) for f in det.faults for t in cfg["campaign"]["fault_times"]]
        free = simulate_cell(st, scen, None, None, range(first, first + n_free),
                             save_for=cases)
        cells = tuning._cells(st, scen, free, range(first, first + n), det.faults)
        assert len(cells) == 1 + len(cases)
        for c in cells[1:]:
            whole = simulate_cell(st, scen, c.fault, c.fault_time, c.runs)
            for f in fields(whole.sim):
                if f.name != "checkpoints":
                    a, b = getattr(whole.sim, f.name), getattr(c.sim, f.name)
                    assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (c.fault, f.name)
        resumed = tuning._residuals(det, cells, windows, ts)
        assert resumed[0].checkpoints is not None
        for r, c in zip(resumed, cells, strict=True):
            plain = cell_residuals(det, c, windows)
            assert r.channels.tobytes() == plain.channels.tobytes(), c.fault
            assert r.mode.tobytes() == plain.mode.tobytes()
            assert all(r.activity[w].tobytes() == plain.activity[w].tobytes() for w in windows)
        # The actuator-fault CUSUM of the held-out fault cells resumed from the fault-free
        # cell's: every outcome as judged from sample 0.
        sets = settings(read_thresholds(res / "tuning" / "thresholds.json")[det.name])
        saved = tuning._with_statistics(det, resumed, sets, ts)
        has = any(isinstance(b, FaultCusum) for b in sets.values())
        assert has == all_actuator(det.faults) == bool(saved[0].statistics)
        for r, c in zip(saved, cells, strict=True):
            got, _, _ = judge_cell(det, r, sets, ts)
            want, _, _ = judge_cell(det, cell_residuals(det, c, windows), sets, ts)
            for name in sets:
                for f in fields(got[name]):
                    a, b = getattr(got[name], f.name), getattr(want[name], f.name)
                    assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (name, c.fault)


def test_an_interrupted_job_resumes_from_its_finished_batches(study, tmp_path,
                                                               monkeypatch) -> None:
    """A job killed after its first batch of runs keeps that batch (the rerun judges only the
    others) and gives the same rows, process times of the kept batch included; a store of
    other inputs is not read. Before, a rerun judged every batch again."""
    from mexfdi import config as cfgmod
    from mexfdi.campaign import shards as campaign
    from mexfdi.campaign.resume import BatchStore, inputs_key
    from mexfdi.detection.detector import load_configured
    from mexfdi.files.thresholds import read_thresholds

    res = study / "results"
    cfg = cfgmod.load(res / "config.json")
    cfg["campaign"]["batch_runs"] = 1  # two batches: runs 0 and 1
    st = Study.of(cfg)
    dets = [load_configured(cfg, res / "design" / f"{d['name']}.json")
            for d in cfg["design"]["detectors"]]
    doc = read_thresholds(res / "tuning" / "thresholds.json")
    job = [campaign.Shard(s.case, s.fault_time, 0, (0, 1)) for s in campaign.shards(cfg)
           if s.chunk == 0][:3]
    ids = [s.id for s in job]

    def rows(out):
        return [[{k: repr(v) for k, v in r.items() if k != "cpu_time_s"} for r in part]
                for part, _ in out]

    whole = campaign.run_shards(st, dets, doc, job)
    store = BatchStore(tmp_path / "resume", inputs_key([res / "tuning" / "thresholds.json"],
                                                       ids))
    batches = []
    real = campaign.cell_draws

    def draws(cfg_, scen, runs):
        batches.append(tuple(runs))
        if len(batches) == 2 and kill:
            raise KeyboardInterrupt  # the job is killed in its second batch
        return real(cfg_, scen, runs)

    monkeypatch.setattr(campaign, "cell_draws", draws)
    kill = True
    with pytest.raises(KeyboardInterrupt):
        campaign.run_shards(st, dets, doc, job, store)
    assert store.load((0,), ids) is not None and store.load((1,), ids) is None
    kept = store.load((0,), ids)
    batches.clear()
    kill = False
    again = campaign.run_shards(st, dets, doc, job, store)
    assert batches == [(1,)]  # the finished batch is not judged again
    assert rows(again) == rows(whole)
    cpu = {(r["detector"], r["setting"], r["run"]): r["cpu_time_s"] for r in kept[0][0]}
    assert all(r["cpu_time_s"] == cpu[r["detector"], r["setting"], r["run"]]
               for r in again[0][0] if r["run"] == 0)
    # Another thresholds file, another key: nothing of this store is read.
    other = BatchStore(tmp_path / "resume", inputs_key([res / "config.json"], ids))
    assert other.load((0,), ids) is None
    store.clear()
    assert not (tmp_path / "resume").exists()


def test_the_fault_free_cell_has_its_own_run_count() -> None:
    from mexfdi.campaign.shards import FAULT_FREE, jobs, shards

    cfg = copy.deepcopy(config.load("config/config.yaml", "config/test.yaml"))
    cfg["campaign"].update(runs=2, fault_free_runs=5, shard_size=2)
    every = shards(cfg)
    free = [s.runs for s in every if s.case == FAULT_FREE]
    assert free == [(0, 1), (2, 3), (4,)]
    assert {s.runs for s in every if s.case != FAULT_FREE} == {(0, 1)}
    # every shard in exactly one job
    dealt = sorted(s.id for j in jobs(cfg) for s in j.shards)
    assert dealt == sorted(s.id for s in every)
    assert config.campaign_runs(cfg) == 5 + 2 * len(cfg["campaign"]["faults"]) * len(
        cfg["campaign"]["fault_times"])
