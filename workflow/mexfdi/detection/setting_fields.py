"""The fields of one setting's object in ``thresholds.json``: their checks, and the
``to_dict`` / ``from_dict`` every setting kind inherits from :class:`JsonSetting`.

A field spec maps each field name to its type: "num" a finite number, "int" an integer ≥ 1,
"count" an integer ≥ 0, "ints" a non-empty list of integers, "array" a rectangular nested
list of numbers (its shape checked by the setting), "str" a string, "optnum" a positive
number or null (∞), "schedule" the object of a :class:`~mexfdi.detection.schedule.ModeSchedule`
(checked when it is built), "calibration" a :class:`~mexfdi.detection.calibration.Calibration`
object or null, "strs" / "bools" a non-empty list of strings / booleans, "fbools" booleans one
per entry of the setting's ``faults`` (their number checked after every other field), "vec"
numbers per residual component (k,), "mat" a (k, k) matrix, "fmat" a (faults, k) matrix.
Numbers in lists may be infinite, never NaN. The field ``text`` is the setting's :meth:`describe`.

A setting declares each field once, as a dataclass field with its type
(``mean: Arr = json_field("vec")``); :attr:`JsonSetting.FIELDS` reads them off in declaration
order, ``text`` last.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any, Self

import numpy as np

from mexfdi.detection.calibration import Calibration
from mexfdi.detection.schedule import ModeSchedule
from mexfdi.errors import SettingFieldError


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_list(at: str, v: Any, ftype: str, k: int | None, n_faults: int | None) -> int:
    """Check a "vec", "mat" or "fmat" field; return the residual components ``k``."""
    rows = v if ftype.endswith("mat") else [v]
    ok = isinstance(v, list) and bool(v) and all(
        isinstance(r, list) and r and all(_is_num(x) and not math.isnan(x) for x in r)
        for r in rows
    )
    if not ok:
        raise SettingFieldError(f"{at} is {str(v)[:60]!r}, expected "
                                f"{'a matrix' if ftype.endswith('mat') else 'a list'} of "
                                "numbers (not NaN)")
    shape = (len(rows), len(rows[0])) if ftype.endswith("mat") else (len(v),)
    if any(len(r) != len(rows[0]) for r in rows):
        raise SettingFieldError(f"{at}: rows of unequal length")
    if ftype in ("vec", "mat"):
        k = k if k is not None else shape[-1]
    expected = {"vec": (k,), "mat": (k, k), "fmat": (n_faults, k)}[ftype]
    if shape != expected:
        raise SettingFieldError(f"{at} has shape {shape}, expected {expected} "
                                "(residual components, faults)")
    return k


def _check_array(at: str, v: Any) -> None:
    """An "array" field: a rectangular nested list of numbers, none NaN."""
    try:
        # numbers only first: np.asarray would take True or "1" for numbers
        a = np.asarray(v, dtype=np.float64) if v and _numbers_only(v) else None
    except ValueError:  # ragged
        a = None
    if not isinstance(v, list) or a is None or np.isnan(a).any():
        raise SettingFieldError(f"{at} is {str(v)[:60]!r}, expected a rectangular list of "
                                "numbers (not NaN)")


def _numbers_only(v: Any) -> bool:
    return all(_numbers_only(x) for x in v) if isinstance(v, list) else _is_num(v)


def check_fields(d: Mapping[str, Any], fields: Mapping[str, str],
                 k: int | None = None) -> int | None:
    """Check the fields of one setting's object against its spec (module notes).

    Parameters
    ----------
    d : mapping
        The setting's object as read from JSON.
    fields : mapping of str to str
        Field name → type, in the order they are checked.
    k : int, optional
        Residual components every "vec" and "mat" field must have; by default those of the
        first such field.

    Returns
    -------
    int or None
        The residual components ``k``; None while no field has carried them (a setting
        whose arrays are not per component, as the actuator-fault CUSUM's).

    Raises
    ------
    SettingFieldError
        The first field missing or not of its type or shape.
    """
    n_faults = len(d["faults"]) if isinstance(d.get("faults"), list) else None
    for name, ftype in fields.items():
        if name not in d:
            raise SettingFieldError(f"field {name!r} is missing")
        v, at = d[name], f"field {name!r}"
        if ftype == "num" and not (_is_num(v) and math.isfinite(v)):
            raise SettingFieldError(f"{at} is {v!r}, expected a finite number")
        if ftype == "int" and not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise SettingFieldError(f"{at} is {v!r}, expected an integer >= 1")
        if ftype == "count" and not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
            raise SettingFieldError(f"{at} is {v!r}, expected an integer >= 0")
        if ftype == "ints" and not (isinstance(v, list) and v and all(
                isinstance(x, int) and not isinstance(x, bool) for x in v)):
            raise SettingFieldError(f"{at} is {str(v)[:60]!r}, expected a list of integers")
        if ftype == "array":
            _check_array(at, v)
        if ftype == "str" and not isinstance(v, str):
            raise SettingFieldError(f"{at} is {v!r}, expected a string")
        if ftype == "optnum" and v is not None and not (_is_num(v) and v > 0):
            raise SettingFieldError(f"{at} is {v!r}, expected a positive number or null")
        if ftype == "schedule" and not isinstance(v, dict):
            raise SettingFieldError(f"{at} is {str(v)[:60]!r}, expected an object")
        if ftype == "calibration" and v is not None:
            try:
                Calibration.from_dict(v)
            except ValueError as exc:
                raise SettingFieldError(f"{at}: {exc}") from exc
        if ftype in ("strs", "bools", "fbools"):
            want = str if ftype == "strs" else bool
            if not (isinstance(v, list) and v and all(isinstance(x, want) for x in v)):
                raise SettingFieldError(f"{at} is {str(v)[:60]!r}, expected a list of "
                                        f"{want.__name__}")
        if ftype in ("vec", "mat", "fmat"):
            k = _check_list(at, v, ftype, k, n_faults)
    for name in (name for name, ftype in fields.items() if ftype == "fbools"):
        if len(d[name]) != n_faults:
            raise SettingFieldError(f"field {name!r} has {len(d[name])} entries, expected "
                                    f"{n_faults} (one per fault)")
    return k


def _encode(v: Any, ftype: str) -> Any:
    if ftype in ("vec", "mat", "fmat", "bools", "fbools", "array"):
        return v.tolist()
    if ftype in ("strs", "ints"):
        return list(v)
    if ftype == "optnum":
        return v if np.isfinite(v) else None
    if ftype in ("schedule", "calibration"):
        return None if v is None else v.to_dict()
    return v


def _decode(v: Any, ftype: str) -> Any:
    if ftype in ("vec", "mat", "fmat", "array"):
        return np.asarray(v, float)
    if ftype == "ints":
        return tuple(int(x) for x in v)
    if ftype in ("bools", "fbools"):
        return np.asarray(v, bool)
    if ftype == "strs":
        return tuple(v)
    if ftype == "optnum":
        return np.inf if v is None else float(v)
    if ftype == "schedule":
        return ModeSchedule.from_dict(v)
    if ftype == "calibration":
        return None if v is None else Calibration.from_dict(v)
    if ftype == "num":
        return float(v)
    if ftype in ("int", "count"):
        return int(v)
    return v


def json_field(ftype: str, **kw: Any) -> Any:
    """A dataclass field of a setting, stored in ``thresholds.json`` as type ``ftype`` (module
    notes); ``kw`` go to :func:`dataclasses.field` (``default``, ``kw_only``)."""
    return dataclasses.field(metadata={"json": ftype}, **kw)


@functools.cache
def _fields_of(cls: type) -> dict[str, str]:
    spec = {f.name: f.metadata["json"] for f in dataclasses.fields(cls) if "json" in f.metadata}
    return {**spec, "text": "str"}


class _Fields:
    """``FIELDS`` of a setting class, read off its :func:`json_field` declarations."""

    def __get__(self, obj: object, cls: type) -> dict[str, str]:
        return _fields_of(cls)


class JsonSetting:
    """The object in ``thresholds.json`` of a setting dataclass: ``kind``, then the fields
    declared by :func:`json_field` in their order (:attr:`FIELDS`), arrays as lists, a tuple
    of names as a list, an infinite "optnum" as null, and ``text``, its :meth:`describe`.

    A subclass has ``kind`` (a class constant, or a field where one class serves several
    kinds), its fields and ``describe()``.
    """

    FIELDS = _Fields()
    kind: str

    def to_dict(self) -> dict[str, Any]:
        """The setting's object (:meth:`from_dict` reads it)."""
        out: dict[str, Any] = {"kind": self.kind}
        for name, ftype in self.FIELDS.items():
            out[name] = self.describe() if name == "text" else _encode(getattr(self, name), ftype)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], k: int | None = None) -> Self:
        """The setting of an object of :meth:`to_dict`, its fields checked first
        (:func:`check_fields`, ``k`` the residual components)."""
        check_fields(d, cls.FIELDS, k)
        return cls(**{name: _decode(d[name], ftype) for name, ftype in cls.FIELDS.items()
                      if name != "text"})
