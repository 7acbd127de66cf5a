"""The project's typed errors, in one light module: a stage raises them, and the CLI catches
them without importing any stage (``mexfdi.cli``). Each is a ``ValueError`` whose message
names the file or the field and the value; the CLI prints it as one line, exit status 2.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DetectorError",
    "EvaluationError",
    "FaultCusumError",
    "FaultError",
    "IdentificationError",
    "IsolationError",
    "LineageError",
    "ManifestError",
    "ModelFileError",
    "OutcomeError",
    "ResidualError",
    "ResidualFileError",
    "ResultsWriteError",
    "ScheduleError",
    "SettingFieldError",
    "SummaryError",
    "SweepFileError",
    "TelemetryError",
    "ThresholdsError",
]


class ResultsWriteError(OSError):
    """A result file that cannot be written: a read-only or full disk, no permission. The
    message names the file and what the system said (its errno's name); nothing of the file
    is left behind."""

    def __str__(self) -> str:
        # The message as given, not OSError's "[Errno n] strerror: filename".
        return str(self.args[0]) if self.args else super().__str__()


class ConfigError(ValueError):
    """A configuration value that the study cannot run with."""


class TelemetryError(ValueError):
    """Telemetry that breaks the catalogue or the file layout (message names field and value)."""


class FaultError(ValueError):
    """An unknown fault name or an onset outside the run."""


class IdentificationError(ValueError):
    """Invalid data or settings passed to an identification routine.

    The message always names the argument (``u``, ``y``, ``order``, ...) and the value or
    shape that was rejected.
    """


class ModelFileError(ValueError):
    """A model file that cannot be read back as a valid model.

    Raised for a missing file, a missing array, an array of the wrong shape, non-finite
    entries or unreadable metadata. The message names the field and the value/shape.
    """


class SweepFileError(ModelFileError):
    """An order-sweep table of a model set that cannot be merged (missing, empty, wrong
    columns, values that are not numbers, not exactly one selected order)."""


class ResidualError(ValueError):
    """Invalid observer, bank or residual data; the message names the field and the value."""


class ResidualFileError(ResidualError):
    """A bank file that cannot be read back; the message names the file and the field."""


class EvaluationError(ValueError):
    """A threshold parameter or residual array that cannot be evaluated."""


class FaultCusumError(EvaluationError):
    """A fault the test cannot judge (not an actuator fault, or no input of the bank carries
    it), or a setting whose fields do not fit together."""


class ScheduleError(ValueError):
    """A threshold schedule that cannot be fitted or applied."""


class SettingFieldError(ValueError):
    """A field of a setting's object missing or of the wrong type or shape (the message names
    the field and the value; the reader of ``thresholds.json`` adds the file, the detector and
    the setting)."""


class IsolationError(ValueError):
    """Invalid signature, band or decision input; the message names the field and value."""


class DetectorError(ValueError):
    """A detector file or configuration that cannot be used."""


class ThresholdsError(ValueError):
    """A ``thresholds.json`` that cannot be used (the message names the file, the detector,
    the setting, the field and the value)."""


class OutcomeError(ValueError):
    """A campaign shard file that cannot be used: unreadable, wrong columns or types, or not
    exactly the runs its shard should hold (the message names the file and the field)."""


class LineageError(ValueError):
    """A results file changed since the stage that wrote it recorded it (:mod:`mexfdi.lineage`):
    the message names the file, the stage and how to go on."""


class ManifestError(ValueError):
    """A checksum manifest that cannot be read, or a results folder it cannot describe."""


class SummaryError(ValueError):
    """A headline table or a README that cannot be summarised (the message names the file)."""
