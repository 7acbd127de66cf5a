"""Telemetry in memory: a batch of runs on one time grid (:class:`Telemetry`).

``data`` has shape ``(runs, samples, signals)``, signals in the order of the catalogue
(:mod:`mexfdi.signals`); run ``r`` holds ``n_valid[r]`` valid samples followed by NaN (a run
stops when a failure criterion is met). Its files are :mod:`mexfdi.files.telemetry`; the
checks of a batch against the pipeline's config are :mod:`mexfdi.files.telemetry_checks`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from mexfdi.signals import COLUMNS, TelemetryError, index, indices

__all__ = ["RESERVED_PREFIX", "Telemetry"]

#: Metadata key prefix reserved for the file format itself (not allowed in user metadata).
RESERVED_PREFIX = "mexfdi."


def first_offence(data: np.ndarray, n_valid: np.ndarray,
                  tail: bool = False) -> tuple[int, int, int] | None:
    """The first ``(run, sample, column)``, in run, sample, column order, of a value that is
    not finite inside a run's valid part (``tail``: not NaN after it); None if there is none.

    Parameters
    ----------
    data : ndarray, shape (runs, samples, signals)
    n_valid : ndarray of int, shape (runs,)
        Valid samples of each run.
    tail : bool
        Check the samples after ``n_valid`` instead of those before it.
    """
    found = _first_offence(data, np.asarray(n_valid, dtype=np.int64), tail)
    return None if found[0] < 0 else (int(found[0]), int(found[1]), int(found[2]))


@njit(cache=True)
def _first_offence(data, n_valid, tail):  # pragma: no cover - compiled
    # One pass in run, sample, column order that stops at the first offence: a mask of the
    # batch would be as large as the data, and one per run is written whole before it is read.
    for r in range(data.shape[0]):
        n = n_valid[r]
        lo, hi = (n, data.shape[1]) if tail else (0, n)
        for k in range(lo, hi):
            for j in range(data.shape[2]):
                v = data[r, k, j]
                if (not np.isnan(v)) if tail else (not np.isfinite(v)):
                    return r, k, j
    return -1, -1, -1


@dataclasses.dataclass(frozen=True, eq=False)
class Telemetry:
    """A batch of runs on one time grid.

    Parameters
    ----------
    time : ndarray, shape (samples,)
        Sample times, s, float64, finite and strictly increasing.
    data : ndarray, shape (runs, samples, signals)
        Signal values in catalogue order (``signals == len(COLUMNS)``), float64, finite for
        the first ``n_valid[r]`` samples of run ``r`` and NaN after them.
    n_valid : ndarray, shape (runs,)
        Valid samples per run, int64, ``1 <= n_valid[r] <= samples``; the longest run spans
        the whole grid (``max(n_valid) == samples``) because files store only valid samples.
        Use :meth:`from_arrays` to trim and NaN-fill simulator output.
    metadata : dict of str to str
        Provenance (``config_hash``, ``seed``, ``scenario``, ``fault``, ``fault_time``, ...).
        Keys starting with ``mexfdi.`` are reserved for the file format.

    Raises
    ------
    TelemetryError
        If a shape, a value or a metadata entry breaks the rules above; the message names the
        field, the column, the run and the sample.
    """

    time: np.ndarray
    data: np.ndarray
    n_valid: np.ndarray
    metadata: dict[str, str] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        time = np.asarray(self.time)
        data = np.asarray(self.data)
        n_valid = np.asarray(self.n_valid)
        if time.ndim != 1:
            raise TelemetryError(f"time must be 1-D (samples,), got shape {time.shape}")
        if data.ndim != 3 or data.shape[1:] != (time.size, len(COLUMNS)):
            raise TelemetryError(
                f"data must have shape (runs, {time.size}, {len(COLUMNS)}), got {data.shape}"
            )
        if n_valid.shape != (data.shape[0],):
            raise TelemetryError(f"n_valid must have shape ({data.shape[0]},), got {n_valid.shape}")
        if data.shape[0] == 0 or time.size == 0:
            raise TelemetryError(
                f"telemetry needs at least one run and one sample, got {data.shape}"
            )
        if n_valid.dtype.kind not in "iu":
            raise TelemetryError(f"n_valid must be integer, got dtype {n_valid.dtype}")
        if not np.issubdtype(data.dtype, np.number) or not np.issubdtype(time.dtype, np.number):
            raise TelemetryError(f"time and data must be numeric, got {time.dtype}, {data.dtype}")
        # Conversion copies only when the dtype differs; object.__setattr__ because frozen.
        time = time.astype(np.float64, copy=False)
        data = data.astype(np.float64, copy=False)
        n_valid = n_valid.astype(np.int64, copy=False)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "n_valid", n_valid)
        object.__setattr__(self, "metadata", _check_metadata(self.metadata))

        bad = np.flatnonzero((n_valid < 1) | (n_valid > time.size))
        if bad.size:
            r = int(bad[0])
            raise TelemetryError(f"n_valid[{r}] = {n_valid[r]} outside 1..{time.size}")
        if n_valid.max() != time.size:
            raise TelemetryError(
                f"max(n_valid) = {n_valid.max()} but samples = {time.size}: trailing samples "
                "no run reaches cannot be stored; trim them (Telemetry.from_arrays does)"
            )
        if not np.all(np.isfinite(time)):
            k = int(np.flatnonzero(~np.isfinite(time))[0])
            raise TelemetryError(f"time[{k}] = {time[k]} is not finite")
        step = np.diff(time)
        if np.any(step <= 0):
            k = int(np.flatnonzero(step <= 0)[0]) + 1
            raise TelemetryError(
                f"time not strictly increasing at sample {k}: {time[k]} after {time[k - 1]}"
            )
        # Every valid part first, then every tail: the first offence reported is the same as
        # a batch-wide scan's.
        for what, tail in (("not finite inside the valid part", False),
                           ("not NaN after n_valid", True)):
            hit = first_offence(data, n_valid, tail)
            if hit is not None:
                r, k, j = hit
                raise TelemetryError(
                    f"column {COLUMNS[j]!r}: value {data[r, k, j]} at run {r}, sample {k} "
                    f"(time {time[k]} s, n_valid {n_valid[r]}) is {what}"
                )

    @classmethod
    def from_arrays(
        cls,
        time: np.ndarray,
        data: np.ndarray,
        n_valid: np.ndarray | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> Telemetry:
        """Build from simulator arrays: trim the grid to the longest run and NaN the tails.

        Parameters
        ----------
        time : ndarray, shape (samples,)
            Sample times, s.
        data : ndarray, shape (runs, samples, signals)
            Values in catalogue order; whatever follows ``n_valid[r]`` is ignored.
        n_valid : ndarray, shape (runs,), optional
            Valid samples per run; default: every sample of every run.
        metadata : mapping of str to str, optional
            Provenance, see :class:`Telemetry`.

        Returns
        -------
        Telemetry
            With ``samples == max(n_valid)``; the input arrays are not modified.
        """
        data = np.asarray(data, dtype=np.float64)
        if data.ndim != 3:
            raise TelemetryError(f"data must be 3-D (runs, samples, signals), got {data.shape}")
        n = (
            np.full(data.shape[0], data.shape[1], np.int64)
            if n_valid is None
            else np.asarray(n_valid)
        )
        keep = int(n.max()) if n.size and n.dtype.kind in "iu" else data.shape[1]
        data = data[:, :keep].copy()
        if n.shape == (data.shape[0],):
            data[np.arange(keep)[None, :] >= n[:, None]] = np.nan
        return cls(np.asarray(time)[:keep], data, n, dict(metadata or {}))

    @property
    def runs(self) -> int:
        """Number of runs."""
        return int(self.data.shape[0])

    @property
    def samples(self) -> int:
        """Number of samples of the time grid."""
        return int(self.time.size)

    def group(self, name: str) -> np.ndarray:
        """Signals of one group.

        Parameters
        ----------
        name : str
            Group name, e.g. ``"gyro"``.

        Returns
        -------
        ndarray, shape (runs, samples, k)
            A view of :attr:`data`, ``k = len(GROUPS[name])``, units as in the catalogue.
        """
        r = indices(name)
        return self.data[:, :, r.start : r.stop]

    def column(self, name: str) -> np.ndarray:
        """One signal, shape ``(runs, samples)`` (a view), unit as in the catalogue."""
        return self.data[:, :, index(name)]

    def flight_mode(self) -> np.ndarray:
        """The commanded control mode (``cpse.mode``), int64 (runs, samples); −1 after a
        run stops."""
        m = self.column("cpse.mode")
        return np.where(np.isfinite(m), m, -1).astype(np.int64)

    def equals(self, other: Telemetry) -> bool:
        """Exact equality of arrays (NaN equal to NaN) and metadata."""
        return (
            np.array_equal(self.time, other.time)
            and np.array_equal(self.n_valid, other.n_valid)
            and np.array_equal(self.data, other.data, equal_nan=True)
            and self.metadata == other.metadata
        )


def _check_metadata(metadata: Any) -> dict[str, str]:
    if not isinstance(metadata, Mapping):
        raise TelemetryError(
            f"metadata must be a mapping of str to str, got {type(metadata).__name__}"
        )
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TelemetryError(
                f"metadata[{key!r}] = {value!r}: keys and values must be str "
                f"(got {type(key).__name__}: {type(value).__name__})"
            )
        if key.startswith(RESERVED_PREFIX):
            raise TelemetryError(
                f"metadata key {key!r} uses the reserved prefix {RESERVED_PREFIX!r}"
            )
    return dict(metadata)
