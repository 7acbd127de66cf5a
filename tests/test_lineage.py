"""Lineage records: a results file changed since the stage that wrote it stops the stage
that reads it, with the file and its writer named; a deliberate edit is accepted by name and
marked on everything computed from it; a failed stage leaves no stale record."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from mexfdi import cli, lineage
from mexfdi.errors import LineageError
from mexfdi.fileio import write_text


@pytest.fixture(autouse=True)
def _fresh_journal(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.delenv(lineage.ACCEPT_ENV, raising=False)
    lineage.discard()
    yield
    lineage.discard()


def _stage(out: Path, text: str, reads: tuple[Path, ...] = (), name: str = "tables") -> None:
    """What the CLI does around one stage: its reads checked, its writes recorded."""
    for p in reads:
        lineage.check(p)
    write_text(out, text)
    lineage.write_records(name)


def test_a_written_file_is_recorded_and_an_edit_of_it_stops_its_reader(tmp_path) -> None:
    a = tmp_path / "tuning" / "thresholds.json"
    _stage(a, '{"h": 1.25}', name="merge-thresholds")
    rec = lineage.read_record(a)
    assert rec is not None and rec["sha256"] == lineage.sha256_file(a)
    assert rec["stage"] == "merge-thresholds" and rec["inputs"] == {} and rec["edited"] == []
    lineage.check(a)  # unchanged: read as it is
    a.write_text('{"h": 1.75}')  # one digit: still valid JSON
    with pytest.raises(LineageError) as info:
        lineage.check(a)
    msg = str(info.value)
    assert str(a) in msg and "`mexfdi merge-thresholds`" in msg and lineage.ACCEPT_ENV in msg


def test_an_accepted_edit_is_marked_on_everything_computed_from_it(tmp_path,
                                                                  monkeypatch) -> None:
    a, b, c = tmp_path / "a.json", tmp_path / "b.md", tmp_path / "c.md"
    _stage(a, "1", name="design")
    a.write_text("2")
    monkeypatch.setenv(lineage.ACCEPT_ENV, str(a))
    _stage(b, "from a", (a,))
    monkeypatch.delenv(lineage.ACCEPT_ENV)
    lineage.check(a)  # accepted once: its record now holds the edited file, marked
    assert lineage.read_record(a)["edited"] == [str(a)]
    lineage.discard()
    _stage(c, "from b", (b,))
    assert lineage.edits_behind([c]) == [str(a)]
    assert lineage.read_record(c)["inputs"] == {str(b): lineage.sha256_file(b)}


def test_a_stage_that_dies_after_rewriting_a_file_leaves_it_without_a_record(tmp_path) -> None:
    a = tmp_path / "a.tsv"
    _stage(a, "x\t1\n")
    write_text(a, "x\t2\n")  # the stage's new file, then the stage fails
    lineage.discard()
    assert lineage.read_record(a) is None
    lineage.check(a)  # no record, no false alarm of an edit


def _copy(study: Path, tmp_path: Path) -> Path:
    work = tmp_path / "work"
    shutil.copytree(study / "results", work / "results", symlinks=True)
    return work


def _tables(work: Path) -> list[str]:
    res = work / "results"
    return ["tables", "--config", str(res / "config.json"),
            "--outcomes", *sorted(str(p) for p in (res / "campaign").glob("*.parquet")),
            "--thresholds", str(res / "tuning" / "thresholds.json"),
            "--timing", *sorted(str(p) for p in (res / "timing" / "campaign").glob("*.parquet")),
            "--out-dir", str(work / "tables"), "--timing-dir", str(work / "timing")]


def test_a_hand_edited_results_file_stops_the_workflows_next_stage(study, tmp_path, capsys,
                                                                   monkeypatch) -> None:
    # A band widened by hand in thresholds.json used to go through to the tables.
    work = _copy(study, tmp_path)
    path = work / "results" / "tuning" / "thresholds.json"
    doc = json.loads(path.read_text())
    band = doc["gyro"]["settings"]["tuned_sigma"]
    band["upper"] = [1.5 * x for x in band["upper"]]
    path.write_text(json.dumps(doc, indent=1))
    assert cli.main(_tables(work)) == 2
    err = capsys.readouterr().err
    assert f"{path}: changed since `mexfdi merge-thresholds` wrote it" in err
    assert not (work / "tables").exists()
    # Deliberately: accepted by name, and every table says so.
    monkeypatch.setenv(lineage.ACCEPT_ENV, str(path))
    assert cli.main(_tables(work)) == 0
    assert f"edited by hand and accepted ({lineage.ACCEPT_ENV}): {path}" in (
        work / "tables" / "gyro_headline.md").read_text()


def test_a_hand_edited_resolved_config_stops_every_stage_that_reads_it(study, tmp_path,
                                                                       capsys) -> None:
    # An edited results/config.json was taken as the study's config by all 20 later jobs.
    work = _copy(study, tmp_path)
    cfg_path = work / "results" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["tuning"]["persistence"] = int(cfg["tuning"]["persistence"]) + 1
    cfg_path.write_text(json.dumps(cfg, indent=1, sort_keys=True))
    assert cli.main(_tables(work)) == 2
    assert f"{cfg_path}: changed since `mexfdi config` wrote it" in capsys.readouterr().err


def test_swapped_telemetry_files_are_each_another_file_than_recorded(study, tmp_path) -> None:
    work = _copy(study, tmp_path)
    data = work / "results" / "data"
    ident, valid = data / "ident.parquet", data / "valid.parquet"
    ident_bytes = ident.read_bytes()
    ident.write_bytes(valid.read_bytes())
    valid.write_bytes(ident_bytes)
    for p in (ident, valid):
        with pytest.raises(LineageError, match="changed since `mexfdi datasets` wrote it"):
            lineage.check(p)
