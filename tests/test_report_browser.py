"""The test study's HTML report (``snakemake --report``) as a reader sees it: each headline table
and its comparison with the lecture, opened with the report's own eye button in headless
Chromium, are shown inside the report as tables, row for row what the TSV holds; and the
report's figures fit a 1000-px window. The browser tests are skipped where no Chromium is
installed (``.ci/run`` installs Debian's)."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import pytest
import script_module

from mexfdi import tsv
from mexfdi.stages import tables as tb

ROOT = Path(__file__).resolve().parents[1]
shots = script_module.load("docs/screenshots.py", "screenshots")

#: Where no Chromium is installed the browser tests are skipped, saying why.
needs_chromium = pytest.mark.skipif(
    shots.chromium() is None, reason="no Chromium on PATH (apt-get install chromium; .ci/run "
    "installs it)")


@pytest.fixture(scope="module")
def report(study: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The report of the finished test study."""
    out = tmp_path_factory.mktemp("report") / "report.html"
    return shots.build_report(study, out, [ROOT / "config" / "test.yaml"])


def _detectors(study: Path) -> dict[str, str]:
    doc = json.loads((study / "results" / "tuning" / "thresholds.json").read_text())
    return {d: entry["headline"]["setting"] for d, entry in doc.items()}


def _opened(report: Path, result: str, tmp_path: Path) -> dict:
    """What the frame showed after ``result``'s eye button was clicked."""
    return shots.probe(shots.dump_dom(shots.open_result(report, result, tmp_path / "view.html")))


def _visible(found: dict) -> None:
    """The frame and its table are laid out, the frame inside the window."""
    assert not found["error"], found["error"]
    frame, (width, height) = found["frame"], found["frame"]["viewport"]
    assert frame["width"] > 300 and frame["height"] > 300
    assert 0 <= frame["x"] and frame["x"] + frame["width"] <= width + 1
    assert 0 <= frame["y"] < height
    assert found["table"]["width"] > 0 and found["table"]["height"] > 0


def _rendered_rows(text: str) -> set[str]:
    # innerText gives a table row as its cells joined by tabs.
    return {line.strip() for line in text.splitlines()}


@pytest.mark.browser
@needs_chromium
def test_headline_table_is_shown_inside_the_report(
    study: Path, report: Path, tmp_path: Path
) -> None:
    for detector, setting in _detectors(study).items():
        found = _opened(report, f"results/tables/{detector}_headline.html", tmp_path)
        _visible(found)
        text = found["text"]
        assert f"{detector} detector, headline setting {setting}" in text
        shown = _rendered_rows(text)
        # The header with its units, then every row of the TSV, "—" where it says nan.
        assert "\t".join(tb.header(c) for c in tb.HEADLINE_COLUMNS) in shown
        rows = (study / "results" / "tables" / f"{detector}_headline.tsv").read_text()
        body = [line.split("\t") for line in rows.splitlines()[1:]]
        assert body
        for cells in body:
            want = "\t".join(tb.NONE if c == "nan" else c for c in cells)
            assert want in shown, f"{detector}: row not on the page: {want}"
        assert "nan" not in text.split()
        assert "median detection time, s" in text and "detection time p50" not in text


@pytest.mark.browser
@needs_chromium
def test_comparison_names_the_lecture_settings(study: Path, report: Path, tmp_path: Path) -> None:
    found = _opened(report, "results/tables/thruster_headline_vs_lecture.html", tmp_path)
    _visible(found)
    text = found["text"]
    assert "ours / lecture table 21 / 22 / 25 / 26 (σ 2.316 / th 0.254 / σ 3 / th 0.1)" in text
    # A row the lecture has: our value, then its four tables' values.
    rows = tsv.read(study / "results" / "tables" / "thruster_headline.tsv")
    lecture = [tsv.read(ROOT / "workflow" / "lecture" / f) for f in (
        "mc_21_thruster_sigma2.316.tsv", "mc_22_thruster_th0.254.tsv",
        "mc_25_thruster_sigma3.tsv", "mc_26_thruster_th0.1.tsv")]
    key = next((r["fault_case"], r["fault_time"]) for r in rows
               if all(any((x["fault_case"], float(x["fault_time"])) ==
                          (r["fault_case"], float(r["fault_time"])) for x in t) for t in lecture))
    ours = next(r for r in rows if (r["fault_case"], r["fault_time"]) == key)
    theirs = [next(x for x in t if (x["fault_case"], float(x["fault_time"])) ==
                   (key[0], float(key[1]))) for t in lecture]
    cell = " / ".join([ours["missed_fault_rate"], *(t["missed_fault_rate"] for t in theirs)])
    line = next(x for x in text.splitlines() if x.startswith(f"{key[0]}\t{key[1]}\t"))
    assert cell in line.split("\t")


@pytest.mark.browser
@needs_chromium
def test_the_check_fails_for_a_table_offered_as_a_download(report: Path, tmp_path: Path) -> None:
    # The same report, the headline page's type changed to Markdown's: the report offers it
    # as a download, opens no frame, and the check above would fail.
    result = "results/tables/thruster_headline.html"
    text = report.read_text(encoding="utf-8")
    at = text.index(json.dumps(result) + ": {")
    mime = re.compile(r'"mime_type": "text/html"')
    m = mime.search(text, at)
    assert m is not None
    copy = tmp_path / "as_markdown.html"
    copy.write_text(text[:m.start()] + '"mime_type": "text/markdown"' + text[m.end():],
                    encoding="utf-8")
    found = _opened(copy, result, tmp_path)
    assert "offered as a download" in found["error"]
    assert found["text"] == ""


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    width, height = struct.unpack(">II", head[16:24])
    return width, height


def test_report_figures_fit_a_1000_px_window(study: Path) -> None:
    # The report centres an image without scaling it: a taller one loses its top. About
    # 140 px of a 1000-px window are the browser's own.
    pngs = sorted((study / "results").rglob("*.png"))
    assert any(p.name.endswith("_residuals.png") for p in pngs)
    for p in pngs:
        width, height = _png_size(p)
        assert height <= 860 and width <= 1000, (p.name, width, height)
