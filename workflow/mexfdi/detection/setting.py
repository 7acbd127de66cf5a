"""What every threshold setting kind is: the contract between a kind's module, the judging
(:mod:`mexfdi.detection.judging`), the tuning that fits it and the file that stores it.

A kind is a frozen dataclass that inherits one of two bases:

- :class:`ChannelSetting`: it turns the directional residuals into alarms per residual
  (a band, a CUSUM per component, the χ² test, the adaptive threshold); the detector's
  isolation (signature or voting) then names the fault;
- :class:`FaultTest`: one statistic per fault, so it decides the fault itself (the matched
  test, the actuator-fault CUSUM).

Each declares its fields once (:func:`mexfdi.detection.setting_fields.json_field`), fits
itself from a :class:`Tuning` (:meth:`SettingKind.tune`) and is registered by one line of
:data:`mexfdi.detection.kinds.KINDS`.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.calibration import Calibration
from mexfdi.detection.setting_fields import JsonSetting
from mexfdi.telemetry import Telemetry

if TYPE_CHECKING:
    from mexfdi.detection.detector import Detector
    from mexfdi.residuals.observer import ResidualBank

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Inputs:
    """What a setting reads of a cell besides its residuals, and what a caller judging many
    settings on one cell computes once.

    Attributes
    ----------
    activity : mapping of int to ndarray, shape (runs, samples)
        Input activity per window (samples), for an adaptive threshold.
    mode : ndarray of int64, shape (runs, samples), optional
        Flight mode (:meth:`mexfdi.telemetry.Telemetry.flight_mode`).
    data : ndarray, shape (runs, samples, signals), optional
        The telemetry, catalogue order.
    picked : ndarray, shape (runs, samples, selected), optional
        The detector's selected directional residuals, ``channels[..., det.selected]``.
    valid : ndarray of bool, shape (runs, samples), optional
        The samples read, ``~isnan(channels[..., 0])``.
    statistic : ndarray, shape (runs, samples, faults), optional
        A fault test's statistics of these runs, where the caller has them (resumed).
    """

    activity: Mapping[int, Arr] = field(default_factory=dict)
    mode: NDArray[np.int64] | None = None
    data: Arr | None = None
    picked: Arr | None = None
    valid: NDArray[np.bool_] | None = None
    statistic: Arr | None = None


class HeldCell(Protocol):
    """A held-out tuning cell as a kind's :meth:`SettingKind.tune` reads it
    (:class:`mexfdi.campaign.cells.CellResiduals` is one)."""

    @property
    def fault(self) -> str | None: ...
    @property
    def fault_time(self) -> float | None: ...
    @property
    def channels(self) -> Arr: ...
    @property
    def mode(self) -> NDArray[np.int64]: ...
    @property
    def data(self) -> Arr: ...


@dataclass(frozen=True)
class Tuning:
    """What a setting kind is fitted on.

    Attributes
    ----------
    detector : Detector
    spec : mapping
        The config's ``tuning`` section (a kind reads its own key).
    ts : float
        Sample time, s.
    free : ndarray, shape (runs, samples − burn_in, k)
        Fault-free residual components of the tuning dataset after the burn-in.
    telemetry : Telemetry
        That dataset.
    held : sequence of HeldCell
        Held-out tuning cells, the fault-free one first.
    torques : ndarray, shape (thrusters, 3)
        Nominal full-cycle torque of each thruster, N·m (the flight computer's geometry).
    """

    detector: Detector
    spec: Mapping[str, Any]
    ts: float
    free: Arr
    telemetry: Telemetry
    held: Sequence[HeldCell]
    torques: Arr


class SettingKind(JsonSetting, ABC):
    """A threshold setting kind (module notes)."""

    #: Whether the kind has its own Monte-Carlo table ``{detector}_{kind}``.
    TABLE: ClassVar[bool] = True

    @classmethod
    def applies(cls, faults: Sequence[str]) -> bool:
        """Whether the kind can judge a detector of ``faults``."""
        return True

    @classmethod
    def tuning_windows(cls, spec: Mapping[str, Any], ts: float) -> tuple[int, ...]:
        """Input-activity windows (samples) its :meth:`tune` reads of the held-out cells."""
        return ()

    def activity_windows(self) -> tuple[int, ...]:
        """Input-activity windows (samples) it reads when it judges."""
        return ()

    @classmethod
    @abstractmethod
    def tune(cls, tuning: Tuning) -> dict[str, Self]:
        """The settings of this kind fitted on ``tuning``, by name."""

    @abstractmethod
    def describe(self) -> str:
        """One sentence for the tables and ``thresholds.json``."""


class ChannelSetting(SettingKind):
    """A kind that alarms per directional residual; the detector's isolation decides."""

    @abstractmethod
    def channel_alarms(
        self, channels: Arr, selected: Sequence[int], inputs: Inputs
    ) -> NDArray[np.bool_]:
        """Alarms before persistence of the directional residuals ``selected`` of
        ``channels`` (runs, samples, 2k): (runs, samples, len(selected))."""

    def vote_excess(self, r: Arr, alarms: NDArray[np.bool_], selected: Sequence[int]) -> Arr:
        """What each selected residual ``r`` (runs, samples, selected) casts in the voting
        isolation: here the residual itself where it alarms."""
        return np.where(alarms, np.abs(r), 0.0)


class FaultTest(SettingKind):
    """A kind with one statistic per fault, which decides the fault itself.

    Attributes ``faults`` (the detector's), ``isolation`` (samples of the decision at the
    start of an alarm episode), ``schedule`` (its thresholds) and ``calibration`` (how they
    were scaled, or None) are fields of the subclass.
    """

    faults: tuple[str, ...]
    isolation: int
    calibration: Calibration | None

    def calibrated(self, calibration: Calibration) -> Self:
        """The test with its thresholds × ``calibration.scale``, the calibration recorded
        (:mod:`mexfdi.detection.calibration`)."""
        schedule = self.schedule.scaled(calibration.scale)  # type: ignore[attr-defined]
        return dataclasses.replace(self, schedule=schedule,  # type: ignore[type-var]
                                   calibration=calibration)

    def calibration_note(self) -> str:
        """`` Thresholds scaled × c for …`` where the thresholds were calibrated, else ``""``."""
        return "" if self.calibration is None else f" Thresholds {self.calibration.describe()}."

    @abstractmethod
    def fault_statistics(
        self, bank: ResidualBank, r: Arr, inputs: Inputs, ts: float
    ) -> tuple[Arr, Arr]:
        """The statistics and the decision scores of residual components ``r`` (runs,
        samples, k) of ``bank``, both (runs, samples, faults)."""

    @abstractmethod
    def thresholds(self, mode: ArrayLike | None, shape: tuple[int, int]) -> Arr:
        """Thresholds along runs of flight modes ``mode``: (runs, samples, faults)."""


class SavedStatistics(Protocol):
    """A fault-free cell's statistics of a :class:`Resumable` setting, states saved."""

    @property
    def setting(self) -> object: ...
    @property
    def g(self) -> Arr: ...


class Resumable(ABC):
    """A fault test whose statistics of a fault case resume from a fault-free cell's saved
    recursion states (:mod:`mexfdi.campaign.cells` saves and resumes them)."""

    @abstractmethod
    def checkpoints(self, bank: ResidualBank, r: ArrayLike, data: ArrayLike,
                    mode: ArrayLike, ts: float, save_at: Sequence[int]) -> SavedStatistics:
        """Statistics of fault-free runs with the states saved before ``save_at``."""

    @abstractmethod
    def resumed(self, base: Any, r: ArrayLike, data: ArrayLike, mode: ArrayLike, ts: float,
                onset: int, rows: ArrayLike) -> Arr:
        """Statistics of a fault case resumed from ``base`` at ``onset``."""
