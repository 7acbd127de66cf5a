"""Bank files: a :class:`~mexfdi.residuals.observer.ResidualBank` as ``.npz``, written
atomically and read back (``allow_pickle=False``) with every field checked.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from mexfdi.errors import ResidualFileError
from mexfdi.fileio import atomic_open, read_npz
from mexfdi.residuals.observer import _MATRICES, _VECTORS, Observer, ResidualBank, ResidualError

__all__ = ["FILE_FORMAT", "ResidualFileError", "load_bank", "save_bank"]

#: Tag stored in every bank file, checked on load.
FILE_FORMAT = "mexfdi.residuals.ResidualBank/1"


def save_bank(bank: ResidualBank, path: str | os.PathLike[str]) -> Path:
    """Write a bank to ``.npz`` atomically (loads with ``allow_pickle=False``).

    Layout: ``format`` (0-d string, :data:`FILE_FORMAT`), ``header`` (0-d JSON string with
    ``scheme`` and, per observer, ``name``, ``inputs``, ``outputs``, ``ts``) and arrays
    ``obs<i>.<field>`` for ``A, B, C, D, H, W, u_mean, y_mean, x0``. Written to a temporary
    file in the target directory and renamed over the target.
    """
    target = Path(path)
    header = {
        "scheme": bank.scheme,
        "observers": [
            {"name": o.name, "inputs": list(o.inputs), "outputs": list(o.outputs), "ts": o.ts}
            for o in bank.observers
        ],
    }
    arrays = {f"obs{i}.{f}": np.asarray(getattr(o, f))
              for i, o in enumerate(bank.observers) for f in (*_MATRICES, *_VECTORS)}
    with atomic_open(target) as fh:
        np.savez(fh, format=np.str_(FILE_FORMAT), header=np.str_(json.dumps(header)),
                 **arrays)
    return target


def load_bank(path: str | os.PathLike[str]) -> ResidualBank:
    """Read a bank written by :func:`save_bank`.

    Raises
    ------
    ResidualFileError
        Unreadable file, wrong ``format``, malformed ``header``, a missing or malformed
        ``obs<i>.<field>`` array, an unstable observer (``ρ(A − HC) >= 1``); the message
        names the file and the field.
    """
    p = Path(path)
    data = read_npz(p, FILE_FORMAT, ResidualFileError, "bank")
    if "header" not in data:
        raise ResidualFileError(f"{p}: missing field 'header'")
    try:
        header = json.loads(str(data["header"]))
        entries = header["observers"]
        scheme = str(header.get("scheme", "custom"))
        if not isinstance(entries, list) or not entries:
            raise TypeError("'observers' must be a non-empty list")
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
        raise ResidualFileError(f"{p}: field 'header' is malformed ({exc})") from exc
    observers = []
    for i, e in enumerate(entries):
        kw: dict[str, Any] = {}
        for f in (*_MATRICES, *_VECTORS):
            key = f"obs{i}.{f}"
            if key not in data:
                raise ResidualFileError(f"{p}: missing field {key!r}")
            if data[key].dtype.kind not in "fiu":
                raise ResidualFileError(f"{p}: field {key!r} has non-numeric dtype "
                                        f"{data[key].dtype}")
            kw[f] = data[key]
        try:
            kw.update(name=str(e["name"]), inputs=tuple(e["inputs"]),
                      outputs=tuple(e["outputs"]), ts=float(e["ts"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ResidualFileError(f"{p}: field 'header.observers[{i}]' is malformed "
                                    f"({exc!r})") from exc
        try:
            obs = Observer(**kw)
        except ResidualError as exc:
            # The observer's message names "<name>.<field>"; add the stored key.
            raise ResidualFileError(f"{p}: observer obs{i}: {exc}") from exc
        rho = obs.spectral_radius()
        if not rho < 1.0:
            raise ResidualFileError(f"{p}: observer obs{i} ({obs.name}): fields 'A', 'H', 'C': "
                                    f"ρ(A − HC) = {rho:.6g} >= 1 (unstable observer)")
        observers.append(obs)
    try:
        return ResidualBank(tuple(observers), scheme)
    except ResidualError as exc:
        raise ResidualFileError(f"{p}: {exc}") from exc
