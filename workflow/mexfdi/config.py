"""Loading and validating the study configuration.

The schema (``config/schema.yaml``) fixes the shape and the ranges; :func:`validate` adds the
checks a schema cannot state (a positive-definite inertia, a fault time inside the horizon, a
thruster layout that can produce every torque). Every error is a :class:`ConfigError` whose
message names the key and the offending value.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import yaml

from mexfdi.fileio import write_text
from mexfdi.spacecraft.faults import Fault, FaultError
from mexfdi.spacecraft.thrusters import allocation_table, torque_per_newton

#: The schema shipped with the workflow.
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "config" / "schema.yaml"


class ConfigError(ValueError):
    """A configuration value that the study cannot run with."""


def _key(path: Any) -> str:
    return ".".join(str(p) for p in path) or "<root>"


def load_schema(path: str | os.PathLike[str] = SCHEMA_PATH) -> dict[str, Any]:
    """The JSON schema of the configuration, as a dictionary."""
    with open(path) as f:
        return yaml.safe_load(f)


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of two configs, ``override`` winning (as Snakemake merges ``--configfile``)."""
    out = dict(base)
    for k, v in override.items():
        out[k] = (
            merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
        )
    return out


def read(path: str | os.PathLike[str]) -> Any:
    """The content of one config file: JSON for ``*.json``, YAML otherwise.

    JSON is parsed as JSON, never as YAML: PyYAML reads YAML 1.1, where the JSON number
    ``1e-05`` (no dot in the mantissa) is a string, so a YAML loader would not give back what
    :func:`write_resolved` wrote.

    Raises
    ------
    ConfigError
        Naming the file, when it cannot be read or parsed.
    """
    name = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            if Path(name).suffix.lower() == ".json":
                return json.load(f)
            return yaml.safe_load(f)
    except OSError as exc:
        raise ConfigError(f"cannot read config file {name!r}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {name!r} is not UTF-8 text: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"config file {name!r} is not valid JSON: {exc}") from exc
    except (yaml.YAMLError, RecursionError) as exc:
        raise ConfigError(f"config file {name!r} is not valid YAML: {exc}") from exc


def load(*paths: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and merge YAML/JSON config files (later files override), then validate.

    Files ending in ``.json`` (the resolved ``results/config.json``) are read as JSON, the
    others as YAML (:func:`read`).

    Raises
    ------
    ConfigError
    """
    cfg: dict[str, Any] = {}
    for p in paths:
        part = read(p)
        if not isinstance(part, dict):
            raise ConfigError(f"config file {os.fspath(p)!r} must hold a mapping, got {part!r}")
        cfg = merge(cfg, part)
    validate(cfg)
    return cfg


def validate(cfg: Mapping[str, Any]) -> None:
    """Check a configuration against the schema and the physical constraints.

    Raises
    ------
    ConfigError
        Naming the key and the value.
    """
    validator = jsonschema.Draft202012Validator(load_schema())
    errors = sorted(validator.iter_errors(cfg), key=lambda e: (len(e.path), list(map(str, e.path))))
    if errors:
        e = errors[0]
        if e.validator == "required":
            missing = e.message.split("'")[1] if "'" in e.message else e.message
            raise ConfigError(f"config key {_key([*e.path, missing])!r} is missing")
        if e.validator == "additionalProperties":
            raise ConfigError(f"config key {_key(e.path) or '<root>'!r}: {e.message}")
        raise ConfigError(
            f"config key {_key(e.path)!r}: value {e.instance!r} is invalid: {e.message}"
        )

    _check_finite(cfg, [])
    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    if not np.allclose(J, J.T):
        raise ConfigError(f"config key 'spacecraft.inertia': value {J.tolist()} is not symmetric")
    eig = np.linalg.eigvalsh(J)
    if eig.min() <= 0.0:
        raise ConfigError(
            f"config key 'spacecraft.inertia': value {J.tolist()} is not positive definite "
            f"(eigenvalues {np.round(eig, 3).tolist()} kg·m²)"
        )
    # Triangle inequality of principal moments: a physical body cannot violate it.
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
        raise ConfigError(
            f"config key 'spacecraft.inertia': principal moments {np.round(eig, 3).tolist()} "
            "violate the triangle inequality (no physical body has them)"
        )
    flex = cfg["spacecraft"]["flexible"]
    if flex["enabled"] and flex["modes"]:
        delta = np.array([m["coupling"] for m in flex["modes"]], dtype=float).T
        if np.linalg.eigvalsh(J - delta @ delta.T).min() <= 0.0:
            raise ConfigError(
                "config key 'spacecraft.flexible.modes': the couplings exceed the inertia "
                "(J − ΔΔᵀ is not positive definite)"
            )
    for i, u in enumerate(cfg["spacecraft"]["thrusters"]["units"]):
        if np.linalg.norm(u["direction"]) == 0.0:
            raise ConfigError(
                f"config key 'spacecraft.thrusters.units.{i}.direction': "
                f"value {u['direction']} is zero"
            )
    th = cfg["spacecraft"]["thrusters"]
    units = th["units"]
    dirs = np.array([u["direction"] for u in units], dtype=float)
    try:
        allocation_table(
            torque_per_newton(
                np.array([u["position"] for u in units], dtype=float),
                dirs / np.linalg.norm(dirs, axis=1, keepdims=True),
                np.asarray(cfg["spacecraft"]["center_of_mass"], dtype=float),
            ),
            float(th["force_n"]),
        )
    except ValueError as exc:
        raise ConfigError(f"config key 'spacecraft.thrusters.units': {exc}") from exc
    ts, n = float(cfg["ts"]), int(cfg["n_samples"])
    horizon = ts * n
    for name in cfg["campaign"]["faults"]:
        try:
            Fault(name, 0.0)
        except FaultError as exc:
            raise ConfigError(f"config key 'campaign.faults': {exc}") from exc
    for t in cfg["campaign"]["fault_times"]:
        try:
            Fault(cfg["campaign"]["faults"][0], float(t)).check_horizon(ts, n)
        except FaultError as exc:
            raise ConfigError(
                f"config key 'campaign.fault_times': value {t} is past the horizon {horizon:g} s "
                f"(n_samples × ts)"
            ) from exc
    _check_ident(cfg["ident"])
    _check_design(cfg)
    for name, sc in cfg["scenarios"].items():
        b0, b1 = sc["burn"]
        if b1 < b0:
            raise ConfigError(
                f"config key 'scenarios.{name}.burn': value {sc['burn']} ends before it starts"
            )


def _check_ident(ident: Mapping[str, Any]) -> None:
    from mexfdi import telemetry

    lo, hi = ident["orders"]
    if lo > hi:
        raise ConfigError(f"config key 'ident.orders': value {[lo, hi]} is not [min, max]")
    names = [m["name"] for m in ident["models"]]
    for i, m in enumerate(ident["models"]):
        if names.count(m["name"]) > 1:
            raise ConfigError(f"config key 'ident.models.{i}.name': value {m['name']!r} repeats")
        for key in ("inputs", "outputs", "exclude"):
            for sig in m.get(key, []):
                if sig not in telemetry.GROUPS and sig not in telemetry.COLUMNS:
                    raise ConfigError(
                        f"config key 'ident.models.{i}.{key}': value {sig!r} is neither a "
                        f"telemetry group ({', '.join(telemetry.GROUPS)}) nor a column"
                    )


def _check_design(cfg: Mapping[str, Any]) -> None:
    from mexfdi import telemetry

    models = {m["name"] for m in cfg["ident"]["models"]}
    names = [d["name"] for d in cfg["design"]["detectors"]]
    for i, d in enumerate(cfg["design"]["detectors"]):
        if names.count(d["name"]) > 1:
            raise ConfigError(
                f"config key 'design.detectors.{i}.name': value {d['name']!r} repeats"
            )
        if d["model"] not in models:
            raise ConfigError(
                f"config key 'design.detectors.{i}.model': value {d['model']!r} is not a model "
                f"set of ident.models ({', '.join(sorted(models))})"
            )
        for f in d["faults"]:
            try:
                Fault(f, 0.0)
            except FaultError as exc:
                raise ConfigError(f"config key 'design.detectors.{i}.faults': {exc}") from exc
        for j, pair in enumerate(d.get("redundancy", [])):
            for col in pair:
                if col not in telemetry.COLUMNS:
                    raise ConfigError(
                        f"config key 'design.detectors.{i}.redundancy.{j}': value {col!r} is "
                        "not a telemetry column"
                    )
            if pair[0] == pair[1]:
                raise ConfigError(
                    f"config key 'design.detectors.{i}.redundancy.{j}': value {pair} pairs a "
                    "channel with itself"
                )
    for name in cfg["tuning"]["matched"].get("detectors", {}):
        if name not in names:
            raise ConfigError(
                f"config key 'tuning.matched.detectors.{name}': no detector of that name in "
                f"design.detectors ({', '.join(names)})"
            )
    t = float(cfg["design"]["onset_s"])
    if round(t / float(cfg["ts"])) >= int(cfg["n_samples"]):
        raise ConfigError(f"config key 'design.onset_s': value {t} is past the horizon")


def _check_finite(node: Any, path: list[Any]) -> None:
    # YAML's .nan/.inf are numbers to the schema; no key of the study accepts them.
    if isinstance(node, Mapping):
        for k, v in node.items():
            _check_finite(v, [*path, k])
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, [*path, i])
    elif isinstance(node, float) and not np.isfinite(node):
        raise ConfigError(f"config key {_key(path)!r}: value {node!r} is not a finite number")


def config_hash(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON form of a config (first 16 hex digits)."""
    return hashlib.sha256(canonical(cfg).encode()).hexdigest()[:16]


def canonical(cfg: Mapping[str, Any]) -> str:
    """Canonical JSON (sorted keys): equal configs give equal text."""
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"))


def write_resolved(cfg: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Validate and write the merged config as JSON, atomically."""
    validate(cfg)
    write_text(path, json.dumps(cfg, indent=1, sort_keys=True))
