"""Damaged results files fed to the stage that reads them: the project's typed error naming
the file, the field and the value (exit code 2 through the CLI), never a traceback and never
silently different data (issue 13, defects 4–6)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from mexfdi import cli, config, fileio, signals
from mexfdi.campaign.outcomes import read_outcomes
from mexfdi.detection.detector import Detector, DetectorError
from mexfdi.errors import OutcomeError, ThresholdsError
from mexfdi.files import telemetry as telemetry_files
from mexfdi.files.thresholds import read_thresholds
from mexfdi.ident.errors import ModelFileError, SweepFileError
from mexfdi.residuals.bankfile import ResidualFileError, load_bank
from mexfdi.stages.design import load_model
from mexfdi.stages.models import read_sweep
from mexfdi.telemetry import Telemetry

pytestmark = pytest.mark.workflow
ROOT = Path(__file__).resolve().parents[1]
TS = 0.1


@pytest.fixture(scope="module")
def cfg() -> dict:
    return config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")


@pytest.fixture
def res(study: Path, tmp_path: Path) -> Path:
    """A private copy of the study's results (without the large, unused folders), and without
    their lineage records: the damage meets each reader's own checks, as a file of no stage's
    (a user's, an older study's) would; tests/test_lineage.py tests the records."""
    out = tmp_path / "results"
    ignore = shutil.ignore_patterns("rerun", "logs", "benchmarks", "*.png", "*.mcap", ".lineage")
    shutil.copytree(study / "results", out, ignore=ignore)
    return out


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run a stage in-process; assert exit code 2 and one error line; return the line."""
    capsys.readouterr()
    rc = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err[-5:]
    assert err and err[-1].startswith(f"mexfdi {argv[0]}: error: "), err[-5:]
    return err[-1]


def _tables(capsys, res: Path, outcomes: list[Path] | None = None) -> str:
    outcomes = outcomes if outcomes is not None else sorted((res / "campaign").glob("*.parquet"))
    timing = sorted((res / "timing" / "campaign").glob("*.parquet"))
    return _cli(capsys, "tables", "--config", res / "config.json", "--outcomes", *outcomes,
                "--timing", *timing, "--thresholds", res / "tuning" / "thresholds.json",
                "--out-dir", res / "tables", "--timing-dir", res / "timing")


# -- thresholds.json -----------------------------------------------------------------------


def _edit_json(path: Path, edit) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (lambda p: p.write_text("}{ garbage"), "not valid JSON"),
        (lambda p: p.write_text(""), "not valid JSON"),
        (lambda p: p.write_text(p.read_text()[: len(p.read_text()) // 2]), "not valid JSON"),
        (lambda p: _edit_json(p, lambda d: d.pop("gyro")), "detector 'gyro' is missing"),
        (lambda p: _edit_json(p, lambda d: d["thruster"]["settings"].pop("cusum")),
         "setting 'cusum' is missing"),
        (lambda p: _edit_json(p, lambda d: d["thruster"]["settings"]["cusum"].update(h="10.3")),
         "field 'h' is '10.3', expected a finite number"),
        (lambda p: _edit_json(p, lambda d: d["gyro"]["settings"]["chi2"].pop("threshold")),
         "field 'threshold' is missing"),
        (lambda p: _edit_json(p, lambda d: d["gyro"]["settings"]["sigma3"]["upper"].pop()),
         re.compile(r"field 'upper' has shape \((\d+),\), expected \((\d+),\)")),
    ],
    ids=["garbage", "empty", "truncated", "no-detector", "no-setting", "string-number",
         "no-field", "short-list"],
)
def test_damaged_thresholds_stop_tables_with_file_and_field(res, capsys, damage, expected):
    path = res / "tuning" / "thresholds.json"
    damage(path)
    line = _tables(capsys, res)
    assert str(path) in line
    if isinstance(expected, re.Pattern):  # one component short of the bank's, whatever its size
        m = expected.search(line)
        assert m and int(m.group(1)) + 1 == int(m.group(2)), line
    else:
        assert expected in line


def test_thresholds_lists_must_match_the_bank(res: Path) -> None:
    path = res / "tuning" / "thresholds.json"
    read_thresholds(path, {"thruster": ["cusum"]}, {"thruster": 6})
    with pytest.raises(ThresholdsError, match=r"setting 'tuned_sigma': field 'lower' has shape"):
        read_thresholds(path, None, {"thruster": 5})


def test_campaign_shard_rejects_damaged_thresholds(res: Path, capsys) -> None:
    path = res / "tuning" / "thresholds.json"
    _edit_json(path, lambda d: d["gyro"]["settings"]["adaptive"].update(window="100"))
    line = _cli(capsys, "campaign-shard", "--config", res / "config.json", "--shard",
                "None_0_0", "--thresholds", path, "--detectors", res / "design" / "thruster.json",
                res / "design" / "gyro.json", "--out", res / "x.parquet", "--timing",
                res / "t.parquet")
    assert "setting 'adaptive': field 'window' is '100'" in line
    assert not (res / "x.parquet").exists()


# -- campaign outcomes ---------------------------------------------------------------------


def _rewrite(path: Path, edit) -> None:
    t = pq.read_table(path)
    pq.write_table(edit(t).replace_schema_metadata(t.schema.metadata), path)


SHARD = "Thruster2Open_50_0.parquet"


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
         "not a readable campaign outcome file"),
        (lambda p: p.write_bytes(b"PAR1" + bytes(range(256)) * 4 + b"PAR1"),
         "not a readable campaign outcome file"),
        (lambda p: _rewrite(p, lambda t: t.set_column(t.schema.get_field_index("run"), "run",
                                                      pc.cast(t["run"], pa.float64()))),
         "outcome column 'run' has type double, expected int64"),
        (lambda p: _rewrite(p, lambda t: t.slice(0, 0)), "rows of shard Thruster2Open_50_0 "
                                                         "are missing"),
        (lambda p: _rewrite(p, lambda t: pa.concat_tables([t, t.slice(0, 1)])), "duplicates row"),
        (lambda p: _rewrite(p, lambda t: t.slice(1)), "1 of the {rows} rows"),
        (lambda p: _rewrite(p, lambda t: t.set_column(
            t.schema.get_field_index("detection_time"), "detection_time",
            pc.multiply(t["detection_time"], 1e6))), "field 'detection_time' is"),
        (lambda p: _rewrite(p, lambda t: t.set_column(
            t.schema.get_field_index("diagnosis"), "diagnosis",
            pa.array(["Thruster4Closed|Gyro1Null"] * t.num_rows))), "field 'diagnosis' is"),
    ],
    ids=["truncated", "garbage", "wrong-type", "zero-rows", "duplicated", "missing-run",
         "scaled", "foreign-diagnosis"],
)
def test_damaged_campaign_shard_stops_tables_naming_the_shard(res, capsys, damage, expected):
    path = res / "campaign" / SHARD
    rows = pq.read_table(path).num_rows  # a shard holds one row per (setting, run)
    damage(path)
    line = _tables(capsys, res)
    assert str(path) in line and expected.format(rows=rows) in line


def test_missing_or_repeated_shard_file_is_rejected(res: Path, capsys) -> None:
    files = sorted((res / "campaign").glob("*.parquet"))
    assert "has no outcome file" in _tables(capsys, res, files[1:])
    assert "already read from" in _tables(capsys, res, [*files, files[0]])


def test_outcomes_unchanged_on_valid_files(res: Path, cfg: dict) -> None:
    files = sorted((res / "campaign").glob("*.parquet"))
    thresholds = read_thresholds(res / "tuning" / "thresholds.json")
    checked, plain = read_outcomes(files, cfg, thresholds), read_outcomes(files)
    assert _same_rows(checked, plain) and len(checked) > 0


# -- models and banks ----------------------------------------------------------------------


def _edit_npz(path: Path, **fields) -> None:
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(fields)
    with open(path, "wb") as f:
        np.savez(f, **data)


MODEL = "ss_torque_gyro.npz"


def test_model_meta_emptied_is_a_model_file_error(res: Path, capsys) -> None:
    path = res / "models" / MODEL
    _edit_npz(path, meta=np.str_("{}"))
    with pytest.raises(ModelFileError, match=r"field 'meta.inputs' is None"):
        load_model(path, TS)
    line = _cli(capsys, "design", "--config", res / "config.json", "--ident",
                res / "data" / "ident.parquet", "--tune", res / "data" / "tune.parquet",
                "--models", *sorted((res / "models").glob("*.npz")),
                "--out-dir", res / "design2")
    assert str(path) in line and "meta.inputs" in line


def test_model_with_another_ts_is_rejected(res: Path) -> None:
    path = res / "models" / MODEL
    load_model(path, TS)
    with pytest.raises(ModelFileError, match=r"field 'ts' is 0.1 s, the config's ts is 0.2 s"):
        load_model(path, 0.2)


def test_unstable_observer_is_rejected(res: Path) -> None:
    path = res / "models" / MODEL
    with np.load(path) as z:
        n, nl = z["A"].shape[0], z["C"].shape[0]
    _edit_npz(path, A=1.5 * np.eye(n), H=np.zeros((n, nl)))
    with pytest.raises(ModelFileError, match=r"ρ\(A − HC\) = 1.5 >= 1"):
        load_model(path, TS)
    bank = res / "design" / "thruster_bank.npz"
    with np.load(bank) as z:
        n, nl = z["obs0.A"].shape[0], z["obs0.C"].shape[0]
    _edit_npz(bank, **{"obs0.A": 1.5 * np.eye(n), "obs0.H": np.zeros((n, nl))})
    with pytest.raises(ResidualFileError, match=r"obs0 .*ρ\(A − HC\) = 1.5"):
        load_bank(bank)


# -- detectors -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("selected", [0, 1, 99], "field 'selected' is [0, 1, 99], expected integers 0..11"),
        ("window", 0, "field 'window' is 0, expected integers >= 1"),
        ("window", -5, "field 'window' is -5"),
        ("window", "10", "field 'window' is '10'"),
        ("burn_in", -1, "field 'burn_in' is -1"),
        ("faults", ["Thruster2Open", "Thruster9Stuck", "Thruster4Open", "Thruster4Closed"],
         "unknown fault name 'Thruster9Stuck'"),
        ("signature", [[1, 0, 0]], "field 'signature' has shape (1, 3)"),
    ],
)
def test_damaged_detector_is_a_detector_error(res: Path, field, value, expected) -> None:
    path = res / "design" / "thruster.json"
    Detector.load(path)
    _edit_json(path, lambda d: d.update({field: value}))
    with pytest.raises(DetectorError) as e:
        Detector.load(path)
    assert str(path) in str(e.value) and expected in str(e.value)


def test_detector_missing_a_config_fault_stops_the_shard(res: Path, capsys) -> None:
    # A detector without a campaign fault would judge nothing in that fault's shards.
    path = res / "design" / "thruster.json"
    _edit_json(path, lambda d: d.update(faults=d["faults"][1:], signature=d["signature"][1:]))
    line = _cli(capsys, "campaign-shard", "--config", res / "config.json", "--shard",
                "Thruster2Open_50_0", "--thresholds", res / "tuning" / "thresholds.json",
                "--detectors", path, "--out", res / "x.parquet", "--timing", res / "t.parquet")
    assert str(path) in line and "field 'faults'" in line


# -- sweeps --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (lambda p: p.write_text(""), "header is []"),
        (lambda p: p.write_text(p.read_text().splitlines()[0] + "\n"), "no rows"),
        (lambda p: p.write_text(p.read_text().replace("\t1\n", "\t0\n")), "0 selected orders"),
        (lambda p: p.write_text("\n".join(p.read_text().splitlines()[:2])[:-9] + "\n"),
         "fields, expected 16"),
    ],
    ids=["empty", "header-only", "none-selected", "cut-row"],
)
def test_damaged_sweep_stops_vaf_table(res: Path, capsys, damage, expected) -> None:
    sweeps = sorted((res / "ident" / "sweep").glob("*.tsv"))
    damage(sweeps[0])
    line = _cli(capsys, "vaf-table", "--sweeps", *sweeps, "--order-sweep", res / "o.tsv",
                "--vaf-table", res / "v.tsv")
    assert str(sweeps[0]) in line and expected in line
    assert not (res / "v.tsv").exists()


# -- telemetry -----------------------------------------------------------------------------


def _scale(t: pa.Table, col: str, k: float) -> pa.Table:
    return t.set_column(t.schema.get_field_index(col), col, pc.multiply(t[col], k))


@pytest.mark.parametrize(
    ("name", "damage", "expected"),
    [
        ("ident", lambda t: pa.concat_tables([t.slice(0, 100), t.slice(105)]),
         "field 'time': step 0.6"),
        ("ident", lambda t: _scale(t, "gyro.g1", 1e6), "column 'gyro.g1'"),
        ("ident", lambda t: _scale(t, "torque.demand_x", 1e6), "column 'torque.demand_x'"),
        ("ident", lambda t: _scale(t, "attitude.roll", 1e6), "column 'attitude.roll'"),
        ("ident", lambda t: _scale(t, "cpse.duration1", 1e6), "outside the control cycle"),
        ("ident", lambda t: _scale(t, "thruster.t1", 2.0), "is not a flag"),
        ("ident", lambda t: _scale(t, "quaternion.q0", 1.01), "group 'quaternion': norm"),
        ("tune", lambda t: pa.concat_tables([t.slice(0, 1490), t.slice(1500)]),
         "run 0 ends at sample 1489 of 1500 without a failure flag"),
    ],
    ids=["gap", "gyro", "torque", "attitude", "duration", "flag", "quaternion", "cut-run"],
)
def test_implausible_telemetry_is_rejected(res, capsys, name, damage, expected) -> None:
    path = res / "data" / f"{name}.parquet"
    telemetry_files.read(path, ts=TS)
    t = pq.read_table(path)
    pq.write_table(damage(t).replace_schema_metadata(t.schema.metadata), path)
    telemetry_files.read(path)  # a valid Telemetry, but not the pipeline's
    with pytest.raises(signals.TelemetryError) as e:
        telemetry_files.read(path, ts=TS)
    assert str(path) in str(e.value) and expected in str(e.value)


def test_telemetry_with_the_end_of_every_run_cut_is_rejected(res: Path) -> None:
    # Every run shortened by the same 10 samples is a valid time grid, only a shorter one
    # than the study's: only n_samples tells.
    path = res / "data" / "ident.parquet"
    t = pq.read_table(path)
    cut = pc.less(t["time"], pc.subtract(pc.max(t["time"]), pa.scalar(0.95)))
    pq.write_table(t.filter(cut).replace_schema_metadata(t.schema.metadata), path)
    telemetry_files.read(path, ts=TS)
    with pytest.raises(signals.TelemetryError, match="n_samples is 1500"):
        telemetry_files.read(path, ts=TS, n_samples=1500)


def test_telemetry_with_another_sample_time_stops_the_models_stage(res: Path, capsys) -> None:
    other = res.parent / "ts.yaml"
    other.write_text("ts: 0.2\nn_samples: 750\n")
    c = config.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml", other)
    config.write_resolved(c, res / "config2.json")
    line = _cli(capsys, "models", "--config", res / "config2.json", "--model", "ss_torque_gyro",
                "--ident", res / "data" / "ident.parquet",
                "--valid", res / "data" / "valid.parquet", "--sweep", res / "s.tsv",
                "--vaf-plot", res / "a.png", "--sv-plot", res / "b.png",
                "--out", res / "m.npz")
    assert "ident.parquet: field 'time': step 0.1" in line and "ts = 0.2 s" in line


# -- Parquet page checksums ----------------------------------------------------------------


def _flip(data: bytes, rng: np.random.Generator, lo: int, hi: int, width: int) -> bytes:
    off = int(rng.integers(lo, hi - width))
    b = bytearray(data)
    b[off : off + width] = bytes(x ^ (int(rng.integers(1, 256))) for x in b[off : off + width])
    return bytes(b)


def test_flipped_bytes_in_telemetry_parquet_never_read_as_other_numbers(res, tmp_path) -> None:
    src = res / "data" / "valid.parquet"
    ref = telemetry_files.read(src, ts=TS)
    data = src.read_bytes()
    footer = int.from_bytes(data[-8:-4], "little") + 8  # metadata length + length + magic
    rng = np.random.default_rng(13)
    bad = tmp_path / "flipped.parquet"
    counts = {"typed": 0, "identical": 0}
    # Single bytes anywhere in the data pages, 8 bytes in the footer (schema, metadata).
    cases = [(1, 4, len(data) - footer)] * 40 + [(8, len(data) - footer, len(data) - 8)] * 40
    for width, lo, hi in cases:
        bad.write_bytes(_flip(data, rng, lo, hi, width))
        try:
            got = telemetry_files.read(bad, ts=TS)
        except signals.TelemetryError:
            counts["typed"] += 1
            continue
        assert got.equals(ref), f"{width}-byte flip read back as other data"
        counts["identical"] += 1
    assert counts["typed"] >= 70, counts  # the checksums catch (nearly) every flip


# -- temporary files -----------------------------------------------------------------------


def test_stale_temp_files_of_the_target_only_are_removed(tmp_path: Path) -> None:
    target = tmp_path / "x.parquet"
    stale = fileio.temp_name(target)
    other = fileio.temp_name(tmp_path / "y.parquet")
    odd = tmp_path / ".x.parquet.notatemp.tmp.parquet"
    fresh = fileio.temp_name(target)
    for p in (stale, other, odd, fresh):
        p.write_bytes(b"half")
    old = time.time() - 3600
    for p in (stale, other, odd):
        os.utime(p, (old, old))
    future = time.time() + 3600
    os.utime(fresh, (future, future))  # written after this process started: in use
    fileio.write_text(target, "done")
    assert target.read_text() == "done"
    assert not stale.exists() and other.exists() and odd.exists() and fresh.exists()


def test_every_atomic_write_fsyncs_file_and_directory(tmp_path, monkeypatch) -> None:
    synced: list[str] = []
    real = os.fsync

    def spy(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}") if Path("/proc/self/fd").exists()
                      else str(fd))
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    target = tmp_path / "plot.txt"
    with fileio.atomic_path(target) as tmp:
        tmp.write_text("written by a library that does not fsync")
    assert len(synced) == 2
    if Path("/proc/self/fd").exists():
        assert synced[0].endswith(".tmp.txt") and synced[1] == str(tmp_path)


def test_kill_during_write_then_rerun_leaves_no_temp_and_a_complete_file(
    tmp_path, subprocess_env
) -> None:
    target = tmp_path / "tel.parquet"
    script = textwrap.dedent(f"""
        import sys, time
        import pyarrow.parquet as pq
        from mexfdi.files import telemetry as telemetry_files
        tel = telemetry_files.read(sys.argv[1])
        if sys.argv[2] == "hang":
            real = pq.write_table
            def slow(table, where, **kw):
                real(table.slice(0, 10), where, **kw)
                print("writing", flush=True)
                time.sleep(60)
            pq.write_table = slow
        telemetry_files.write_parquet({str(target)!r}, tel)
        print("done", flush=True)
    """)
    src = tmp_path / "src.parquet"
    tel = Telemetry.from_arrays(np.arange(50) * TS, np.zeros((1, 50, len(signals.COLUMNS))),
                                   metadata={"scenario": "x"})
    telemetry_files.write_parquet(src, tel)
    cmd = [sys.executable, "-c", script, str(src)]
    proc = subprocess.Popen([*cmd, "hang"], stdout=subprocess.PIPE, text=True, env=subprocess_env)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not target.exists()
    assert len(list(tmp_path.glob(".tel.parquet.*.tmp.parquet"))) == 1  # the killed writer's
    time.sleep(0.05)  # the rerun starts after the killed file's last write
    done = subprocess.run([*cmd, "ok"], capture_output=True, text=True, env=subprocess_env,
                          timeout=60)
    assert done.stdout.strip() == "done", done.stderr[-2000:]
    assert list(tmp_path.glob(".*.tmp*")) == []
    assert telemetry_files.read(target).equals(tel)


# -- fuzz: damaged files fed to each reader ------------------------------------------------


def _damage_table(t: pa.Table, kind: str, draw) -> pa.Table:
    if kind == "delete":
        k = draw(st.integers(0, t.num_rows - 1))
        n = draw(st.integers(1, 5))
        return pa.concat_tables([t.slice(0, k), t.slice(k + n)])
    names = [c for c in t.column_names if pa.types.is_floating(t.schema.field(c).type)]
    col = draw(st.sampled_from(names))
    i = t.schema.get_field_index(col)
    if kind == "scale":
        return t.set_column(i, col, pc.multiply(t[col], 1e6))
    return t.set_column(i, col, pc.cast(t[col], pa.string()))  # a type swapped


DAMAGES = ("truncate", "flip", "delete", "scale", "swap")


@seed(13)
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_damaged_parquet_files(study: Path, tmp_path_factory, cfg: dict, data) -> None:
    """Telemetry and campaign shards: identical data, or the reader's typed error."""
    res = study / "results"
    thresholds = read_thresholds(res / "tuning" / "thresholds.json")
    which = data.draw(st.sampled_from(["telemetry", "outcomes"]))
    src = res / "data" / "tune.parquet" if which == "telemetry" else res / "campaign" / SHARD
    kind = data.draw(st.sampled_from(DAMAGES))
    raw = src.read_bytes()
    bad = tmp_path_factory.mktemp("fuzz") / src.name
    if kind == "truncate":
        bad.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    elif kind == "flip":
        rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
        bad.write_bytes(_flip(raw, rng, 0, len(raw), data.draw(st.sampled_from([1, 8]))))
    else:
        t = pq.read_table(src)
        damaged = _damage_table(t, kind, data.draw)
        pq.write_table(damaged.replace_schema_metadata(t.schema.metadata), bad)
    if which == "telemetry":
        try:
            got = telemetry_files.read(bad, ts=TS)
        except signals.TelemetryError as e:
            assert str(bad) in str(e)
            return
        assert got.equals(telemetry_files.read(src, ts=TS))
    else:
        others = [p for p in sorted((res / "campaign").glob("*.parquet")) if p.name != SHARD]
        try:
            got = read_outcomes([*others, bad], cfg, thresholds)
        except OutcomeError as e:
            assert str(bad) in str(e)
            return
        ref = read_outcomes([*others, src], cfg, thresholds)
        assert _same_rows(got, ref)


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    def norm(v):
        return "nan" if isinstance(v, float) and np.isnan(v) else v

    return [{k: norm(v) for k, v in r.items()} for r in a] == [
        {k: norm(v) for k, v in r.items()} for r in b
    ]


def _json_damage(doc, draw):
    """Delete a key, swap a number for a string, or scale a number, somewhere in ``doc``."""
    paths = []

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                paths.append((*path, k))
                walk(v, (*path, k))
        elif isinstance(x, list) and x:
            paths.append((*path, 0))
            walk(x[0], (*path, 0))

    walk(doc, ())
    path = draw(st.sampled_from(paths))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    kind = draw(st.sampled_from(["delete", "swap"]))
    if kind == "delete" and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = str(parent[path[-1]]) if not isinstance(parent[path[-1]], str) else 7
    return path, kind


@seed(17)
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_damaged_json_npz_and_tsv(study: Path, tmp_path_factory, data) -> None:
    """thresholds.json, detector JSON, model .npz, sweep TSV: truncated, a key deleted or a
    type swapped (JSON), bytes flipped (.npz, whose zip members carry CRC-32s): the typed
    error, or data equal to the original."""
    res = study / "results"
    work = tmp_path_factory.mktemp("fuzz")
    which = data.draw(st.sampled_from(["thresholds", "detector", "model", "sweep"]))
    if which == "thresholds":
        src, err = res / "tuning" / "thresholds.json", ThresholdsError

        def read(p):  # what the campaign and the tables use
            doc = read_thresholds(p, {"thruster": [], "gyro": []})
            return {d: (e["settings"], e["headline"]["setting"]) for d, e in doc.items()}
    elif which == "detector":
        for f in ("thruster.json", "thruster_bank.npz"):
            shutil.copy(res / "design" / f, work / f)
        src, err = res / "design" / "thruster.json", (DetectorError, ResidualFileError)

        def read(p):
            d = Detector.load(p)
            return (d.faults, d.selected, d.signature.tolist(), d.residual_names, d.window,
                    d.burn_in, d.isolation, d.name)
    elif which == "model":
        src, err = res / "models" / MODEL, ModelFileError

        def read(p):
            m = load_model(p, TS)
            return [m.A.tolist(), m.B.tolist(), m.C.tolist(), m.D.tolist(), m.H.tolist(),
                    m.x0.tolist(), m.ts, m.meta]
    else:
        src, err = sorted((res / "ident" / "sweep").glob("*.tsv"))[0], SweepFileError
        read = read_sweep
    bad = work / src.name
    raw = src.read_bytes()
    kind = data.draw(st.sampled_from(["truncate", "structure"]))
    if kind == "truncate":
        bad.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    elif which in ("thresholds", "detector"):
        doc = json.loads(raw)
        _json_damage(doc, data.draw)
        bad.write_text(json.dumps(doc))
    elif which == "model":
        rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
        bad.write_bytes(_flip(raw, rng, 0, len(raw), data.draw(st.sampled_from([1, 8]))))
    else:
        lines = raw.decode().splitlines()
        k = data.draw(st.integers(0, len(lines) - 1))
        bad.write_text("\n".join(lines[:k] + lines[k + 1 :]) + "\n")  # a row deleted
    try:
        got = read(bad)
    except err as e:
        assert str(bad) in str(e) or str(work) in str(e)
        return
    if which == "sweep" and kind == "structure":
        # A deleted unselected order is another (shorter) sweep, not a damaged file.
        assert got == [r for r in read(src) if r in got]
        return
    assert json.dumps(got, default=str) == json.dumps(read(src), default=str)


# -- swapped and stale files: the metadata they carry, checked against the config -----------


def _models_cli(capsys, res: Path, ident: Path, valid: Path) -> str:
    return _cli(capsys, "models", "--config", res / "config.json", "--model", "ss_torque_gyro",
                "--ident", ident, "--valid", valid, "--sweep", res / "s.tsv",
                "--vaf-plot", res / "a.png", "--sv-plot", res / "b.png", "--out", res / "m.npz")


def test_swapped_telemetry_stops_the_stage_that_reads_it(res: Path, capsys) -> None:
    # ident and valid swapped, tune replaced by ident: each was read as the other.
    data = res / "data"
    line = _models_cli(capsys, res, data / "valid.parquet", data / "ident.parquet")
    assert str(data / "valid.parquet") in line
    assert "metadata 'scenario' is 'valid', expected 'ident'" in line
    line = _cli(capsys, "thresholds", "--config", res / "config.json", "--tune",
                data / "ident.parquet", "--detectors", res / "design" / "thruster.json",
                "--out-dir", res / "tuning2")
    assert "metadata 'scenario' is 'ident', expected 'tune'" in line
    assert not (res / "tuning2").exists() or not list((res / "tuning2").iterdir())


def test_telemetry_of_another_config_stops_the_stage(res: Path, capsys) -> None:
    # A hand-edited config.json ran every later stage on the old telemetry.
    cfg = config.load(res / "config.json")
    cfg["tuning"]["persistence"] = int(cfg["tuning"]["persistence"]) + 1
    (res / "config.json").write_text(json.dumps(cfg))
    line = _models_cli(capsys, res, res / "data" / "ident.parquet", res / "data" / "valid.parquet")
    assert "metadata 'config_hash' is" in line and config.config_hash(cfg) in line


def test_swapped_model_files_stop_the_design(res: Path, capsys) -> None:
    models = res / "models"
    a, b = models / "ss_torque_gyro.npz", models / "ss_thruster_gyro.npz"
    tmp = models / "x.tmp"
    a.rename(tmp)
    b.rename(a)
    tmp.rename(b)
    with pytest.raises(ModelFileError, match=r"field 'meta.name' is 'ss_thruster_gyro', "
                       r"expected 'ss_torque_gyro'"):
        load_model(a, TS, "ss_torque_gyro")
    line = _cli(capsys, "design", "--config", res / "config.json", "--ident",
                res / "data" / "ident.parquet", "--tune", res / "data" / "tune.parquet",
                "--models", *sorted(models.glob("*.npz")), "--out-dir", res / "design2")
    assert "field 'meta.name'" in line
