"""The actuator-fault CUSUM: one sequential test per thruster fault, on the residual that
fault is predicted to cause.

A stuck valve changes the plant's input by an amount the flight computer knows from its own
commands: a valve stuck closed removes each commanded on-time ``d_j(t)``, one stuck open adds
``Ts − d_j(t)``. Through the nominal thruster torque ``τ_j`` this is a change ``Δu_f(t)`` of
the bank's input columns (:func:`input_change`), and through the residual generator a change
of the residual, the fault's *signature* (Willsky and Jones 1976; Basseville and Nikiforov
1993, §7.2.2: the innovation signature of an additive change in a state-space model)::

    e(t+1) = (A − HC) e(t) + (B − HD) Δu_f(t),   ψ_f(t) = W (C e(t) + D Δu_f(t)),

from ``e = 0`` at the onset. The test of "fault ``f`` at full size from some onset" against
"no fault" is Page's CUSUM of the log-likelihood ratio of the whitened residual ``z``::

    g_f(t) = max(0, g_f(t−1) + ψ̃_fᵀ z̃(t) − ½ ψ̃_fᵀ ψ̃_f),

restarted, with ``e = 0``, whenever it reaches 0 (the onset is then assumed to be the next
sample). Evidence accrues only while the fault changes the input: a valve stuck closed shows
each time it is commanded and never between, so sparse pulses add up without the noise of the
samples between them; and a valve stuck open (``ψ`` from the whole cycle) is told from one
stuck closed (``ψ`` from the commanded on-times only) by its time course, not only by its
direction.

Two nuisances of an identified model on a scattered plant are removed before the test:

- *a per-run bias* (the disturbance estimate's slow error, the centre of mass): ``z̃`` and
  ``ψ̃`` are ``z`` and ``ψ`` minus their exponentially weighted mean over ``bias_window``
  (the signature's since the restart), the same linear filter on both, so a fault's filtered
  signature is still exactly ``ψ̃``; without it a bias along a thruster that fires all
  through the burn would be integrated without bound;
- *the noise level of the flight phase*: ``z = W_b (r − μ_b)`` with the mean and whitening of
  the fault-free tuning residuals in the same flight mode and time in it (bins ``edges``):
  the minutes after the burn, when the arrays ring and the loop settles, have a residual
  covariance several times the settled hold's, and one whitening for the whole run either
  drowns the hold's small pulses or counts the ringing as evidence.

The thresholds are ``margin`` × the fault-free tuning runs' envelope, scheduled on the flight
mode and the time in it (:mod:`mexfdi.detection.schedule`), and never below ``ln ARL₀`` (Wald's
bound:
a CUSUM of log-likelihood ratios with threshold ``h`` has a mean time between false alarms of
at least ``e^h`` samples on white residuals). The decision is the alarming fault of the
largest statistic (the most likely fault), latched like the matched test's
(:func:`mexfdi.detection.detector.judge`).

References
----------
A. S. Willsky and H. L. Jones, "A generalized likelihood ratio approach to the detection and
estimation of jumps in linear systems", IEEE TAC 21(1), 1976.
M. Basseville and I. V. Nikiforov, *Detection of Abrupt Changes*, Prentice Hall, 1993, §2.2
(CUSUM), §7.2 (additive changes in state-space models).
E. S. Page, "Continuous inspection schemes", Biometrika 41, 1954.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi import signals
from mexfdi.detection.evaluation import Arr
from mexfdi.detection.schedule import ModeSchedule, mode_clock
from mexfdi.detection.setting_fields import JsonSetting
from mexfdi.errors import FaultCusumError
from mexfdi.residuals.observer import ResidualBank
from mexfdi.residuals.whitening import whitening
from mexfdi.spacecraft.faults import Fault, all_actuator


def input_change(
    fault: str, inputs: Sequence[str], data: ArrayLike, tau: ArrayLike, ts: float
) -> Arr:
    """``Δu_f``: each input column as the faulty valve makes it, minus as recorded.

    Parameters
    ----------
    fault : str
        ``Thruster<k>Open`` or ``Thruster<k>Closed``.
    inputs : sequence of str
        Input columns of a bank (``torque.applied_*``, ``thruster.t<k>``, ``cpse.flag<k>``,
        ``cpse.duration<k>`` carry the fault; every other column is unchanged).
    data : array_like, shape (runs, samples, signals)
        Telemetry values in catalogue order (:data:`mexfdi.signals.COLUMNS`); NaN after a
        run stops.
    tau : array_like, shape (3,)
        The thruster's nominal full-cycle torque, N·m (the flight computer's, from which it
        computes ``torque.applied_*``).
    ts : float
        Sample time = control cycle, s.

    Returns
    -------
    ndarray, shape (runs, samples, len(inputs))
        Zero after a run stops.

    Raises
    ------
    FaultCusumError
        Not a thruster fault, or none of ``inputs`` carries it.
    """
    f = Fault(fault, 0.0)
    if f.component != "thruster":
        raise FaultCusumError(f"fault cusum: {fault} is not an actuator fault")
    k = f.index + 1
    x = np.asarray(data, dtype=np.float64)
    carrying = [i for i, col in enumerate(inputs) if col in f.input_columns]
    if not carrying:
        raise FaultCusumError(f"fault cusum: no input of the bank carries {fault} (inputs "
                              f"{list(inputs)}; one of {list(f.input_columns)} would)")
    # Per carrying input: its column (-1: a torque, from the duty) and the factor or full
    # value of its change (the torque's τ component, the full command of a drive column).
    src = np.array([-1 if inputs[i].startswith("torque.applied_") else signals.index(inputs[i])
                    for i in carrying], dtype=np.int64)
    scale = np.array([
        float(np.asarray(tau)["xyz".index(inputs[i][-1])]) if j < 0
        else ts if inputs[i].startswith("cpse.duration") else 1.0
        for i, j in zip(carrying, src, strict=True)])
    out = np.zeros((*x.shape[:2], len(inputs)))
    _input_change(x, signals.index(f"cpse.duration{k}"), np.array(carrying, dtype=np.int64),
                  src, scale, f.mode == "Open", float(ts), out)
    return out


@njit(cache=True, inline="always")
def _nan_to_num(v):  # pragma: no cover - compiled
    # np.nan_to_num of one value: NaN → 0, ±inf → ± the largest finite float64.
    if v != v:
        return 0.0
    if v == np.inf:
        return np.finfo(np.float64).max
    if v == -np.inf:
        return -np.finfo(np.float64).max
    return v


@njit(cache=True)
def _input_change(x, duration, carrying, src, scale, opened, ts, out):  # pragma: no cover
    # One pass over the samples instead of numpy's column arrays; the same roundings:
    # nan_to_num of the recorded values, then the change. `out` comes zeroed: a stopped
    # run's samples (recorded duration NaN) stay 0.
    runs, n = x.shape[0], x.shape[1]
    for r in range(runs):
        for t in range(n):
            rec = x[r, t, duration]
            if rec != rec:
                continue  # the run has stopped: no command, no change
            duty = _nan_to_num(rec) / ts
            for c in range(carrying.size):
                if src[c] < 0:
                    # applied = Σ_j d_j/Ts τ_j: open adds (1 − d/Ts) τ, closed removes d/Ts τ
                    out[r, t, carrying[c]] = scale[c] * (1.0 - duty if opened else -duty)
                else:
                    v = _nan_to_num(x[r, t, src[c]])
                    # the drive as the faulty valve makes it (full on, or off) minus recorded
                    out[r, t, carrying[c]] = scale[c] - v if opened else -v


@dataclass(frozen=True)
class SignatureSystem:
    """The residual generator of a bank as a system from an input change to the residual
    components: ``e(t+1) = Ao e + Bo Δu``, ``ψ = Co e + Do Δu`` (observers stacked, block
    diagonal), ``Δu`` over the union of the observers' input columns.

    Measured outputs that an observer reads as inputs are taken as unchanged by the fault
    (a thruster fault changes the commands' effect, not what another sensor's column holds).
    """

    inputs: tuple[str, ...]
    Ao: Arr
    Bo: Arr
    Co: Arr
    Do: Arr

    @classmethod
    def of(cls, bank: ResidualBank) -> SignatureSystem:
        inputs = tuple(dict.fromkeys(c for o in bank.observers for c in o.inputs))
        col = {c: i for i, c in enumerate(inputs)}
        n = sum(o.n_states for o in bank.observers)
        k, m = bank.n_components, len(inputs)
        Ao, Bo = np.zeros((n, n)), np.zeros((n, m))
        Co, Do = np.zeros((k, n)), np.zeros((k, m))
        s = 0
        for o, sl in zip(bank.observers, bank.slices, strict=True):
            x = slice(s, s + o.n_states)
            u = [col[c] for c in o.inputs]
            Ao[x, x] = o.A - o.H @ o.C
            Bo[x, u] = o.B - o.H @ o.D
            Co[sl, x] = o.W @ o.C
            Do[sl, u] = o.W @ o.D
            s += o.n_states
        return cls(inputs, Ao, Bo, Co, Do)

    def response(self, du: ArrayLike) -> Arr:
        """``ψ`` of an input change ``du`` (runs, samples, m) from ``e = 0`` at sample 0,
        (runs, samples, k): the residual the change causes if it starts there."""
        du = np.asarray(du, dtype=np.float64)
        e = np.zeros((du.shape[0], self.Ao.shape[0]))
        out = np.empty((*du.shape[:2], self.Co.shape[0]))
        for t in range(du.shape[1]):
            out[:, t] = e @ self.Co.T + du[:, t] @ self.Do.T  # ψ = Co e + Do Δu
            e = e @ self.Ao.T + du[:, t] @ self.Bo.T  # e ← Ao e + Bo Δu
        return out


def bins(mode: ArrayLike, edges: ArrayLike, modes: Sequence[int]) -> NDArray[np.int64]:
    """Whitening bin of every sample: ``i·B + b`` for mode ``modes[i]`` and time in mode in
    bin ``b`` of ``edges`` (bin starts, samples, ascending from 0); ``len(modes)·B`` for a
    mode not in ``modes``. Shape (runs, samples)."""
    mode = np.asarray(mode)
    e = np.asarray(edges, dtype=np.int64)
    b = np.searchsorted(e, mode_clock(mode), side="right") - 1
    out = np.full(mode.shape, len(modes) * e.size, dtype=np.int64)
    for i, m in enumerate(modes):
        sel = mode == m
        out[sel] = i * e.size + b[sel]
    return out


def whiten_by_bin(r: ArrayLike, binned: ArrayLike, mean: ArrayLike, Ws: ArrayLike) -> Arr:
    """``z = W_b (r − μ_b)`` of every sample with its bin's whitening.

    Parameters
    ----------
    r : array_like, shape (runs, samples, k)
    binned : array_like of int, shape (runs, samples)
        Each sample's bin (:func:`bins`), in ``0 .. len(Ws) − 1``.
    mean : array_like, shape (bins, k)
    Ws : array_like, shape (bins, k, k)

    Returns
    -------
    ndarray, shape (runs, samples, k)
        The numbers of the product of each bin's samples taken through a boolean mask: each
        bin's samples are gathered in flat order, the rows such a mask takes, so every
        bin's product has the same operands (one counting sort instead of a mask of every
        sample per bin).
    """
    r = np.asarray(r, dtype=np.float64)
    Ws = np.asarray(Ws, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    k = r.shape[-1]
    b_flat = np.asarray(binned, dtype=np.int64).reshape(-1)
    if b_flat.size and not (0 <= b_flat.min() and b_flat.max() < Ws.shape[0]):
        raise FaultCusumError(f"fault cusum: bins in 0..{Ws.shape[0] - 1}, got "
                              f"{b_flat.min()}..{b_flat.max()}")  # the sort writes unchecked
    order, starts = _grouped(b_flat, Ws.shape[0])
    rf, zf = r.reshape(-1, k), np.empty((b_flat.size, k))
    for b in np.flatnonzero(np.diff(starts)):
        at = order[starts[b] : starts[b + 1]]
        zf[at] = (rf[at] - mean[b]) @ Ws[b].T  # z = W_b (r − μ_b)
    return zf.reshape(r.shape)


@njit(cache=True)
def _grouped(binned, n_bins):  # pragma: no cover - compiled
    # The indices of binned (values in 0..n_bins-1) grouped by value, ascending within each
    # group, and the groups' starts (n_bins + 1): a counting sort, one pass to count and one
    # to place, instead of a boolean mask of every sample per bin.
    starts = np.zeros(n_bins + 1, dtype=np.int64)
    for i in range(binned.size):
        starts[binned[i] + 1] += 1
    for b in range(n_bins):
        starts[b + 1] += starts[b]
    fill = starts[:-1].copy()
    order = np.empty(binned.size, dtype=np.int64)
    for i in range(binned.size):
        b = binned[i]
        order[fill[b]] = i
        fill[b] += 1
    return order, starts


@njit(cache=True, inline="always")
def _add_product(out, MT, x):  # pragma: no cover - compiled
    # out += M x for M given as its transpose MT (len(x), len(out)): each out[j] gets its
    # terms M[j, 0] x[0], M[j, 1] x[1], … in order, every output's sum side by side.
    for i in range(x.size):
        xi = x[i]
        for j in range(out.size):
            out[j] += MT[i, j] * xi


def state_size(ns: int, k: int) -> int:
    """Length of a run's saved recursion state (:func:`_cusum`): the signature filter
    ``e`` (``ns``), the bias filters ``m_z`` and ``m_ψ`` (``k`` each), the statistic ``s``
    and whether the test is at rest."""
    return ns + 2 * k + 2


def rest_state(runs: int, ns: int, k: int) -> Arr:
    """Every run's recursion state at sample 0, at rest: shape (runs, :func:`state_size`)."""
    state = np.zeros((runs, state_size(ns, k)))
    state[:, -1] = 1.0
    return state


@njit(cache=True, inline="always")
def _save_state(out, e, mz, mp, s, rest):  # pragma: no cover - compiled
    # A run's recursion state in the layout of state_size: e, m_z, m_ψ, s, at rest.
    ns, k = e.size, mz.size
    out[:ns] = e
    out[ns : ns + k] = mz
    out[ns + k : ns + 2 * k] = mp
    out[ns + 2 * k] = s
    out[ns + 2 * k + 1] = 1.0 if rest else 0.0


@njit(cache=True)
def _cusum(z, du, valid, binned, Ws, Ao, Bo, Co, Do, lam, start, t_first, state_in, t_save,
           state_out):  # pragma: no cover - compiled
    # Per run, the recursion of the module notes with explicit loops (no temporaries: the
    # campaign runs it for every fault on every run). z (R, N, k) whitened residuals; du
    # (R, N, m) the fault's input change; binned (R, N) the whitening bin; Ws (bins, k, k).
    # Every product is summed over its terms in order (_add_product): the outputs' sums run
    # side by side instead of one chain after another, and each output keeps the bits of its
    # own sum. Run r starts at sample t_first[r] from the state state_in[r] (state_size
    # layout; the rest state at sample 0) and saves its state before each sample of t_save
    # (ascending) in state_out[r]; g stays NaN before t_first[r].
    runs, n, k = z.shape
    ns, m = Ao.shape[0], du.shape[2]
    AoT, BoT = np.ascontiguousarray(Ao.T), np.ascontiguousarray(Bo.T)
    CoT, DoT = np.ascontiguousarray(Co.T), np.ascontiguousarray(Do.T)
    WsT = np.ascontiguousarray(Ws.transpose(0, 2, 1))
    g = np.full((runs, n), np.nan)
    e = np.zeros(ns)
    en = np.zeros(ns)
    q = np.zeros(k)
    p = np.zeros(k)
    mz = np.zeros(k)
    mp = np.zeros(k)
    for r in range(runs):
        st = state_in[r]
        e[:] = st[:ns]
        mz[:] = st[ns : ns + k]
        mp[:] = st[ns + k : ns + 2 * k]
        s = st[ns + 2 * k]
        # At rest: just restarted (s = 0, m_ψ = 0) with e = 0. A sample of no input change
        # then leaves the test at rest (ψ = 0 exactly, so g stays 0: a stuck-closed valve
        # between its pulses); only the residuals' bias filter moves.
        rest = st[ns + 2 * k + 1] != 0.0
        i_save = 0
        while i_save < t_save.size and t_save[i_save] < t_first[r]:
            i_save += 1
        for t in range(t_first[r], n):
            while i_save < t_save.size and t_save[i_save] == t:
                _save_state(state_out[r, i_save], e, mz, mp, s, rest)
                i_save += 1
            if not valid[r, t]:
                continue
            idle = True
            for c in range(m):
                if du[r, t, c] != 0.0:
                    idle = False
                    break
            if t < start or (rest and idle):
                for j in range(k):
                    mz[j] = lam * mz[j] + (1.0 - lam) * z[r, t, j]
                g[r, t] = 0.0
                continue
            # q = Co e + Do Δu (the signature before whitening)
            q[:] = 0.0
            _add_product(q, CoT, e)
            _add_product(q, DoT, du[r, t])
            # ψ̃ = W_b q, then its bias removed
            p[:] = 0.0
            _add_product(p, WsT[binned[r, t]], q)
            inc = 0.0
            for j in range(k):
                zt = z[r, t, j] - mz[j]  # z̃ = z − m_z(t−1)
                pt = p[j] - mp[j]  # ψ̃ = ψ − m_ψ(t−1)
                inc += pt * zt - 0.5 * pt * pt  # ψ̃ᵀz̃ − ½ ψ̃ᵀψ̃
                mz[j] = lam * mz[j] + (1.0 - lam) * z[r, t, j]
                mp[j] = lam * mp[j] + (1.0 - lam) * p[j]
            s += inc
            fresh = s <= 0.0
            if fresh:
                # restart: the onset is now, its signature is zero before it
                s = 0.0
                mp[:] = 0.0
            # e ← Ao e + Bo Δu (from e = 0 after a restart)
            en[:] = 0.0
            if not fresh:
                _add_product(en, AoT, e)
            _add_product(en, BoT, du[r, t])
            e, en = en, e
            rest = fresh and idle
            g[r, t] = s
        while i_save < t_save.size:
            # a save at or past the horizon holds the state after the last sample
            _save_state(state_out[r, i_save], e, mz, mp, s, rest)
            i_save += 1
    return g


def cusum_reference(
    z: Arr, du: Arr, valid: NDArray[np.bool_], binned: NDArray[np.int64], Ws: Arr,
    system: SignatureSystem, lam: float, start: int,
) -> Arr:
    """The compiled recursion in plain numpy, one sample at a time (the tests' reference).

    Parameters as :meth:`FaultCusum.statistics` builds them: ``z`` (runs, samples, k) whitened
    residuals, ``du`` (runs, samples, m) the fault's input change, ``valid`` (runs, samples),
    ``binned`` (runs, samples) whitening bins of ``Ws`` (bins, k, k), ``lam`` the bias
    forgetting factor, ``start`` the first sample tested. Returns ``g`` (runs, samples), NaN
    where not valid.
    """
    g = np.full(z.shape[:2], np.nan)
    for r in range(z.shape[0]):
        e = np.zeros(system.Ao.shape[0])
        mz, mp, s = np.zeros(z.shape[2]), np.zeros(z.shape[2]), 0.0
        for t in range(z.shape[1]):
            if not valid[r, t]:
                continue
            if t >= start:
                p = Ws[binned[r, t]] @ (system.Co @ e + system.Do @ du[r, t])
                s += (p - mp) @ (z[r, t] - mz) - 0.5 * (p - mp) @ (p - mp)
                mp = lam * mp + (1 - lam) * p
                if s <= 0.0:
                    s, mp, e = 0.0, np.zeros_like(mp), np.zeros_like(e)
                e = system.Ao @ e + system.Bo @ du[r, t]
                g[r, t] = s
            else:
                g[r, t] = 0.0
            mz = lam * mz + (1 - lam) * z[r, t]
    return g


@dataclass(frozen=True, eq=False)
class Checkpoints:
    """A fault-free cell's actuator-fault CUSUM with its recursions' states saved
    (:meth:`FaultCusum.checkpoints`).

    Attributes
    ----------
    setting : FaultCusum
    bank : ResidualBank
    g : ndarray, shape (runs, samples, faults)
        The statistics of the fault-free runs.
    save_at : ndarray of int64, shape (saves,)
        Samples before which the states were saved, ascending.
    states : ndarray, shape (faults, runs, saves, state_size)
        Every fault's recursion state per run before each of ``save_at``
        (:func:`state_size` layout).
    """

    setting: FaultCusum
    bank: ResidualBank
    g: Arr
    save_at: NDArray[np.int64]
    states: Arr


@dataclass(frozen=True)
class FaultCusum(JsonSetting):
    """The actuator-fault CUSUM of a detector (module notes).

    Attributes
    ----------
    faults : tuple of str
        Thruster faults, the detector's order.
    tau : ndarray, shape (faults, 3)
        Nominal full-cycle torque of each fault's thruster, N·m.
    modes : tuple of int
        Flight modes of the whitening bins.
    edges : tuple of int
        Bin starts in time in mode, samples, ascending from 0.
    mean : ndarray, shape (len(modes)·len(edges) + 1, k)
        Fault-free residual mean per bin; the last row (every mode pooled) serves a mode
        the tuning runs never visited.
    W : ndarray, shape ((len(modes)·len(edges) + 1)·k, k)
        Per bin, the lower-triangular whitening ``L⁻¹`` of the fault-free covariance, stacked.
    bias_window : float
        Time constant of the bias removal, samples.
    start : int
        First sample tested (the observer's transient before it).
    schedule : ModeSchedule
        Thresholds by flight mode and time in it.
    margin : float
        ``schedule`` is ``margin`` × the fault-free envelope …
    floor : float
        … and never below ``floor = ln ARL₀``.
    isolation : int
        Samples at the start of an alarm episode over which the decision is taken, then
        latched for the episode (:func:`mexfdi.detection.detector.latch`).
    """

    kind: ClassVar[str] = "fault_cusum"
    FIELDS: ClassVar[dict[str, str]] = {
        "faults": "strs", "tau": "array", "modes": "ints", "edges": "ints", "mean": "array",
        "W": "array", "bias_window": "num", "start": "count", "schedule": "schedule",
        "margin": "num", "floor": "num", "isolation": "int", "text": "str",
    }

    faults: tuple[str, ...]
    tau: Arr
    modes: tuple[int, ...]
    edges: tuple[int, ...]
    mean: Arr
    W: Arr
    bias_window: float
    start: int
    schedule: ModeSchedule
    margin: float
    floor: float
    isolation: int = 10

    def __post_init__(self) -> None:
        nb = len(self.modes) * len(self.edges) + 1
        for f in self.faults:
            if not all_actuator([f]):
                raise FaultCusumError(f"fault cusum: field 'faults': {f} is not an actuator "
                                      "fault")
        checks = (
            ("tau", self.tau.shape == (len(self.faults), 3), f"({len(self.faults)}, 3)"),
            ("edges", len(self.edges) > 0 and self.edges[0] == 0
             and all(b > a for a, b in zip(self.edges, self.edges[1:], strict=False)),
             "ascending from 0"),
            ("mean", self.mean.ndim == 2 and self.mean.shape[0] == nb, f"({nb}, k)"),
            ("W", self.W.shape == (nb * self.mean.shape[-1], self.mean.shape[-1]),
             f"({nb}·k, k)"),
            ("bias_window", self.bias_window > 0.0, "> 0"),
            ("floor", self.floor > 0.0, "> 0"),
            ("margin", self.margin >= 1.0, ">= 1"),
        )
        for name, ok, want in checks:
            if not ok:
                value = getattr(self, name)
                shown = np.shape(value) if isinstance(value, np.ndarray) else value
                raise FaultCusumError(f"fault cusum: field {name!r} is {shown}, expected {want}")

    @property
    def lam(self) -> float:
        """Forgetting factor of the bias removal, ``exp(−1/bias_window)``."""
        return float(np.exp(-1.0 / self.bias_window))

    @property
    def k(self) -> int:
        return int(self.mean.shape[-1])

    def whitenings(self) -> Arr:
        """``W`` per bin, shape (bins, k, k)."""
        return self.W.reshape(-1, self.k, self.k)

    def thresholds(self, mode: ArrayLike | None, shape: tuple[int, int]) -> Arr:
        """Thresholds along runs of flight modes ``mode`` (runs, samples) → (runs, samples,
        faults)."""
        return self.schedule.along(mode, shape, "fault cusum")

    def statistics(
        self, bank: ResidualBank, r: ArrayLike, data: ArrayLike, mode: ArrayLike, ts: float
    ) -> Arr:
        """``g_f`` for residual components ``r`` (runs, samples, k) of ``bank`` on telemetry
        ``data`` (runs, samples, signals; catalogue order) with flight modes ``mode``,
        shape (runs, samples, faults); NaN after a run stops."""
        return self._run(bank, r, data, mode, ts, None, ())[0]

    def checkpoints(
        self, bank: ResidualBank, r: ArrayLike, data: ArrayLike, mode: ArrayLike, ts: float,
        save_at: Sequence[int],
    ) -> Checkpoints:
        """:meth:`statistics` of fault-free runs with every fault's recursion state saved
        before each sample of ``save_at`` (the onsets of fault cases of the same runs to
        come, :meth:`resumed`)."""
        at = np.unique(np.asarray(save_at, dtype=np.int64))
        if at.size and at[0] < 0:
            raise FaultCusumError(f"fault cusum: save_at holds a negative sample {int(at[0])}")
        g, states = self._run(bank, r, data, mode, ts, None, at)
        return Checkpoints(self, bank, g, at, states)

    def resumed(
        self, base: Checkpoints, r: ArrayLike, data: ArrayLike, mode: ArrayLike, ts: float,
        onset: int, rows: ArrayLike,
    ) -> Arr:
        """:meth:`statistics` of a fault case whose runs are rows ``rows`` of the fault-free
        ``base`` (:meth:`checkpoints`, saved at ``onset``): before its onset a run is the
        fault-free one (the same residuals and telemetry), so its statistics there are
        ``base``'s and the recursions start at the onset from their saved states; the same
        numbers as :meth:`statistics` from sample 0.

        Raises
        ------
        FaultCusumError
            ``base`` of another setting, no state saved at ``onset``, or ``rows`` not one
            row of ``base`` per run of ``r``.
        """
        if base.setting is not self:
            raise FaultCusumError("fault cusum: resume from the checkpoints of another setting")
        rows = np.asarray(rows, dtype=np.int64)
        runs = np.shape(r)[0]
        if rows.shape != (runs,) or (rows.size and not (
                0 <= rows.min() and rows.max() < base.g.shape[0])):
            # the compiled recursion reads one saved state per run, unchecked
            raise FaultCusumError(f"fault cusum: rows: one run of the fault-free batch per run of "
                             f"the residuals ({runs}), got {rows.tolist()}")
        hit = np.flatnonzero(base.save_at == onset)
        if not hit.size:
            raise FaultCusumError(f"fault cusum: no state saved at the onset sample {onset} "
                             f"(saved at {base.save_at.tolist()})")
        g, _ = self._run(base.bank, r, data, mode, ts,
                         (np.full(rows.size, onset, dtype=np.int64),
                          base.states[:, rows, hit[0]]), ())
        g[:, :onset] = base.g[rows, :onset]
        return g

    def _run(
        self, bank: ResidualBank, r: ArrayLike, data: ArrayLike, mode: ArrayLike, ts: float,
        resume: tuple[NDArray[np.int64], Arr] | None, save_at: Sequence[int],
    ) -> tuple[Arr, Arr]:
        """``g`` (runs, samples, faults) and the states saved at ``save_at`` (faults, runs,
        len(save_at), :func:`state_size`); ``resume``: each run's first sample and every
        fault's state there (faults, runs, state_size), else from rest at sample 0."""
        r = np.asarray(r, dtype=np.float64)
        if r.shape[-1] != self.k or bank.n_components != self.k:
            raise FaultCusumError(f"fault cusum: {self.k} residual components, the bank and "
                                  f"residuals have {bank.n_components} and {r.shape[-1]}")
        binned = bins(mode, self.edges, self.modes)
        Ws = self.whitenings()
        z = whiten_by_bin(r, binned, self.mean, Ws)
        valid = np.isfinite(z).all(axis=2)  # the recursion reads z only there
        sysm = SignatureSystem.of(bank)
        runs, size = r.shape[0], state_size(sysm.Ao.shape[0], self.k)
        t_save = np.asarray(save_at, dtype=np.int64)
        if resume is None:
            t_first = np.zeros(runs, dtype=np.int64)
            state_in = np.broadcast_to(rest_state(runs, sysm.Ao.shape[0], self.k),
                                       (len(self.faults), runs, size))
        else:
            t_first, state_in = resume
        out = np.empty((*r.shape[:2], len(self.faults)))
        states = np.empty((len(self.faults), runs, t_save.size, size))
        for i, f in enumerate(self.faults):
            du = input_change(f, sysm.inputs, data, self.tau[i], ts)
            out[..., i] = _cusum(z, du, valid, binned, Ws, sysm.Ao, sysm.Bo, sysm.Co, sysm.Do,
                                 self.lam, self.start, t_first,
                                 np.ascontiguousarray(state_in[i]), t_save, states[i])
        return out, states

    @classmethod
    def fit(
        cls, faults: Sequence[str], tau: ArrayLike, bank: ResidualBank, r_free: ArrayLike,
        data_free: ArrayLike, mode_free: ArrayLike, ts: float, *, bias_window: float,
        edges: Sequence[int], margin: float, arl: float, lag: int, start: int,
        isolation: int,
    ) -> FaultCusum:
        """Whitening bins and thresholds from fault-free tuning runs.

        Parameters
        ----------
        faults : sequence of str
        tau : array_like, shape (faults, 3)
            Nominal full-cycle torque of each fault's thruster, N·m.
        bank : ResidualBank
        r_free : array_like, shape (runs, samples, k)
            Fault-free tuning residuals of ``bank`` (at least 20 runs: the envelope is their
            extreme).
        data_free : array_like, shape (runs, samples, signals)
            Their telemetry (catalogue order).
        mode_free : array_like of int, shape (runs, samples)
        ts : float
        bias_window : float
            Time constant of the bias removal, samples (> 0).
        edges : sequence of int
            Whitening bin starts in time in mode, samples, ascending from 0.
        margin : float
            Thresholds are ``margin`` × the fault-free envelope (≥ 1) …
        arl : float
            … and at least ``ln arl`` (> 1).
        lag : int
            Timing tolerance of the threshold schedule, samples.
        start : int
            First sample tested.
        isolation : int
            Samples of the decision at the start of an alarm episode.
        """
        r = np.asarray(r_free, dtype=np.float64)
        mode = np.asarray(mode_free)
        k = r.shape[-1]
        use = np.isfinite(r).all(axis=2)
        use[:, :start] = False
        modes = tuple(int(m) for m in np.unique(mode[use]))
        if not modes:
            raise FaultCusumError("fault cusum: no valid fault-free sample to fit on")
        binned = bins(mode, edges, modes)
        pooled = r[use]
        means, Ws = [], []
        for b in range(len(modes) * len(edges)):
            x = r[use & (binned == b)]
            if x.shape[0] < _MIN_SAMPLES * k:
                # Too few samples for a covariance: the mode's pooled one (or every mode's).
                x = r[use & (mode == modes[b // len(edges)])]
                x = x if x.shape[0] >= _MIN_SAMPLES * k else pooled
            means.append(x.mean(axis=0))
            Ws.append(whitening(x))
        means.append(pooled.mean(axis=0))
        Ws.append(whitening(pooled))
        test = cls(tuple(faults), np.asarray(tau, dtype=np.float64), modes,
                   tuple(int(e) for e in edges), np.array(means), np.concatenate(Ws),
                   float(bias_window), int(start),
                   ModeSchedule.constant(np.ones(len(faults))), float(margin),
                   float(math.log(arl)), max(1, int(isolation)))
        g = test.statistics(bank, r, data_free, mode, ts)
        sched = ModeSchedule.fit(g, mode, float(margin), lag=int(lag), start=int(start))
        return replace(test, schedule=sched.floored(test.floor))

    def describe(self) -> str:
        per_mode = self.schedule.ranges(self.faults, 1)
        return (f"Actuator-fault CUSUM: each fault's residual signature from the commanded "
                f"on-times, log-likelihood ratio of the full fault on residuals whitened by "
                f"flight mode and time in it ({len(self.edges)} bins), bias removed over "
                f"{self.bias_window:g} samples; thresholds {self.margin:g} × the fault-free "
                f"envelope, at least ln ARL₀ = {self.floor:.1f} ({per_mode}); decision over "
                f"the first {self.isolation} samples of each alarm episode.")


#: Samples per residual component below which a bin's covariance is not estimated.
_MIN_SAMPLES = 20
