"""The lecture's tables from the campaign outcomes: TSV, Markdown, LaTeX, and ours beside
the lecture's.

Metric definitions (per table row = fault case × fault time, over its Monte-Carlo runs;
decisions as in :mod:`mexfdi.evaluation` and :mod:`mexfdi.detector`):

- false alarm rate: share of the fault-free campaign runs with any alarm (one figure per
  table, as in the lecture); the share of this row's runs with an alarm before the onset is
  ``pre_onset_false_alarm_rate``;
- correct / wrong isolation rate: share of the row's runs detected and isolated as the true
  fault / detected and isolated as another fault or not at all;
- missed fault rate: share with no alarm from the onset on; fault alarm probability = 1 − it;
- mean detection time, mean isolation time: over the runs detected / correctly isolated, s;
- mean CPU time: process time of residual generation and evaluation per run and setting, s;
- every rate has a 95 % Clopper–Pearson interval (``*_lo``, ``*_hi``), and detection times
  their median and 90th percentile;
- detected before failure rate: share of the row's runs detected before the plant met a
  failure criterion (every detection of a run that never failed);
- dormant rate: share of the row's runs whose faulty actuator is never commanded from the
  onset on (:func:`mexfdi.montecarlo.dormant`; such runs stay counted as missed);
- median detection time: over the detected runs that are not dormant, s.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

LECTURE_DIR = Path(__file__).resolve().parents[1] / "lecture"

MC_COLUMNS = (
    "fault_case", "fault_time", "false_alarm_rate", "correct_isolation_rate",
    "wrong_isolation_rate", "missed_fault_rate", "mean_detection_time", "mean_isolation_time",
    "fault_alarm_probability", "monte_carlo_runs", "mean_cpu_time_s",
)  # fmt: skip
MC_EXTRA = (
    "pre_onset_false_alarm_rate",
    "false_alarm_rate_lo", "false_alarm_rate_hi",
    "correct_isolation_rate_lo", "correct_isolation_rate_hi",
    "wrong_isolation_rate_lo", "wrong_isolation_rate_hi",
    "missed_fault_rate_lo", "missed_fault_rate_hi",
    "detection_time_p50", "detection_time_p90", "fault_free_runs",
    "detected_before_failure_rate", "dormant_rate", "median_detection_time",
)  # fmt: skip
SINGLE_COLUMNS = (
    "fault_case", "fault_time", "failure_criterion", "max_disturbance_time", "max_depointing",
    "max_rate", "min_detection_delay", "fault_detection", "fault_isolation",
    "not_isolable_from", "max_simulation_time_with_fault",
)  # fmt: skip


@dataclass(frozen=True)
class TableSpec:
    """One table: id, kind (``monte_carlo`` | ``single_run``), detector, setting.

    ``setting`` is the key of the threshold setting in ``thresholds.json``:
    ``{evaluation}{parameter:g}`` for the lecture's tables, ``setting_key`` for ours.
    """

    id: str
    kind: str
    detector: str
    evaluation: str
    parameter: float
    file: str  # the lecture's TSV ("" for our own tables)
    wall_time_s: float
    setting_key: str = ""

    @property
    def setting(self) -> str:
        return self.setting_key or f"{self.evaluation}{self.parameter:g}"

    @property
    def lecture(self) -> bool:
        """The lecture has this table (so it gets a comparison)."""
        return bool(self.file)


def manifest(path: str | os.PathLike[str] = LECTURE_DIR / "manifest.tsv") -> list[TableSpec]:
    """The lecture's table list."""
    with open(path, newline="") as f:
        return [
            TableSpec(
                r["table"],
                r["kind"],
                r["fault_group"],
                r["evaluation"],
                float(r["parameter"]),
                r["file"],
                float(r["wall_time_s"]) if r["wall_time_s"] else float("nan"),
            )
            for r in csv.DictReader(f, delimiter="\t")
        ]


#: Our own settings (keys of ``thresholds.json``) that get tables shaped like the lecture's
#: Monte-Carlo ones, with the evaluation each one uses.
OUR_SETTINGS = {"tuned_sigma": "sigma", "tuned_th": "th", "cusum": "cusum", "chi2": "chi2",
                "adaptive": "adaptive", "matched": "matched"}  # fmt: skip


def our_table_specs(detectors: Iterable[str]) -> list[TableSpec]:
    """One Monte-Carlo table ``{detector}_{setting}`` for every detector and setting of
    :data:`OUR_SETTINGS`."""
    return [TableSpec(f"{d}_{setting}", "monte_carlo", d, kind, float("nan"), "",
                      float("nan"), setting_key=setting)
            for d in detectors for setting, kind in OUR_SETTINGS.items()]  # fmt: skip


def read_tsv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial confidence interval of a rate ``k/n``."""
    if n == 0:
        return float("nan"), float("nan")
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def _mean(x: Sequence[float]) -> float:
    v = [a for a in x if not math.isnan(a)]
    return float(np.mean(v)) if v else float("nan")


def _median(x: Sequence[float]) -> float:
    v = [a for a in x if not math.isnan(a)]
    return float(np.median(v)) if v else float("nan")


def _before_failure(o: Mapping[str, Any]) -> bool:
    # Detected strictly before the sample at which the plant met a failure criterion (a run
    # that never failed: any detection).
    return o["failure_criterion"] == "None" or (
        o["fault_time"] + o["detection_time"] < o["failure_time"] - 1e-9
    )


def _row_order(spec: TableSpec, cells: Sequence[tuple[str, float]]) -> list[tuple[str, float]]:
    # The lecture's row order where it has the row, then ours in campaign order.
    path = LECTURE_DIR / spec.file
    order = []
    if spec.file and path.is_file():
        order = [(r["fault_case"], float(r["fault_time"])) for r in read_tsv(path)]
    known = [c for c in order if c in set(cells)]
    return known + [c for c in cells if c not in set(known)]


def monte_carlo_rows(
    outcomes: Sequence[Mapping[str, Any]], detector: str, setting: str,
    cells: Sequence[tuple[str, float]], spec: TableSpec,
) -> list[dict[str, Any]]:  # fmt: skip
    """The rows of a Monte-Carlo table (columns :data:`MC_COLUMNS` + :data:`MC_EXTRA`)."""
    mine = [o for o in outcomes if o["detector"] == detector and o["setting"] == setting]
    free = [o for o in mine if o["fault_case"] == "None"]
    n_free = len(free)
    k_free = sum(o["false_alarm"] for o in free)
    fa = k_free / n_free if n_free else float("nan")
    rows = []
    for case, t in _row_order(spec, cells):
        runs = [o for o in mine if o["fault_case"] == case and o["fault_time"] == t]
        n = len(runs)
        if n == 0:
            raise ValueError(f"table {spec.id}: no outcome of {case} at {t:g} s for {setting}")
        det = [o for o in runs if o["detected"]]
        ok = [o for o in runs if o["correct_isolation"]]
        k_ok, k_det = len(ok), len(det)
        dt = [o["detection_time"] for o in det]
        row = {
            "fault_case": case, "fault_time": t, "false_alarm_rate": fa,
            "correct_isolation_rate": k_ok / n, "wrong_isolation_rate": (k_det - k_ok) / n,
            "missed_fault_rate": (n - k_det) / n,
            "mean_detection_time": _mean(dt),
            "mean_isolation_time": _mean([o["isolation_time"] for o in ok]),
            "fault_alarm_probability": k_det / n, "monte_carlo_runs": n,
            "mean_cpu_time_s": _mean([o["cpu_time_s"] for o in runs]),
            "pre_onset_false_alarm_rate": sum(o["false_alarm"] for o in runs) / n,
            "detection_time_p50": float(np.median(dt)) if dt else float("nan"),
            "detection_time_p90": float(np.percentile(dt, 90)) if dt else float("nan"),
            "fault_free_runs": n_free,
            "detected_before_failure_rate": sum(_before_failure(o) for o in det) / n,
            "dormant_rate": sum(o["dormant"] for o in runs) / n,
            "median_detection_time": _median([o["detection_time"] for o in det
                                              if not o["dormant"]]),
        }  # fmt: skip
        for name, k, m in (
            ("false_alarm_rate", k_free, n_free), ("correct_isolation_rate", k_ok, n),
            ("wrong_isolation_rate", k_det - k_ok, n), ("missed_fault_rate", n - k_det, n),
        ):  # fmt: skip
            row[f"{name}_lo"], row[f"{name}_hi"] = clopper_pearson(k, m)
        rows.append(row)
    return rows


def single_run_rows(
    outcomes: Sequence[Mapping[str, Any]], detector: str, setting: str,
    cells: Sequence[tuple[str, float]], spec: TableSpec,
) -> list[dict[str, Any]]:  # fmt: skip
    """One Monte-Carlo experiment (the first run of each cell), the lecture's 21a–24a."""
    mine = [o for o in outcomes if o["detector"] == detector and o["setting"] == setting]
    rows = []
    for case, t in _row_order(spec, cells):
        runs = sorted((o for o in mine if o["fault_case"] == case and o["fault_time"] == t),
                      key=lambda o: o["run"])  # fmt: skip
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
        })  # fmt: skip
    return rows


def _fmt(v: Any, col: str) -> str:
    if col in ("monte_carlo_runs", "fault_free_runs"):
        return str(int(v))
    if col == "fault_time":
        return f"{v:g}"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def to_tsv(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> str:
    return (
        "\n".join(["\t".join(cols)] + ["\t".join(_fmt(r[c], c) for c in cols) for r in rows]) + "\n"
    )


def to_markdown(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], title: str, notes: Sequence[str]
) -> str:
    head = "| " + " | ".join(c.replace("_", " ") for c in cols) + " |"
    sep = "| " + " | ".join("---" for _ in cols) + " |"
    body = ["| " + " | ".join(_fmt(r[c], c) for c in cols) + " |" for r in rows]
    return "\n".join([f"# {title}", "", head, sep, *body, "", *notes]) + "\n"


def to_latex(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], caption: str, label: str
) -> str:
    def esc(s: str) -> str:
        return s.replace("_", r"\_").replace("%", r"\%")

    lines = [
        r"\begin{table}[ht]", r"\centering\footnotesize", rf"\caption{{{esc(caption)}}}",
        rf"\label{{tab:{label}}}", r"\begin{tabular}{" + "l" * 2 + "r" * (len(cols) - 2) + "}",
        r"\toprule", " & ".join(esc(c.replace("_", " ")) for c in cols) + r" \\", r"\midrule",
    ]  # fmt: skip
    lines += [" & ".join(esc(_fmt(r[c], c)) for c in cols) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def vs_lecture(
    rows: Sequence[Mapping[str, Any]], cols: Sequence[str], specs: Sequence[TableSpec],
    title: str,
) -> str:  # fmt: skip
    """Markdown with ``ours / lecture table a / b / …`` in every cell: one of our tables
    beside one or several of the lecture's for the same rows (a headline setting beside the
    lecture's four tables of its fault family). ``—`` where a table has no such row."""
    known = [s for s in specs if s.file and (LECTURE_DIR / s.file).is_file()]
    lec = [{(r["fault_case"], float(r["fault_time"])): r for r in read_tsv(LECTURE_DIR / s.file)}
           for s in known]  # fmt: skip
    ids = " / ".join(s.id for s in known) or "—"
    head = "| " + " | ".join(c.replace("_", " ") for c in cols) + " |"
    out = [f"# {title}: ours / lecture table {ids}", "",
           f"Each cell: our value / the lecture's table {ids} (— where a table has no such "
           "row).", "", head, "| " + " | ".join("---" for _ in cols) + " |"]  # fmt: skip
    for r in rows:
        key = (r["fault_case"], float(r["fault_time"]))
        cells = []
        for c in cols:
            ours = _fmt(r[c], c)
            if c in ("fault_case", "fault_time"):
                cells.append(ours)
            else:
                theirs = [t[key][c] if key in t and c in t[key] else "—" for t in lec] or ["—"]
                cells.append(" / ".join([ours, *theirs]))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def wall_time_sentence(seconds: float) -> str:
    """The lecture's words: 'The Monte Carlo simulation took: 0 day(s), 2 hour(s), …'."""
    d, rem = divmod(max(seconds, 0.0), 86400.0)
    h, rem = divmod(rem, 3600.0)
    m, s = divmod(rem, 60.0)
    return (f"The Monte Carlo simulation took: {int(d)} day(s), {int(h)} hour(s), {int(m)} "
            f"minute(s) and {s:.2f} seconds.")  # fmt: skip
