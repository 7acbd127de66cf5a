"""The tables stage: the lecture's tables (TSV, Markdown, LaTeX) from the campaign outcomes,
ours shaped like them, each beside the lecture's (``*_vs_lecture.md``), and the plant's failure
pattern (``failures.*``). What the campaign measured of the machine (CPU per run, wall time)
is a table of its own under ``timing/`` (:func:`write_cpu_times`), so that every table here is
the same bits wherever the study runs.

Which tables there are comes from the lecture's manifest (:mod:`mexfdi.files.lecture`) and our
settings (:func:`mexfdi.files.lecture.our_settings`); what a figure means and how it is computed is
:mod:`mexfdi.campaign.metrics`; this module picks each table's rows and lays them out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mexfdi import lineage, tsv
from mexfdi.campaign import failures, metrics
from mexfdi.campaign.outcomes import CPU_TIME, Timings, read_outcomes, read_timings
from mexfdi.config import ConfigError, Study, lecture_tables
from mexfdi.fileio import write_text
from mexfdi.files import htmltable, plots
from mexfdi.files import lecture as lec
from mexfdi.files.lecture import TableSpec
from mexfdi.files.thresholds import read_thresholds

MC_COLUMNS = (
    "fault_case", "fault_time", "false_alarm_rate", "correct_isolation_rate",
    "wrong_isolation_rate", "missed_fault_rate", "mean_detection_time", "mean_isolation_time",
    "fault_alarm_probability", "monte_carlo_runs",
)
#: The lecture's column measured of a machine: in the CPU-time table, not beside the rates.
MEAN_CPU = "mean_cpu_time_s"
CPU_COLUMNS = ("detector", "fault_case", "fault_time", "monte_carlo_runs", MEAN_CPU)
MC_EXTRA = (
    "pre_onset_false_alarm_rate",
    "false_alarm_rate_lo", "false_alarm_rate_hi",
    "correct_isolation_rate_lo", "correct_isolation_rate_hi",
    "wrong_isolation_rate_lo", "wrong_isolation_rate_hi",
    "missed_fault_rate_lo", "missed_fault_rate_hi",
    "detection_time_p90", "fault_free_runs",
    "detected_before_failure_rate", "dormant_rate", "median_detection_time",
    "isolability_bound", "true_fault_in_set_rate", "true_fault_in_set_rate_lo",
    "true_fault_in_set_rate_hi", "mean_set_size",
)
# No median over every detected run (metrics' detection_time_p50): it differs from
# median_detection_time (the summary's column) only where a dormant run is detected.
#: A headline table's columns: the false-alarm rate with its 95 % upper bound and the
#: fault-free runs it rests on side by side, the correct isolation with the bound it can
#: reach and the diagnosis sets', then the rest.
_BESIDE_FA = ("false_alarm_rate_hi", "fault_free_runs")
_BESIDE_ISO = ("isolability_bound", "true_fault_in_set_rate", "mean_set_size")
HEADLINE_COLUMNS = (
    *MC_COLUMNS[:3], *_BESIDE_FA, MC_COLUMNS[3], *_BESIDE_ISO, *MC_COLUMNS[4:],
    *(c for c in MC_EXTRA if c not in _BESIDE_FA + _BESIDE_ISO),
)
SINGLE_COLUMNS = (
    "fault_case", "fault_time", "failure_criterion", "max_disturbance_time", "max_depointing",
    "max_rate", "min_detection_delay", "fault_detection", "fault_isolation",
    "not_isolable_from", "max_simulation_time_with_fault",
)


#: The footer of a Monte-Carlo table: where its measured times are.
CPU_NOTE = "CPU and wall times: `timing/cpu_time.md` (measured on the machine, not reproduced)."
#: The footer of every table: what made its bits.
PROVENANCE_NOTE = ("Computed with the pinned numerics that `provenance.json` records (OpenBLAS "
                   "kernel, numpy's code paths, numba's target).")


def _row_order(spec: TableSpec, cells: Sequence[tuple[str, float]]) -> list[tuple[str, float]]:
    # The lecture's row order where it has the row, then ours in campaign order.
    order = [(r["fault_case"], float(r["fault_time"])) for r in lec.rows(spec)]
    known = [c for c in order if c in set(cells)]
    return known + [c for c in cells if c not in set(known)]


def monte_carlo_rows(
    outcomes: Sequence[Mapping[str, Any]], detector: str, setting: str,
    cells: Sequence[tuple[str, float]], spec: TableSpec,
) -> list[dict[str, Any]]:
    """The rows of a Monte-Carlo table (columns :data:`MC_COLUMNS` + :data:`MC_EXTRA`)."""
    mine = [o for o in outcomes if o["detector"] == detector and o["setting"] == setting]
    free = [o for o in mine if o["fault_case"] == "None"]
    rows = []
    for case, t in _row_order(spec, cells):
        runs = [o for o in mine if o["fault_case"] == case and o["fault_time"] == t]
        if not runs:
            raise ValueError(f"table {spec.id}: no outcome of {case} at {t:g} s for {setting}")
        rows.append({"fault_case": case, "fault_time": t, **metrics.cell_row(runs, free)})
    return rows


def single_run_rows(
    outcomes: Sequence[Mapping[str, Any]], detector: str, setting: str,
    cells: Sequence[tuple[str, float]], spec: TableSpec,
) -> list[dict[str, Any]]:
    """One Monte-Carlo experiment (the first run of each cell), the lecture's 21a–24a."""
    mine = [o for o in outcomes if o["detector"] == detector and o["setting"] == setting]
    rows = []
    for case, t in _row_order(spec, cells):
        runs = sorted((o for o in mine if o["fault_case"] == case and o["fault_time"] == t),
                      key=lambda o: o["run"])
        if not runs:
            continue
        o = runs[0]
        wrong = o["detected"] and not o["correct_isolation"]
        rows.append({
            "fault_case": case, "fault_time": t,
            "failure_criterion": "NotDetected" if o["failure_criterion"] == "None"
            else o["failure_criterion"],
            "max_disturbance_time": o["max_disturbance_time"],
            "max_depointing": o["max_depointing"], "max_rate": o["max_rate"],
            "min_detection_delay": o["detection_time"],
            "fault_detection": "Detectable" if o["detected"] else "Not detectable",
            "fault_isolation": "Isolable" if o["correct_isolation"] else "Not Isolable",
            "not_isolable_from": o["decided_fault"] if wrong else "None",
            "max_simulation_time_with_fault": o["simulation_time"],
        })
    return rows


def _fmt(v: Any, col: str) -> str:
    """A value as the TSV prints it: ``nan`` for none, which every reader of the TSV
    (``float()``, pandas, :mod:`mexfdi.stages.summary`) parses as a number."""
    if col in ("monte_carlo_runs", "fault_free_runs"):
        return str(int(v))
    if col == "fault_time":
        return f"{v:g}"
    if col == MEAN_CPU:  # a run's share is about a millisecond: to the microsecond
        return f"{v:.6f}"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3f}"
    return str(v)


#: What a person reads for none (Markdown, HTML, LaTeX); the TSV keeps ``nan``.
NONE = "—"


def _text(v: Any, col: str) -> str:
    """A value as a person reads it: :func:`_fmt`, :data:`NONE` for none."""
    return NONE if isinstance(v, float) and math.isnan(v) else _fmt(v, col)


#: The unit of every column that has one (rates are shares of runs, 0 to 1; counts bare).
UNITS: dict[str, str] = {
    **dict.fromkeys((
        "fault_time", "mean_detection_time", "mean_isolation_time", "detection_time_p90",
        "median_detection_time", "max_disturbance_time", "min_detection_delay",
        "max_simulation_time_with_fault", MEAN_CPU, "time_to_failure_median_s",
        "time_to_failure_p10_s", "time_to_failure_p90_s", "lecture_time_to_failure_s",
    ), "s"),
    "max_depointing": "deg", "max_rate": "deg/s", "mean_set_size": "faults",
}

_RATE_DEFS = {
    "false_alarm_rate": "share of the campaign's fault-free runs with any alarm",
    "correct_isolation_rate": "share of the cell's runs detected and isolated as the true fault",
    "wrong_isolation_rate": "share of the cell's runs detected and not isolated as the true "
                            "fault",
    "missed_fault_rate": "share of the cell's runs with no alarm from the onset to the end of "
                         "their data",
    "true_fault_in_set_rate": "share of the cell's runs detected with the true fault in their "
                              "diagnosis set",
}
#: What each column is, for the HTML pages' glossaries and header tooltips; ``docs/metrics.md``
#: (Decisions, Table metrics) has the full definitions, :mod:`mexfdi.campaign.metrics` the code.
DEFINITIONS: dict[str, str] = {
    "fault_case": "the fault injected (None: fault-free)",
    "fault_time": "the fault's onset, from the start of the run",
    **_RATE_DEFS,
    **{f"{c}_lo": f"95 % Clopper–Pearson lower bound of the {c.replace('_', ' ')}"
       for c in _RATE_DEFS},
    **{f"{c}_hi": f"95 % Clopper–Pearson upper bound of the {c.replace('_', ' ')}"
       for c in _RATE_DEFS},
    "fault_free_runs": "fault-free runs the false-alarm rate is a share of",
    "isolability_bound": "share of the cell's runs whose telemetry no other fault of the "
                         "detector can give: the most the correct isolation rate can reach",
    "mean_set_size": "faults in the diagnosis set (the decided fault and those the telemetry "
                     "cannot tell from it), mean over the detected runs",
    "mean_detection_time": "first alarm after the onset, from the onset; mean over the "
                           "detected runs",
    "mean_isolation_time": "from the onset until the decision is the true fault and stays so; "
                           "mean over the correctly isolated runs",
    "fault_alarm_probability": "1 − missed fault rate",
    "monte_carlo_runs": "faulty runs of the cell",
    "pre_onset_false_alarm_rate": "share of the cell's faulty runs with an alarm at or before "
                                  "the onset",
    "detection_time_p90": "90th percentile of the detection time over the detected runs",
    "detected_before_failure_rate": "share of the cell's runs detected strictly before the "
                                    "plant met a failure criterion",
    "dormant_rate": "share of the cell's runs whose faulty actuator is never commanded from "
                    "the onset on (counted as missed)",
    "median_detection_time": "median detection time over the detected runs that are not "
                             "dormant",
    "failure_criterion": "the failure criterion the run met (NotDetected: none)",
    "max_disturbance_time": "time of the largest disturbance-estimate magnitude",
    "max_depointing": "largest depointing of the run",
    "max_rate": "largest body rate of the run",
    "min_detection_delay": "detection time: first alarm after the onset, from the onset",
    "fault_detection": "whether the run's fault was detected",
    "fault_isolation": "whether it was isolated as the true fault",
    "not_isolable_from": "the fault decided instead, where the isolation was wrong",
    "max_simulation_time_with_fault": "the time the run stopped (at a failure criterion or "
                                      "the end)",
    "runs": "runs of the cell",
    "failed_share": "share of the cell's runs that met a failure criterion",
    "criterion": "the most frequent criterion (None: most runs survive)",
    "time_to_failure_median_s": "from the onset to the failure, median over the runs that "
                                "failed",
    "time_to_failure_p10_s": "10th percentile of the time to failure",
    "time_to_failure_p90_s": "90th percentile of the time to failure",
    "lecture_criterion": "the criteria of the lecture's single-run tables",
    "lecture_time_to_failure_s": "the lecture's times to failure (none: it survived)",
    "fate_match": "the cell fails or survives as the lecture's runs did",
    "time_match": "and, where both fail, within a factor 2 of the lecture's time",
    "criterion_match": "the criterion is one of the lecture's",
    MEAN_CPU: "process time of one run and threshold setting, mean over the cell",
}


def header(col: str) -> str:
    """A column's header for people: its words, and its unit after a comma (``mean detection
    time, s``); a 95 % bound says so (``false alarm rate hi 95 %``)."""
    name = col.removesuffix("_s") if col.endswith("_s") and col in UNITS else col
    words = name.replace("_", " ")
    if col.endswith(("_lo", "_hi")) and col[:-3] in _RATE_DEFS:
        words += " 95 %"
    unit = UNITS.get(col)
    return f"{words}, {unit}" if unit else words


def glossary(cols: Sequence[str]) -> dict[str, str]:
    """Header → definition of the columns :data:`DEFINITIONS` knows."""
    return {header(c): DEFINITIONS[c] for c in cols if c in DEFINITIONS}


def to_tsv(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> str:
    """A table as TSV, figures to three decimals, ``nan`` for none (for programs: the
    column names as they are)."""
    return tsv.to_text(rows, cols, _fmt)


def to_markdown(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], title: str, notes: Sequence[str]
) -> str:
    """A table as Markdown for people: headers with units, :data:`NONE` for none."""
    head = "| " + " | ".join(header(c) for c in cols) + " |"
    sep = "| " + " | ".join("---" for _ in cols) + " |"
    body = ["| " + " | ".join(_text(r[c], c) for c in cols) + " |" for r in rows]
    return "\n".join([f"# {title}", "", head, sep, *body, "", *notes, PROVENANCE_NOTE]) + "\n"


def to_html(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], title: str, notes: Sequence[str]
) -> str:
    """A table as a self-contained HTML page (what the report shows): as :func:`to_markdown`,
    with a glossary of its columns."""
    return htmltable.page(title, [header(c) for c in cols],
                          [[_text(r[c], c) for c in cols] for r in rows],
                          notes=[*notes, PROVENANCE_NOTE], glossary=glossary(cols))


def to_latex(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], caption: str, label: str
) -> str:
    def esc(s: str) -> str:
        return s.replace("_", r"\_").replace("%", r"\%").replace(NONE, "--")

    lines = [
        r"\begin{table}[ht]", r"\centering\footnotesize", rf"\caption{{{esc(caption)}}}",
        rf"\label{{tab:{label}}}", r"\begin{tabular}{" + "l" * 2 + "r" * (len(cols) - 2) + "}",
        r"\toprule", " & ".join(esc(header(c)) for c in cols) + r" \\", r"\midrule",
    ]
    lines += [" & ".join(esc(_text(r[c], c)) for c in cols) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}", f"% {PROVENANCE_NOTE}"]
    return "\n".join(lines) + "\n"


def lecture_setting(spec: TableSpec) -> str:
    """Which setting a lecture table is, as the lecture names it: ``σ 2.316``, ``th 0.254``."""
    symbol = {"sigma": "σ"}.get(spec.evaluation, spec.evaluation)
    return f"{symbol} {spec.parameter:g}"


def _comparison(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], specs: Sequence[TableSpec],
) -> tuple[str, str, list[list[str]]]:
    """The lecture's tables ``ids`` (``21 / 22``), their settings (``σ 2.316 / th 0.254``),
    and the comparison's cells: ``ours / theirs / …``, :data:`NONE` where a table has no
    such row."""
    known = [s for s in specs if lec.rows(s)]
    theirs_by_table = [{(r["fault_case"], float(r["fault_time"])): r for r in lec.rows(s)}
                       for s in known]
    ids = " / ".join(s.id for s in known) or NONE
    settings = " / ".join(lecture_setting(s) for s in known) or NONE
    body = []
    for r in rows:
        key = (r["fault_case"], float(r["fault_time"]))
        cells = []
        for c in cols:
            ours = _text(r[c], c)
            if c in ("fault_case", "fault_time"):
                cells.append(ours)
            else:
                theirs = [t[key][c] if key in t and c in t[key] else NONE
                          for t in theirs_by_table] or [NONE]
                cells.append(" / ".join([ours, *theirs]))
        body.append(cells)
    return ids, settings, body


def _comparison_title(title: str, ids: str, settings: str) -> str:
    return f"{title}: ours / lecture table {ids} ({settings})"


def _comparison_intro(ids: str, settings: str) -> str:
    return (f"Each cell: our value / the lecture's table {ids} ({settings}; {NONE} where a "
            "table has no such row).")


def vs_lecture(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], specs: Sequence[TableSpec],
    title: str,
) -> str:
    """Markdown with ``ours / lecture table a / b / …`` in every cell: one of our tables
    beside one or several of the lecture's for the same rows (a headline setting beside the
    lecture's four tables of its fault family), each lecture table's setting in the title.
    ``—`` where a table has no such row."""
    ids, settings, body = _comparison(rows, cols, specs)
    head = "| " + " | ".join(header(c) for c in cols) + " |"
    out = [f"# {_comparison_title(title, ids, settings)}", "", _comparison_intro(ids, settings),
           "", head, "| " + " | ".join("---" for _ in cols) + " |"]
    out += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join([*out, "", PROVENANCE_NOTE]) + "\n"


def vs_lecture_html(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], specs: Sequence[TableSpec],
    title: str,
) -> str:
    """:func:`vs_lecture` as a self-contained HTML page."""
    ids, settings, body = _comparison(rows, cols, specs)
    return htmltable.page(_comparison_title(title, ids, settings), [header(c) for c in cols],
                          body, intro=[_comparison_intro(ids, settings)],
                          notes=[PROVENANCE_NOTE], glossary=glossary(cols))


def wall_time_sentence(seconds: float) -> str:
    """The lecture's words: 'The Monte Carlo simulation took: 0 day(s), 2 hour(s), …'."""
    d, rem = divmod(max(seconds, 0.0), 86400.0)
    h, rem = divmod(rem, 3600.0)
    m, s = divmod(rem, 60.0)
    return (f"The Monte Carlo simulation took: {int(d)} day(s), {int(h)} hour(s), {int(m)} "
            f"minute(s) and {s:.2f} seconds.")


def write_tables(study: Study, outcomes: Sequence[str], timings: Sequence[str],
                 thresholds_path: str, out: Path, timing_out: Path) -> None:
    """The tables stage: every table of the lecture's manifest (unless ``tables.lecture`` is
    false) and of ours, each detector's headline table and detection-time plot, and the
    failure pattern, into ``out``; the CPU and wall times of the campaign's shards
    (``timings``) beside the lecture's into ``timing_out`` (:func:`write_cpu_times`).

    Raises
    ------
    ConfigError
        A table of a detector the config does not define.
    ThresholdsError, OutcomeError
        A damaged thresholds file or campaign shard (the message names the file and field).
    """
    cfg = study.cfg
    detectors = {d["name"]: d["faults"] for d in cfg["design"]["detectors"]}
    lecture = lec.manifest() if lecture_tables(cfg) else []
    specs = lecture + lec.our_table_specs(detectors)
    # The settings of the tables written here (a table of an unknown detector: ConfigError
    # below); the detection-time plots read tuned_sigma.
    need: dict[str, list[str]] = {d: ["tuned_sigma"] for d in detectors}
    for spec in specs:
        if spec.detector in need:
            need[spec.detector].append(spec.setting)
    thresholds = read_thresholds(thresholds_path, need)
    rows = read_outcomes(outcomes, cfg, thresholds)
    edited = lineage.edits_behind([*outcomes, thresholds_path])
    edit_notes = [f"Rests on files edited by hand and accepted ({lineage.ACCEPT_ENV}): "
                  f"{', '.join(edited)}."] if edited else []
    for spec in specs:
        if spec.detector not in detectors:
            raise ConfigError(f"config key 'design.detectors': table {spec.id} needs a detector "
                              f"named {spec.detector!r}")
        cells = _cells(cfg, detectors[spec.detector])
        if spec.kind == "monte_carlo":
            body = monte_carlo_rows(rows, spec.detector, spec.setting, cells, spec)
            cols, lecture_cols = (*MC_COLUMNS, *MC_EXTRA), MC_COLUMNS
        else:
            body = single_run_rows(rows, spec.detector, spec.setting, cells, spec)
            cols = lecture_cols = SINGLE_COLUMNS
        notes = [thresholds[spec.detector]["settings"][spec.setting]["text"], *edit_notes]
        if spec.kind == "monte_carlo":
            notes.append(CPU_NOTE)
        _write_table(out, spec.id, body, cols, lecture_cols,
                     f"Table {spec.id}: {spec.detector} faults, {spec.setting}", notes,
                     [spec] if spec.lecture else [])
    for d in detectors:
        family = [s for s in lecture if s.kind == "monte_carlo" and s.detector == d]
        _write_headline(rows, cfg, thresholds, d, detectors[d], family, out, edit_notes)
        plots.detection_times(rows, d, "tuned_sigma", out / f"{d}_detection_times.png")
    _write_failures(rows, cfg, out)
    write_cpu_times(read_timings(timings), cfg, lecture, timing_out)


def _cells(cfg: Mapping[str, Any], faults: Sequence[str]) -> list[tuple[str, float]]:
    """The campaign's (fault case, fault time) cells of a detector's faults, in campaign order."""
    return [(f, float(t)) for f in cfg["campaign"]["faults"] if f in faults
            for t in cfg["campaign"]["fault_times"]]


def _write_headline(rows: Sequence[Mapping[str, Any]], cfg: Mapping[str, Any],
                    thresholds: Mapping[str, Any], detector: str, faults: Sequence[str],
                    family: Sequence[TableSpec], out: Path, extra: Sequence[str] = ()) -> None:
    """``{detector}_headline.{tsv,md,tex}`` and ``_vs_lecture.md``: the detector's headline
    setting (chosen on the tuning runs) beside ``family``, the lecture's Monte-Carlo tables
    of its fault family; ``extra`` notes below the table's own."""
    setting = thresholds[detector]["headline"]["setting"]  # checked by read_thresholds
    spec = TableSpec(f"{detector}_headline", "monte_carlo", detector, "headline", math.nan, "",
                     math.nan, setting_key=setting)
    cells = _cells(cfg, faults)
    body = monte_carlo_rows(rows, detector, setting, cells, spec)
    cols = HEADLINE_COLUMNS
    notes = [thresholds[detector]["settings"][setting]["text"],
             "Headline: the detector's best setting on the held-out tuning runs (false alarm, "
             "then missed, then wrong isolation, then detection time).", *extra, CPU_NOTE]
    _write_table(out, spec.id, body, cols, cols, f"{detector} detector, headline setting "
                 f"{setting}", notes, family, MC_COLUMNS)


def _wall_sentence(wall: Mapping[str, float], cases: Sequence[str]) -> str:
    seconds = wall.get("None", 0.0) + sum(wall.get(f, 0.0) for f in cases)
    return (wall_time_sentence(seconds) + " (serial sum of the detector's shards; every "
            "threshold setting is judged in the same pass)")


def cpu_time_rows(timings: Timings, detector: str,
                  cells: Sequence[tuple[str, float]]) -> list[dict[str, Any]]:
    """Per cell of ``detector``, the mean process time of a run and setting, s (columns
    :data:`CPU_COLUMNS`): each batch's time is shared evenly by its runs and settings."""
    mine = [r for r in timings.rows if r["detector"] == detector]
    out = []
    for case, t in cells:
        cell = [r for r in mine if r["fault_case"] == case and r["fault_time"] == t]
        cpu = [r[CPU_TIME] for r in cell]
        out.append({"detector": detector, "fault_case": case, "fault_time": t,
                    "monte_carlo_runs": len({r["run"] for r in cell}),
                    MEAN_CPU: sum(cpu) / len(cpu) if cpu else math.nan})
    return out


def write_cpu_times(timings: Timings, cfg: Mapping[str, Any], lecture: Sequence[TableSpec],
                    out: Path) -> None:
    """``cpu_time.{tsv,md,html}`` in ``out``: the lecture's CPU-time column and wall-time
    sentence for our campaign, per detector and cell, beside the lecture's Monte-Carlo tables
    of the detector's fault family (the Markdown and HTML). Measured: they differ from run to
    run."""
    body, lines, cells_all, intro, notes = [], [], [], [], []
    for d, faults in ((d["name"], d["faults"]) for d in cfg["design"]["detectors"]):
        rows = cpu_time_rows(timings, d, _cells(cfg, faults))
        body += rows
        family = [s for s in lecture if s.kind == "monte_carlo" and s.detector == d]
        theirs = [{(r["fault_case"], float(r["fault_time"])): r for r in lec.rows(s)}
                  for s in family]
        ids = " / ".join(s.id for s in family)
        cols = ["fault case", header("fault_time"), "runs", header(MEAN_CPU)]
        if family:
            cols.append(f"lecture {ids}")
            intro.append(f"{d}: lecture table {ids} "
                         f"({' / '.join(lecture_setting(s) for s in family)}).")
        lines += [f"## {d} detector", "", "| " + " | ".join(cols) + " |",
                  "| " + " | ".join("---" for _ in cols) + " |"]
        for r in rows:
            cells = [r["fault_case"], _fmt(r["fault_time"], "fault_time"),
                     _fmt(r["monte_carlo_runs"], "monte_carlo_runs"), _text(r[MEAN_CPU], MEAN_CPU)]
            key = (r["fault_case"], r["fault_time"])
            lecture_cell = " / ".join(t[key][MEAN_CPU] if key in t else NONE for t in theirs)
            if family:
                cells.append(lecture_cell)
            lines.append("| " + " | ".join(cells) + " |")
            cells_all.append([d, *cells[:4], lecture_cell or NONE])
        sentences = [_wall_sentence(timings.wall_s, faults),
                     *(f"The lecture's table {s.id}: {wall_time_sentence(s.wall_time_s)}"
                       for s in family if not math.isnan(s.wall_time_s))]
        lines += ["", *sentences, ""]
        notes += [f"{d}: {x}" for x in sentences]
    title = "CPU time of the Monte-Carlo campaign"
    what = ("Process time per run and setting, s, and the wall time of the campaign's shards, "
            "measured on this machine.")
    write_text(out / "cpu_time.tsv", to_tsv(body, CPU_COLUMNS))
    write_text(out / "cpu_time.md", "\n".join([f"# {title}", "", what, "", *lines]))
    head = ["detector", "fault case", header("fault_time"), "runs", header(MEAN_CPU),
            "lecture, s"]
    write_text(out / "cpu_time.html", htmltable.page(
        title, head, cells_all, intro=[what, *intro], notes=notes,
        glossary={header(MEAN_CPU): DEFINITIONS[MEAN_CPU],
                  "lecture, s": "the lecture's mean CPU time of the same cell, one value per "
                                "table of the detector's fault family"}))


def _write_table(out: Path, table_id: str, body: Sequence[Mapping[str, Any]],
                 cols: Sequence[str], tex_cols: Sequence[str], title: str,
                 notes: Sequence[str], lecture: Sequence[TableSpec],
                 vs_cols: Sequence[str] | None = None) -> None:
    """``{id}.{tsv,md,html,tex}`` and, when ``lecture`` names tables of the lecture,
    ``{id}_vs_lecture.{md,html}`` beside them (on ``vs_cols``, by default ``tex_cols``)."""
    write_text(out / f"{table_id}.tsv", to_tsv(body, cols))
    write_text(out / f"{table_id}.md", to_markdown(body, cols, title, notes))
    write_text(out / f"{table_id}.html", to_html(body, cols, title, notes))
    write_text(out / f"{table_id}.tex", to_latex(body, tex_cols, title, table_id))
    if lecture:
        write_text(out / f"{table_id}_vs_lecture.md",
                   vs_lecture(body, vs_cols or tex_cols, lecture, title))
        write_text(out / f"{table_id}_vs_lecture.html",
                   vs_lecture_html(body, vs_cols or tex_cols, lecture, title))


def _write_failures(rows: Sequence[Mapping[str, Any]], cfg: Mapping[str, Any], out: Path) -> None:
    """``failures.{tsv,md,html}``: time to failure per fault case and time, beside the
    lecture's."""
    cells = {(c.fault_case, c.fault_time): c for c in failures.cells_from_outcomes(rows)}
    order = [cells[(f, float(t))] for f in cfg["campaign"]["faults"]
             for t in cfg["campaign"]["fault_times"] if (f, float(t)) in cells]
    body = failures.failure_rows(order, failures.lecture_failures())
    free = failures.fault_free_failures(rows)
    notes = [
        f"{failures.score(body)}.",
        f"Fault-free campaign runs: {free.runs}, of which failed: {free.failed}.",
        "A cell fails when most of its runs fail; criterion: the most frequent one (None when "
        "most runs survive); times to failure over the runs that failed, s from the onset. "
        "Lecture: its single-run tables 21a/22a (thrusters) and 23a/24a (gyro), both values "
        "where they differ.",
    ]
    write_text(out / "failures.tsv", to_tsv(body, failures.FAILURE_COLUMNS))
    write_text(out / "failures.md", to_markdown(body, failures.FAILURE_COLUMNS,
                                                "Time to failure after the fault", notes))
    write_text(out / "failures.html", to_html(body, failures.FAILURE_COLUMNS,
                                              "Time to failure after the fault", notes))


def calibration_report(study: Study, runs: int, stream: str) -> str:
    """The failure-pattern table of ``runs`` held-out plants per cell (seed stream ``stream``)
    as TSV, and the count of the lecture's cells it reproduces; re-measure it whenever the
    plant changes."""
    c = study.cfg["campaign"]
    cells = failures.simulate_cells(study, c["faults"], c["fault_times"], range(runs), stream)
    body = failures.failure_rows(cells, failures.lecture_failures())
    free = failures.simulate_fault_free(study, range(runs), stream)
    return (to_tsv(body, failures.FAILURE_COLUMNS) + f"{failures.score(body)}; fault-free runs "
            f"failed: {free.failed} of {free.runs}\n")
