"""The ``datasets`` stage: simulate a scenario's fault-free runs and write them as telemetry."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mexfdi import telemetry
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import ConfigError, Study
from mexfdi.files import telemetry as telemetry_files


def write_all(t: telemetry.Telemetry, paths: Sequence[str | os.PathLike[str]]) -> None:
    """Write one telemetry object to several files; on any failure none of them is left."""
    done: list[Path] = []
    try:
        for p in paths:
            telemetry_files.write(p, t)
            done.append(Path(p))
    except BaseException:
        for p in done:
            p.unlink(missing_ok=True)
        raise


def write_scenario(study: Study, scenario: str,
                   paths: Sequence[str | os.PathLike[str]]) -> telemetry.Telemetry:
    """The datasets stage: simulate scenario ``scenario`` and write its telemetry to every
    path (Parquet and/or MCAP, by suffix); returns the telemetry written.

    Raises
    ------
    ConfigError
        ``scenarios.<scenario>`` is not in the config, or every run of it met a failure
        criterion (the telemetry would be cut short of ``n_samples``: the message names the
        criterion and the ``failure`` keys, which no reader of the cut file could).
    """
    cfg = study.cfg
    if scenario not in cfg["scenarios"]:
        raise ConfigError(f"config key 'scenarios.{scenario}' is missing "
                          f"(known: {', '.join(cfg['scenarios'])})")
    tel = simulate_scenario(study, scenario)
    if tel.samples < int(cfg["n_samples"]):
        crit = tel.metadata["criterion"].split(",")
        r = int(np.argmax(tel.n_valid))
        limits = ", ".join(f"'failure.{k}' ({v!r})" for k, v in cfg["failure"].items())
        raise ConfigError(
            f"scenario {scenario!r}: every run met a failure criterion (the longest, run {r}: "
            f"{crit[r]} at {tel.time[-1]:g} s), so its telemetry would have {tel.samples} of "
            f"the config's n_samples {cfg['n_samples']} samples; the plant cannot fly this "
            f"scenario under the limits {limits}")
    write_all(tel, paths)
    return tel
