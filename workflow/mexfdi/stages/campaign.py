"""The campaign stage: one job's shards simulated and judged
(:func:`~mexfdi.campaign.shards.run_shards`),
their outcomes and timings written once every shard has run.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

from mexfdi.campaign.outcomes import write_outcomes, write_timing
from mexfdi.campaign.resume import BatchStore, inputs_key
from mexfdi.campaign.shards import find_shard, run_shards
from mexfdi.config import Study
from mexfdi.detection.detector import load_configured
from mexfdi.errors import ConfigError
from mexfdi.files.thresholds import read_thresholds

log = logging.getLogger(__name__)


def shard_stage(
    study: Study, shard_ids: Sequence[str], detectors: Sequence[str | os.PathLike[str]],
    thresholds: str | os.PathLike[str], outs: Sequence[str | os.PathLike[str]],
    timings: Sequence[str | os.PathLike[str]], resume: str | os.PathLike[str] | None = None,
) -> None:
    """The campaign stage of one job: each of the shards ``shard_ids`` judged by the
    detectors of files ``detectors`` (checked against the config) with every setting of
    ``thresholds``; its per-run outcomes written to the file of ``outs`` at the same place
    (:func:`write_outcomes`) and its times to that of ``timings`` (:func:`write_timing`),
    all of them once every shard has run. With a ``resume`` folder, each finished batch of
    runs is kept there until then, and a rerun of an interrupted job takes the batches it
    finished from there (:mod:`mexfdi.campaign.resume`).

    Raises
    ------
    ConfigError
        A shard not of the configured campaign, or not one outcome and one timing file per
        shard.
    """
    if not len(shard_ids) == len(outs) == len(timings):
        raise ConfigError(f"campaign-shard: {len(shard_ids)} shards for {len(outs)} outcome "
                          f"and {len(timings)} timing files (one of each per shard)")
    todo = [find_shard(study.cfg, s) for s in shard_ids]
    dets = [load_configured(study.cfg, p) for p in detectors]
    doc = read_thresholds(thresholds, {d.name: () for d in dets},
                          {d.name: d.bank.n_components for d in dets})
    store = None
    if resume is not None:
        banks = sorted({p for d in detectors for p in Path(d).parent.glob("*_bank.npz")})
        key = inputs_key([thresholds, *detectors, *banks], [study.config_hash, *shard_ids])
        store = BatchStore(resume, key)
    done = []
    for shard, (rows, wall) in zip(todo, run_shards(study, dets, doc, todo, store), strict=True):
        done.append((shard, rows, wall))
        log.info("shard %s: %d runs, %d outcome rows in %.2f s", shard.id, len(shard.runs),
                 len(rows), wall)
    # Written once every shard has run: a job that fails leaves none of its files.
    for (shard, rows, wall), out, timing in zip(done, outs, timings, strict=True):
        meta = {"shard": shard.id, "case": shard.case}
        write_outcomes(out, rows, meta)
        write_timing(timing, rows, {**meta, "wall_s": f"{wall:.6f}"})
    if store is not None:
        store.clear()
