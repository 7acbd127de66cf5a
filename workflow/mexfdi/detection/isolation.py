"""Isolation for a bank of structured residuals: which residuals isolate, what cannot be
isolated, and which fault a run's alarms point to.

Isolation needs every row of the fault signature matrix (:mod:`mexfdi.detection.signatures`)
distinct
and nonzero; :func:`choose_residual_set` finds the smallest residual subset that achieves it
and :func:`isolability_report` explains what cannot be achieved. Decisions are made per sample
by signature matching (:func:`isolate_signature`, nearest row in Hamming distance) or by the
lecture's voting scheme (:func:`isolate_voting`, the residual with the largest ``‖r_i‖²`` over
a window), selectable with :func:`isolate`.

References
----------
Isolability and Hamming-distance decisions: Gertler (1998), ch. 7–8; the voting scheme: Simani,
Fantuzzi and Patton (2003), ch. 5 (full references in :mod:`mexfdi.detection.signatures`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.signatures import IsolationError, Signature

__all__ = [
    "AMBIGUOUS",
    "ISOLATION_METHODS",
    "NO_ALARM",
    "ResidualSet",
    "choose_residual_set",
    "isolability_report",
    "isolate",
    "isolate_signature",
    "isolate_voting",
]

#: Values of the ``method`` argument of :func:`isolate`.
ISOLATION_METHODS = ("signature", "voting")
#: Decision code: no residual in alarm.
NO_ALARM = -1
#: Decision code: several faults match the alarm pattern equally well.
AMBIGUOUS = -2
#: Largest number of residuals searched exhaustively by :func:`choose_residual_set`.
MAX_EXHAUSTIVE = 12


# --------------------------------------------------------------------------------------------
# Residual-set choice and isolability
# --------------------------------------------------------------------------------------------


def _as_signature(signature: Signature | ArrayLike, faults: Sequence[str] | None,
                  residual_names: Sequence[str] | None) -> Signature:
    if isinstance(signature, Signature):
        return signature
    M = np.asarray(signature)
    if M.ndim != 2:
        raise IsolationError(f"signature: expected a 2-D matrix, got shape {M.shape}")
    fa = tuple(faults) if faults is not None else tuple(f"f{i + 1}" for i in range(M.shape[0]))
    rn = tuple(residual_names) if residual_names is not None else tuple(
        f"r{i + 1}" for i in range(M.shape[1]))
    return Signature(M, fa, rn)


@dataclass(frozen=True, eq=False)
class ResidualSet:
    """Result of :func:`choose_residual_set`.

    Attributes
    ----------
    indices : tuple of int
        Chosen residual columns of the input signature.
    signature : Signature
        The reduced signature (chosen columns only).
    isolable : bool
        Every row distinct and nonzero.
    min_distance : int
        Smallest Hamming distance between rows that are distinct in the full matrix.
    non_isolable_pairs : tuple of (str, str)
        Fault pairs with identical rows in the chosen set.
    undetectable : tuple of str
        Faults with an all-zero row in the chosen set.
    search : str
        ``"exhaustive"`` or ``"greedy"`` (more than :data:`MAX_EXHAUSTIVE` residuals).
    """

    indices: tuple[int, ...]
    signature: Signature
    isolable: bool
    min_distance: int
    non_isolable_pairs: tuple[tuple[str, str], ...]
    undetectable: tuple[str, ...]
    search: str


def _defects(M: NDArray[np.int8]) -> tuple[list[tuple[int, int]], list[int]]:
    same = [(a, b) for a, b in itertools.combinations(range(M.shape[0]), 2)
            if np.array_equal(M[a], M[b])]
    zero = [int(f) for f in np.flatnonzero(~M.any(axis=1))]
    return same, zero


def choose_residual_set(
    signature: Signature | ArrayLike,
    faults: Sequence[str] | None = None,
    residual_names: Sequence[str] | None = None,
) -> ResidualSet:
    """Smallest residual subset whose signature rows are pairwise distinct and nonzero.

    Parameters
    ----------
    signature : Signature or array_like of 0/1, shape (faults, residuals)
    faults, residual_names : sequence of str, optional
        Names when ``signature`` is a plain matrix.

    Returns
    -------
    ResidualSet

    Notes
    -----
    Subsets are ranked by (number of defects, size, −minimum Hamming distance, indices),
    where a defect is an identical row pair or an all-zero row. When some subset isolates
    every fault this is the smallest such subset, ties going to the largest minimum Hamming
    distance between rows (more residuals must be wrong before a decision is), then to the
    lowest indices. When none does (two rows identical in every residual, or a fault no
    residual sees), the defects of the full set are unavoidable and the smallest subset
    that adds no other defect is returned with them listed. Exhaustive for up to
    :data:`MAX_EXHAUSTIVE` residuals, greedy forward selection beyond.
    """
    sig = _as_signature(signature, faults, residual_names)
    M = sig.matrix
    nf, nr = M.shape
    if nr == 0 or nf == 0:
        raise IsolationError(f"signature: empty matrix of shape {M.shape}")
    full_same, _ = _defects(M)
    separable = [(a, b) for a, b in itertools.combinations(range(nf), 2)
                 if (a, b) not in full_same]

    def score(ix: tuple[int, ...]) -> tuple[int, int, int, tuple[int, ...]]:
        sub = M[:, list(ix)]
        same, zero = _defects(sub)
        dist = min((int(np.sum(sub[a] != sub[b])) for a, b in separable), default=len(ix))
        return (len(same) + len(zero), len(ix), -dist, ix)

    if nr <= MAX_EXHAUSTIVE:
        search = "exhaustive"
        best = min(score(ix) for k in range(1, nr + 1)
                   for ix in itertools.combinations(range(nr), k))
    else:
        # Forward selection: add the residual that most reduces the defects until none does.
        search = "greedy"
        chosen: tuple[int, ...] = ()
        best = score(tuple(range(nr)))
        target = best[0]
        while True:
            cand = min(score(tuple(sorted((*chosen, j))))
                       for j in range(nr) if j not in chosen)
            chosen = cand[3]
            if cand[0] <= target or len(chosen) == nr:
                best = cand
                break
    ix = best[3]
    sub = sig.subset(ix)
    same, zero = _defects(sub.matrix)
    return ResidualSet(
        indices=ix, signature=sub, isolable=not same and not zero, min_distance=-best[2],
        non_isolable_pairs=tuple((sig.faults[a], sig.faults[b]) for a, b in same),
        undetectable=tuple(sig.faults[f] for f in zero), search=search,
    )


def _md_table(sig: Signature) -> list[str]:
    head = "| fault | " + " | ".join(sig.residuals) + " |"
    rule = "| --- |" + " --- |" * len(sig.residuals)
    rows = [f"| {f} | " + " | ".join(str(int(v)) for v in row) + " |"
            for f, row in zip(sig.faults, sig.matrix, strict=True)]
    return [head, rule, *rows]


def isolability_report(
    signature: Signature | ArrayLike,
    faults: Sequence[str] | None = None,
    residual_names: Sequence[str] | None = None,
    *,
    title: str = "Isolability",
) -> str:
    """Markdown report: the matrix, faults that cannot be told apart and undetectable faults.

    Parameters
    ----------
    signature : Signature or array_like, shape (faults, residuals)
        A structural :class:`Signature` also explains *why* (shared fault entry point,
        which residuals read which column).
    faults, residual_names : sequence of str, optional
        Names when ``signature`` is a plain matrix.
    title : str
        Heading of the report.

    Returns
    -------
    str
        Markdown text ending with a newline; also lists the smallest isolating residual set
        from :func:`choose_residual_set`.
    """
    sig = _as_signature(signature, faults, residual_names)
    M = sig.matrix
    same, zero = _defects(M)
    lines = [f"# {title}", "", *_md_table(sig), ""]
    lines += ["## Faults that cannot be told apart", ""]
    if not same:
        lines.append("None: every pair of rows differs in at least one residual.")
    for a, b in same:
        fire = [sig.residuals[i] for i in np.flatnonzero(M[a])]
        text = (f"- **{sig.faults[a]}** and **{sig.faults[b]}** cannot be told apart: "
                f"same residuals fire ({', '.join(fire) if fire else 'none'})")
        if sig.columns is not None and sig.columns[a] == sig.columns[b]:
            text += (f"; both act on `{sig.columns[a]}`, and a fault's structural signature "
                     "depends only on its channel, not on its mode")
        elif sig.why is not None and fire:
            text += "; " + "; ".join(f"{sig.residuals[i]}: {sig.why[a][i]} / {sig.why[b][i]}"
                                     for i in np.flatnonzero(M[a]))
        lines.append(text + ".")
    lines += ["", "## Undetectable faults", ""]
    if not zero:
        lines.append("None: every fault makes at least one residual respond.")
    for f in zero:
        text = f"- **{sig.faults[f]}**: no residual responds (all-zero row)"
        if sig.why is not None:
            text += ": " + "; ".join(f"{r}: {w}" for r, w in zip(sig.residuals, sig.why[f],
                                                                   strict=True))
        lines.append(text + ".")
    choice = choose_residual_set(sig)
    lines += ["", "## Smallest isolating residual set", ""]
    names = ", ".join(choice.signature.residuals)
    if choice.isolable:
        lines.append(f"{names} ({len(choice.indices)} of {M.shape[1]}; rows differ in at "
                     f"least {choice.min_distance} residual(s); {choice.search} search).")
    else:
        lines.append(f"No subset isolates every fault; {names} keeps only the unavoidable "
                     f"defects above ({choice.search} search).")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Decisions
# --------------------------------------------------------------------------------------------


def isolate_signature(
    alarms: ArrayLike, signature: Signature | ArrayLike, *, max_distance: int | None = None
) -> NDArray[np.int64]:
    """Fault decision per sample by signature matching (nearest row in Hamming distance).

    Parameters
    ----------
    alarms : array_like of bool, shape (runs, samples, k) or (samples, k)
        Alarm pattern of the ``k`` residuals (e.g. :func:`mexfdi.detection.evaluation.outside`).
    signature : Signature or array_like, shape (faults, k)
    max_distance : int, optional
        Patterns farther than this from every row give :data:`AMBIGUOUS`; default: any.

    Returns
    -------
    ndarray of int64, shape alarms.shape[:-1]
        Row index of the decided fault; :data:`NO_ALARM` (−1) where no residual is in
        alarm; :data:`AMBIGUOUS` (−2) where several rows are equally near (e.g. identical
        rows) or none is within ``max_distance``.
    """
    sig = _as_signature(signature, None, None)
    a = np.asarray(alarms, dtype=bool)
    if a.shape[-1] != sig.matrix.shape[1]:
        raise IsolationError(f"alarms: {a.shape[-1]} residuals, signature has "
                             f"{sig.matrix.shape[1]}")
    table = signature_table(sig, max_distance=max_distance)
    if table is None:
        return _nearest_row(a, sig.matrix.astype(bool), max_distance)
    flat = np.ascontiguousarray(a).reshape(-1, a.shape[-1])
    return _look_up(flat, table).reshape(a.shape[:-1])


def signature_table(
    signature: Signature | ArrayLike, *, max_distance: int | None = None
) -> NDArray[np.int64] | None:
    """The decision of :func:`isolate_signature` for every alarm pattern, by its code
    ``Σ a_i 2^i``: shape (2^k,); None beyond :data:`_TABLE_BITS` residuals.

    With few residuals each of the 2^k patterns is decided once and every sample's pattern
    looked up (the tuning judges hundreds of settings per cell).
    """
    M = _as_signature(signature, None, None).matrix.astype(bool)
    k = M.shape[1]
    if k > _TABLE_BITS:
        return None
    patterns = (np.arange(1 << k)[:, None] >> np.arange(k)) & 1
    return _nearest_row(patterns.astype(bool), M, max_distance)


@njit(cache=True)
def _look_up(a, table):  # pragma: no cover - compiled
    # table[Σ a_i 2^i] for each row of a (m, k): one pass, no (…, k) integer temporaries.
    m, k = a.shape
    out = np.empty(m, dtype=np.int64)
    for i in range(m):
        code = 0
        for j in range(k):
            if a[i, j]:
                code |= 1 << j
        out[i] = table[code]
    return out


#: Largest number of residuals whose alarm patterns :func:`isolate_signature` tabulates.
_TABLE_BITS = 16


def _nearest_row(a: NDArray[np.bool_], M: NDArray[np.bool_],
                 max_distance: int | None) -> NDArray[np.int64]:
    """The signature row nearest in Hamming distance to each pattern of ``a`` (…, k)."""
    # Distance to each row, accumulated per residual to keep memory at (…, faults).
    d = np.zeros((*a.shape[:-1], M.shape[0]), dtype=np.int32)
    for i in range(M.shape[1]):
        d += a[..., i, None] != M[None, :, i]
    best = d.min(axis=-1)
    out = np.argmin(d, axis=-1).astype(np.int64)
    tie = (d == best[..., None]).sum(axis=-1) > 1
    out[tie] = AMBIGUOUS
    if max_distance is not None:
        out[best > max_distance] = AMBIGUOUS
    out[~a.any(axis=-1)] = NO_ALARM
    return out


def isolate_voting(
    r: ArrayLike,
    window: int,
    residual_to_fault: Sequence[int] | None = None,
    *,
    alarms: ArrayLike | None = None,
) -> NDArray[np.int64]:
    """The lecture's voting scheme: the faulty residual has the largest windowed ``‖r_i‖²``.

    Parameters
    ----------
    r : array_like, shape (runs, samples, k) or (samples, k)
        One scalar residual per column (whitened, so that they are comparable; for vector
        residuals pass :func:`mexfdi.residuals.generation.residual_norms`). NaN samples (after a run
        stops) give :data:`NO_ALARM`.
    window : int
        Samples in the causal moving window ``t - window + 1 … t`` (shorter at the start).
    residual_to_fault : sequence of int, optional
        Fault index decided when residual ``i`` wins (−1 for none); default: the residual
        index itself. Suits banks in which residual ``i`` is the one most sensitive to fault
        ``i`` (dedicated schemes).
    alarms : array_like of bool, shape (runs, samples) or (runs, samples, k), optional
        Decide only where an alarm is raised (any residual for the 3-D form); elsewhere
        :data:`NO_ALARM`.

    Returns
    -------
    ndarray of int64, shape r.shape[:-1]
    """
    ra = np.asarray(r, dtype=np.float64)
    if ra.ndim not in (2, 3):
        raise IsolationError(f"r: expected (runs, samples, k) or (samples, k), got {ra.shape}")
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise IsolationError(f"window: expected a positive integer, got {window!r}")
    k = ra.shape[-1]
    mapping = np.arange(k) if residual_to_fault is None else np.asarray(residual_to_fault)
    if mapping.shape != (k,) or mapping.dtype.kind not in "iu":
        raise IsolationError(f"residual_to_fault: expected {k} integers, got {mapping!r}")
    nan = np.isnan(ra).any(axis=-1)
    sq = np.where(np.isnan(ra), 0.0, ra * ra)
    cs = np.cumsum(sq, axis=-2)
    score = cs.copy()
    w = int(window)
    if w < ra.shape[-2]:
        score[..., w:, :] -= cs[..., :-w, :]
    out = mapping[np.argmax(score, axis=-1)].astype(np.int64)
    out[nan] = NO_ALARM
    if alarms is not None:
        al = np.asarray(alarms, dtype=bool)
        if al.shape == ra.shape:
            al = al.any(axis=-1)
        if al.shape != ra.shape[:-1]:
            raise IsolationError(f"alarms: shape {al.shape} does not match r {ra.shape}")
        out[~al] = NO_ALARM
    return out


def isolate(method: str, **kw: Any) -> NDArray[np.int64]:
    """Isolation decision by ``method``: ``"signature"`` or ``"voting"``.

    ``isolate("signature", alarms=..., signature=..., [max_distance=...])`` calls
    :func:`isolate_signature`; ``isolate("voting", r=..., window=...,
    [residual_to_fault=..., alarms=...])`` calls :func:`isolate_voting`.
    """
    if method == "signature":
        return isolate_signature(**kw)
    if method == "voting":
        return isolate_voting(**kw)
    raise IsolationError(f"method: expected one of {ISOLATION_METHODS}, got {method!r}")
