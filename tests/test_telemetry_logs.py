"""A study's datasets from the user's files (``datasets.source: files``): every bad-file case
stops the datasets stage with one line naming the file, the column and the row, exit status
2, no traceback and nothing written; good files (ours, or renamed by ``datasets.columns``)
become the pipeline's telemetry unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from mexfdi import cli, config
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import ConfigError, Study
from mexfdi.files import telemetry as telemetry_files

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study() -> Study:
    return Study.of(config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml"))


@pytest.fixture(scope="module")
def ident(study: Study, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test study's ident dataset as the simulator writes it (Parquet)."""
    p = tmp_path_factory.mktemp("ident") / "ident.parquet"
    telemetry_files.write(p, simulate_scenario(study, "ident"))
    return p


def _config(tmp: Path, ident: str | Path, columns: dict[str, str] | None = None) -> Path:
    cfg = {"datasets": {"source": "files",
                        "files": {"ident": str(ident), "valid": str(ident), "tune": str(ident)}}}
    if columns:
        cfg["datasets"]["columns"] = columns
    p = tmp / "files.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def _datasets(tmp: Path, log: Path, capsys: pytest.CaptureFixture[str],
              columns: dict[str, str] | None = None) -> tuple[int, str, list[Path]]:
    out = [tmp / "results" / "data" / "ident.parquet", tmp / "results" / "data" / "ident.mcap"]
    out[0].parent.mkdir(parents=True, exist_ok=True)
    code = cli.main(["datasets", "--config", str(ROOT / "config" / "config.yaml"),
                     str(ROOT / "config" / "test.yaml"), str(_config(tmp, log, columns)),
                     "--scenario", "ident", "--out", *map(str, out)])
    return code, capsys.readouterr().err, out


def _rewrite(src: Path, dst: Path, edit) -> Path:
    table = pq.read_table(src)
    pq.write_table(edit(table), dst)
    return dst


def _set(table: pa.Table, name: str, values: np.ndarray, type_: pa.DataType | None = None
         ) -> pa.Table:
    i = table.column_names.index(name)
    return table.set_column(i, table.schema.field(i).with_type(type_ or pa.float64()),
                            pa.array(values, type=type_ or pa.float64()))


def _time_edit(fn):
    def edit(t: pa.Table) -> pa.Table:
        time = t.column("time").to_numpy().copy()
        fn(time)
        return _set(t, "time", time)
    return edit


def _value_edit(col: str, row: int, value: float):
    def edit(t: pa.Table) -> pa.Table:
        x = t.column(col).to_numpy().copy()
        x[row] = value
        return _set(t, col, x)
    return edit


def _swap(time: np.ndarray) -> None:
    time[[700, 701]] = time[[701, 700]]


def _repeat(time: np.ndarray) -> None:
    time[701] = time[700]


def _halve(time: np.ndarray) -> None:
    time *= 0.5


BAD = {
    "missing channel": (lambda t: t.drop_columns(["gyro.g1"]),
                        "column 'gyro.g1' missing"),
    "extra channel": (lambda t: t.append_column("imu.temperature", pa.array(np.zeros(t.num_rows))),
                      "column 'imu.temperature' is neither a catalogue column"),
    "time backwards": (_time_edit(_swap),
                       "column 'time': row 701 (run 0) at 70 s after row 700 at 70.1 s: time "
                       "goes backwards"),
    "duplicated time": (_time_edit(_repeat),
                        "column 'time': row 701 (run 0) at 70 s after row 700 at 70 s: a "
                        "duplicated sample"),
    "gap": (lambda t: pa.concat_tables([t.slice(0, 500), t.slice(501)]),
            "column 'time': row 500 (run 0) at 50.1 s after row 499 at 49.9 s: a gap of 1 missing "
            "sample(s) at the study's ts = 0.1 s"),
    "other sample time": (_time_edit(_halve),
                          "column 'time': row 1 (run 0) at 0.05 s after row 0 at 0 s: step 0.05 "
                          "s is not the study's ts = 0.1 s (the pipeline does not resample"),
    "NaN sample": (_value_edit("gyro.g2", 812, np.nan),
                   "column 'gyro.g2': value nan at row 812 (run 0, time 81.2 s) is not finite"),
    "infinite sample": (_value_edit("torque.demand_x", 33, np.inf),
                        "column 'torque.demand_x': value inf at row 33 (run 0, time 3.3 s) is not "
                        "finite"),
    "wrong dtype": (lambda t: _set(t, "gyro.g3", t.column("gyro.g3").to_numpy(), pa.float32()),
                    "column 'gyro.g3' has type float, expected double (float64)"),
    "text column": (lambda t: _set(t, "attitude.roll",
                                   np.array(["x"] * t.num_rows, dtype=object), pa.string()),
                    "column 'attitude.roll' has type string, expected double (float64)"),
    "short run": (lambda t: t.slice(0, 1000),
                  "run 0 (rows 0-999) has 1000 samples (100 s), shorter than the 1500 the "
                  "study needs (150 s: n_samples, the models' horizon)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_stops_the_stage_with_file_column_and_row(
    case: str, ident: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    edit, text = BAD[case]
    log = _rewrite(ident, tmp_path / "flight.parquet", edit)
    code, err, out = _datasets(tmp_path, log, capsys)
    assert code == 2
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"mexfdi datasets: error: {log}: "), err
    assert text in err, err
    assert not any(p.exists() for p in out)
    assert not list((tmp_path / "results" / "data").iterdir())


def test_bad_mcap_names_the_column_and_row(
    ident: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    tel = telemetry_files.read(ident)
    # A sample dropped: valid telemetry (time still increases), not the study's grid.
    bad = type(tel)(np.delete(tel.time, 321), np.delete(tel.data, 321, axis=1),
                    tel.n_valid - 1, tel.metadata)
    log = tmp_path / "flight.mcap"
    telemetry_files.write(log, bad)
    code, err, out = _datasets(tmp_path, log, capsys)
    assert code == 2 and "Traceback" not in err
    assert err.startswith(f"mexfdi datasets: error: {log}: "), err
    assert "column 'time': row 321 (run 0) at 32.2 s after row 320 at 32 s: a gap of 1 " \
        "missing sample(s)" in err, err
    assert not any(p.exists() for p in out)


def test_files_become_the_pipelines_telemetry_unchanged(
    ident: Path, tmp_path: Path, study: Study, capsys: pytest.CaptureFixture[str],
) -> None:
    code, err, out = _datasets(tmp_path, ident, capsys)
    assert code == 0, err
    written = telemetry_files.read(out[0])
    assert written.equals(telemetry_files.read(out[1]))
    src = telemetry_files.read(ident)
    assert np.array_equal(written.data, src.data, equal_nan=True)
    assert np.array_equal(written.time, src.time)
    assert written.metadata["scenario"] == "ident"
    assert written.metadata["source"] == "files"
    assert written.metadata["files"] == "ident.parquet"
    assert written.metadata["criterion"] == src.metadata["criterion"]


def test_column_map_renames_the_users_channels(
    ident: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    log = _rewrite(ident, tmp_path / "flight.parquet",
                   lambda t: t.rename_columns([{"gyro.g1": "imu_rate_x", "time": "t_s"}.get(c, c)
                                               for c in t.column_names]))
    code, err, _ = _datasets(tmp_path, log, capsys)
    assert code == 2 and "column 't_s' is neither a catalogue column" in err
    code, err, out = _datasets(tmp_path, log, capsys, {"gyro.g1": "imu_rate_x", "time": "t_s"})
    assert code == 0, err
    assert np.array_equal(telemetry_files.read(out[0]).data, telemetry_files.read(ident).data)
    # The message names the user's column for ours.
    nan = _rewrite(log, tmp_path / "nan.parquet", _value_edit("imu_rate_x", 5, np.nan))
    code, err, _ = _datasets(tmp_path, nan, capsys, {"gyro.g1": "imu_rate_x", "time": "t_s"})
    assert "column 'gyro.g1' (the log's 'imu_rate_x', datasets.columns): value nan at row 5" \
        in err, err


@pytest.mark.parametrize(("section", "message"), [
    ({"source": "files", "files": {"ident": "a.parquet", "valid": "b.parquet"}},
     "config key 'datasets.files.tune' is missing (datasets.source is 'files')"),
    ({"source": "files", "files": {"ident": "a.csv", "valid": "b.mcap", "tune": "c.mcap"}},
     "config key 'datasets.files.ident': value 'a.csv' is not a .parquet or .mcap file"),
    ({"source": "simulate", "columns": {"gyro.g9": "x"}},
     "config key 'datasets.columns.gyro.g9': 'gyro.g9' is not a catalogue column"),
    ({"source": "simulate", "columns": {"gyro.g1": "x", "gyro.g2": "x"}},
     "config key 'datasets.columns.gyro.g2': value 'x' is also the name of 'gyro.g1'"),
    ({"source": "tape"}, "config key 'datasets.source': value 'tape' is invalid"),
])
def test_datasets_config_errors_name_key_and_value(section: dict, message: str) -> None:
    cfg = config.merged(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    with pytest.raises(ConfigError) as e:
        config.validate({**cfg, "datasets": section})
    assert message in str(e.value)


def test_a_pattern_matching_no_file_names_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    code, err, _ = _datasets(tmp_path, tmp_path / "none*.mcap", capsys)
    assert code == 2
    assert f"config key 'datasets.files.ident': value '{tmp_path}/none*.mcap' matches no file" \
        in err, err


def test_default_config_has_no_datasets_section() -> None:
    # Its absence is the simulator: the default study's config (and hash) are unchanged.
    cfg = json.loads(json.dumps(config.load(ROOT / "config" / "config.yaml")))
    assert "datasets" not in cfg and "detect" not in cfg
