"""How a fault makes the spacecraft fail: time to the first failure criterion per fault case and
fault time, and how that pattern compares with the lecture's single-run tables.

The lecture reports, per (fault case, fault time), one run's failure criterion and its
``max_simulation_time_with_fault`` (1000 s: the run survived); tables 21a/22a (thrusters) and
23a/24a (gyro) are two such runs. Ours are Monte-Carlo cells, so a cell *fails* when most of
its runs fail, its criterion is the most frequent one (``None`` when most runs survive), and its
time to failure is the median over the runs that failed.

A cell *matches* the lecture when it fails or survives as the lecture's runs did and, where
both fail, its median time to failure lies within a factor 2 of the lecture's (of either value
where 21a/22a or 23a/24a differ); its criterion matches when it is one of the lecture's.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mexfdi import tsv
from mexfdi.files.lecture import LECTURE_DIR, manifest

if TYPE_CHECKING:
    from mexfdi.config import Study

#: Columns of ``results/tables/failures.tsv``.
FAILURE_COLUMNS = (
    "fault_case", "fault_time", "runs", "failed_share", "criterion",
    "time_to_failure_median_s", "time_to_failure_p10_s", "time_to_failure_p90_s",
    "lecture_criterion", "lecture_time_to_failure_s", "fate_match", "time_match",
    "criterion_match",
)
#: The lecture's horizon: a run that ends at 1000 s did not fail.
LECTURE_HORIZON_S = 1000.0
#: Largest ratio between our median time to failure and the lecture's for a time match.
TIME_FACTOR = 2.0


@dataclass(frozen=True)
class LectureFailure:
    """The lecture's runs of one cell: criteria (``None`` for a survivor) and times to
    failure (s; ``inf`` for a survivor), one entry per single-run table that has the cell."""

    criteria: tuple[str, ...]
    time_to_failure_s: tuple[float, ...]

    @property
    def fails(self) -> bool:
        """Most of the lecture's runs failed (a tie counts as failed)."""
        return 2 * sum(c != "None" for c in self.criteria) >= len(self.criteria)


def lecture_failures(lecture_dir: Path = LECTURE_DIR) -> dict[tuple[str, float], LectureFailure]:
    """The lecture's single-run failures, keyed by (fault case, fault time)."""
    runs: dict[tuple[str, float], list[tuple[str, float]]] = {}
    for spec in manifest(lecture_dir / "manifest.tsv"):
        if spec.kind != "single_run":
            continue
        for r in tsv.read(lecture_dir / spec.file):
            t = float(r["fault_time"])
            end = float(r["max_simulation_time_with_fault"])
            survived = end >= LECTURE_HORIZON_S
            crit = "None" if survived or r["failure_criterion"] == "NotDetected" else r[
                "failure_criterion"
            ]
            runs.setdefault((r["fault_case"], t), []).append(
                (crit, math.inf if crit == "None" else end - t)
            )
    return {
        k: LectureFailure(tuple(c for c, _ in v), tuple(x for _, x in v)) for k, v in runs.items()
    }


@dataclass(frozen=True)
class CellFailures:
    """Our runs of one cell: criterion (``"None"`` for a survivor) and failure time (s, NaN
    for a survivor), one entry per run."""

    fault_case: str
    fault_time: float
    criteria: tuple[str, ...]
    failure_time_s: tuple[float, ...]

    @property
    def runs(self) -> int:
        return len(self.criteria)

    @property
    def failed(self) -> int:
        """Runs that met a failure criterion."""
        return sum(c != "None" for c in self.criteria)

    @property
    def failed_share(self) -> float:
        return self.failed / self.runs if self.runs else math.nan

    @property
    def fails(self) -> bool:
        """The median run fails: more than half of the runs failed."""
        return self.failed_share > 0.5

    @property
    def criterion(self) -> str:
        """The most frequent criterion of the failed runs; ``None`` when most runs survive."""
        if not self.fails:
            return "None"
        counts = Counter(c for c in self.criteria if c != "None")
        # Ties go to the criterion checked first (Attitude, Torque, Rate).
        order = {"Attitude": 0, "Torque": 1, "Rate": 2}
        return min(counts, key=lambda c: (-counts[c], order.get(c, 3)))

    def time_to_failure(self, q: float) -> float:
        """Percentile ``q`` (0–100) of the time from onset to failure over the failed runs."""
        ttf = [t - self.fault_time for c, t in zip(self.criteria, self.failure_time_s,
                                                   strict=True) if c != "None"]
        return float(np.percentile(ttf, q)) if ttf else math.nan


def cells_from_outcomes(outcomes: Iterable[Mapping[str, Any]]) -> list[CellFailures]:
    """One :class:`CellFailures` per faulty cell of the campaign's per-run outcome rows.

    The rows carry one entry per (detector, setting, run); the plant's fate is the same in
    all of them, so each run is counted once.
    """
    per_cell: dict[tuple[str, float], dict[int, tuple[str, float]]] = {}
    for o in outcomes:
        if o["fault_case"] == "None":
            continue
        key = (str(o["fault_case"]), float(o["fault_time"]))
        per_cell.setdefault(key, {})[int(o["run"])] = (
            str(o["failure_criterion"]), float(o["failure_time"])
        )
    out = []
    for (case, t), runs in per_cell.items():
        fates = [runs[r] for r in sorted(runs)]
        out.append(CellFailures(case, t, tuple(c for c, _ in fates), tuple(x for _, x in fates)))
    return out


def _time_match(ours: float, lecture: Sequence[float]) -> bool:
    finite = [x for x in lecture if math.isfinite(x)]
    return bool(finite) and any(
        x / TIME_FACTOR <= ours <= x * TIME_FACTOR for x in finite
    )


def failure_rows(
    cells: Sequence[CellFailures], lecture: Mapping[tuple[str, float], LectureFailure]
) -> list[dict[str, Any]]:
    """Rows of the failures table (columns :data:`FAILURE_COLUMNS`), in the cells' order.

    Cells the lecture has no row for carry ``—`` in the lecture's columns and no match flags.
    """
    rows = []
    for c in cells:
        ref = lecture.get((c.fault_case, c.fault_time))
        row: dict[str, Any] = {
            "fault_case": c.fault_case, "fault_time": c.fault_time, "runs": c.runs,
            "failed_share": c.failed_share, "criterion": c.criterion,
            "time_to_failure_median_s": c.time_to_failure(50),
            "time_to_failure_p10_s": c.time_to_failure(10),
            "time_to_failure_p90_s": c.time_to_failure(90),
        }
        if ref is None:
            row.update(lecture_criterion="—", lecture_time_to_failure_s="—", fate_match="—",
                       time_match="—", criterion_match="—")
        else:
            fate = c.fails == ref.fails
            timed = fate and (not c.fails or _time_match(row["time_to_failure_median_s"],
                                                         ref.time_to_failure_s))
            row.update(
                lecture_criterion="/".join(dict.fromkeys(ref.criteria)),
                lecture_time_to_failure_s="/".join(
                    "none" if math.isinf(x) else f"{x:g}" for x in dict.fromkeys(
                        ref.time_to_failure_s)
                ),
                fate_match=fate, time_match=timed,
                criterion_match=c.criterion in ref.criteria,
            )
        rows.append(row)
    return rows


@dataclass(frozen=True)
class CalibrationScore:
    """How many of the lecture's cells our plant reproduces.

    Attributes
    ----------
    cells : int
        Cells that both we and the lecture have.
    matched : int
        Cells whose fate matches and, where both fail, whose time to failure is within
        :data:`TIME_FACTOR` of the lecture's.
    criterion_matched : int
        Cells whose most frequent criterion is one of the lecture's.
    """

    cells: int
    matched: int
    criterion_matched: int

    def __str__(self) -> str:
        return (
            f"{self.matched} of {self.cells} cells match the lecture (fate and time to failure "
            f"within ×{TIME_FACTOR:g}); criterion in {self.criterion_matched}"
        )


def score(rows: Sequence[Mapping[str, Any]]) -> CalibrationScore:
    """Count the matches of :func:`failure_rows`."""
    known = [r for r in rows if r["time_match"] != "—"]
    return CalibrationScore(
        cells=len(known),
        matched=sum(bool(r["time_match"]) for r in known),
        criterion_matched=sum(bool(r["criterion_match"]) for r in known),
    )


def simulate_cells(
    study: Study, faults: Sequence[str], fault_times: Sequence[float],
    runs: Sequence[int], stream: str = "calibration",
) -> list[CellFailures]:
    """Simulate every (fault, fault time) cell on the campaign scenario's settings, drawing
    the plants from ``stream`` (by default not the campaign's own: the calibration never
    looks at the runs the tables are measured on).
    """
    # Imported here: the tables stage reads outcomes and has no use for the simulator.
    from mexfdi.spacecraft import Fault, draw, simulate

    sc, scen = study.spacecraft, study.scenario("campaign", stream)
    draws = draw(sc, scen, study.seed, list(runs))
    out = []
    for f in faults:
        for t in fault_times:
            res = simulate(sc, scen, study.seed, list(runs), Fault(f, float(t)), draws)
            out.append(CellFailures(f, float(t), res.criterion, tuple(res.failure_time)))
    return out


def fault_free_failures(outcomes: Iterable[Mapping[str, Any]]) -> CellFailures:
    """The fault-free campaign runs' fates (each run once)."""
    runs = {int(o["run"]): (str(o["failure_criterion"]), float(o["failure_time"]))
            for o in outcomes if o["fault_case"] == "None"}
    fates = [runs[r] for r in sorted(runs)]
    return CellFailures("None", math.nan, tuple(c for c, _ in fates), tuple(x for _, x in fates))


def simulate_fault_free(
    study: Study, runs: Sequence[int], stream: str = "calibration"
) -> CellFailures:
    """Fault-free runs of the campaign scenario's settings on ``stream``."""
    from mexfdi.spacecraft import simulate

    res = simulate(study.spacecraft, study.scenario("campaign", stream), study.seed,
                   list(runs))
    return CellFailures("None", math.nan, res.criterion, tuple(res.failure_time))
