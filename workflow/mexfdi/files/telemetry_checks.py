"""The checks of telemetry as the pipeline's: the config's sample time, no gaps, plausibility.

A file can be valid :class:`~mexfdi.telemetry.Telemetry` and still not be the pipeline's:
another sample time, rows deleted, the end of every run cut, a flag other than 0 or 1, a value
beyond what the spacecraft can produce. :func:`check_pipeline` rejects these; every stage reads
its telemetry through :func:`mexfdi.files.telemetry.read` with the config's ``ts``, which calls
it.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from mexfdi.signals import COLUMNS, GROUPS, TelemetryError, index, signal
from mexfdi.telemetry import Telemetry

__all__ = ["PHYSICAL_BOUNDS", "check_pipeline"]

#: Relative tolerance on the time step (float times ``k * ts`` differ from ``ts`` by rounding
#: only, ~1e-13 relative; a deleted row makes one step ``2 ts``).
_TS_RTOL = 1e-6
#: Bound on ``|value|`` per group of continuous signals, in the catalogue's units. Each is far
#: (≥ 10²) beyond what the spacecraft can produce, so a valid run never reaches it, and far
#: below a value scaled by 10⁶ (units confused, a damaged file):
#:
#: - ``torque`` and ``disturbance``, N·m: eight 10 N thrusters on a ~2 m bus give ~10² N·m;
#:   the PD demand up to the 2° depointing limit (where a run stops) is of the same order.
#: - ``gyro``, deg/s: 360 deg/s is a turn per second; the safe-mode rate limits are 0.04 and
#:   1 deg/s and spacecraft rate gyros saturate at tens of deg/s.
#: - ``attitude``, deg: a small-angle component of an error rotation cannot exceed 180°.
PHYSICAL_BOUNDS: Mapping[str, float] = MappingProxyType(
    {"torque": 1.0e4, "disturbance": 1.0e4, "gyro": 360.0, "attitude": 180.0}
)
#: Groups and columns that are flags: 0 or 1 exactly.
_FLAG_COLUMNS = (
    *(c for c in GROUPS["cpse"] if ".flag" in c),
    "cpse.mode",
    *GROUPS["thruster"],
    *GROUPS["failure"],
)
#: Tolerance on the unit norm of the measured quaternion (the simulator normalises it; float
#: rounding leaves ~1e-12).
_QUATERNION_NORM_TOL = 1.0e-6


def check_pipeline(
    telemetry: Telemetry, ts: float, where: str = "telemetry", n_samples: int | None = None
) -> None:
    """Check telemetry as the pipeline's: the config's sample time, no gaps, plausible values.

    Parameters
    ----------
    telemetry : Telemetry
        Data already valid as a :class:`Telemetry` (shapes, finiteness, one time grid).
    ts : float
        The config's sample time, s.
    where : str
        Prefix of the messages (the file name).
    n_samples : int, optional
        The config's samples per run: the time grid must hold exactly as many.

    Raises
    ------
    TelemetryError
        A time step other than ``ts`` (another sample time, or rows deleted: a gap of
        ``2 ts``); a time grid of another length than ``n_samples`` (the end of every run
        cut, or another study's file); a flag not 0 or 1; a thruster on-time outside
        ``[0, ts]`` or a pulse delay outside ``[0, ts/2]`` (the propulsion electronics
        centre the pulses in the cycle); a
        torque, rate or angle beyond :data:`PHYSICAL_BOUNDS`; a quaternion whose norm is not
        1; a run shorter than the grid whose last sample meets no failure criterion. The
        message names the column, the run, the sample and the value.
    """
    _check_grid(telemetry, ts, where, n_samples)
    valid = np.arange(telemetry.samples)[None, :] < telemetry.n_valid[:, None]  # (runs, samples)
    _check_flags(telemetry, where, valid)
    _check_cycle_times(telemetry, ts, where, valid)
    _check_bounds(telemetry, where, valid)
    _check_run_ends(telemetry, where)
    _check_quaternion(telemetry, where, valid)


def _check_grid(t: Telemetry, ts: float, where: str, n_samples: int | None) -> None:
    """The time step is the config's ``ts`` everywhere and the grid has ``n_samples``."""
    step = np.diff(t.time)
    off = np.flatnonzero(np.abs(step - ts) > _TS_RTOL * ts)
    if off.size:
        k = int(off[0]) + 1
        raise TelemetryError(
            f"{where}: field 'time': step {float(step[k - 1]):.6g} s from sample {k - 1} "
            f"({float(t.time[k - 1])!r} s) to {k} ({float(t.time[k])!r} s) differs from the "
            f"config's ts = {ts!r} s (another sample time, or rows deleted)"
        )
    if n_samples is not None and t.samples != n_samples:
        raise TelemetryError(
            f"{where}: field 'time': {t.samples} samples per run, the config's n_samples is "
            f"{n_samples} (the end of every run cut, or another study's file)"
        )


def _reject(t: Telemetry, where: str, valid: np.ndarray, j: int, mask: np.ndarray,
            rule: str) -> None:
    """Raise on the first valid (run, sample) of column ``j`` where ``mask`` holds.

    ``valid`` and ``mask`` are (runs, samples); ``rule`` ends the message (what is wrong).
    """
    hit = np.argwhere(mask & valid)
    if hit.size:
        r, k = (int(v) for v in hit[0])
        raise TelemetryError(
            f"{where}: column {COLUMNS[j]!r}: value {float(t.data[r, k, j])!r} at run {r}, "
            f"sample {k} (time {float(t.time[k])!r} s) {rule}"
        )


def _check_flags(t: Telemetry, where: str, valid: np.ndarray) -> None:
    for c in _FLAG_COLUMNS:
        j = index(c)
        x = t.data[:, :, j]
        _reject(t, where, valid, j, (x != 0.0) & (x != 1.0), "is not a flag (0 or 1)")


def _check_cycle_times(t: Telemetry, ts: float, where: str, valid: np.ndarray) -> None:
    """On-times inside the control cycle, the pulse delay in its first half."""
    tol = 1e-9 * ts
    for c in GROUPS["cpse"]:
        j = index(c)
        x = t.data[:, :, j]
        if ".duration" in c:
            _reject(t, where, valid, j, (x < 0.0) | (x > ts + tol),
                    f"is outside the control cycle [0, {ts!r}] s")
        elif c == "cpse.delay":
            _reject(t, where, valid, j, (x < 0.0) | (x > 0.5 * ts + tol),
                    f"is outside [0, ts/2 = {0.5 * ts!r}] s")


def _check_bounds(t: Telemetry, where: str, valid: np.ndarray) -> None:
    for g, bound in PHYSICAL_BOUNDS.items():
        for c in GROUPS[g]:
            j = index(c)
            _reject(t, where, valid, j, np.abs(t.data[:, :, j]) > bound,
                    f"exceeds the physical bound {bound:g} {signal(c).unit}")


def _check_run_ends(t: Telemetry, where: str) -> None:
    # A run stops early only when a failure criterion is met, at the sample that meets it; a
    # shorter run without a failure flag on its last sample lost rows at its end.
    last = t.group("failure")[np.arange(t.runs), t.n_valid - 1]  # (runs, 3)
    cut = np.flatnonzero((t.n_valid < t.samples) & ~np.any(last == 1.0, axis=1))
    if cut.size:
        r = int(cut[0])
        raise TelemetryError(
            f"{where}: run {r} ends at sample {int(t.n_valid[r]) - 1} of {t.samples} "
            "without a failure flag (a run stops early only on a failure criterion: rows deleted?)"
        )


def _check_quaternion(t: Telemetry, where: str, valid: np.ndarray) -> None:
    q = t.group("quaternion")
    norm = np.sqrt(np.sum(q * q, axis=-1))
    bad = np.argwhere(valid & (np.abs(norm - 1.0) > _QUATERNION_NORM_TOL))
    if bad.size:
        r, k = (int(v) for v in bad[0])
        raise TelemetryError(
            f"{where}: group 'quaternion': norm {float(norm[r, k])!r} at run {r}, sample {k} "
            f"(time {float(t.time[k])!r} s) is not 1"
        )
