"""The table catalogue: the lecture's published tables, shipped in ``workflow/lecture/``
(which tables there are, ``manifest.tsv``, and their rows), and ours shaped like them.

:class:`TableSpec` describes both; ours are put beside the lecture's (``*_vs_lecture.md``),
and the plant's failure pattern is compared with its single-run tables
(:mod:`mexfdi.campaign.failures`). Light on purpose: the workflow's rules read the catalogue when
they
plan the jobs.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from mexfdi import tsv
from mexfdi.detection import kinds

#: Folder of the lecture's tables as TSV (its manifest, Monte-Carlo and single-run tables).
LECTURE_DIR = Path(__file__).resolve().parents[2] / "lecture"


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
        for r in tsv.read(path)
    ]


def rows(spec: TableSpec, lecture_dir: Path = LECTURE_DIR) -> list[dict[str, str]]:
    """The rows of the lecture's table ``spec`` (empty for a table the lecture does not have)."""
    path = lecture_dir / spec.file
    return tsv.read(path) if spec.file and path.is_file() else []


#: The lecture's own settings, as the tuning chose them (keys of ``thresholds.json``) →
#: their kinds; every other table is a registered kind's (:func:`mexfdi.detection.kinds.tabled`).
TUNED_SETTINGS = {"tuned_sigma": "sigma", "tuned_th": "th"}


def our_settings(faults: Sequence[str]) -> dict[str, str]:
    """Setting → kind of every table ``{detector}_{setting}`` of a detector of ``faults``."""
    return {**TUNED_SETTINGS, **kinds.tabled(faults)}


def our_table_specs(detectors: Mapping[str, Sequence[str]]) -> list[TableSpec]:
    """One Monte-Carlo table ``{detector}_{setting}`` for every detector (name → its faults)
    and setting of :func:`our_settings`."""
    return [TableSpec(f"{d}_{setting}", "monte_carlo", d, kind, float("nan"), "",
                      float("nan"), setting_key=setting)
            for d, faults in detectors.items() for setting, kind in our_settings(faults).items()]
