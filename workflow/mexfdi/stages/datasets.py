"""The ``datasets`` stage: a scenario's telemetry, simulated (``datasets.source: simulate``,
the default) or read from the user's files (``datasets.source: files``), written as the
pipeline's Parquet and MCAP files; every later stage reads those and cannot tell the two
apart."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mexfdi import telemetry
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import ConfigError, Study
from mexfdi.files import telemetry as telemetry_files
from mexfdi.files.telemetry_logs import read_log
from mexfdi.files.telemetry_sources import dataset_files, source
from mexfdi.lineage import sha256_file
from mexfdi.signals import TelemetryError

#: The scenarios a study reads from files when ``datasets.source`` is ``files``.
FILE_SCENARIOS = ("ident", "valid", "tune")


def read_scenario(study: Study, scenario: str) -> telemetry.Telemetry:
    """The telemetry of ``scenario`` from the user's files: each read and checked
    (:func:`mexfdi.files.telemetry_logs.read_log`, runs of ``n_samples``), their runs in the
    files' sorted order, stamped as the study's (``scenario``, ``config_hash``) with the files'
    names and SHA-256 (``files``, ``sha256``).

    Raises
    ------
    TelemetryError
        A file's defect (file, column, row), or files whose time grids differ.
    """
    cfg = study.cfg
    columns = cfg["datasets"].get("columns") or {}
    logs = [read_log(p, study.ts, columns, n_samples=study.n_samples)
            for p in dataset_files(cfg, scenario)]
    grid = logs[0].telemetry.time
    for lg in logs[1:]:
        if not np.array_equal(lg.telemetry.time, grid):
            raise TelemetryError(f"{lg.path}: field 'time': its grid starts at "
                                 f"{float(lg.telemetry.time[0])!r} s, {logs[0].path}'s at "
                                 f"{float(grid[0])!r} s: the files of one dataset share one grid")
    tels = [lg.telemetry for lg in logs]
    n_valid = np.concatenate([t.n_valid for t in tels])
    flags = np.concatenate([t.group("failure")[np.arange(t.runs), t.n_valid - 1] for t in tels])
    names = ("Attitude", "Torque", "Rate")
    criterion = [next((c for c, f in zip(names, row, strict=True) if f == 1.0), "None")
                 for row in flags]
    meta = {
        **study.telemetry_metadata(scenario), "seed": "", "fault": "None", "fault_time": "",
        "runs": ",".join(str(r) for r in range(n_valid.size)), "criterion": ",".join(criterion),
        "source": "files", "files": ",".join(lg.path.name for lg in logs),
        "sha256": ",".join(sha256_file(lg.path) for lg in logs),
    }
    return telemetry.Telemetry(grid, np.concatenate([t.data for t in tels]), n_valid, meta)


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
    """The datasets stage: simulate scenario ``scenario`` (or read it from the user's files,
    :func:`read_scenario`) and write its telemetry to every path (Parquet and/or MCAP, by
    suffix); returns the telemetry written.

    Raises
    ------
    ConfigError
        ``scenarios.<scenario>`` is not in the config, or every run of it met a failure
        criterion (the telemetry would be cut short of ``n_samples``: the message names the
        criterion and the ``failure`` keys, which no reader of the cut file could).
    TelemetryError
        A user's file that breaks the layout (:func:`read_scenario`).
    """
    cfg = study.cfg
    if source(cfg) == "files":
        if scenario not in FILE_SCENARIOS:
            raise ConfigError(f"scenario {scenario!r}: datasets.source is 'files', which "
                              f"gives {', '.join(FILE_SCENARIOS)} only")
        tel = read_scenario(study, scenario)
        write_all(tel, paths)
        return tel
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
