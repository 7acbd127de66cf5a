"""The README's headline block from a study's headline tables: figures read from the tables,
ranges over the fault times, the block replaced between its markers and checked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mexfdi.stages import summary

ROOT = Path(__file__).resolve().parents[1]
COLS = ("fault_case", "fault_time", "correct_isolation_rate", "median_detection_time",
        "monte_carlo_runs", "fault_free_runs", "false_alarm_rate", "false_alarm_rate_hi",
        "isolability_bound", "true_fault_in_set_rate")


def _study(tmp_path: Path, gyro_const: str = "0.250") -> tuple[Path, Path]:
    tables = tmp_path / "tables"
    tables.mkdir()
    rows = {"thruster": [("Thruster2Open", 100, "1.000", "0.100"),
                         ("Thruster2Open", 300, "1.000", "0.100"),
                         ("Thruster2Closed", 100, "0.990", "0.600"),
                         ("Thruster2Closed", 300, "1.000", "nan")],
            "gyro": [("Gyro1Const", 100, gyro_const, "1.000"),
                     ("Gyro1Const", 300, "0.490", "1.600")]}
    for det, body in rows.items():
        # A Const run frozen at 0 reads as a null gyro: bound below 1, the set holds both.
        bound, in_set = ("0.410", "0.980") if det == "gyro" else ("1.000", "1.000")
        lines = ["\t".join(COLS)] + ["\t".join([c, str(t), ok, dt, "100", "100", "0.010",
                                                "0.054", bound, in_set])
                                      for c, t, ok, dt in body]
        (tables / f"{det}_headline.tsv").write_text("\n".join(lines) + "\n")
    thresholds = tmp_path / "thresholds.json"
    thresholds.write_text(json.dumps({"thruster": {"headline": {"setting": "fault_cusum"}},
                                      "gyro": {"headline": {"setting": "matched"}}}))
    return tables, thresholds


def test_the_figures_are_the_tables(tmp_path: Path) -> None:
    got = summary.read(*_study(tmp_path))
    assert [s.detector for s in got] == ["thruster", "gyro"]  # the config's order
    th = got[0]
    assert (th.setting, th.runs, th.fault_free_runs) == ("fault_cusum", 100, 100)
    c = th.cases[1]
    assert (c.case, c.correct, c.median_detection[0]) == ("Thruster2Closed", (0.99, 1.0), 0.6)
    assert c.median_detection[1] != c.median_detection[1]  # NaN
    text = summary.render(got)
    assert ("| thruster (`fault_cusum`) | 0.010 (0.054) of 100 | Thruster2Open | 1.00 (1.00) | "
            "1.00 | 0.1 |") in text
    # A range over the fault times; NaN (no detection) left out of the median's range.
    assert "| Thruster2Closed | 0.99–1.00 (1.00) | 1.00 | 0.6 |" in text
    assert ("| gyro (`matched`) | 0.010 (0.054) of 100 | Gyro1Const | 0.25–0.49 (0.41) | 0.98 | "
            "1.0–1.6 |") in text


def test_check_fails_on_a_figure_typed_by_hand(tmp_path: Path) -> None:
    tables, thresholds = _study(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{summary.BEGIN}\nold\n{summary.END}\n\nafter\n")
    assert not summary.check(readme, summary.read(tables, thresholds))
    run = [sys.executable, "-m", "mexfdi", "summary", "--tables", str(tables), "--thresholds",
           str(thresholds)]
    assert subprocess.run([*run, "--write", str(readme)], cwd=ROOT).returncode == 0
    assert readme.read_text().endswith(f"{summary.END}\n\nafter\n")
    assert subprocess.run([*run, "--check", str(readme)], cwd=ROOT).returncode == 0
    readme.write_text(readme.read_text().replace("0.25–0.49", "0.30–0.49"))
    proc = subprocess.run([*run, "--check", str(readme)], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.returncode == 1 and "differ" in proc.stderr


def test_bad_input_is_named(tmp_path: Path) -> None:
    tables, thresholds = _study(tmp_path, gyro_const="lots")
    with pytest.raises(summary.SummaryError, match=r"gyro_headline\.tsv: column "
                       r"'correct_isolation_rate' is 'lots'"):
        summary.read(tables, thresholds)
    with pytest.raises(summary.SummaryError, match="one headline block"):
        summary.replace_block("no markers", "x")
    with pytest.raises(summary.SummaryError, match="no headline table"):
        summary.read(tmp_path / "nowhere", thresholds)
