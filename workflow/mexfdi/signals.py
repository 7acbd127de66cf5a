"""The signal catalogue: names, units, meanings and groups of the monitored signals.

The catalogue (:data:`SIGNALS`) is the single source of names, units and meanings of the
monitored signals of the lecture (CPSE commands, torques, thruster on/off, gyros, attitude,
quaternion, disturbance estimate, failure flags). Every telemetry array in the project uses its
order on the last axis; :func:`index` and :func:`indices` give positions on that axis.

:class:`TelemetryError` is the error of every telemetry module (the catalogue, the
:class:`~mexfdi.telemetry.Telemetry` container, its files and the pipeline's checks).
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

from mexfdi.errors import TelemetryError

__all__ = [
    "COLUMNS",
    "GROUPS",
    "GROUP_DESCRIPTIONS",
    "SIGNALS",
    "Signal",
    "TelemetryError",
    "columns",
    "index",
    "indices",
    "signal",
]


@dataclasses.dataclass(frozen=True)
class Signal:
    """One monitored signal.

    Parameters
    ----------
    group : str
        Lecture group (``cpse``, ``torque``, ...).
    name : str
        Signal name inside the group.
    unit : str
        Physical unit; ``-`` for dimensionless values and flags.
    description : str
        Meaning, one sentence.
    """

    group: str
    name: str
    unit: str
    description: str

    @property
    def column(self) -> str:
        """Column name ``"<group>.<name>"`` used in files and in :data:`COLUMNS`."""
        return f"{self.group}.{self.name}"


# One function per group; SIGNALS chains them in the order of the signal axis.


def _cpse() -> list[Signal]:
    # The lecture counts 18 CPSE signals as "command flag, delay, duration and mode"; with 8
    # thrusters this reads as 8 flags + 8 durations + one delay common to all thrusters + mode.
    flags = [
        Signal("cpse", f"flag{k}", "-", f"1 if the controller commands thruster {k} in this cycle")
        for k in range(1, 9)
    ]
    durations = [
        Signal(
            "cpse",
            f"duration{k}",
            "s",
            f"commanded on-time of thruster {k} (before the minimum-impulse filter)",
        )
        for k in range(1, 9)
    ]
    return [
        *flags,
        *durations,
        Signal(
            "cpse",
            "delay",
            "s",
            "start of the pulse train after the cycle start, common to all thrusters "
            "(the propulsion electronics centre the pulses in the cycle)",
        ),
        Signal("cpse", "mode", "-", "control mode: 0 = attitude hold, 1 = main-engine burn"),
    ]


def _torque() -> list[Signal]:
    return [
        Signal("torque", f"demand_{a}", "N·m", f"controller torque demand, body {a}") for a in "xyz"
    ] + [
        Signal("torque", f"applied_{a}", "N·m", f"torque expected from the driven pulses, body {a}")
        for a in "xyz"
    ]


def _thruster() -> list[Signal]:
    return [
        Signal(
            "thruster",
            f"t{k}",
            "-",
            f"1 if valve {k} is driven open in the sample (a stuck valve does not show)",
        )
        for k in range(1, 9)
    ]


def _gyro() -> list[Signal]:
    return [
        Signal("gyro", f"g{k}", "deg/s", f"triad A, body {a} rate (used by the controller)")
        for k, a in zip((1, 2, 3), "xyz", strict=True)
    ] + [
        Signal("gyro", f"g{k}", "deg/s", f"triad B (redundant), body {a} rate")
        for k, a in zip((4, 5, 6), "xyz", strict=True)
    ]


def _attitude() -> list[Signal]:
    return [
        Signal(
            "attitude",
            axis,
            "deg",
            f"depointing {axis}: small-angle {a} component of the error rotation between true "
            "and commanded attitude",
        )
        for axis, a in zip(("roll", "pitch", "yaw"), "xyz", strict=True)
    ]


def _quaternion() -> list[Signal]:
    held = "scalar first, body to inertial, held between 2 Hz star-tracker updates"
    scalar = Signal("quaternion", "q0", "-", f"measured attitude quaternion, scalar part ({held})")
    return [scalar] + [
        Signal(
            "quaternion", f"q{k}", "-", f"measured attitude quaternion, vector part {a} ({held})"
        )
        for k, a in zip((1, 2, 3), "xyz", strict=True)
    ]


def _disturbance() -> list[Signal]:
    return [
        Signal(
            "disturbance",
            a,
            "N·m",
            f"on-board estimate of the main-engine disturbance torque, body {a}",
        )
        for a in "xyz"
    ]


def _failure() -> list[Signal]:
    return [
        Signal("failure", name, "-", f"1 from the sample the {what} failure criterion is met")
        for name, what in (("attitude", "attitude"), ("torque", "torque"), ("rate", "rate"))
    ]


#: The catalogue, in the order of the signal axis of every telemetry array.
SIGNALS: tuple[Signal, ...] = tuple(
    s
    for group in (_cpse, _torque, _thruster, _gyro, _attitude, _quaternion, _disturbance, _failure)
    for s in group()
)
#: All column names ``"<group>.<name>"``, in catalogue order.
COLUMNS: tuple[str, ...] = tuple(s.column for s in SIGNALS)
#: Group name -> column names of the group, in catalogue order (groups are contiguous).
GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        g: tuple(s.column for s in SIGNALS if s.group == g)
        for g in dict.fromkeys(s.group for s in SIGNALS)
    }
)
#: Group name -> one-line description (used in the MCAP JSON Schemas and the docs).
GROUP_DESCRIPTIONS: Mapping[str, str] = MappingProxyType(
    {
        "cpse": "commands to the propulsion electronics for the current 0.1 s control cycle",
        "torque": "controller torque demand and the torque the flight computer expects from the "
        "driven pulses (nominal geometry, cycle average), body frame",
        "thruster": "thruster valve on/off state",
        "gyro": "gyro rate measurements, two redundant triads",
        "attitude": "depointing (attitude error) angles",
        "quaternion": "star-tracker measured attitude quaternion",
        "disturbance": "on-board estimate of the main-engine disturbance torque",
        "failure": "failure criteria flags (a run stops when one is met)",
    }
)
_INDEX = {c: i for i, c in enumerate(COLUMNS)}


def _unknown(kind: str, name: str, known: Any) -> TelemetryError:
    hint = difflib.get_close_matches(name, list(known), n=1)
    return TelemetryError(
        f"unknown {kind} {name!r}" + (f" (did you mean {hint[0]!r}?)" if hint else "")
    )


def signal(column: str) -> Signal:
    """Catalogue entry of a column name ``"<group>.<name>"`` (unit, description)."""
    return SIGNALS[index(column)]


def index(column: str) -> int:
    """Position of a column on the signal axis.

    Parameters
    ----------
    column : str
        Column name ``"<group>.<name>"``, e.g. ``"gyro.g1"``.

    Returns
    -------
    int
        Index into the last axis of :attr:`mexfdi.telemetry.Telemetry.data` and into
        :data:`COLUMNS`.
    """
    try:
        return _INDEX[column]
    except KeyError:
        raise _unknown("column", column, COLUMNS) from None


def expand(names: Sequence[str]) -> list[str]:
    """Names of groups and columns, each group replaced by its columns (catalogue order);
    any other name as it is, for the caller to check."""
    out: list[str] = []
    for n in names:
        out.extend(GROUPS[n] if n in GROUPS else [n])
    return out


def indices(group: str) -> range:
    """Positions of a group's columns on the signal axis.

    Parameters
    ----------
    group : str
        Group name, e.g. ``"gyro"``.

    Returns
    -------
    range
        Contiguous positions (groups are contiguous in the catalogue), usable as
        ``data[..., slice(r.start, r.stop)]`` for a view.
    """
    if group not in GROUPS:
        raise _unknown("group", group, GROUPS)
    first = _INDEX[GROUPS[group][0]]
    return range(first, first + len(GROUPS[group]))


def columns(names: Sequence[str], exclude: Sequence[str] = ()) -> list[str]:
    """Expand group names to their columns (catalogue order) and drop ``exclude``."""
    out = [signal(c).column for c in expand(names)]
    return [c for c in out if c not in set(exclude)]
