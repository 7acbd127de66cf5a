"""Stuck-reading indicators of quantised sensors, as derived telemetry columns.

A rate gyro that dies reads 0; one whose electronics latch reads the same value for ever.
Both stop the reading from moving, which a quantised sensor in good health does only part of
the time (in inertial hold the default study's gyros repeat their previous reading in 30–43 %
of the samples, and a run of 20 repeats has a probability below 10⁻⁷). A frozen gyro and a
drifting one can push the difference of two co-aligned gyros the same way for seconds; the
indicators tell them apart at once: the frozen one stops moving, the drifting one does not.
This is the signal-based symptom of limit and trend checking (Isermann 2006, §7.1) for the
one trend a model residual cannot see, the absence of noise.

Indicator columns are named ``<column>~<kind>`` and computed from the column on demand (the
residual generator's compiled gather, from :func:`sources`; :func:`extend` is its numpy
reference), so an observer of the residual bank reads them like any telemetry column:
the hardware-redundancy residual of two indicators
(:func:`mexfdi.residuals.structured.redundancy_observer`) is the weighted share of samples in
which one sensor is frozen (or reads 0) and its co-aligned partner is not.

References
----------
R. Isermann, *Fault-Diagnosis Systems*, Springer, 2006, §7.1 (limit and trend checking).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

#: Indicator kinds: ``frozen`` is 1 where the reading equals the previous one (0 on the first
#: sample), ``zero`` is 1 where the reading is exactly 0. NaN where the reading is NaN.
KINDS = ("frozen", "zero")


def column(base: str, kind: str) -> str:
    """The name of indicator ``kind`` of telemetry column ``base``."""
    if kind not in KINDS:
        raise ValueError(f"indicator kind {kind!r} is not one of {', '.join(KINDS)}")
    return f"{base}~{kind}"


def parse(name: str) -> tuple[str, str] | None:
    """``(base column, kind)`` of an indicator column name, None for any other name."""
    base, sep, kind = name.rpartition("~")
    return (base, kind) if sep and base and kind in KINDS else None


def indicator(x: NDArray[np.float64], kind: str) -> NDArray[np.float64]:
    """Indicator ``kind`` of readings ``x`` (runs, samples) → (runs, samples), 0/1 or NaN."""
    if kind == "frozen":
        out = np.zeros(x.shape)
        out[:, 1:] = x[:, 1:] == x[:, :-1]
    elif kind == "zero":
        out = (x == 0.0).astype(np.float64)
    else:
        raise ValueError(f"indicator kind {kind!r} is not one of {', '.join(KINDS)}")
    return np.where(np.isnan(x), np.nan, out)


#: Codes of :func:`sources`: a telemetry column as it is, and each kind of :data:`KINDS`.
PLAIN, FROZEN, ZERO = 0, 1, 2
_CODES = {"frozen": FROZEN, "zero": ZERO}


def sources(
    index: Mapping[str, int], names: Iterable[str]
) -> dict[str, tuple[int, int]]:
    """Each of ``names`` that resolves → ``(column of index, code)``: the column itself
    (:data:`PLAIN`) or the column an indicator is computed from and its kind (:data:`FROZEN`,
    :data:`ZERO`); in the order of ``(column, code)``, repeats and names that do not resolve
    left out (for the caller to report). The compiled gather of
    :mod:`mexfdi.residuals.generation` computes the indicators from these, as
    :func:`indicator` does."""
    out = {}
    for n in dict.fromkeys(names):
        p = parse(n)
        if n in index:
            out[n] = (index[n], PLAIN)
        elif p is not None and p[0] in index:
            out[n] = (index[p[0]], _CODES[p[1]])
    return dict(sorted(out.items(), key=lambda kv: kv[1]))


def extend(
    arr: NDArray[np.float64], index: Mapping[str, int], names: Iterable[str]
) -> tuple[NDArray[np.float64], dict[str, int]]:
    """The columns ``names`` of ``arr`` (runs, samples, signals), indicator columns computed.

    Without an indicator among ``names``, ``arr`` and ``index`` as they are; with one, a new
    array holding exactly the names that resolve (a column of ``arr``, or an indicator of
    one), in order, and their index: a copy of the few columns a bank reads, not of all.
    Names that do not resolve are left out, for the caller to report.
    """

    def resolves(n: str) -> bool:
        p = parse(n)
        return n in index or (p is not None and p[0] in index)

    names = [n for n in dict.fromkeys(names) if resolves(n)]
    if all(n in index for n in names):
        return arr, dict(index)
    out = np.empty((*arr.shape[:2], len(names)))
    for j, n in enumerate(names):
        p = parse(n)
        out[:, :, j] = (arr[:, :, index[n]] if n in index
                        else indicator(arr[:, :, index[p[0]]], p[1]))  # type: ignore[index]
    return out, {n: j for j, n in enumerate(names)}
