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
(:func:`mexfdi.detection.judging.judge`).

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi.detection.actuator_signature import SignatureSystem, input_change
from mexfdi.detection.calibration import Calibration
from mexfdi.detection.evaluation import Arr
from mexfdi.detection.phase_whitening import bins, fit_bins, whiten_by_bin
from mexfdi.detection.schedule import ModeSchedule
from mexfdi.detection.setting import FaultTest, Inputs, Resumable, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.errors import DetectorError, FaultCusumError
from mexfdi.residuals.observer import ResidualBank
from mexfdi.spacecraft.faults import Fault, all_actuator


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
    """Per run, the recursion of the module notes with explicit loops (no temporaries: the
    campaign runs it for every fault on every run). z (R, N, k) whitened residuals; du (R, N,
    m) the fault's input change; binned (R, N) the whitening bin; Ws (bins, k, k). Every
    product is summed over its terms in order (_add_product): the outputs' sums run side by
    side instead of one chain after another, and each output keeps the bits of its own sum. Run
    r starts at sample t_first[r] from the state state_in[r] (state_size layout; the rest state
    at sample 0) and saves its state before each sample of t_save (ascending) in state_out[r];
    g stays NaN before t_first[r]."""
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
class FaultCusumSpec:
    """How an actuator-fault CUSUM is fitted (:meth:`FaultCusum.fit`), in samples.

    Attributes
    ----------
    bias_window : float
        Time constant of the bias removal (> 0).
    edges : tuple of int
        Whitening bin starts in time in mode, ascending from 0.
    margin : float
        Thresholds are ``margin`` × the fault-free envelope (≥ 1) …
    arl : float
        … and at least ``ln arl`` (> 1).
    lag : int
        Timing tolerance of the threshold schedule.
    start : int
        First sample tested.
    isolation : int
        Samples of the decision at the start of an alarm episode.
    """

    bias_window: float
    edges: tuple[int, ...]
    margin: float
    arl: float
    lag: int
    start: int
    isolation: int

    @classmethod
    def from_config(cls, spec: Mapping[str, Any], ts: float, start: int) -> FaultCusumSpec:
        """From the config's ``tuning.fault_cusum`` (seconds), tested from sample ``start``."""
        return cls(float(spec["bias_window_s"]) / ts,
                   (0, *(round(float(b) / ts) for b in spec["bins_s"])), float(spec["margin"]),
                   float(spec["arl_samples"]), round(float(spec["lag_s"]) / ts), start,
                   round(float(spec["isolation_s"]) / ts))


@dataclass(frozen=True)
class FaultCusum(FaultTest, Resumable):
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
        latched for the episode (:func:`mexfdi.detection.judging.latch`).
    """

    kind: ClassVar[str] = "fault_cusum"
    faults: tuple[str, ...] = json_field("strs")
    tau: Arr = json_field("array")
    modes: tuple[int, ...] = json_field("ints")
    edges: tuple[int, ...] = json_field("ints")
    mean: Arr = json_field("array")
    W: Arr = json_field("array")
    bias_window: float = json_field("num")
    start: int = json_field("count")
    schedule: ModeSchedule = json_field("schedule")
    margin: float = json_field("num")
    floor: float = json_field("num")
    isolation: int = json_field("int", default=10)
    calibration: Calibration | None = json_field("calibration", default=None)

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
    def applies(cls, faults: Sequence[str]) -> bool:
        """A detector of thruster faults only: the test reads the commanded on-times a
        thruster fault changes."""
        return all_actuator(faults)

    def fault_statistics(
        self, bank: ResidualBank, r: Arr, inputs: Inputs, ts: float
    ) -> tuple[Arr, Arr]:
        """:meth:`statistics` (or ``inputs.statistic`` where the caller resumed them), which
        are also the decision scores: the largest log-likelihood ratio names the fault."""
        if inputs.statistic is not None:
            return inputs.statistic, inputs.statistic
        if inputs.data is None or inputs.mode is None:
            raise DetectorError("fault cusum: the telemetry and the flight mode are needed "
                                "(the commanded on-times drive the signatures)")
        g = self.statistics(bank, r, inputs.data, inputs.mode, ts)
        return g, g

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, FaultCusum]:
        """Fitted on the fault-free held-out tuning cell (``tuning.fault_cusum``), with the
        nominal torques of the detector's thrusters."""
        det, ts = tuning.detector, tuning.ts
        free = next(c for c in tuning.held if c.fault is None)
        tau = tuning.torques[[Fault(f, 0.0).index for f in det.faults]]
        spec = FaultCusumSpec.from_config(tuning.spec["fault_cusum"], ts, det.burn_in)
        k = det.bank.n_components
        return {"fault_cusum": cls.fit(det.faults, tau, det.bank, free.channels[..., :k],
                                       free.data, free.mode, ts, spec)}

    @classmethod
    def fit(
        cls, faults: Sequence[str], tau: ArrayLike, bank: ResidualBank, r_free: ArrayLike,
        data_free: ArrayLike, mode_free: ArrayLike, ts: float, spec: FaultCusumSpec,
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
        spec : FaultCusumSpec
        """
        r = np.asarray(r_free, dtype=np.float64)
        mode = np.asarray(mode_free)
        use = np.isfinite(r).all(axis=2)
        use[:, : spec.start] = False
        modes = tuple(int(m) for m in np.unique(mode[use]))
        if not modes:
            raise FaultCusumError("fault cusum: no valid fault-free sample to fit on")
        edges = spec.edges
        means, Ws = fit_bins(r, mode, use, edges, modes)
        test = cls(tuple(faults), np.asarray(tau, dtype=np.float64), modes,
                   tuple(int(e) for e in edges), means, Ws,
                   float(spec.bias_window), int(spec.start),
                   ModeSchedule.constant(np.ones(len(faults))), float(spec.margin),
                   float(math.log(spec.arl)), max(1, int(spec.isolation)))
        g = test.statistics(bank, r, data_free, mode, ts)
        sched = ModeSchedule.fit(g, mode, float(spec.margin), lag=int(spec.lag),
                                 start=int(spec.start))
        return replace(test, schedule=sched.floored(test.floor))

    def describe(self) -> str:
        per_mode = self.schedule.ranges(self.faults, 1)
        return (f"Actuator-fault CUSUM: each fault's residual signature from the commanded "
                f"on-times, log-likelihood ratio of the full fault on residuals whitened by "
                f"flight mode and time in it ({len(self.edges)} bins), bias removed over "
                f"{self.bias_window:g} samples; thresholds {self.margin:g} × the fault-free "
                f"envelope, at least ln ARL₀ = {self.floor:.1f} ({per_mode}); decision over "
                f"the first {self.isolation} samples of each alarm episode."
                f"{self.calibration_note()}")
