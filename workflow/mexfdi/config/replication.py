"""The replication of a study: the whole pipeline again at other root seeds.

``replication.seeds`` replicas of the study, each the same config at a root seed of its own,
drawn from the study's root seed on a stream of their own, so that one root seed still drives
every number. Each replica builds its data, models, detectors, thresholds and campaign in
``results/replication/seed{seed}/results/``, one job per stage as the study does
(``workflow/rules/replication.smk``), without the lecture's tables and without replicas of
its own. Every replica's detectors are then judged on ``replication.unseen_runs`` fault-free
plants of a stream no replica draws: :data:`UNSEEN_STREAM` under the study's own root seed.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from mexfdi.spacecraft.scenario import run_seed

#: Seed stream of the plants every replica's detectors are judged on: no stage of any
#: replica, nor of the study itself, draws from it.
UNSEEN_STREAM = "replication-unseen"
#: Seed stream the replicas' root seeds are drawn from.
SEED_STREAM = "replication-seeds"
#: ``replication`` without the section (config/schema.yaml): an optional section keeps the
#: config, and so every file's config hash, as it was for a study that does not replicate.
DEFAULTS = {"seeds": 3, "unseen_runs": 2000}


def _spec(cfg: Mapping[str, Any]) -> dict[str, int]:
    return {**DEFAULTS, **cfg.get("replication", {})}


def seeds(cfg: Mapping[str, Any]) -> tuple[int, ...]:
    """The replicas' root seeds: ``replication.seeds`` of them (:data:`DEFAULTS`), drawn from
    the study's root seed, distinct from it and from each other."""
    n = int(_spec(cfg)["seeds"])
    root = int(cfg["seed"])
    out: list[int] = []
    k = 0
    while len(out) < n:
        s = int(run_seed(root, SEED_STREAM, k).generate_state(1)[0])
        k += 1
        if s != root and s not in out:
            out.append(s)
    return tuple(out)


def replica(cfg: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """The config of the replica at root seed ``seed``: ``cfg`` with that seed, no replicas
    and no lecture tables (the replication compares the headline tables)."""
    out = copy.deepcopy(dict(cfg))
    out["seed"] = int(seed)
    out["replication"] = {**out.get("replication", {}), "seeds": 0}
    out["tables"] = {**out.get("tables", {}), "lecture": False}
    return out


def unseen_chunks(cfg: Mapping[str, Any]) -> list[range]:
    """The unseen stream's runs dealt into jobs of ``campaign.shard_size ×
    campaign.shards_per_job`` runs, the size of a campaign job."""
    n = int(_spec(cfg)["unseen_runs"])
    c = cfg["campaign"]
    size = int(c["shard_size"]) * int(c["shards_per_job"])
    return [range(i, min(i + size, n)) for i in range(0, n, size)]
