"""The study a validated configuration describes, built once per job and passed down: the
plant, the scenarios and the figures every stage reads, instead of the config's dictionary
and a plant rebuilt at every use.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from mexfdi.spacecraft import Scenario, Spacecraft


@dataclass(frozen=True)
class Study:
    """A validated configuration and what it builds.

    Attributes
    ----------
    cfg : mapping
        The configuration (:func:`mexfdi.config.load`); its sections are read as they are.
    spacecraft : Spacecraft
        The plant, built once.
    seed : int
        The root seed of every random number.
    ts : float
        Sample time, s.
    n_samples : int
        Samples per run.
    config_hash : str
        :func:`mexfdi.config.config_hash` of ``cfg``.
    """

    cfg: Mapping[str, Any]
    spacecraft: Spacecraft
    seed: int
    ts: float
    n_samples: int
    config_hash: str
    _scenarios: dict[str, Scenario] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, cfg: Mapping[str, Any]) -> Study:
        """The study of a validated configuration."""
        return cls(cfg, Spacecraft.from_config(dict(cfg)), int(cfg["seed"]), float(cfg["ts"]),
                   int(cfg["n_samples"]), config_hash(cfg))

    def scenario(self, name: str, stream: str | None = None) -> Scenario:
        """Scenario ``name``, drawing its seeds from ``stream`` (default its name): a second
        held-out set reuses a scenario's settings under another stream key, so its runs
        share no random number with the first."""
        if name not in self._scenarios:
            self._scenarios[name] = Scenario.from_config(name, dict(self.cfg))
        s = self._scenarios[name]
        return replace(s, name=stream) if stream else s

    def telemetry_metadata(self, scenario: str) -> dict[str, str]:
        """What the telemetry of ``scenario`` says of itself: the metadata a stage checks the
        file it reads against (a swapped or stale file stops there)."""
        return {"scenario": scenario, "config_hash": self.config_hash}


def canonical(cfg: Mapping[str, Any]) -> str:
    """Canonical JSON (sorted keys): equal configs give equal text."""
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"))


def config_hash(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON form of a config (first 16 hex digits)."""
    return hashlib.sha256(canonical(cfg).encode()).hexdigest()[:16]
