"""benchmarks/record.py: rewriting one section of docs/benchmarks.md between its markers."""

from __future__ import annotations

from pathlib import Path

import pytest
import script_module

ROOT = Path(__file__).resolve().parents[1]


record = script_module.load("benchmarks/record.py", "bench_record")

DOC = (
    "# Benchmark figures\n"
    "\n"
    "Intro, with trailing spaces   \n"
    "<!-- bench:alpha start -->\n"
    "old alpha\n"
    "<!-- bench:alpha end -->\n"
    "\r\n"
    "between the sections\n"
    "<!-- bench:beta start -->\n"
    "old beta | 1.0\n"
    "<!-- bench:beta end -->\n"
    "tail without a newline"
)


def test_rewrite_keeps_every_other_byte() -> None:
    new = record.replace_section(DOC, "alpha", "new alpha\n\n| a | b |\n")
    head, _, rest = DOC.partition("<!-- bench:alpha start -->")
    _, _, tail = rest.partition("<!-- bench:alpha end -->")
    assert new == (head + "<!-- bench:alpha start -->\nnew alpha\n\n| a | b |\n"
                   "<!-- bench:alpha end -->" + tail)
    # Back to the old body: the whole doc again, other section and odd line endings included.
    assert record.replace_section(new, "alpha", "old alpha") == DOC


def test_rewrite_through_the_file_is_byte_identical_elsewhere(tmp_path: Path) -> None:
    doc = tmp_path / "benchmarks.md"
    doc.write_bytes(DOC.encode())
    record.write_section("beta", "new beta", doc)
    data = doc.read_bytes()
    start = data.index(b"<!-- bench:beta start -->")
    end = data.index(b"<!-- bench:beta end -->")
    assert data[:start] == DOC.encode()[:start]
    assert data[start:end] == b"<!-- bench:beta start -->\nnew beta\n"
    assert data[end:] == DOC.encode()[DOC.encode().index(b"<!-- bench:beta end -->"):]
    assert [p.name for p in tmp_path.iterdir()] == ["benchmarks.md"]  # no temporary left


def test_a_new_section_is_appended() -> None:
    new = record.replace_section(DOC, "gamma", "gamma's figures")
    assert new == (DOC + "\n\n<!-- bench:gamma start -->\ngamma's figures\n"
                   "<!-- bench:gamma end -->\n")
    assert record.replace_section("", "gamma", "g") == (
        "<!-- bench:gamma start -->\ng\n<!-- bench:gamma end -->\n")


def test_a_new_doc_is_created(tmp_path: Path) -> None:
    doc = tmp_path / "benchmarks.md"
    record.write_section("alpha", "a", doc)
    assert doc.read_text() == "<!-- bench:alpha start -->\na\n<!-- bench:alpha end -->\n"


@pytest.mark.parametrize(("text", "message"), [
    ("<!-- bench:alpha start -->\nno end\n", "no '<!-- bench:alpha end -->' marker"),
    ("no start\n<!-- bench:alpha end -->\n", "no '<!-- bench:alpha start -->' marker"),
    ("<!-- bench:alpha end -->\n<!-- bench:alpha start -->\n", "end marker before its start"),
    ("<!-- bench:alpha start -->\n<!-- bench:alpha end -->\n<!-- bench:alpha start -->\n",
     "2 and 1 times"),
])
def test_broken_markers_raise(text: str, message: str) -> None:
    with pytest.raises(record.SectionError, match=message):
        record.replace_section(text, "alpha", "x")


def test_broken_markers_leave_the_file(tmp_path: Path) -> None:
    doc = tmp_path / "benchmarks.md"
    doc.write_text("<!-- bench:alpha start -->\nkept\n")
    with pytest.raises(record.SectionError, match=r"benchmarks\.md: section 'alpha' has no"):
        record.write_section("alpha", "x", doc)
    assert doc.read_text() == "<!-- bench:alpha start -->\nkept\n"


def test_bad_section_name() -> None:
    with pytest.raises(ValueError, match="section name"):
        record.markers("two words")


def test_table_holds_the_printed_strings() -> None:
    table = record.markdown_table(("figure", "ms", "ratio"),
                                  [("a | b", "11.20", "2.9x"), ("c", "", "13.1%")])
    assert table.splitlines() == ["| figure | ms | ratio |", "| --- | ---: | ---: |",
                                  r"| a \| b | 11.20 | 2.9x |", "| c |  | 13.1% |"]
    with pytest.raises(TypeError, match="printed strings"):
        record.markdown_table(("figure",), [(1.5,)])
    with pytest.raises(ValueError, match="2 cells for 1 columns"):
        record.markdown_table(("figure",), [("a", "b")])


def test_command_has_no_machine_paths() -> None:
    argv = [str(ROOT / "benchmarks" / "bench_study.py"), "--results",
            str(ROOT / "results"), "--out", "/elsewhere/scratch/results", "--run"]
    assert record.command_line(argv) == (
        "python benchmarks/bench_study.py --results results --out .../results --run")
