"""Fault cases: names, what they act on, and their parsing.

The lecture's seven cases are ``Thruster2Open``, ``Thruster2Closed``, ``Thruster4Open``,
``Thruster4Closed``, ``Gyro1Null``, ``Gyro1Drift`` and ``Gyro1Const``; the same grammar names a
fault of any thruster (1–8) or gyro channel (1–6): ``Thruster<k>(Open|Closed)``,
``Gyro<k>(Null|Drift|Const)``.

- *Open*: the valve sticks open from the onset: the thruster fires continuously.
- *Closed*: the valve never opens again.
- *Null*: the channel reads 0.
- *Drift*: a bias ramp of ``faults.gyro_drift_deg_s_per_s`` is added from the onset.
- *Const*: the channel is frozen at its reading at the onset sample.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from mexfdi.errors import FaultError

LECTURE_FAULTS = (
    "Thruster2Open",
    "Thruster2Closed",
    "Thruster4Open",
    "Thruster4Closed",
    "Gyro1Null",
    "Gyro1Drift",
    "Gyro1Const",
)

_PATTERN = re.compile(r"^(?:Thruster([1-8])(Open|Closed)|Gyro([1-6])(Null|Drift|Const))$")


@dataclass(frozen=True)
class Fault:
    """A single fault.

    Attributes
    ----------
    name : str
        Contract name, e.g. ``"Thruster2Open"``.
    onset_s : float
        Fault time from the start of the run, s.
    """

    name: str
    onset_s: float

    def __post_init__(self) -> None:
        if _PATTERN.match(self.name) is None:
            raise FaultError(
                f"unknown fault name {self.name!r}: expected Thruster<1-8>(Open|Closed) or "
                f"Gyro<1-6>(Null|Drift|Const), e.g. {', '.join(LECTURE_FAULTS)}"
            )
        if not self.onset_s >= 0.0:
            raise FaultError(f"fault time {self.onset_s!r} s of {self.name} is negative")

    @property
    def component(self) -> str:
        """``"thruster"`` or ``"gyro"``."""
        return "thruster" if self.name.startswith("Thruster") else "gyro"

    @property
    def index(self) -> int:
        """Zero-based thruster or gyro-channel index."""
        m = _PATTERN.match(self.name)
        assert m is not None
        return int(m.group(1) or m.group(3)) - 1

    @property
    def mode(self) -> str:
        """``"Open"``, ``"Closed"``, ``"Null"``, ``"Drift"`` or ``"Const"``."""
        m = _PATTERN.match(self.name)
        assert m is not None
        return m.group(2) or m.group(4)

    @property
    def reading(self) -> str | None:
        """What the faulty channel reads exactly, whatever the plant does: ``"zero"``
        (``Null``), ``"frozen"`` (``Const``: its reading at the onset, held); None where the
        reading still follows the plant (``Drift``) or the fault is an actuator's."""
        return {"Null": "zero", "Const": "frozen"}.get(self.mode)

    @property
    def channel(self) -> str | None:
        """The telemetry column a sensor fault acts on (``gyro.g<k>``); None for a thruster."""
        return f"gyro.g{self.index + 1}" if self.component == "gyro" else None

    @property
    def input_columns(self) -> tuple[str, ...]:
        """The flight computer's input columns whose meaning a thruster fault changes (the
        torque it expects, the valve's drive and command), empty for a sensor fault."""
        if self.component != "thruster":
            return ()
        k = self.index + 1
        return ("torque.applied_x", "torque.applied_y", "torque.applied_z", f"thruster.t{k}",
                f"cpse.flag{k}", f"cpse.duration{k}")

    def onset_sample(self, ts: float) -> int:
        """First sample index at or after the onset."""
        # The slack keeps onsets that are whole multiples of ts on their own sample despite
        # binary rounding (0.3 / 0.1 = 2.9999999999999996).
        return math.ceil(self.onset_s / ts - 1e-9)

    def check_horizon(self, ts: float, n_samples: int) -> None:
        """Raise :class:`FaultError` if the onset is at or past the last sample."""
        if self.onset_sample(ts) >= n_samples:
            raise FaultError(
                f"fault time {self.onset_s} s of {self.name} is past the horizon "
                f"{n_samples * ts:g} s (n_samples={n_samples}, ts={ts})"
            )


def all_actuator(names: Sequence[str]) -> bool:
    """Whether every fault of ``names`` is a thruster (actuator) fault: it changes the
    plant's input from the commanded one, and leaves the sensors as they are."""
    return bool(names) and all(Fault(n, 0.0).component == "thruster" for n in names)


@dataclass(frozen=True)
class ReadingTwin:
    """Two sensor faults whose telemetry is the same, bit for bit, while the sensor's channel
    reads exactly 0: a channel frozen at its reading at the onset (``Const``) when that
    reading was 0 (a quantised sensor at rest), and the same channel reading 0 (``Null``).
    No residual can tell them apart then; any other reading tells them apart.

    Attributes
    ----------
    const, null : str
        ``Gyro<k>Const`` and ``Gyro<k>Null``.
    channel : str
        The telemetry column both act on, ``gyro.g<k>``.
    """

    const: str
    null: str
    channel: str


def reading_twins(names: Sequence[str]) -> tuple[ReadingTwin, ...]:
    """Every :class:`ReadingTwin` of which both faults are among ``names``, in their order."""
    out = []
    for name in names:
        f = Fault(name, 0.0)
        null = f"Gyro{f.index + 1}Null"
        if f.mode == "Const" and null in names:
            out.append(ReadingTwin(name, null, f"gyro.g{f.index + 1}"))
    return tuple(out)

