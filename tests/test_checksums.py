"""The checksum manifest of a study: written from a results folder, checked against one (each
file same, differs, missing or unexpected), readable by ``sha256sum -c``, and a malformed one
is a one-line error."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mexfdi import cli
from mexfdi.files import checksums

#: Reproducible files of the synthetic study: relative path → content.
PRODUCTS = {
    "config.json": b'{"seed": 1}\n',
    "data/ident.parquet": b"PAR1 ident",
    "data/ident.mcap": b"\x89MCAP0\r\n",
    "models/ss_thruster_gyro.npz": bytes(range(256)) * 8,
    "ident/order_sweep.tsv": b"model\torder\n",
    "ident/sweep/arx_cpse_gyro.tsv": b"order\tvaf\n1\t90.0\n",
    "design/gyro.json": b"{}\n",
    "tuning/thresholds.json": b"{}\n",
    "campaign/None_0_0.parquet": b"PAR1 campaign",
    "tables/21.tex": b"\\begin{tabular}\n",
}

#: Files of a study that are not reproducible: never listed, never checked.
OTHERS = {
    "ident/arx_cpse_gyro_vaf.png": b"\x89PNG",
    "logs/x.log": b"took 3 s\n",
    "timing/x.tsv": b"cpu_s\n1.2\n",
    "benchmarks/b.tsv": b"wall_s\n1.0\n",
    "rerun/run0.rrd": b"RRF2",
    "provenance.json": b"{}\n",
    "config.json.validated": b"abc\n",
    # A temporary of an atomic writer (fileio.temp_name) is not a product either.
    "data/.ident.parquet.0123456789abcdef0123456789abcdef.tmp.parquet": b"half",
}


@pytest.fixture
def results(tmp_path: Path) -> Path:
    root = tmp_path / "results"
    for rel, data in {**PRODUCTS, **OTHERS}.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    return root


@pytest.fixture
def manifest(results: Path) -> Path:
    out = results.parent / "config" / "default.sha256"
    assert checksums.write_manifest(results, out) == len(PRODUCTS)
    return out


def _statuses(report: checksums.Report) -> dict[str, str]:
    return {e.path: e.status for e in report.entries}


def _cli(results: Path, manifest: Path, *extra: str) -> int:
    return cli.main(["checksums", "--results", str(results), "--manifest", str(manifest),
                     *extra])


def test_digest_lists_exactly_the_reproducible_files(results: Path) -> None:
    got = checksums.digest(results)
    assert list(got) == sorted(PRODUCTS)
    assert all(len(h) == 64 and int(h, 16) >= 0 for h in got.values())


def test_manifest_is_sha256sum_text_sorted_by_path(manifest: Path) -> None:
    lines = manifest.read_text().splitlines()
    assert lines[0].startswith("#")
    paths = [line.split("  ", 1)[1] for line in lines[1:]]
    assert paths == sorted(PRODUCTS)
    assert all(len(line.split("  ", 1)[0]) == 64 for line in lines[1:])


def test_written_manifest_checks_all_same(results: Path, manifest: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    report = checksums.check(results, manifest)
    assert report.ok
    assert set(_statuses(report).values()) == {"same"}
    assert _cli(results, manifest) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"same     {sorted(PRODUCTS)[0]}"
    assert out[-1] == f"{len(PRODUCTS)} same, 0 differ, 0 missing, 0 unexpected"


def test_one_changed_byte_differs(results: Path, manifest: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    p = results / "models" / "ss_thruster_gyro.npz"
    data = bytearray(p.read_bytes())
    data[100] ^= 1
    p.write_bytes(bytes(data))
    report = checksums.check(results, manifest)
    assert not report.ok
    assert {k: v for k, v in _statuses(report).items() if v != "same"} == {
        "models/ss_thruster_gyro.npz": "differs"}
    assert _cli(results, manifest) == 1
    out = capsys.readouterr().out.splitlines()
    assert "differs  models/ss_thruster_gyro.npz" in out
    assert out[-1] == f"{len(PRODUCTS) - 1} same, 1 differ, 0 missing, 0 unexpected"


def test_deleted_file_is_missing(results: Path, manifest: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    (results / "tables" / "21.tex").unlink()
    report = checksums.check(results, manifest)
    assert _statuses(report)["tables/21.tex"] == "missing"
    assert report.count("missing") == 1 and not report.ok
    assert _cli(results, manifest) == 1
    assert "missing  tables/21.tex" in capsys.readouterr().out.splitlines()


def test_new_reproducible_file_is_unexpected(results: Path, manifest: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    (results / "tables" / "22.md").write_text("| a |\n")
    report = checksums.check(results, manifest)
    assert _statuses(report)["tables/22.md"] == "unexpected"
    assert report.count("unexpected") == 1 and not report.ok
    assert _cli(results, manifest) == 1
    out = capsys.readouterr().out.splitlines()
    assert "unexpected tables/22.md" in out
    assert out[-1].endswith("0 differ, 0 missing, 1 unexpected")


def test_files_that_need_not_reproduce_change_nothing(results: Path, manifest: Path) -> None:
    for rel in OTHERS:
        (results / rel).write_bytes(b"other bytes")
    (results / "logs" / "y.log").write_text("new\n")
    (results / "timing" / "y.tsv").write_text("new\n")
    (results / "tuning" / "gyro_th.png").write_bytes(b"\x89PNG")
    report = checksums.check(results, manifest)
    assert report.ok
    assert sorted(_statuses(report)) == sorted(PRODUCTS)


def test_missing_results_folder_is_all_missing(tmp_path: Path, manifest: Path) -> None:
    report = checksums.check(tmp_path / "nothing", manifest)
    assert report.count("missing") == len(PRODUCTS) and not report.ok


def test_an_empty_results_folder_has_no_manifest(tmp_path: Path) -> None:
    with pytest.raises(checksums.ManifestError, match="no reproducible file"):
        checksums.write_manifest(tmp_path, tmp_path / "m.sha256")
    assert not (tmp_path / "m.sha256").exists()


def test_write_option_writes_the_manifest(results: Path, tmp_path: Path) -> None:
    out = tmp_path / "written.sha256"
    assert _cli(results, out, "--write") == 0
    assert checksums.read_manifest(out) == checksums.digest(results)


@pytest.mark.skipif(shutil.which("sha256sum") is None, reason="no sha256sum on this machine")
def test_sha256sum_accepts_the_manifest(results: Path, manifest: Path) -> None:
    proc = subprocess.run(["sha256sum", "-c", str(manifest)], cwd=results,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "WARNING" not in proc.stderr
    assert proc.stdout.count(": OK") == len(PRODUCTS)


def test_binary_mode_lines_and_upper_case_digests_are_read(tmp_path: Path) -> None:
    m = tmp_path / "m.sha256"
    m.write_text(f"{'AB' * 32} *config.json\n\n# note\n{'0' * 64}  data/a b.parquet\n")
    assert checksums.read_manifest(m) == {"config.json": "ab" * 32,
                                          "data/a b.parquet": "0" * 64}


@pytest.mark.parametrize(("text", "match"), [
    ("abc  config.json\n", r"line 1 is not '<64 hex>  <path>': 'abc  config.json'"),
    (f"# c\n{'0' * 64}config.json\n", r"line 2 is not"),
    (f"{'0' * 64}  ../etc/passwd\n", r"line 1 names a path outside"),
    (f"{'0' * 64}  /etc/passwd\n", r"line 1 names a path outside"),
    (f"{'0' * 64}  a.tsv\n{'1' * 64}  a.tsv\n", r"line 2 lists 'a.tsv' again"),
])
def test_malformed_manifest_names_file_line_and_text(tmp_path: Path, text: str,
                                                     match: str) -> None:
    m = tmp_path / "bad.sha256"
    m.write_text(text)
    with pytest.raises(checksums.ManifestError, match=match) as info:
        checksums.check(tmp_path, m)
    assert str(m) in str(info.value)


def test_unreadable_manifests_are_manifest_errors(tmp_path: Path) -> None:
    with pytest.raises(checksums.ManifestError, match="no such manifest file"):
        checksums.read_manifest(tmp_path / "none.sha256")
    bad = tmp_path / "latin1.sha256"
    bad.write_bytes(b"\xff\xfe\n")
    with pytest.raises(checksums.ManifestError, match="not UTF-8"):
        checksums.read_manifest(bad)


def test_cli_malformed_manifest_is_one_line_without_traceback(results: Path,
                                                              tmp_path: Path) -> None:
    m = tmp_path / "bad.sha256"
    m.write_text(f"{'0' * 64}  config.json\nnot a checksum line\n")
    proc = subprocess.run(
        [sys.executable, "-m", "mexfdi", "checksums", "--results", str(results), "--manifest",
         str(m)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (f"mexfdi checksums: error: {m}: line 2 is not '<64 hex>  "
                                   "<path>': 'not a checksum line'")


def test_cli_exit_status_in_a_subprocess(results: Path, manifest: Path) -> None:
    cmd = [sys.executable, "-m", "mexfdi", "checksums", "--results", str(results),
           "--manifest", str(manifest)]
    assert subprocess.run(cmd, capture_output=True, timeout=120).returncode == 0
    (results / "config.json").write_bytes(b"{}\n")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "differs  config.json" in proc.stdout.splitlines()


def test_the_optional_targets_tables_leave_a_default_manifest_as_it_is(
    results: Path, manifest: Path
) -> None:
    # replication and robustness are not part of the default study: a folder that ran them
    # too still checks against its manifest.
    (results / "tables").mkdir(exist_ok=True)
    for name in ("replication.tsv", "replication.md", "robustness.tsv", "robustness.md"):
        (results / "tables" / name).write_text("rows\n")
    assert checksums.check(results, manifest).ok
