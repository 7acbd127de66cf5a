"""The study configuration: the resolved config round-trips, and the cross-key rules that a
schema cannot state stop at load with a :class:`ConfigError` naming the key and the value."""

from __future__ import annotations

import copy
import functools
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from mexfdi import cli, config
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.campaign.shards import shards
from mexfdi.config import ConfigError, Study
from mexfdi.stages.datasets import write_scenario

ROOT = Path(__file__).resolve().parents[1]
FILES = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")


@functools.cache
def _base() -> dict[str, Any]:
    return config.load(*FILES)


def cfg_with(mutate: Callable[[dict[str, Any]], Any]) -> dict[str, Any]:
    """A deep copy of config/test.yaml merged over config/config.yaml, edited by ``mutate``."""
    cfg = copy.deepcopy(_base())
    mutate(cfg)
    return cfg


def rejects(mutate: Callable[[dict[str, Any]], Any], *words: str) -> str:
    """Assert that validation of the mutated config raises a ConfigError naming ``words``."""
    with pytest.raises(ConfigError) as info:
        config.validate(cfg_with(mutate))
    msg = str(info.value)
    for w in words:
        assert w in msg, msg
    return msg


def test_the_shipped_configs_are_valid() -> None:
    config.load(FILES[0])
    config.load(*FILES)


# --------------------------------------------------------------------------------------------
# 1. results/config.json round-trips
# --------------------------------------------------------------------------------------------


def _tiny_floats(cfg: dict[str, Any]) -> None:
    cfg["sensors"]["disturbance_estimate"]["noise_nm"] = 0.00001
    cfg["sensors"]["gyro"]["scale_factor_ppm"] = 1e30
    cfg["uncertainty"]["products_nm2"] = 1e-300
    cfg["faults"]["gyro_drift_deg_s_per_s"] = -2.5e-7


def test_resolved_config_round_trips_exactly(tmp_path: Path) -> None:
    cfg = cfg_with(_tiny_floats)
    config.validate(cfg)
    path = tmp_path / "config.json"
    config.write_resolved(cfg, path)
    back = config.load(path)
    assert back == cfg
    assert config.config_hash(back) == config.config_hash(cfg)
    assert back["sensors"]["disturbance_estimate"]["noise_nm"] == 0.00001


def test_resolved_config_round_trips_through_the_cli(tmp_path: Path) -> None:
    cfg = cfg_with(_tiny_floats)
    src = tmp_path / "study.yaml"
    src.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "results" / "config.json"
    assert cli.main(["config", "--config", str(src), "--out", str(out)]) == 0
    assert config.load(out) == cfg
    # And a stage reading it accepts it (no "'1e-05' is not of type 'number'").
    assert cli.main(["config", "--config", str(out), "--out", str(tmp_path / "again.json")]) == 0
    assert (tmp_path / "again.json").read_text() == out.read_text()


def test_resolved_config_from_standard_input(tmp_path: Path, monkeypatch,
                                             capsys: pytest.CaptureFixture) -> None:
    # The workflow's config job pipes Snakemake's merged config in as canonical JSON.
    cfg = cfg_with(_tiny_floats)
    out = tmp_path / "results" / "config.json"
    monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(
        config.canonical(cfg).encode())))
    assert cli.main(["config", "--config", "-", "--out", str(out)]) == 0
    assert config.load(out) == cfg
    monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(b'{"seed": 1,')))
    assert cli.main(["config", "--config", "-", "--out", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err
    assert "the config on standard input is not valid JSON" in err, err
    assert not (tmp_path / "bad.json").exists()


def test_a_stamped_resolved_config_is_validated_once(tmp_path: Path, monkeypatch) -> None:
    # The workflow's stages read results/config.json: its stamp says write_resolved validated
    # this very content under this schema and validator, so load does not check it again.
    cfg = cfg_with(_tiny_floats)
    path = tmp_path / "config.json"
    config.write_resolved(cfg, path)
    assert config.stamp_path(path) == tmp_path / "config.json.validated"
    assert config.stamp_path(path).read_text().strip() == config.validation_digest(cfg)

    def validated_again(_cfg: Any) -> None:
        raise AssertionError("a stamped resolved config was validated again")

    monkeypatch.setattr(config, "validate", validated_again)
    assert config.load(path) == cfg
    # Merged with another file it is a new config: validated.
    other = tmp_path / "other.yaml"
    other.write_text("seed: 7\n")
    with pytest.raises(AssertionError, match="validated again"):
        config.load(path, other)


def test_an_edited_resolved_config_is_validated_despite_its_stamp(tmp_path: Path) -> None:
    path = tmp_path / "config.json"
    config.write_resolved(_base(), path)
    edited = json.loads(path.read_text())
    edited["ts"] = -0.1
    path.write_text(json.dumps(edited))
    with pytest.raises(ConfigError, match=r"'ts'.*-0\.1"):
        config.load(path)
    # A stamp that is not the digest (damaged, or of an older validator) vouches for nothing.
    config.stamp_path(path).write_text("0" * 64 + "\n")
    with pytest.raises(ConfigError, match=r"'ts'.*-0\.1"):
        config.load(path)
    config.stamp_path(path).write_bytes(b"\xff\xfe")
    with pytest.raises(ConfigError, match=r"'ts'.*-0\.1"):
        config.load(path)


def test_the_validation_digest_covers_the_schema_and_the_content(tmp_path: Path,
                                                               monkeypatch) -> None:
    cfg = _base()
    digest = config.validation_digest(cfg)
    assert config.validation_digest(copy.deepcopy(cfg)) == digest
    assert config.validation_digest(cfg_with(lambda c: c.update(seed=c["seed"] + 1))) != digest
    schema = tmp_path / "schema.yaml"
    schema.write_text(config.SCHEMA_PATH.read_text() + "\n# another schema\n")
    monkeypatch.setattr(config, "SCHEMA_PATH", schema)
    assert config.validation_digest(cfg) != digest


def test_a_json_config_that_is_not_json_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "config.json"
    bad.write_text('{"ts": 0.1,')
    with pytest.raises(ConfigError, match=r"config\.json.*not valid JSON"):
        config.load(bad)


# --------------------------------------------------------------------------------------------
# 2. Cross-key rules
# --------------------------------------------------------------------------------------------


def set_key(cfg: dict[str, Any], key: str, value: Any) -> None:
    """Set the leaf named by a dotted key (list positions as numbers)."""
    *path, last = (int(p) if p.isdigit() else p for p in key.split("."))
    node: Any = cfg
    for p in path:
        node = node[p]
    node[last] = value


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("design.window_s", 0.04),
        ("tuning.adaptive.window_s", 0.04),
        ("tuning.matched.window_s", 0.01),
        ("tuning.matched.symptom_s", 1e-05),
        ("tuning.matched.isolation_s", 0.04),
        ("tuning.matched.detectors.gyro.symptom_s", 0.04),
        ("design.detectors.1.redundancy_windows_s", [0.01]),
        ("failure.torque_window_s", 0.04),
        ("tuning.fault_cusum.bias_window_s", 0.04),
        ("tuning.fault_cusum.isolation_s", 0.04),
    ],
)
def test_a_window_shorter_than_a_sample_is_rejected(key: str, value: Any) -> None:
    rejects(lambda c: set_key(c, key, value), repr(key), "ts")


def test_a_window_longer_than_the_run_is_rejected() -> None:
    rejects(lambda c: set_key(c, "design.window_s", 1e9), "'design.window_s'", "1000000000.0")


def test_a_window_of_one_sample_is_accepted() -> None:
    def one_sample(c: dict[str, Any]) -> None:
        c["design"]["window_s"] = c["ts"]
        c["tuning"]["adaptive"]["window_s"] = c["ts"]

    config.validate(cfg_with(one_sample))


def test_burn_in_past_the_horizon_is_rejected() -> None:
    rejects(lambda c: c["design"].__setitem__("burn_in_s", 1e6), "'design.burn_in_s'", "horizon")


@pytest.mark.parametrize("key", ["sigma_grid", "th_grid"])
@pytest.mark.parametrize(
    ("grid", "words"),
    [
        ([6.0, 1.0, 0.1], ("start", "stop")),
        ([1.0, 6.0, 0.0], ("step",)),
        ([0.0, 1e9, 1.0], ("points",)),
    ],
)
def test_a_bad_grid_is_rejected(key: str, grid: list[float], words: tuple[str, ...]) -> None:
    msg = rejects(lambda c: c["tuning"].__setitem__(key, grid), f"'tuning.{key}'", *words)
    assert str(grid) in msg


def test_a_grid_of_one_point_is_accepted() -> None:
    config.validate(cfg_with(lambda c: c["tuning"].__setitem__("sigma_grid", [3.0, 3.0, 0.5])))


def test_a_long_detector_name_is_rejected() -> None:
    def rename(c: dict[str, Any]) -> None:
        c["design"]["detectors"][0]["name"] = "t" * 300
        c["tables"] = {"lecture": False}

    rejects(rename, "'design.detectors.0.name'", "t" * 20)


@pytest.mark.parametrize("name", ["gyro/x", "../gyro", "gyro x", ""])
def test_a_detector_name_that_is_not_a_file_name_is_rejected(name: str) -> None:
    rejects(lambda c: c["design"]["detectors"][1].__setitem__("name", name),
            "'design.detectors.1.name'")


def test_a_long_model_name_is_rejected() -> None:
    def rename(c: dict[str, Any]) -> None:
        old = c["ident"]["models"][0]["name"]
        c["ident"]["models"][0]["name"] = "m" * 300
        for d in c["design"]["detectors"]:
            if d["model"] == old:
                d["model"] = "m" * 300

    rejects(rename, "'ident.models.0.name'")


def test_a_detector_of_thruster_faults_needs_inputs_that_carry_them() -> None:
    # Its actuator-fault CUSUM reads the commanded on-times through the model's inputs; a
    # model of the disturbance estimate alone failed in the thresholds stage.
    def blind(c: dict[str, Any]) -> None:
        c["ident"]["models"].append({"name": "dist_gyro", "method": "arx",
                                     "inputs": ["disturbance"], "outputs": ["gyro"]})
        c["design"]["detectors"][0]["model"] = "dist_gyro"

    rejects(blind, "'design.detectors.0.model'", "dist_gyro", "Thruster2Open",
            "torque.applied_x")


@pytest.mark.parametrize("bins", [[0.04, 5.0], [5.0, 5.0], [10.0, 5.0]])
def test_whitening_bins_that_do_not_ascend_from_a_sample_are_rejected(bins: list[float]) -> None:
    rejects(lambda c: set_key(c, "tuning.fault_cusum.bins_s", bins),
            "'tuning.fault_cusum.bins_s'", "ascend")


def test_full_scheme_with_other_outputs_is_rejected() -> None:
    # The thruster detector's model outputs the six gyro channels: a full bank cannot pick
    # three of them (design.build_bank raised a ValueError the CLI did not catch).
    def outputs(c: dict[str, Any]) -> None:
        c["design"]["detectors"][0]["outputs"] = ["gyro.g1", "gyro.g2", "gyro.g3"]

    rejects(outputs, "'design.detectors.0.outputs'", "full", "gyro.g1")


@pytest.mark.parametrize(
    "outputs", [["gyro"], ["gyro.g1", "gyro.g2", "gyro.g3", "gyro.g4", "gyro.g5", "gyro.g6"]]
)
def test_full_scheme_with_the_models_outputs_is_accepted(outputs: list[str]) -> None:
    config.validate(cfg_with(lambda c: c["design"]["detectors"][0].__setitem__("outputs", outputs)))


def test_detector_outputs_that_are_no_telemetry_column_are_rejected() -> None:
    rejects(lambda c: c["design"]["detectors"][1].__setitem__("outputs", ["gyro.g9"]),
            "'design.detectors.1.outputs'", "gyro.g9")


def test_gos_with_one_output_is_rejected() -> None:
    def gos(c: dict[str, Any]) -> None:
        c["design"]["detectors"][1]["scheme"] = "gos"
        c["design"]["detectors"][1]["outputs"] = ["gyro.g1"]

    rejects(gos, "'design.detectors.1.outputs'", "gos")


def test_fault_times_sharing_a_shard_id_are_rejected() -> None:
    def times(c: dict[str, Any]) -> None:
        c["campaign"]["fault_times"] = [50.0, 50.0000001, 100.0]

    msg = rejects(times, "'campaign.fault_times'", "50.0000001")
    # The reason the rule exists: those two would be one shard.
    ids = [s.id for s in shards(cfg_with(times))]
    assert len(set(ids)) < len(ids), msg


def test_fault_times_on_one_sample_are_rejected() -> None:
    rejects(lambda c: c["campaign"].__setitem__("fault_times", [50.01, 50.02]),
            "'campaign.fault_times'", "sample")


def test_shard_ids_of_the_shipped_configs_are_distinct() -> None:
    for cfg in (config.load(FILES[0]), _base()):
        ids = [s.id for s in shards(cfg)]
        assert len(set(ids)) == len(ids)


def test_fixed_settings_without_the_lectures_values_are_rejected() -> None:
    msg = rejects(lambda c: c["tuning"]["fixed"]["thruster"].__setitem__("sigma", [3.0]),
                  "'tuning.fixed.thruster.sigma'", "2.316")
    assert "tables.lecture" in msg


def test_fixed_settings_missing_a_detector_are_rejected() -> None:
    rejects(lambda c: c["tuning"]["fixed"].pop("gyro"), "'tuning.fixed.gyro'", "tables.lecture")


def test_a_renamed_detector_is_rejected_while_the_lecture_tables_are_on() -> None:
    def rename(c: dict[str, Any]) -> None:
        c["design"]["detectors"][0]["name"] = "valves"
        c["tuning"]["fixed"]["valves"] = c["tuning"]["fixed"].pop("thruster")

    rejects(rename, "'design.detectors'", "'thruster'", "tables.lecture")


def test_the_lecture_tables_switched_off_lift_those_rules() -> None:
    def rename(c: dict[str, Any]) -> None:
        c["design"]["detectors"][0]["name"] = "valves"
        c["tuning"]["fixed"] = {}
        c["tables"] = {"lecture": False}

    config.validate(cfg_with(rename))


def test_fixed_values_equal_in_their_setting_name_are_rejected() -> None:
    rejects(lambda c: c["tuning"]["fixed"]["gyro"].__setitem__("th", [0.1, 0.3, 0.30000001]),
            "'tuning.fixed.gyro.th'", "th0.3")


def test_a_campaign_fault_no_detector_covers_is_rejected() -> None:
    def omit(c: dict[str, Any]) -> None:
        c["design"]["detectors"][1]["faults"] = ["Gyro1Drift", "Gyro1Const"]

    rejects(omit, "'campaign.faults'", "Gyro1Null")


def test_a_detector_covering_no_campaign_fault_is_rejected() -> None:
    # Every campaign fault covered, but the gyro detector's tables would have no row.
    def only_thrusters(c: dict[str, Any]) -> None:
        c["campaign"]["faults"] = ["Thruster2Open"]

    rejects(only_thrusters, "'design.detectors.1.faults'", "gyro")


@pytest.mark.parametrize("ts", [1000.0, 1.0, 0.5])
def test_a_sample_time_the_loop_cannot_run_at_is_rejected(ts: float) -> None:
    def slow(c: dict[str, Any]) -> None:
        c["ts"] = ts
        c["n_samples"] = 10_000

    rejects(slow, "'ts'", f"{ts}")


def test_the_integrator_bound_names_the_substeps() -> None:
    # With the loop stable (bandwidths low), one RK4 step per 0.25 s cannot follow the
    # flexible modes.
    def coarse(c: dict[str, Any]) -> None:
        c["ts"] = 0.25
        c["controller"]["bandwidth_rad_s"] = [0.3, 0.3, 0.3]
        c["spacecraft"]["integrator"]["substeps"] = 1

    rejects(coarse, "'ts'", "spacecraft.integrator.substeps")


def test_the_default_sample_time_keeps_a_margin() -> None:
    # The bound is not so tight that the study's own settings sit on it: twice the sample
    # time is still accepted.
    config.validate(cfg_with(lambda c: c.__setitem__("ts", 0.2)))


def test_a_diverging_simulation_names_the_keys() -> None:
    # Defence behind the load-time bound: a simulation that diverges anyway says which
    # keys drive it. validate() is bypassed here on purpose.
    cfg = cfg_with(lambda c: c.update(ts=5.0, n_samples=40))
    st = Study.of(cfg)
    with pytest.raises(ConfigError) as info:
        simulate_scenario(st, "ident")
    assert "'ts'" in str(info.value) and "diverged" in str(info.value)


def test_the_bound_matches_the_simulator() -> None:
    # Just inside the bound: the fault-free runs are finite and meet no failure criterion.
    ts = 0.2
    cfg = cfg_with(lambda c: c.update(ts=ts, n_samples=round(150 / ts)))
    st = Study.of(cfg)
    config.validate(cfg)
    tel = simulate_scenario(st, "tune")
    assert np.isfinite(tel.data).all()
    assert tel.metadata["criterion"] == "None,None"


def test_tables_key_must_be_boolean() -> None:
    rejects(lambda c: c.__setitem__("tables", {"lecture": "no"}), "'tables.lecture'")


def test_errors_are_one_line_from_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg = cfg_with(lambda c: c["tuning"].__setitem__("sigma_grid", [1.0, 6.0, 0.0]))
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(cfg))
    assert cli.main(["config", "--config", str(src), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'tuning.sigma_grid'" in err[0], err


def test_a_yaml_float_without_a_dot_gets_a_hint(tmp_path: Path) -> None:
    # YAML 1.1 (PyYAML, and Snakemake's loader) reads 1e-05 as a string.
    src = tmp_path / "tiny.yaml"
    src.write_text("sensors:\n  disturbance_estimate:\n    noise_nm: 1e-05\n")
    with pytest.raises(ConfigError) as info:
        config.load(*FILES, src)
    msg = str(info.value)
    assert "'sensors.disturbance_estimate.noise_nm'" in msg and "1.0e-05" in msg, msg


@pytest.mark.parametrize(
    ("key", "value"),
    [(("tuning", "fault_free_runs"), 10**12), (("campaign", "batch_runs"), 10**6),
     (("design", "runs"), 10**9), (("campaign", "runs"), 10**12)],
)
def test_a_run_count_no_machine_can_hold_is_rejected(key: tuple[str, str], value: int) -> None:
    # 10¹² campaign runs once built a list of 10¹⁰ shards before anything failed (the fuzz
    # test ran the machine out of memory); a batch of 10¹² fault-free runs is petabytes.
    def mutate(cfg: dict[str, Any]) -> None:
        cfg[key[0]][key[1]] = value
        if key == ("campaign", "batch_runs"):
            cfg["campaign"]["runs"] = cfg["campaign"]["shard_size"] = value

    rejects(mutate, ".".join(key))


def test_a_scenario_the_plant_cannot_fly_names_the_failure_limits(tmp_path: Path) -> None:
    # A torque-duty limit of 8 % stops the identification run (which fires thrusters on a
    # PRBS dither) within two minutes. The datasets stage used to write the cut telemetry,
    # and the next stage stopped on "1207 samples per run, the config's n_samples is 1500",
    # which names neither the cause nor its key.
    cfg = copy.deepcopy(_base())
    cfg["failure"]["torque_duty"] = 0.08
    st = Study.of(cfg)
    out = tmp_path / "ident.parquet"
    with pytest.raises(ConfigError, match=r"scenario 'ident': every run met a failure "
                                          r"criterion .*'failure\.torque_duty' \(0\.08\)"):
        write_scenario(st, "ident", [out])
    assert not out.exists()


@pytest.mark.parametrize("value", [0, -2, 1.5, "5"])
def test_shards_per_job_below_one_or_not_an_integer_is_rejected(value: Any) -> None:
    rejects(lambda c: set_key(c, "campaign.shards_per_job", value), "campaign.shards_per_job")


def test_a_large_shard_is_accepted_in_batches_a_machine_can_hold() -> None:
    # Memory grows with campaign.batch_runs, not with the shard: 10⁶ runs in one shard are
    # judged 25 at a time.
    def mutate(cfg: dict[str, Any]) -> None:
        c = cfg["campaign"]
        c["runs"] = c["fault_free_runs"] = c["shard_size"] = 10**6

    config.validate(cfg_with(mutate))


@pytest.mark.parametrize("value", [0, 2.5])
def test_batch_runs_below_one_or_not_an_integer_is_rejected(value: Any) -> None:
    rejects(lambda c: set_key(c, "campaign.batch_runs", value), "campaign.batch_runs")


@pytest.mark.parametrize("name", ["thruster\n", "gyro\n", "x" * 65])
def test_a_name_is_the_whole_string(name: str) -> None:
    # The schema's ^…$ let a trailing newline through (Python's $ matches before it), which
    # then split a job's shell command.
    rejects(lambda c: c["design"]["detectors"][0].__setitem__("name", name),
            "'design.detectors.0.name'")
    rejects(lambda c: c["ident"]["models"][0].__setitem__("name", name),
            "'ident.models.0.name'")


@pytest.mark.parametrize("k", [7.5, 1e-6])
def test_a_cusum_whose_threshold_cannot_reach_its_arl_is_refused(k: float) -> None:
    # k >= 7.5 passed the schema and crashed the thresholds stage in scipy's root finder.
    rejects(lambda c: c["tuning"]["cusum"].__setitem__("k", k), "'tuning.cusum.k'", repr(k),
            "arl_samples", "no threshold h")


def test_a_model_whose_output_is_among_its_inputs_is_refused() -> None:
    def feed_back(c: dict[str, Any]) -> None:
        m = c["ident"]["models"][0]
        m["inputs"] = [*m["inputs"], m["outputs"][0]]

    msg = rejects(feed_back, "'ident.models.0.outputs'", "among its inputs")
    assert repr(cfg_with(lambda c: None)["ident"]["models"][0]["name"]) in msg


def test_a_dataset_that_cannot_fit_its_job_is_refused_with_its_estimate() -> None:
    # scenarios.tune.runs: 100000 passed validation and asked for tens of GB when it ran.
    msg = rejects(lambda c: c["scenarios"]["tune"].__setitem__("runs", 100000),
                  "'scenarios.tune.runs'", "100000", "GB", f"{config.DATASETS_MEM_MB} MB")
    fit = int(msg.rsplit("at most ", 1)[1].split()[0])
    n = cfg_with(lambda c: None)["n_samples"]
    assert config.dataset_memory_mb(fit, n) <= config.DATASETS_MEM_MB
    assert config.dataset_memory_mb(fit + 1, n) > config.DATASETS_MEM_MB
    config.validate(cfg_with(lambda c: c["scenarios"]["tune"].__setitem__("runs", fit)))


def test_the_campaign_estimate_counts_every_cell() -> None:
    cfg = cfg_with(lambda c: c["campaign"].update(runs=100000, fault_free_runs=250000))
    c = cfg["campaign"]
    runs = 100000 * len(c["faults"]) * len(c["fault_times"]) + 250000
    assert config.campaign_runs(cfg) == runs
    assert config.campaign_cpu_hours(cfg) == pytest.approx(runs * 0.015 / 3600)
    assert f"{runs} Monte-Carlo runs" in config.campaign_estimate(cfg)


def test_too_few_calibration_runs_for_the_false_alarm_alpha_are_refused() -> None:
    # ⌈(n + 1)(1 − α)⌉ ≤ n needs n ≥ 1/α − 1: 999 runs for α = 0.1 %.
    def few(c: dict[str, Any]) -> None:
        c["tuning"]["false_alarm"] = {"alpha": 0.001, "calibration_runs": 998}

    rejects(few, "'tuning.false_alarm.calibration_runs'", "998", "at least 999")
    config.validate(cfg_with(lambda c: c["tuning"].update(
        false_alarm={"alpha": 0.001, "calibration_runs": 999})))
    rejects(lambda c: c["tuning"]["false_alarm"].update(alpha=0.0),
            "'tuning.false_alarm.alpha'")


def test_a_fault_free_cell_smaller_than_the_faulty_cells_is_refused() -> None:
    rejects(lambda c: c["campaign"].update(runs=5, fault_free_runs=4),
            "'campaign.fault_free_runs'", "campaign.runs 5")
