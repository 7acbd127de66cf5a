"""Where a study's and a detection's telemetry files are: ``datasets.files`` and
``detect.telemetry``, paths or globs resolved to files. Light (no file format imported): the
workflow resolves them as it loads."""

from __future__ import annotations

import glob
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mexfdi.errors import ConfigError

__all__ = ["dataset_files", "matching", "source"]


def source(cfg: Mapping[str, Any]) -> str:
    """Where a study's datasets come from: ``simulate`` (no ``datasets`` key) or ``files``."""
    return str((cfg.get("datasets") or {}).get("source", "simulate"))


def matching(patterns: str | Sequence[str], key: str) -> list[Path]:
    """The files of a path or glob, or of a list of them (each relative to the working
    directory), each pattern's matches sorted, in the order of the patterns.

    Raises
    ------
    ConfigError
        A pattern that matches no file, naming the config key and the pattern.
    """
    out: list[Path] = []
    for p in [patterns] if isinstance(patterns, str) else list(patterns):
        found = sorted(glob.glob(p)) if glob.has_magic(p) else [p] if Path(p).is_file() else []
        if not found:
            raise ConfigError(f"config key {key!r}: value {p!r} matches no file")
        out += [Path(f) for f in found]
    return out


def dataset_files(cfg: Mapping[str, Any], scenario: str) -> list[Path]:
    """The user's files of dataset ``scenario`` (``datasets.files.<scenario>``); none when
    the study simulates."""
    if source(cfg) != "files":
        return []
    return matching(str(cfg["datasets"]["files"][scenario]), f"datasets.files.{scenario}")
