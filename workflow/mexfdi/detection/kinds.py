"""The threshold setting kinds, registered in one table: a new kind is a module with its
class (:mod:`mexfdi.detection.setting`) and one line of :data:`KINDS`. Everything else
reads this table: ``thresholds.json``'s reader, the tuning that fits every kind, the
campaign that judges with them and the tables they get.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mexfdi.detection.adaptive import AdaptiveThreshold
from mexfdi.detection.evaluation import Band
from mexfdi.detection.fault_cusum import FaultCusum
from mexfdi.detection.matched import Matched
from mexfdi.detection.setting import SettingKind, Tuning
from mexfdi.detection.statistical import Chi2, Cusum

#: The field ``kind`` of a setting in ``thresholds.json`` → its class, in the order the
#: tuning fits them and ``thresholds.json`` lists them.
KINDS: dict[str, type[SettingKind]] = {
    "sigma": Band,
    "th": Band,
    "custom": Band,
    "cusum": Cusum,
    "chi2": Chi2,
    "adaptive": AdaptiveThreshold,
    "matched": Matched,
    "fault_cusum": FaultCusum,
}


def classes() -> list[type[SettingKind]]:
    """Every registered class once, in the table's order."""
    return list(dict.fromkeys(KINDS.values()))


def tune_all(tuning: Tuning) -> dict[str, SettingKind]:
    """Every kind that applies to the detector, fitted on ``tuning`` (each kind's ``tune``)."""
    out: dict[str, SettingKind] = {}
    for cls in classes():
        if cls.applies(tuning.detector.faults):
            out.update(cls.tune(tuning))
    return out


def tabled(faults: Sequence[str]) -> dict[str, str]:
    """Setting → kind of every kind with its own table for a detector of ``faults``; the
    setting a kind's ``tune`` names after the kind."""
    return {kind: kind for kind, cls in KINDS.items() if cls.TABLE and cls.applies(faults)}


def tuning_windows(spec: Mapping[str, Any], ts: float) -> list[int]:
    """The input-activity windows (samples) the kinds' tuning reads of held-out cells
    (``spec``: the config's ``tuning`` section)."""
    return sorted({w for cls in classes() for w in cls.tuning_windows(spec, ts)})
