"""The unstable-model guard of the subspace sweeps: models with ``ρ(A) >= 1`` from output
data that do not grow (``docs/identification.md``, "What the API checks for its user")."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import UnstableModelError, UnstableModelWarning, check_choice
from .linalg import spectral_radius
from .model import StateSpaceModel

__all__ = ["GROWTH_RATIO", "output_grows", "stability_guard"]

#: The subspace weightings (:func:`mexfdi.ident.subspace.n4sid_sweep`); the guard's advice
#: names those a model was not estimated with.
_WEIGHTINGS = ("CVA", "MOESP", "N4SID")
#: What :func:`stability_guard` may do about an unstable model.
_UNSTABLE = ("warn", "raise", "ignore")
#: Growth of the output's RMS (last quarter of the record over its first half) above which
#: the data are taken to come from an unstable plant (:func:`output_grows`).
GROWTH_RATIO = 10.0


def output_grows(y: NDArray[np.float64]) -> bool:
    """Whether the record looks like an unstable plant's: for some output the RMS of the last
    quarter exceeds :data:`GROWTH_RATIO` times the RMS of the first half.

    Parameters
    ----------
    y : ndarray, shape (samples, outputs)

    Notes
    -----
    A stable plant driven by a stationary input gives a ratio near 1; an unstable one in
    open loop grows like ``ρ(A)^t``. Closed-loop data of an unstable plant do not grow
    although its model is rightly unstable: that is what ``unstable="ignore"`` is for.
    """
    N = y.shape[0]
    if N < 4:
        return False
    head = np.sqrt(np.mean(y[: N // 2] ** 2, axis=0))
    tail = np.sqrt(np.mean(y[N - N // 4 :] ** 2, axis=0))
    return bool(np.any(tail > GROWTH_RATIO * head))


def stability_guard(models: Sequence[StateSpaceModel], y: NDArray[np.float64],
                    unstable: str) -> None:
    """Warn about, or refuse, models with ``ρ(A) >= 1`` estimated from output data that do
    not grow (:func:`output_grows`): their free run diverges although the plant does not.

    Parameters
    ----------
    models : sequence of StateSpaceModel
        One sweep's models; ``meta`` may name the method, weighting and block rows.
    y : ndarray, shape (samples, outputs)
        The output record they were estimated on.
    unstable : {"warn", "raise", "ignore"}
        ``"warn"``: one :class:`~mexfdi.ident.errors.UnstableModelWarning` naming every
        unstable order; ``"raise"``: :class:`~mexfdi.ident.errors.UnstableModelError`;
        ``"ignore"``: nothing.
    """
    unstable = check_choice("unstable", unstable, _UNSTABLE)
    if unstable == "ignore" or not models:
        return
    radii = [(int(M.n_states), spectral_radius(M.A)) for M in models]
    bad = [(n, r) for n, r in radii if not r < 1.0]
    if not bad or output_grows(y):
        return
    meta = models[0].meta
    where = ", ".join(f"{k} {meta[k]!r}" for k in ("method", "weighting", "block_rows")
                      if k in meta)
    orders = ", ".join(f"order {n}: ρ(A) = {r:.6g}" for n, r in bad)
    others = " or ".join(repr(w) for w in _WEIGHTINGS if w != meta.get("weighting"))
    msg = (f"unstable model from output data that do not grow ({where}; {orders}): its "
           f"free run diverges. Try weighting={others}, other block_rows or another order; "
           "for an unstable plant (closed-loop data) pass unstable='ignore'")
    if unstable == "raise":
        raise UnstableModelError(msg)
    # stacklevel 3: the caller of the sweep that calls the guard, not the sweep.
    warnings.warn(msg, UnstableModelWarning, stacklevel=3)
