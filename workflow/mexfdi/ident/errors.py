"""Typed errors and input validation for :mod:`mexfdi.ident`.

Every public estimator funnels its data through :func:`as_io_data` and its settings through
:func:`check_order`, :func:`check_flag` and :func:`check_choice`, so that a bad call stops
with a message naming the argument, the offending value and what was expected instead of a
LinAlgError deep inside a factorisation (or a truthy string silently taken for ``True``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mexfdi.errors import IdentificationError, ModelFileError, SweepFileError

__all__ = [
    "IdentificationError",
    "IoData",
    "ModelFileError",
    "SweepFileError",
    "UnstableModelError",
    "UnstableModelWarning",
    "as_io_data",
    "check_choice",
    "check_flag",
    "check_order",
    "sweep_index",
]


class UnstableModelWarning(UserWarning):
    """An estimator returned a model with ``ρ(A) >= 1`` from output data that do not grow."""


class UnstableModelError(IdentificationError):
    """The same as :class:`UnstableModelWarning`, raised where the caller asked to refuse."""


@dataclass(frozen=True, eq=False)
class IoData:
    """Validated input/output record.

    Attributes
    ----------
    u : ndarray, shape (samples, inputs)
    y : ndarray, shape (samples, outputs)
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]

    @property
    def n_samples(self) -> int:
        return int(self.y.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.u.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.y.shape[1])


def _as_2d(name: str, x: ArrayLike) -> NDArray[np.float64]:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name}: cannot be converted to a float array ({exc})") from exc
    if a.ndim == 1:
        # A 1-D vector is the common single-channel case; treat it as one column.
        a = a[:, None]
    if a.ndim != 2:
        raise IdentificationError(
            f"{name}: expected shape (samples, channels), got ndim={a.ndim} shape={a.shape}"
        )
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise IdentificationError(f"{name}: empty array, shape={a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        t, c = np.argwhere(bad)[0]
        raise IdentificationError(
            f"{name}: non-finite value {float(a[t, c])!r} at sample {t}, channel {c} "
            f"({int(bad.sum())} non-finite entries)"
        )
    return a


def as_io_data(
    u: ArrayLike,
    y: ArrayLike,
    *,
    min_samples: int = 2,
    check_constant_input: bool = True,
) -> IoData:
    """Validate and convert an input/output record.

    Parameters
    ----------
    u : array_like, shape (samples, inputs) or (samples,)
        Input record.
    y : array_like, shape (samples, outputs) or (samples,)
        Output record.
    min_samples : int
        Smallest number of samples the caller can work with.
    check_constant_input : bool
        Reject an input channel with zero variance: it carries no information about the
        input-output map and makes every regressor matrix singular.

    Returns
    -------
    IoData
        Float64 copies with two dimensions.

    Raises
    ------
    IdentificationError
        Wrong ndim, empty, non-finite entries, mismatched lengths, a constant input, or fewer
        than ``min_samples`` samples.
    """
    ua = _as_2d("u", u)
    ya = _as_2d("y", y)
    for name, a, what in (("u", ua, "inputs"), ("y", ya, "outputs")):
        # A record with more channels than samples cannot be identified; it is nearly
        # always an array passed as (channels, samples).
        if a.shape[1] > a.shape[0]:
            raise IdentificationError(
                f"{name}: shape {a.shape} has more channels ({a.shape[1]}) than samples "
                f"({a.shape[0]}); expected (samples, {what}): pass {name}.T if it is "
                "transposed"
            )
    if ua.shape[0] != ya.shape[0]:
        raise IdentificationError(
            f"u and y: mismatched lengths, u has {ua.shape[0]} samples, y has {ya.shape[0]}"
        )
    if ya.shape[0] < min_samples:
        raise IdentificationError(
            f"y: {ya.shape[0]} samples, at least {min_samples} are needed for these settings"
        )
    if check_constant_input:
        spread = np.ptp(ua, axis=0)
        const = np.flatnonzero(spread == 0.0)
        if const.size:
            c = int(const[0])
            raise IdentificationError(
                f"u: input channel {c} is constant (value {float(ua[0, c])!r}, zero variance)"
            )
    return IoData(ua, ya)


def check_order(name: str, value: object, *, minimum: int = 1) -> int:
    """Return ``value`` as an int ``>= minimum`` or raise :class:`IdentificationError`.

    An integral float (``7.0``, e.g. read from a table or computed) is that integer; a
    fractional one, a bool or a string is refused.
    """
    if isinstance(value, float | np.floating) and np.isfinite(value) and float(value).is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise IdentificationError(
            f"{name}: expected an integer >= {minimum} (or an integral float such as 7.0), "
            f"got {value!r}"
        )
    if int(value) < minimum:
        raise IdentificationError(f"{name}: must be >= {minimum}, got {value!r}")
    return int(value)


def check_flag(name: str, value: object) -> bool:
    """Return ``value`` if it is a bool (Python or numpy), else raise
    :class:`IdentificationError`: a string such as ``"no"`` is truthy and would otherwise
    switch the option on."""
    if not isinstance(value, bool | np.bool_):
        raise IdentificationError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices`` (case-sensitive), else raise
    :class:`IdentificationError` naming them."""
    if not isinstance(value, str) or value not in choices:
        raise IdentificationError(f"{name}: expected one of {choices}, got {value!r}")
    return value


def sweep_index(orders: tuple[int, ...], order: object) -> int:
    """Position of ``order`` in a sweep's ``orders``, or an :class:`IdentificationError`
    naming the order asked for and the orders fitted."""
    n = check_order("order", order)
    if n not in orders:
        raise IdentificationError(
            f"order: {n} was not fitted by this sweep; expected one of {orders}"
        )
    return orders.index(n)
