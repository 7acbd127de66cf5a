"""The study configuration: the resolved config round-trips, and the cross-key rules that a
schema cannot state stop at load with a :class:`ConfigError` naming the key and the value."""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from mexfdi import cli, config
from mexfdi.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
FILES = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")


@functools.cache
def _base() -> dict[str, Any]:
    return config.load(*FILES)


def cfg_with(mutate: Callable[[dict[str, Any]], Any]) -> dict[str, Any]:
    """A deep copy of config/test.yaml merged over config/config.yaml, edited by ``mutate``."""
    cfg = copy.deepcopy(_base())
    mutate(cfg)
    return cfg


def rejects(mutate: Callable[[dict[str, Any]], Any], *words: str) -> str:
    """Assert that validation of the mutated config raises a ConfigError naming ``words``."""
    with pytest.raises(ConfigError) as info:
        config.validate(cfg_with(mutate))
    msg = str(info.value)
    for w in words:
        assert w in msg, msg
    return msg


def test_the_shipped_configs_are_valid() -> None:
    config.load(FILES[0])
    config.load(*FILES)


# --------------------------------------------------------------------------------------------
# 1. results/config.json round-trips
# --------------------------------------------------------------------------------------------


def _tiny_floats(cfg: dict[str, Any]) -> None:
    cfg["sensors"]["disturbance_estimate"]["noise_nm"] = 0.00001
    cfg["sensors"]["gyro"]["scale_factor_ppm"] = 1e30
    cfg["uncertainty"]["products_nm2"] = 1e-300
    cfg["faults"]["gyro_drift_deg_s_per_s"] = -2.5e-7


def test_resolved_config_round_trips_exactly(tmp_path: Path) -> None:
    cfg = cfg_with(_tiny_floats)
    config.validate(cfg)
    path = tmp_path / "config.json"
    config.write_resolved(cfg, path)
    back = config.load(path)
    assert back == cfg
    assert config.config_hash(back) == config.config_hash(cfg)
    assert back["sensors"]["disturbance_estimate"]["noise_nm"] == 0.00001


def test_resolved_config_round_trips_through_the_cli(tmp_path: Path) -> None:
    cfg = cfg_with(_tiny_floats)
    src = tmp_path / "study.yaml"
    src.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "results" / "config.json"
    assert cli.main(["config", "--config", str(src), "--out", str(out)]) == 0
    assert config.load(out) == cfg
    # And a stage reading it accepts it (no "'1e-05' is not of type 'number'").
    assert cli.main(["config", "--config", str(out), "--out", str(tmp_path / "again.json")]) == 0
    assert (tmp_path / "again.json").read_text() == out.read_text()


def test_a_json_config_that_is_not_json_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "config.json"
    bad.write_text('{"ts": 0.1,')
    with pytest.raises(ConfigError, match=r"config\.json.*not valid JSON"):
        config.load(bad)
