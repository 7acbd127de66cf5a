"""Batched residual generation: every observer of a bank over every run, by a compiled loop.

:func:`residuals` returns the **signed residual components**: the last axis is the
concatenation of every observer's ``r_i(t)`` (``l_i`` components each, labelled
:attr:`~mexfdi.residuals.observer.ResidualBank.component_labels`). :func:`residual_norms`
reduces them to one scalar residual per observer, ``‖r_i(t)‖`` (the lecture's voting uses
``‖r_i(t)‖²``). For a bank of single-output observers (the dedicated output scheme) the two
coincide up to sign. Arrays are ``(runs, samples, signals)``; run ``r`` is valid for
``n_valid[r]`` samples and its residuals are NaN after them.

The compiled observer loop (``_run_observer``, numba) has its reference beside it:
:func:`observer_system`, the same recursion as a state-space system from ``[u; y]`` to ``r``,
which the tests run through python-control's ``forced_response`` and compare with the loop.
The layout kernels (``_infer_n_valid``, ``_gather``, ``_scatter``) move the data to and from
the loop's runs-innermost layout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.residuals import indicators
from mexfdi.residuals.indicators import FROZEN, ZERO
from mexfdi.residuals.observer import Observer, ResidualBank, ResidualError

__all__ = ["Checkpoints", "observer_states", "observer_system", "residual_checkpoints",
           "residual_norms", "residuals", "resumed_residuals"]

Arr = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# The observer recursion: its reference and the compiled loop
# --------------------------------------------------------------------------------------------


def observer_system(obs: Observer) -> tuple[Arr, Arr, Arr, Arr]:
    """State-space matrices of the residual generator as a system from ``[u; y]`` to ``r``.

    Parameters
    ----------
    obs : Observer

    Returns
    -------
    (Ao, Bo, Co, Do) : tuple of ndarray
        ``Ao = A - HC`` (n, n), ``Bo = [B - HD, H]`` (n, m + l), ``Co = -W C`` (l, n),
        ``Do = W [-D, I]`` (l, m + l). The inputs are the *mean-removed* columns
        ``u - u_mean`` and ``y - y_mean``; e.g. ``control.ss(*observer_system(obs), obs.ts)``.
    """
    Ao = obs.A - obs.H @ obs.C
    Bo = np.hstack([obs.B - obs.H @ obs.D, obs.H])
    Co = -obs.W @ obs.C
    Do = obs.W @ np.hstack([-obs.D, np.eye(obs.n_outputs)])
    return Ao, Bo, Co, Do


@njit(cache=True, nogil=True)
def _run_observer(z, in_idx, out_idx, u_mean, y_mean, A, jstart, B, C, D, H, W, x_first, r_out,
                  col0, states, store_states, t_first, t_save,
                  x_saved):  # pragma: no cover - compiled
    # One observer over every run at once, in the runs-innermost layout: z is
    # (samples, columns, runs), r_out (samples, components, runs), states (samples, n, runs).
    # Elementwise loops over independent runs vectorise without fastmath, so a run's numbers
    # do not depend on the batch size; a data-dependent branch in them would stop that.
    # nogil: a bank's observers write disjoint slices of r_out, so they run on threads.
    # Row i of A (Hessenberg) is zero left of column jstart[i].
    # Checkpoints: the runs start at sample t_first from x_first (n, runs), and their state
    # before each sample of t_save (sorted, distinct) is saved to x_saved (len, n, runs).
    samples, runs = z.shape[0], z.shape[2]
    n, m, nl = A.shape[0], in_idx.size, out_idx.size
    x = np.empty((n, runs))
    xn = np.empty((n, runs))
    u = np.empty((m, runs))
    eps = np.empty((nl, runs))
    for i in range(n):
        for r in range(runs):
            x[i, r] = x_first[i, r]
    i_save = 0
    while i_save < t_save.size and t_save[i_save] < t_first:
        i_save += 1
    for t in range(t_first, samples):
        if i_save < t_save.size and t_save[i_save] == t:
            for i in range(n):
                for r in range(runs):
                    x_saved[i_save, i, r] = x[i, r]
            i_save += 1
        if store_states:
            for i in range(n):
                for r in range(runs):
                    states[t, i, r] = x[i, r]
        for k in range(m):
            c, mu = in_idx[k], u_mean[k]
            for r in range(runs):
                u[k, r] = z[t, c, r] - mu
        # ε = (y - ȳ) - C x̂ - D ũ
        for j in range(nl):
            c, mu = out_idx[j], y_mean[j]
            for r in range(runs):
                eps[j, r] = z[t, c, r] - mu
            for i in range(n):
                cji = C[j, i]
                for r in range(runs):
                    eps[j, r] -= cji * x[i, r]
            for k in range(m):
                djk = D[j, k]
                for r in range(runs):
                    eps[j, r] -= djk * u[k, r]
        # r = W ε
        for j in range(nl):
            for r in range(runs):
                r_out[t, col0 + j, r] = 0.0
            for i in range(nl):
                wji = W[j, i]
                for r in range(runs):
                    r_out[t, col0 + j, r] += wji * eps[i, r]
        # x̂(t+1) = A x̂ + B ũ + H ε  (= (A - HC) x̂ + (B - HD) ũ + H ỹ)
        for i in range(n):
            for r in range(runs):
                xn[i, r] = 0.0
            for j in range(jstart[i], n):
                aij = A[i, j]
                for r in range(runs):
                    xn[i, r] += aij * x[j, r]
            for k in range(m):
                bik = B[i, k]
                for r in range(runs):
                    xn[i, r] += bik * u[k, r]
            for j in range(nl):
                hij = H[i, j]
                for r in range(runs):
                    xn[i, r] += hij * eps[j, r]
        x, xn = xn, x


# --------------------------------------------------------------------------------------------
# Layout kernels
# --------------------------------------------------------------------------------------------


# Runs are processed in blocks of one cache line (8 float64) when (runs, samples, signals)
# arrays are transposed to and from the kernel's runs-innermost layout.
_BLOCK = 8


@njit(cache=True)
def _infer_n_valid(data, used):  # pragma: no cover - compiled
    # Last sample (+1) of each run at which every used column is finite.
    runs, samples = data.shape[0], data.shape[1]
    nv = np.zeros(runs, dtype=np.int64)
    for r in range(runs):
        for t in range(samples - 1, -1, -1):
            ok = True
            for c in used:
                if not np.isfinite(data[r, t, c]):
                    ok = False
                    break
            if ok:
                nv[r] = t + 1
                break
    return nv


@njit(cache=True)
def _gather(data, src, code, n_valid, z, t_first):  # pragma: no cover - compiled
    # z[t, k, r] = column k at data[r, t] inside the valid part, 0 after it (keeps the
    # recursion finite; those residuals become NaN), from sample t_first on (the samples
    # before are a resumed batch's, left alone). Column k is data[..., src[k]] as it is
    # (code PLAIN) or its indicator (FROZEN, ZERO: mexfdi.residuals.indicators.indicator, NaN where
    # the reading is NaN). Returns the first non-finite value inside a valid part as
    # (run, sample, k) or (-1, -1, -1).
    runs, samples = data.shape[0], data.shape[1]
    bad_r, bad_t, bad_k = -1, -1, -1
    for r0 in range(0, runs, _BLOCK):
        r1 = min(r0 + _BLOCK, runs)
        for t in range(t_first, samples):
            for k in range(src.size):
                c, kind = src[k], code[k]
                for r in range(r0, r1):
                    if t < n_valid[r]:
                        v = data[r, t, c]
                        if kind == FROZEN and not np.isnan(v):
                            v = 1.0 if t > 0 and v == data[r, t - 1, c] else 0.0
                        elif kind == ZERO and not np.isnan(v):
                            v = 1.0 if v == 0.0 else 0.0
                        if not np.isfinite(v) and bad_r < 0:
                            bad_r, bad_t, bad_k = r, t, k
                        z[t, k, r] = v
                    else:
                        z[t, k, r] = 0.0
    return bad_r, bad_t, bad_k


@njit(cache=True)
def _scatter(buf, n_valid, out, signs, t_first):  # pragma: no cover - compiled
    # out[r, t, j] = buf[t, j, r] and, with signs == 2, out[r, t, k + j] = -buf[t, j, r]
    # (the directional residuals) from sample t_first on; NaN after the run stops, negated
    # in the second half like the values (so the result is bit for bit
    # np.concatenate((r, -r), axis=-1)).
    samples, k, runs = buf.shape
    for r0 in range(0, runs, _BLOCK):
        r1 = min(r0 + _BLOCK, runs)
        for t in range(t_first, samples):
            for j in range(k):
                for r in range(r0, r1):
                    out[r, t, j] = buf[t, j, r]
            if signs == 2:
                for j in range(k):
                    for r in range(r0, r1):
                        out[r, t, k + j] = -buf[t, j, r]
    neg_nan = math.copysign(math.nan, -1.0)  # what numpy's -r gives (a compiled -nan does not)
    for r in range(runs):
        stop = max(n_valid[r], t_first)
        out[r, stop:, :k] = math.nan
        if signs == 2:
            out[r, stop:, k:] = neg_nan


# --------------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------------


def _as_batch(
    data: Any, columns: Sequence[str] | None, n_valid: ArrayLike | None
) -> tuple[NDArray[np.float64], dict[str, int], NDArray[np.int64] | None, bool]:
    """Normalise ``data`` to ``(runs, samples, signals)`` plus a column index."""
    if hasattr(data, "data") and hasattr(data, "n_valid"):
        # A mexfdi.telemetry.Telemetry: catalogue order, its own n_valid.
        from mexfdi.signals import COLUMNS

        arr = np.asarray(data.data, dtype=np.float64)
        cols = tuple(columns) if columns is not None else COLUMNS
        nv = np.asarray(data.n_valid if n_valid is None else n_valid)
        squeeze = False
    else:
        arr = np.asarray(data, dtype=np.float64)
        squeeze = arr.ndim == 2
        if squeeze:
            arr = arr[None]
        if arr.ndim != 3:
            raise ResidualError(
                f"data: expected shape (runs, samples, signals) or (samples, signals), "
                f"got {np.shape(data)}"
            )
        if columns is None:
            raise ResidualError("columns: required when data is a plain array")
        cols = tuple(columns)
        nv = None if n_valid is None else np.asarray(n_valid)
    if len(cols) != arr.shape[2]:
        raise ResidualError(f"columns: {len(cols)} names for {arr.shape[2]} signals of data")
    index = {c: i for i, c in enumerate(cols)}
    if len(index) != len(cols):
        raise ResidualError("columns: repeated column name")
    if nv is not None:
        if nv.shape != (arr.shape[0],) or nv.dtype.kind not in "iu":
            raise ResidualError(
                f"n_valid: expected integer shape ({arr.shape[0]},), got {nv.dtype} {nv.shape}"
            )
        nv = nv.astype(np.int64)
        bad = np.flatnonzero((nv < 0) | (nv > arr.shape[1]))
        if bad.size:
            raise ResidualError(f"n_valid[{bad[0]}] = {nv[bad[0]]} outside 0..{arr.shape[1]}")
    return arr, index, nv, squeeze


def _column_indices(obs: Observer, index: Mapping[str, int]) -> tuple[NDArray[np.int64], ...]:
    out = []
    for kind, cols in (("inputs", obs.inputs), ("outputs", obs.outputs)):
        missing = [c for c in cols if c not in index]
        if missing:
            raise ResidualError(f"{obs.name}.{kind}: column {missing[0]!r} not in data columns")
        out.append(np.array([index[c] for c in cols], dtype=np.int64))
    return tuple(out)


def _prepare(arr: Arr, src: NDArray[np.int64], code: NDArray[np.int64],
             nv: NDArray[np.int64] | None, names: Sequence[str],
             t_first: int = 0) -> tuple[Arr, NDArray[np.int64]]:
    """Gather the used columns (``src``, ``code`` as :func:`mexfdi.residuals.indicators.sources`
    gives
    them, named ``names``) into the kernel layout, from sample ``t_first`` on; infer and check
    ``n_valid``.

    Returns ``z`` of shape (samples, len(src), runs) and ``n_valid``.
    """
    arr = np.ascontiguousarray(arr)
    if nv is None:
        # An indicator is finite exactly where its reading is.
        nv = _infer_n_valid(arr, src)
    z = np.empty((arr.shape[1], src.size, arr.shape[0]))
    r, t, k = _gather(arr, src, code, nv, z, t_first)
    if r >= 0:
        raise ResidualError(
            f"data: column {names[k]!r} is {z[t, k, r]} at run {r}, sample {t} "
            f"(inside n_valid = {nv[r]})"
        )
    return z, nv


def _kernel_args(obs: Observer) -> tuple[Arr, tuple[Any, ...]]:
    """Observer matrices in the basis ``z = Qᵀ x`` where ``Qᵀ A Q`` is upper Hessenberg.

    The orthogonal change of basis is backward stable and does not change the residual; it
    makes ``A`` zero below its first subdiagonal, so the state update costs about
    ``n²/2`` instead of ``n²`` multiply-adds. Returns ``Q`` (to map states back) and the
    kernel's arguments.
    """
    c = np.ascontiguousarray
    if obs.n_states > 2:
        Ah, Q = scipy.linalg.hessenberg(obs.A, calc_q=True)
        Ah = np.triu(Ah, -1)  # exact zeros below the subdiagonal
    else:
        Ah, Q = np.array(obs.A), np.eye(obs.n_states)
    nz = Ah != 0
    jstart = np.where(nz.any(axis=1), np.argmax(nz, axis=1), obs.n_states).astype(np.int64)
    args = (c(obs.u_mean), c(obs.y_mean), c(Ah), jstart, c(Q.T @ obs.B), c(obs.C @ Q),
            c(obs.D), c(Q.T @ obs.H), c(obs.W), c(Q.T @ obs.x0))
    return Q, args


def residuals(
    bank: ResidualBank | Observer,
    data: Any,
    columns: Sequence[str] | None = None,
    n_valid: ArrayLike | None = None,
    *,
    threads: int = 1,
    directional: bool = False,
) -> Arr:
    """Signed residual components of every observer of a bank, batched over runs.

    Parameters
    ----------
    bank : ResidualBank or Observer
    data : Telemetry or ndarray, shape (runs, samples, signals) or (samples, signals)
        Telemetry values in telemetry units. A :class:`mexfdi.telemetry.Telemetry` brings its
        columns (catalogue order) and ``n_valid``.
    columns : sequence of str, optional
        Column name of each signal of ``data`` (required for a plain array).
    n_valid : array_like of int, shape (runs,), optional
        Valid samples per run. For a plain array it defaults to the last sample where every
        column the bank reads is finite.
    threads : int
        Observers run concurrently on up to this many threads (the compiled loop releases
        the GIL); the result does not depend on it. Match it to the Snakemake rule's
        ``threads``.
    directional : bool
        Return the directional residuals ``[r, −r]`` (last axis ``2·n_components``, the
        form :meth:`mexfdi.detection.detector.Detector.channels` judges), written in one pass
        instead
        of a concatenation of the signed ones.

    Returns
    -------
    ndarray, shape (runs, samples, bank.n_components) (or (samples, …) for 2-D data)
        ``r_i(t) = W_i (y_i(t) - ȳ_i - C_i x̂_i(t) - D_i (u_i(t) - ū_i))`` for each observer,
        concatenated in bank order (:attr:`ResidualBank.slices`); NaN after ``n_valid``.

    Raises
    ------
    ResidualError
        A column the bank needs is missing, a non-finite value inside a valid part, bad
        ``n_valid``.

    Notes
    -----
    One compiled loop over samples per observer (numba), vectorised over runs; each sample
    costs ``n² + n(m + l) + l(n + m + l)`` multiply-adds per run.
    ``benchmarks/bench_residuals.py`` times 100 runs × 10000 samples × 10 observers of
    order 20.
    """
    r, _, _ = _generate(bank, data, columns, n_valid, store_states=False, threads=threads,
                        signs=2 if directional else 1)
    return r


@dataclass(frozen=True, eq=False)
class Checkpoints:
    """A bank's residuals of fault-free runs, with every observer's state saved before some
    samples: where the residuals of a fault case of the same runs part from them.

    Before its onset a faulty run's telemetry is the fault-free run's bit for bit (common
    random numbers), and so are its residuals and observer states; :func:`resumed_residuals`
    starts the observers at the onset from these states instead of at sample 0.

    Attributes
    ----------
    bank : ResidualBank
    signs : int
        1 for the signed residuals, 2 for the directional ``[r, −r]``.
    samples : tuple of int
        Ascending.
    states : tuple of ndarray
        Per observer, shape (len(samples), n_i, runs): its state before each sample, in the
        compiled loop's basis (:func:`_kernel_args`).
    residuals : ndarray, shape (runs, samples, signs·components)
        The residuals, as :func:`residuals` returns them.
    """

    bank: ResidualBank
    signs: int
    samples: tuple[int, ...]
    states: tuple[Arr, ...]
    residuals: Arr


def residual_checkpoints(
    bank: ResidualBank, data: Any, save_at: Sequence[int], columns: Sequence[str] | None = None,
    n_valid: ArrayLike | None = None, *, threads: int = 1, directional: bool = False,
) -> Checkpoints:
    """:func:`residuals` of fault-free runs (arguments as there), with every observer's
    state saved before the samples ``save_at`` (the onsets of the fault cases to come). A
    sample past the data's end saves nothing: no run reaches it.

    Raises
    ------
    ResidualError
        As :func:`residuals`; a negative sample in ``save_at``.
    """
    t_save = np.array(sorted({int(k) for k in save_at}), dtype=np.int64)
    if t_save.size and t_save[0] < 0:
        raise ResidualError(f"save_at: samples must be >= 0, got {list(save_at)}")
    signs = 2 if directional else 1
    r, _, states = _generate(bank, data, columns, n_valid, store_states=False,
                             threads=threads, signs=signs, t_save=t_save)
    return Checkpoints(bank, signs, tuple(int(k) for k in t_save), states, r)


def resumed_residuals(
    base: Checkpoints, data: Any, onset: int, rows: Sequence[int],
    columns: Sequence[str] | None = None, n_valid: ArrayLike | None = None, *,
    threads: int = 1,
) -> Arr:
    """:func:`residuals` of a fault case of some of ``base``'s runs, from its onset on.

    Parameters
    ----------
    base : Checkpoints
        The fault-free runs' residuals, their states saved at ``onset``.
    data : Telemetry or ndarray, shape (runs, samples, signals)
        The faulty runs' telemetry, the same as the fault-free runs' before ``onset``.
    onset : int
        The fault's first sample.
    rows : sequence of int
        The run of ``base`` that each run of ``data`` is.
    columns, n_valid, threads
        As :func:`residuals`.

    Returns
    -------
    ndarray
        What :func:`residuals` gives for ``data`` (signed or directional as ``base``), bit for
        bit: the observers start at ``onset`` from ``base``'s states, and the samples before
        are ``base``'s.

    Raises
    ------
    ResidualError
        No state of ``base`` at ``onset``, or ``rows`` not one per run of ``data``.
    """
    if onset not in base.samples:
        raise ResidualError(f"resume: no observer state saved at sample {onset} (saved at "
                            f"{list(base.samples)})")
    rows = np.asarray(rows, dtype=np.int64)
    runs = np.shape(data.data if hasattr(data, "n_valid") else data)[0]
    if rows.shape != (runs,) or (rows.size and not (
            0 <= rows.min() and rows.max() < base.residuals.shape[0])):
        raise ResidualError(f"rows: one run of the fault-free batch per run of the data, "
                            f"got {rows.tolist()}")
    j = base.samples.index(onset)
    first = tuple(s[j][:, rows] for s in base.states)
    r, _, _ = _generate(base.bank, data, columns, n_valid, store_states=False,
                        threads=threads, signs=base.signs, t_first=onset, x_first=first)
    # Shorter than the onset where every run stopped before it: each is then base's whole.
    upto = min(onset, r.shape[1])
    for i, row in enumerate(rows):
        r[i, :upto] = base.residuals[row, :upto]
    return r


def observer_states(
    obs: Observer, data: Any, columns: Sequence[str] | None = None,
    n_valid: ArrayLike | None = None,
) -> Arr:
    """Observer states ``x̂(t)`` (before the update at ``t``), shape (runs, samples, n).

    Same arguments as :func:`residuals` for one observer; NaN after ``n_valid``. Used to
    check the estimation-error recursion ``e_x(t+1) = (A - HC) e_x(t)``.
    """
    _, states, _ = _generate(obs, data, columns, n_valid, store_states=True)
    return states


def _generate(
    bank: ResidualBank | Observer, data: Any, columns: Sequence[str] | None,
    n_valid: ArrayLike | None, *, store_states: bool, threads: int = 1, signs: int = 1,
    t_first: int = 0, x_first: Sequence[Arr] | None = None,
    t_save: NDArray[np.int64] | None = None,
) -> tuple[Arr, Arr, tuple[Arr, ...]]:
    """The residuals (and with ``store_states`` the first observer's states) of a bank: the
    observers run from sample ``t_first`` (from their initial state at 0, from the states
    ``x_first`` after it: one (n_i, runs) array per observer, the loop's basis) and save their
    states before the samples ``t_save``, the third result (one (len, n_i, runs) array each).
    The samples before ``t_first`` are left to the caller."""
    if isinstance(bank, Observer):
        bank = ResidualBank((bank,))
    arr, index, nv, squeeze = _as_batch(data, columns, n_valid)
    # The bank's columns, indicators computed while they are gathered (not a copy of arr).
    cols = indicators.sources(index, bank.columns)
    vindex = {n: j for j, n in enumerate(cols)}
    idx = [_column_indices(o, vindex) for o in bank.observers]
    used = np.unique(np.concatenate([np.concatenate(p) for p in idx]))
    src, code = (np.array(a, dtype=np.int64)[used] for a in zip(*cols.values(), strict=True))
    names = list(cols)
    z, nv = _prepare(arr, src, code, nv, [names[j] for j in used], t_first)
    pos = np.full(len(cols), -1, dtype=np.int64)
    pos[used] = np.arange(used.size)
    runs, samples = arr.shape[:2]
    buf = np.empty((samples, bank.n_components, runs))
    n0 = bank.observers[0].n_states
    sbuf = np.empty((samples, n0, runs) if store_states else (1, 1, 1))
    t_save = np.zeros(0, dtype=np.int64) if t_save is None else t_save
    saved = tuple(np.empty((t_save.size, o.n_states, runs)) for o in bank.observers)

    def run(k: int) -> None:
        (ii, oi), sl = idx[k], bank.slices[k]
        *args, x0 = _kernel_args(bank.observers[k])[1]
        x = np.repeat(x0[:, None], runs, axis=1) if x_first is None else x_first[k]
        _run_observer(z, pos[ii], pos[oi], *args, np.ascontiguousarray(x), buf, sl.start,
                      sbuf, store_states, t_first, t_save, saved[k])

    workers = max(1, min(int(threads), len(bank)))
    if workers == 1:
        for k in range(len(bank)):
            run(k)
    else:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(run, range(len(bank))))
    out = np.empty((runs, samples, signs * bank.n_components))
    _scatter(buf, nv, out, signs, t_first)
    states = np.empty((runs, samples, n0) if store_states else (1, 1, 1))
    if store_states:
        _scatter(sbuf, nv, states, 1, 0)
        Q = _kernel_args(bank.observers[0])[0]
        states = states @ Q.T  # back to the model's state basis
    if squeeze:
        return out[0], states[0], saved
    return out, states, saved


def residual_norms(bank: ResidualBank, r: ArrayLike) -> Arr:
    """One scalar residual per observer: ``‖r_i(t)‖`` (Euclidean norm of its components).

    Parameters
    ----------
    bank : ResidualBank
    r : ndarray, shape (..., bank.n_components)
        Output of :func:`residuals`.

    Returns
    -------
    ndarray, shape (..., len(bank))
        NaN where ``r`` is NaN. Square it for the lecture's ``‖r_i(t)‖²``.
    """
    ra = np.asarray(r, dtype=np.float64)
    if ra.shape[-1] != bank.n_components:
        raise ResidualError(
            f"r: last axis has {ra.shape[-1]} components, bank has {bank.n_components}"
        )
    return np.stack([np.sqrt(np.sum(ra[..., s] ** 2, axis=-1)) for s in bank.slices], axis=-1)
