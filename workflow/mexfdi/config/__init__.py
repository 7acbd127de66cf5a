"""Loading and validating the study configuration.

The schema (``config/schema.yaml``) fixes the shape and the ranges; :func:`validate` adds the
checks a schema cannot state, once, at load: a positive-definite inertia, a thruster layout that
can produce every torque, a sample time the attitude loop and the integrator can run at, fault
times inside the horizon and distinct at the precision of the shard ids, windows of at least
one sample, bounded grids, detectors that cover the campaign's faults, and the settings the
lecture's tables need (unless ``tables.lecture`` is false). Every error is a
:class:`ConfigError` whose message names the key and the offending value.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from mexfdi.config.costs import (
    DATASETS_MEM_MB,
    MS_PER_RUN,
    campaign_cpu_hours,
    campaign_estimate,
    campaign_runs,
    dataset_memory_mb,
)
from mexfdi.config.plant import check_simulation, fastest_mode_rad_s, loop_spectral_radius
from mexfdi.config.rules import _key, check, lecture_tables
from mexfdi.config.study import Study, canonical, config_hash
from mexfdi.errors import ConfigError
from mexfdi.fileio import write_text

__all__ = [
    "DATASETS_MEM_MB",
    "MS_PER_RUN",
    "SCHEMA_PATH",
    "ConfigError",
    "Study",
    "campaign_cpu_hours",
    "campaign_estimate",
    "campaign_runs",
    "canonical",
    "check",
    "check_simulation",
    "config_hash",
    "dataset_memory_mb",
    "fastest_mode_rad_s",
    "lecture_tables",
    "load",
    "loop_spectral_radius",
    "merge",
    "merged",
    "read",
    "stamp_path",
    "study",
    "validate",
    "validation_digest",
    "write_resolved",
]

if TYPE_CHECKING:
    import jsonschema

#: The schema shipped with the workflow.
SCHEMA_PATH = Path(__file__).resolve().parents[3] / "config" / "schema.yaml"


def load_schema(path: str | os.PathLike[str] = SCHEMA_PATH) -> dict[str, Any]:
    """The JSON schema of the configuration, as a dictionary."""
    with open(path) as f:
        return yaml.safe_load(f)


@functools.cache
def _validator(path: str) -> jsonschema.Draft202012Validator:
    # Parsing the schema's YAML dominates a validation: once per process. Imported here: a
    # stage reading a stamped resolved config (load) never validates it again.
    import jsonschema

    return jsonschema.Draft202012Validator(load_schema(path))


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of two configs, ``override`` winning (as Snakemake merges ``--configfile``)."""
    out = dict(base)
    for k, v in override.items():
        out[k] = (
            merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
        )
    return out


def read(path: str | os.PathLike[str]) -> Any:
    """The content of one config file: JSON for ``*.json`` and for ``-`` (standard input:
    the workflow passes its merged config so), YAML otherwise.

    JSON is parsed as JSON, never as YAML: PyYAML reads YAML 1.1, where the JSON number
    ``1e-05`` (no dot in the mantissa) is a string, so a YAML loader would not give back what
    :func:`write_resolved` wrote.

    Raises
    ------
    ConfigError
        Naming the file, when it cannot be read or parsed.
    """
    name = os.fspath(path)
    what = "the config on standard input" if name == "-" else f"config file {name!r}"
    try:
        if name == "-":
            return json.loads(sys.stdin.buffer.read().decode("utf-8"))
        with open(path, encoding="utf-8") as f:
            if Path(name).suffix.lower() == ".json":
                return json.load(f)
            return yaml.safe_load(f)
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} is not UTF-8 text: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{what} is not valid JSON: {exc}") from exc
    except (yaml.YAMLError, RecursionError) as exc:
        raise ConfigError(f"{what} is not valid YAML: {exc}") from exc


def load(*paths: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and merge YAML/JSON config files (later files override), then validate.

    Files ending in ``.json`` (the resolved ``results/config.json``) are read as JSON, the
    others as YAML (:func:`read`). A single file whose stamp (:func:`stamp_path`, written by
    :func:`write_resolved`) is the digest of its content under this validator and schema
    (:func:`validation_digest`) has been validated already and is not checked again: every
    stage of the workflow reads such a file. Any other content, an edit of the file included,
    is validated.

    Raises
    ------
    ConfigError
    """
    cfg = merged(*paths)
    if not (len(paths) == 1 and _stamped(paths[0], cfg)):
        validate(cfg)
    return cfg


def merged(*paths: str | os.PathLike[str]) -> dict[str, Any]:
    """Config files read and merged (later files override), not validated.

    Raises
    ------
    ConfigError
        A file that cannot be read or does not hold a mapping.
    """
    cfg: dict[str, Any] = {}
    for p in paths:
        part = read(p)
        if not isinstance(part, dict):
            raise ConfigError(f"config file {os.fspath(p)!r} must hold a mapping, got {part!r}")
        cfg = merge(cfg, part)
    return cfg


def study(*paths: str | os.PathLike[str]) -> Study:
    """The study of the config files ``paths`` (:func:`load`), built once for a job."""
    return Study.of(load(*paths))


def stamp_path(path: str | os.PathLike[str]) -> Path:
    """The validation stamp beside a resolved config: ``<path>.validated``."""
    p = Path(path)
    return p.with_name(p.name + ".validated")


def validation_digest(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of a config's canonical form together with the schema and the source of this
    package (the validator): a stamp of it vouches for this content under these checks only."""
    h = hashlib.sha256()
    sources = [Path(__file__).with_name(n).read_bytes()
               for n in ("__init__.py", "plant.py", "rules.py", "costs.py")]
    for part in (SCHEMA_PATH.read_bytes(), *sources, canonical(cfg).encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def _stamped(path: str | os.PathLike[str], cfg: Mapping[str, Any]) -> bool:
    try:
        text = stamp_path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return False
    return text.strip() == validation_digest(cfg)


def validate(cfg: Mapping[str, Any]) -> None:
    """Check a configuration against the schema and the physical constraints.

    Raises
    ------
    ConfigError
        Naming the key and the value.
    """
    validator = _validator(os.fspath(SCHEMA_PATH))
    errors = sorted(validator.iter_errors(cfg), key=lambda e: (len(e.path), list(map(str, e.path))))
    if errors:
        e = errors[0]
        if e.validator == "required":
            missing = e.message.split("'")[1] if "'" in e.message else e.message
            raise ConfigError(f"config key {_key([*e.path, missing])!r} is missing")
        if e.validator == "additionalProperties":
            raise ConfigError(f"config key {_key(e.path) or '<root>'!r}: {e.message}")
        hint = ""
        if e.validator == "type" and isinstance(e.instance, str) and _is_number(e.instance):
            hint = (f" (YAML 1.1 reads {e.instance} as a string: write it with a dot in the "
                    f"mantissa, e.g. {float(e.instance):.1e})")
        raise ConfigError(
            f"config key {_key(e.path)!r}: value {e.instance!r} is invalid: {e.message}{hint}"
        )

    check(cfg)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True




def write_resolved(cfg: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Validate and write the merged config as JSON, atomically, and its validation stamp
    beside it (:func:`stamp_path`), so that :func:`load` does not validate it again."""
    validate(cfg)
    write_text(path, json.dumps(cfg, indent=1, sort_keys=True, allow_nan=False))
    write_text(stamp_path(path), validation_digest(cfg) + "\n")
