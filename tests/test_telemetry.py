"""Tests of the telemetry modules: the catalogue (signals), in-memory validation (telemetry),
Parquet and MCAP I/O (telemetry_files)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import hypothesis.extra.numpy as hnp
import jsonschema
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import SeekingReader, make_reader
from mcap.writer import Writer

from mexfdi import signals
from mexfdi.files import telemetry as telemetry_files
from mexfdi.telemetry import Telemetry

K = len(signals.COLUMNS)
FORMATS = [".parquet", ".mcap"]


def make(
    n_valid: tuple[int, ...] = (40, 17, 1), seed: int = 0, meta: dict[str, str] | None = None
) -> Telemetry:
    """Random telemetry with runs of different valid lengths on a 0.1 s grid."""
    rng = np.random.default_rng(seed)
    samples = max(n_valid)
    data = rng.normal(size=(len(n_valid), samples, K)) * 10.0 ** rng.integers(-8, 8, size=K)
    meta = {"config_hash": "abc123", "seed": "42", "fault": "Gyro1Drift"} if meta is None else meta
    return Telemetry.from_arrays(np.arange(samples) * 0.1, data, np.array(n_valid), meta)


def assert_same(a: Telemetry, b: Telemetry) -> None:
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.n_valid, b.n_valid)
    assert np.array_equal(a.data, b.data, equal_nan=True)
    assert a.metadata == b.metadata
    assert a.equals(b)


def rewrite_mcap(src: Path, dst: Path, edit: Any = None, drop_topic: str | None = None) -> None:
    """Copy an MCAP file message by message, letting ``edit(topic, msg)`` alter decoded JSON."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        writer = Writer(out)
        writer.start()
        ids = {}
        for ch in summary.channels.values():
            if ch.topic == drop_topic:
                continue
            s = summary.schemas[ch.schema_id]
            sid = writer.register_schema(s.name, s.encoding, s.data)
            ids[ch.id] = writer.register_channel(ch.topic, ch.message_encoding, sid)
        for _, ch, m in reader.iter_messages(log_time_order=False):
            if ch.id not in ids:
                continue
            msg = json.loads(m.data)
            if edit is not None:
                msg = edit(ch.topic, msg)
            writer.add_message(ids[ch.id], m.log_time, json.dumps(msg).encode(), m.publish_time)
        for md in reader.iter_metadata():
            writer.add_metadata(md.name, md.metadata)
        writer.finish()


def rewrite_parquet(src: Path, dst: Path, edit: Any) -> None:
    """Copy a Parquet file with ``edit(table) -> table``, keeping the file metadata."""
    table = pq.read_table(src)
    pq.write_table(edit(table).replace_schema_metadata(table.schema.metadata), dst)


def set_column(table: pa.Table, name: str, values: np.ndarray) -> pa.Table:
    i = table.schema.get_field_index(name)
    array = pa.array(values)
    return table.set_column(i, pa.field(name, array.type), array)


# --- catalogue ---------------------------------------------------------------------------


def test_catalogue_groups_sizes_and_order() -> None:
    sizes = {g: len(c) for g, c in signals.GROUPS.items()}
    assert sizes == {
        "cpse": 18,
        "torque": 6,
        "thruster": 8,
        "gyro": 6,
        "attitude": 3,
        "quaternion": 4,
        "disturbance": 3,
        "failure": 3,
    }
    assert list(sizes) == list(sizes.keys())  # insertion order is the catalogue order
    assert list(signals.GROUPS) == [
        "cpse",
        "torque",
        "thruster",
        "gyro",
        "attitude",
        "quaternion",
        "disturbance",
        "failure",
    ]
    assert len(set(signals.COLUMNS)) == len(signals.COLUMNS) == 51
    assert signals.COLUMNS == tuple(c for cols in signals.GROUPS.values() for c in cols)
    cpse = [c.split(".")[1] for c in signals.GROUPS["cpse"]]
    assert cpse == [f"flag{k}" for k in range(1, 9)] + [f"duration{k}" for k in range(1, 9)] + [
        "delay",
        "mode",
    ]
    assert signals.GROUPS["torque"][0] == "torque.demand_x"
    assert signals.GROUPS["torque"][3] == "torque.applied_x"
    assert signals.GROUPS["thruster"] == tuple(f"thruster.t{k}" for k in range(1, 9))
    assert signals.GROUPS["gyro"] == tuple(f"gyro.g{k}" for k in range(1, 7))
    assert signals.GROUPS["attitude"] == ("attitude.roll", "attitude.pitch", "attitude.yaw")
    assert signals.GROUPS["quaternion"] == tuple(f"quaternion.q{k}" for k in range(4))
    assert signals.GROUPS["disturbance"] == ("disturbance.x", "disturbance.y", "disturbance.z")
    assert signals.GROUPS["failure"] == ("failure.attitude", "failure.torque", "failure.rate")
    assert all(s.unit and s.description for s in signals.SIGNALS)
    assert {s.unit for s in signals.SIGNALS if s.group == "gyro"} == {"deg/s"}


def test_index_helpers() -> None:
    assert signals.index("cpse.flag1") == 0
    assert signals.index("gyro.g1") == 32
    assert [signals.COLUMNS[i] for i in signals.indices("gyro")] == list(signals.GROUPS["gyro"])
    with pytest.raises(signals.TelemetryError, match=r"gyro\.g7.*gyro\.g"):
        signals.index("gyro.g7")
    with pytest.raises(signals.TelemetryError, match="gyros"):
        signals.indices("gyros")


# --- in-memory validation ------------------------------------------------------------------


def test_telemetry_group_and_column_views() -> None:
    t = make()
    assert t.group("gyro").shape == (3, 40, 6)
    np.testing.assert_array_equal(t.group("gyro")[..., 0], t.column("gyro.g1"))
    assert np.isnan(t.data[1, 17:]).all() and np.isfinite(t.data[1, :17]).all()


def test_from_arrays_trims_to_longest_run() -> None:
    data = np.zeros((2, 10, K))
    t = Telemetry.from_arrays(np.arange(10.0), data, np.array([6, 4]))
    assert t.samples == 6 and t.runs == 2
    assert np.isnan(t.data[1, 4:]).all() and not np.isnan(data).any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"time": np.zeros((2, 2))}, "time must be 1-D"),
        ({"data": np.zeros((1, 3, K - 1))}, "data must have shape"),
        ({"n_valid": np.array([3, 3])}, "n_valid must have shape"),
        ({"n_valid": np.array([4])}, r"n_valid\[0\] = 4"),
        ({"n_valid": np.array([2])}, r"max\(n_valid\)"),
        ({"n_valid": np.array([3.0])}, "integer"),
        ({"time": np.array([0.0, 0.2, 0.1])}, r"strictly increasing at sample 2"),
        ({"metadata": {"seed": 42}}, r"metadata\['seed'\] = 42"),
        ({"metadata": {"mexfdi.schema_version": "9"}}, "reserved"),
    ],
)
def test_telemetry_rejects_bad_fields(kwargs: dict[str, Any], match: str) -> None:
    args = {"time": np.arange(3.0), "data": np.zeros((1, 3, K)), "n_valid": np.array([3])}
    args |= kwargs
    with pytest.raises(signals.TelemetryError, match=match):
        Telemetry(**args)


def test_telemetry_rejects_nan_inside_and_values_after_valid_part() -> None:
    data = np.zeros((2, 3, K))
    data[1, 2] = np.nan
    data[0, 1, signals.index("gyro.g2")] = np.nan
    with pytest.raises(signals.TelemetryError, match=r"'gyro\.g2'.*run 0, sample 1.*not finite"):
        Telemetry(np.arange(3.0), data, np.array([3, 2]))
    data[0, 1] = 0.0
    with pytest.raises(signals.TelemetryError, match="not NaN after n_valid"):
        Telemetry(np.arange(3.0), data, np.array([3, 1]))


# --- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", FORMATS)
def test_round_trip_runs_of_different_lengths(tmp_path: Path, suffix: str) -> None:
    t = make((40, 17, 1, 40))
    path = tmp_path / "sub" / f"ident{suffix}"
    telemetry_files.write(path, t)
    assert sorted(os.listdir(path.parent)) == [path.name]  # no temp file left behind
    assert_same(telemetry_files.read(path), t)


def test_mcap_small_blocks_round_trip(tmp_path: Path) -> None:
    t = make((23, 5))
    telemetry_files.write_mcap(tmp_path / "x.mcap", t, block=7)
    assert_same(telemetry_files.read_mcap(tmp_path / "x.mcap"), t)
    with pytest.raises(signals.TelemetryError, match="block"):
        telemetry_files.write_mcap(tmp_path / "y.mcap", t, block=0)


def test_parquet_layout(tmp_path: Path) -> None:
    t = make((5, 3))
    telemetry_files.write_parquet(tmp_path / "x.parquet", t)
    schema = pq.read_schema(tmp_path / "x.parquet")
    assert schema.names == ["run", "time", *signals.COLUMNS]
    assert schema.field("run").type == pa.int64()
    assert all(schema.field(c).type == pa.float64() for c in ["time", *signals.COLUMNS])
    assert schema.field("gyro.g1").metadata[b"unit"] == b"deg/s"
    assert schema.metadata[b"mexfdi.schema_version"] == telemetry_files.SCHEMA_VERSION.encode()
    assert schema.metadata[b"fault"] == b"Gyro1Drift"
    table = pq.read_table(tmp_path / "x.parquet")
    assert table.num_rows == 8
    assert table.column("run").to_pylist() == [0] * 5 + [1] * 3


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def telemetries(draw: st.DrawFn) -> Telemetry:
    runs = draw(st.integers(1, 3))
    samples = draw(st.integers(1, 12))
    n_valid = draw(hnp.arrays(np.int64, runs, elements=st.integers(1, samples)))
    n_valid[draw(st.integers(0, runs - 1))] = samples
    time = np.sort(draw(hnp.arrays(np.float64, samples, elements=st.floats(0, 1e9), unique=True)))
    data = draw(hnp.arrays(np.float64, (runs, samples, K), elements=finite))
    keys = st.text(min_size=1, max_size=8).filter(lambda k: not k.startswith("mexfdi."))
    meta = draw(st.dictionaries(keys, st.text(max_size=20), max_size=3))
    return Telemetry.from_arrays(time, data, n_valid, meta)


@settings(max_examples=40, deadline=None)
@given(t=telemetries(), block=st.integers(1, 5))
def test_round_trip_is_exact_for_any_finite_values(t: Telemetry, block: int) -> None:
    # tmp_path is function-scoped and hypothesis reuses it across examples; use our own dir.
    with tempfile.TemporaryDirectory() as d:
        telemetry_files.write_mcap(Path(d) / "x.mcap", t, block=block)
        telemetry_files.write_parquet(Path(d) / "x.parquet", t)
        assert_same(telemetry_files.read_mcap(Path(d) / "x.mcap"), t)
        assert_same(telemetry_files.read_parquet(Path(d) / "x.parquet"), t)


# --- MCAP layout ---------------------------------------------------------------------------


def test_mcap_channels_schemas_and_messages(tmp_path: Path) -> None:
    t = make((25, 10))
    path = tmp_path / "x.mcap"
    telemetry_files.write_mcap(path, t, block=10)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert sorted(channels) == sorted(f"/mexfdi/{g}" for g in signals.GROUPS)
        validators = {}
        for g in signals.GROUPS:
            ch = channels[f"/mexfdi/{g}"]
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(doc)
            assert set(doc["properties"]) == {"run", "time"} | {
                c.split(".")[1] for c in signals.GROUPS[g]
            }
            assert all("[" in p["description"] for k, p in doc["properties"].items() if k != "run")
            validators[ch.id] = jsonschema.Draft202012Validator(doc)
            # 3 blocks for run 0 (10+10+5), 1 for run 1
            assert summary.statistics.channel_message_counts[ch.id] == 4
        seen = 0
        for _, ch, m in reader.iter_messages(log_time_order=False):
            msg = json.loads(m.data)
            validators[ch.id].validate(msg)
            assert m.log_time == m.publish_time == round(msg["time"][0] * 1e9)
            assert len(msg["time"]) <= 10
            seen += 1
        assert seen == 4 * len(signals.GROUPS)
        bad = dict(msg, run="zero")
        with pytest.raises(jsonschema.ValidationError):
            validators[ch.id].validate(bad)
        (md,) = [r for r in reader.iter_metadata() if r.name == "mexfdi"]
        version = telemetry_files.SCHEMA_VERSION
        assert md.metadata == {**t.metadata, "mexfdi.schema_version": version}


def test_json_schema_unknown_group() -> None:
    with pytest.raises(signals.TelemetryError, match="gyros"):
        telemetry_files.json_schema("gyros")


# --- bad files -----------------------------------------------------------------------------


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    t = make((6, 4))
    paths = {s: tmp_path / f"good{s}" for s in FORMATS}
    for p in paths.values():
        telemetry_files.write(p, t)
    return paths


def test_parquet_missing_column(files: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.parquet"
    rewrite_parquet(files[".parquet"], bad, lambda t: t.drop_columns(["gyro.g3"]))
    with pytest.raises(signals.TelemetryError, match=r"bad\.parquet.*'gyro\.g3' missing"):
        telemetry_files.read_parquet(bad)


@pytest.mark.parametrize(
    ("column", "edit", "match"),
    [
        (
            "time",
            lambda v: v[[0, 2, 1, *range(3, v.size)]],
            r"time not strictly increasing in run 0",
        ),
        ("time", lambda v: np.where(np.arange(v.size) == 7, v + 1e-9, v), "one time grid"),
        ("run", lambda v: v + 1, "run = 1 at row 0"),
        ("run", lambda v: np.where(v == 1, 2, v), "run 1 missing"),
        ("gyro.g1", lambda v: np.where(np.arange(v.size) == 3, np.nan, v), r"'gyro\.g1'.*sample 3"),
    ],
)
def test_parquet_bad_values(
    files: dict[str, Path], tmp_path: Path, column: str, edit: Any, match: str
) -> None:
    bad = tmp_path / "bad.parquet"

    def change(table: pa.Table) -> pa.Table:
        return set_column(table, column, edit(table.column(column).to_numpy()))

    rewrite_parquet(files[".parquet"], bad, change)
    with pytest.raises(signals.TelemetryError, match=match):
        telemetry_files.read_parquet(bad)


def test_parquet_wrong_type_and_version(files: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.parquet"
    rewrite_parquet(
        files[".parquet"],
        bad,
        lambda t: set_column(t, "cpse.mode", np.array(["x"] * t.num_rows)),
    )
    with pytest.raises(signals.TelemetryError, match=r"'cpse\.mode' has type string"):
        telemetry_files.read_parquet(bad)
    table = pq.read_table(files[".parquet"])
    pq.write_table(table.replace_schema_metadata({"mexfdi.schema_version": "0"}), bad)
    with pytest.raises(signals.TelemetryError, match=r"mexfdi\.schema_version = '0'"):
        telemetry_files.read_parquet(bad)


def test_mcap_missing_signal_channel_and_bad_time(files: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"

    def drop_g3(topic: str, msg: dict[str, Any]) -> dict[str, Any]:
        if topic == "/mexfdi/gyro":
            del msg["g3"]
        return msg

    rewrite_mcap(files[".mcap"], bad, drop_g3)
    with pytest.raises(signals.TelemetryError, match=r"bad\.mcap.*'gyro\.g3'.*missing"):
        telemetry_files.read_mcap(bad)

    rewrite_mcap(files[".mcap"], bad, drop_topic="/mexfdi/failure")
    with pytest.raises(signals.TelemetryError, match="'/mexfdi/failure' missing"):
        telemetry_files.read_mcap(bad)

    def swap_times(topic: str, msg: dict[str, Any]) -> dict[str, Any]:
        msg["time"][0], msg["time"][1] = msg["time"][1], msg["time"][0]
        return msg

    rewrite_mcap(files[".mcap"], bad, swap_times)
    with pytest.raises(signals.TelemetryError, match="time not strictly increasing"):
        telemetry_files.read_mcap(bad)

    def shift_torque(topic: str, msg: dict[str, Any]) -> dict[str, Any]:
        if topic == "/mexfdi/torque":
            msg["time"] = [x + 1.0 for x in msg["time"]]
        return msg

    rewrite_mcap(files[".mcap"], bad, shift_torque)
    with pytest.raises(signals.TelemetryError,
                       match=r"'/mexfdi/torque' covers other \(run, time\)"):
        telemetry_files.read_mcap(bad)

    def short_column(topic: str, msg: dict[str, Any]) -> dict[str, Any]:
        if topic == "/mexfdi/attitude":
            msg["yaw"] = msg["yaw"][:-1]
        return msg

    rewrite_mcap(files[".mcap"], bad, short_column)
    with pytest.raises(signals.TelemetryError, match=r"'attitude\.yaw' has \d+ values"):
        telemetry_files.read_mcap(bad)


def test_mcap_messages_disagreeing_with_summary(
    files: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Simulates a file whose data section lost messages the summary still counts.
    real = SeekingReader.iter_messages

    def lose_last(self: SeekingReader, *args: Any, **kwargs: Any) -> Any:
        return list(real(self, *args, **kwargs))[:-1]

    monkeypatch.setattr(SeekingReader, "iter_messages", lose_last)
    with pytest.raises(signals.TelemetryError, match="summary counts"):
        telemetry_files.read_mcap(files[".mcap"])


@pytest.mark.parametrize("suffix", FORMATS)
def test_garbage_truncated_and_missing_files(
    files: dict[str, Path], tmp_path: Path, suffix: str
) -> None:
    garbage = tmp_path / f"garbage{suffix}"
    garbage.write_bytes(b"definitely not telemetry" * 10)
    with pytest.raises(signals.TelemetryError, match=rf"garbage\{suffix}"):
        telemetry_files.read(garbage)
    truncated = tmp_path / f"truncated{suffix}"
    blob = files[suffix].read_bytes()
    truncated.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(signals.TelemetryError, match=rf"truncated\{suffix}"):
        telemetry_files.read(truncated)
    with pytest.raises(signals.TelemetryError, match=rf"missing\{suffix}: no such"):
        telemetry_files.read(tmp_path / f"missing{suffix}")


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(signals.TelemetryError, match=r"'\.csv'"):
        telemetry_files.write(tmp_path / "x.csv", make())
    with pytest.raises(signals.TelemetryError, match=r"'\.csv'"):
        telemetry_files.read(tmp_path / "x.csv")
    assert not list(tmp_path.iterdir())


def test_mcap_rejects_negative_time(tmp_path: Path) -> None:
    t = Telemetry(np.array([-1.0, 0.0]), np.zeros((1, 2, K)), np.array([2]))
    with pytest.raises(signals.TelemetryError, match=r"time\[0\] = -1\.0"):
        telemetry_files.write_mcap(tmp_path / "x.mcap", t)
    assert not list(tmp_path.iterdir())


# --- atomic writes -------------------------------------------------------------------------


class BoomError(RuntimeError):
    pass


def test_failing_parquet_write_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def half_then_fail(table: pa.Table, where: Any, **kwargs: Any) -> None:
        where.write(b"PAR1 half a file")
        raise BoomError("disk full")

    monkeypatch.setattr(pq, "write_table", half_then_fail)
    with pytest.raises(BoomError):
        telemetry_files.write_parquet(tmp_path / "x.parquet", make())
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("suffix", FORMATS)
def test_failing_write_keeps_previous_file(
    files: dict[str, Path], monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    before = files[suffix].read_bytes()
    calls = {"n": 0}
    real = Writer.add_message

    def fail_later(self: Writer, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] > 5:
            raise BoomError("interrupted")
        real(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "add_message", fail_later)

    def fail_at_once(*args: Any, **kwargs: Any) -> None:
        raise BoomError("interrupted")

    monkeypatch.setattr(pq, "write_table", fail_at_once)
    with pytest.raises(BoomError):
        telemetry_files.write(files[suffix], make((9, 2), seed=1))
    assert files[suffix].read_bytes() == before
    assert sorted(p.name for p in files[suffix].parent.iterdir()) == sorted(
        p.name for p in files.values()
    )


# --- documentation -------------------------------------------------------------------------


def test_docs_catalogue_matches_code() -> None:
    doc = (Path(__file__).parents[1] / "docs" / "telemetry.md").read_text(encoding="utf-8")
    rows = {}
    for line in doc.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].strip("`") in signals.COLUMNS:
            rows[cells[0].strip("`")] = (cells[1], cells[2])
    assert list(rows) == list(signals.COLUMNS)
    assert rows == {s.column: (s.unit, s.description) for s in signals.SIGNALS}


def _first_offence_by_mask(data, n_valid, tail=False):
    """:func:`first_offence` as its definition: the first True of each run's mask."""
    for r in range(data.shape[0]):
        n = int(n_valid[r])
        bad = ~np.isnan(data[r, n:]) if tail else ~np.isfinite(data[r, :n])
        if bad.any():
            k, j = (int(v) for v in np.argwhere(bad)[0])
            return r, k + (n if tail else 0), j
    return None


@pytest.mark.parametrize("seed", range(4))
def test_first_offence_is_the_first_of_the_masks(seed) -> None:
    # NaN and ±inf inside the valid part, a value after it, several offences per run and
    # runs of every length: the compiled pass stops where the masks' first True is.
    from mexfdi.telemetry import first_offence

    rng = np.random.default_rng(seed)
    data = rng.normal(size=(5, 60, 7))
    n_valid = rng.integers(1, 61, 5)
    for r, n in enumerate(n_valid):
        data[r, n:] = np.nan
    for _ in range(rng.integers(0, 4)):
        r, k, j = rng.integers(0, 5), rng.integers(0, 60), rng.integers(0, 7)
        data[r, k, j] = rng.choice([np.nan, np.inf, -np.inf, 1.0, -0.0])
    for tail in (False, True):
        assert first_offence(data, n_valid, tail) == _first_offence_by_mask(data, n_valid, tail)
    assert first_offence(data[:, :0], np.zeros(5, int)) is None
