"""``thresholds.json``: its one writer and its validating reader. Each detector's entry holds
its tuned bands, every setting the campaign judges (each by its kind's ``to_dict``) and its
headline choice; the reader builds every setting by its kind's ``from_dict``
(:data:`mexfdi.detection.kinds.KINDS`), so a file that reads is a file the campaign can
judge with.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mexfdi.detection.detector import Detector
from mexfdi.detection.evaluation import Band
from mexfdi.detection.kinds import KINDS
from mexfdi.detection.setting import SettingKind
from mexfdi.detection.setting_fields import SettingFieldError, check_fields
from mexfdi.errors import ThresholdsError
from mexfdi.fileio import write_text


def settings(
    entry: Mapping[str, Any], where: str = "thresholds.json", k: int | None = None
) -> dict[str, SettingKind]:
    """The settings of one detector's entry of ``thresholds.json``, each read by the
    ``from_dict`` of its kind (:data:`KINDS`), which checks its fields first.

    Parameters
    ----------
    entry : mapping
        ``{"settings": {name: object, ...}, ...}``.
    where : str
        Names the file and the detector in the errors.
    k : int, optional
        Residual components of every setting; by default those of the first.

    Raises
    ------
    ThresholdsError
        A setting not an object, of an unknown kind, or a field missing or of the wrong type
        or shape. A setting whose fields are right but that cannot be built raises the
        class's own error (:func:`read_thresholds` names it).
    """
    sets = entry["settings"]
    # Every setting's fields first, then the builds (each from_dict checks its fields again,
    # with k known by then): the error named is a file's first wrong field, before any setting
    # whose fields are right but that cannot be built.
    for name, s in sets.items():
        at = f"{where}, setting {name!r}"
        if not isinstance(s, dict):
            raise ThresholdsError(f"{at}: is {type(s).__name__} {str(s)[:60]!r}, expected object")
        kind = s.get("kind")
        if not isinstance(kind, str) or kind not in KINDS:
            raise ThresholdsError(f"{at}: field 'kind' is {kind!r}, expected one of "
                                  f"{list(KINDS)}")
        try:
            k = check_fields(s, KINDS[kind].FIELDS, k)
        except SettingFieldError as exc:
            raise ThresholdsError(f"{at}: {exc}") from exc
    return {name: KINDS[s["kind"]].from_dict(s, k) for name, s in sets.items()}


def write_thresholds(path: str | os.PathLike[str], doc: Mapping[str, Mapping[str, Any]]) -> None:
    """Write ``thresholds.json``, the form :func:`read_thresholds` reads, atomically.

    Parameters
    ----------
    path : path-like
    doc : mapping
        Detector → its entry ``{"tuned", "settings", "headline"}``: the tuning's
        (:meth:`mexfdi.stages.thresholds.DetectorThresholds.entry`), or as
        :func:`read_thresholds` returned it (:func:`merge_thresholds`).
    """
    write_text(path, json.dumps(dict(doc), indent=1, allow_nan=True) + "\n")


def merge_thresholds(parts: Sequence[str | os.PathLike[str]]) -> dict[str, Any]:
    """One document from per-detector ``thresholds.json`` parts, each read and checked.

    Raises
    ------
    ThresholdsError
        A part that :func:`read_thresholds` rejects, or a detector in two parts.
    """
    doc: dict[str, Any] = {}
    for path in parts:
        for det, entry in read_thresholds(path).items():
            if det in doc:
                raise ThresholdsError(f"{path}: detector {det!r} is in another part too")
            doc[det] = entry
    return doc


def read_thresholds(
    path: str | os.PathLike[str],
    required: Mapping[str, Sequence[str]] | None = None,
    components: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """Read and validate ``thresholds.json``.

    Parameters
    ----------
    path : path-like
    required : mapping of str to sequence of str, optional
        Detector name → setting names the caller needs (the headline setting is always
        required).
    components : mapping of str to int, optional
        Detector name → residual components of its bank: every per-component list of its
        settings must have this length.

    Returns
    -------
    dict
        The document: detector → ``{"tuned", "settings", "headline"}``; its settings are
        checked and built by :func:`settings`.

    Raises
    ------
    ThresholdsError
        Missing or unreadable file, not JSON, a detector, setting or field missing, a value
        of the wrong type (a string where a number belongs), a non-finite number, lists of the
        wrong length; the message names the file, the detector, the setting and the field.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ThresholdsError(f"{p}: no such thresholds file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ThresholdsError(f"{p}: cannot read thresholds file ({exc})") from exc
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ThresholdsError(f"{p}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or not doc:
        raise ThresholdsError(f"{p}: expected an object of detectors, got {str(doc)[:60]!r}")
    for det in required or {}:
        if det not in doc:
            raise ThresholdsError(f"{p}: detector {det!r} is missing (has: {', '.join(doc)})")
    for det, entry in doc.items():
        where = f"{p}: detector {det!r}"
        if not isinstance(entry, dict):
            raise ThresholdsError(f"{where}: is {str(entry)[:60]!r}, expected an object")
        sets = entry.get("settings")
        if not isinstance(sets, dict) or not sets:
            raise ThresholdsError(f"{where}: field 'settings' is {str(sets)[:60]!r}, expected a "
                                  "non-empty object")
        head = entry.get("headline")
        name = head.get("setting") if isinstance(head, dict) else None
        if not isinstance(name, str) or name not in sets:
            raise ThresholdsError(f"{where}: field 'headline.setting' is {name!r}, expected one "
                                  f"of its settings ({', '.join(sets)})")
        for need in (required or {}).get(det, ()):
            if need not in sets:
                raise ThresholdsError(f"{where}: setting {need!r} is missing (has: "
                                      f"{', '.join(sets)})")
        try:
            settings(entry, where, (components or {}).get(det))
        except ThresholdsError:
            raise
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            raise ThresholdsError(f"{where}: settings do not build evaluators ({exc})") from exc
    return doc


#: The band the recordings and ``detect`` draw the residuals against (a setting of every
#: detector's thresholds).
RESIDUAL_BAND = "tuned_sigma"


@dataclass(frozen=True)
class Judged:
    """A detector with the settings a log is judged and drawn under."""

    detector: Detector
    setting: str
    test: SettingKind
    band: Band


def headlines(detector_paths: Sequence[str | Path], thresholds_path: str | Path,
              band: str = RESIDUAL_BAND) -> tuple[Judged, ...]:
    """Every detector's file with its headline setting and the residual band ``band`` of
    ``thresholds.json``.

    Raises
    ------
    ThresholdsError
        A headline or ``band`` missing, or ``band`` not a band.
    """
    dets = [Detector.load(p) for p in detector_paths]
    doc = read_thresholds(thresholds_path, {d.name: [band] for d in dets},
                          {d.name: d.bank.n_components for d in dets})
    out = []
    for d in dets:
        every = settings(doc[d.name])
        if not isinstance(every[band], Band):
            raise ThresholdsError(f"{thresholds_path}: detector {d.name!r}, setting {band!r} "
                                  f"is a {every[band].kind}, not a band")
        name = doc[d.name]["headline"]["setting"]
        out.append(Judged(d, name, every[name], every[band]))
    return tuple(out)
