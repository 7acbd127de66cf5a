"""The residual signature of an actuator fault: the change a stuck valve makes to a bank's
input columns, known from the flight computer's own commands (:func:`input_change`), and the
residual generator as a system from that change to the residual components
(:class:`SignatureSystem`; Willsky and Jones 1976; Basseville and Nikiforov 1993, §7.2.2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mexfdi import signals
from mexfdi.errors import FaultCusumError
from mexfdi.residuals.observer import ResidualBank
from mexfdi.spacecraft.faults import Fault

Arr = NDArray[np.float64]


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
