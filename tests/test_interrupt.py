"""End to end: a campaign job interrupted mid-way through Snakemake (SIGKILL or SIGINT of its
whole process group) and rerun with the README's commands ("After an interrupt") takes the
batches it had finished from its resume folder and gives an uninterrupted run's files.

The study is config/test.yaml with a campaign of one job of many one-run batches, so that the
job is still running when its first batch is saved. Any config override rewrites
results/config.json, which every stage reads, so the session's ``study`` cannot be reused:
this module runs the stages before the campaign once, and every test works on a copy.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from mexfdi import config
from mexfdi.campaign.resume import inputs_key
from mexfdi.campaign.shards import Job, jobs

ROOT = Path(__file__).resolve().parents[1]
TEST_CONFIG = str(ROOT / "config" / "test.yaml")
#: Runs of a cell, judged one at a time in one job of a shard per cell: 40 batches, about
#: 0.1 s each on a 2-core machine after the job's start-up of a few seconds.
RUNS = 40
#: Seconds to wait for a job's first saved batch, or for Snakemake to end after a signal.
TIMEOUT = 180


@pytest.fixture(scope="module")
def before_campaign(tmp_path_factory: pytest.TempPathFactory,
                    run_snakemake: Callable) -> tuple[Path, list[str], str]:
    """A workdir holding every result of the study but the campaign's and the tables, the
    ``--configfile`` arguments of its study, and the digest of the library's source it was
    computed with (:func:`_library`)."""
    code = _library()
    work = tmp_path_factory.mktemp("before_campaign")
    campaign = {"runs": RUNS, "shard_size": RUNS, "batch_runs": 1}
    if "fault_free_runs" in config.load(ROOT / "config" / "config.yaml")["campaign"]:
        campaign["fault_free_runs"] = RUNS  # the fault-free cell's own runs, >= campaign.runs
    override = tmp_path_factory.mktemp("config") / "interrupt.yaml"
    override.write_text(yaml.safe_dump({"campaign": campaign}))
    args = ["--configfile", TEST_CONFIG, str(override)]
    cfg = config.load(ROOT / "config" / "config.yaml", TEST_CONFIG, override)
    assert [len(j.shards) for j in jobs(cfg)] == [5]  # one job, a shard per cell
    proc = run_snakemake(work, *args, "--omit-from", f"campaign_{jobs(cfg)[0].id}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not (work / "results" / "campaign").exists()
    return work, args, code


def _library() -> str:
    """The digest of the library's source, a part of every batch store's key."""
    return inputs_key([], [])


@pytest.fixture(scope="module")
def uninterrupted(before_campaign: tuple[Path, list[str], str],
                  tmp_path_factory: pytest.TempPathFactory,
                  run_snakemake: Callable) -> tuple[Path, Path]:
    """The same study run to its end without an interrupt, and the checksum manifest of its
    results (``python -m mexfdi checksums --write``)."""
    base, args, _ = before_campaign
    work = tmp_path_factory.mktemp("uninterrupted") / "work"
    shutil.copytree(base, work, symlinks=True)
    proc = run_snakemake(work, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    manifest = work.parent / "uninterrupted.sha256"
    _mexfdi("checksums", "--results", str(work / "results"), "--manifest", str(manifest),
            "--write")
    listed = manifest.read_text()
    assert "  campaign/" in listed and "  tables/" in listed
    return work, manifest


def _mexfdi(*args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "mexfdi", *args], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _saved_batches(resume: Path, job: Job) -> dict[tuple[str, str, str, int], float]:
    """The process time of every row of the batches of ``job`` whose every shard is saved in
    its resume folder (:class:`mexfdi.campaign.resume.BatchStore`: ``<key>/<shard>_<first
    run>-<last run>.parquet`` for each shard of the batch's runs; a batch saved in part is
    judged again), by (shard, detector, setting, run)."""
    files: dict[str, set[str]] = {}
    for p in resume.glob("*/*.parquet"):
        if not p.name.startswith("."):  # a writer's temporary (mexfdi.fileio.temp_name)
            shard, runs = p.stem.rsplit("_", 1)
            files.setdefault(runs, set()).add(shard)
    out = {}
    for runs, have in files.items():
        first = int(runs.split("-")[0])
        if have == {s.id for s in job.shards if first in s.runs}:
            for shard in have:
                (p,) = resume.glob(f"*/{shard}_{runs}.parquet")
                for r in pq.read_table(p).to_pylist():
                    out[shard, r["detector"], r["setting"], r["run"]] = r["cpu_time_s"]
    return out


def _cpu_times(results: Path, shards: list[str]) -> dict[tuple[str, str, str, int], float]:
    """The process time of every outcome row of a job's timing files, keyed as
    :func:`_saved_batches`."""
    return {(shard, r["detector"], r["setting"], r["run"]): r["cpu_time_s"]
            for shard in shards
            for r in pq.read_table(results / "timing" / "campaign" / f"{shard}.parquet")
            .to_pylist()}


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_an_interrupted_campaign_job_reruns_from_its_saved_batches(
    sig: signal.Signals, before_campaign: tuple[Path, list[str], str],
    uninterrupted: tuple[Path, Path], tmp_path: Path, run_snakemake: Callable,
    subprocess_env: dict[str, str],
) -> None:
    base, args, code = before_campaign
    work = tmp_path / "work"
    shutil.copytree(base, work, symlinks=True)
    results = work / "results"
    cfg = config.load(results / "config.json")
    (job,) = jobs(cfg)
    shards = [s.id for s in job.shards]
    resume = results / "campaign" / f".resume-{job.id}"

    # The run run_snakemake makes, as a process group of its own: Snakemake and its jobs.
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(work),
           "-c2", *args]
    killed = tmp_path / "killed.log"
    with open(killed, "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=subprocess_env,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + TIMEOUT
            while not _saved_batches(resume, job):
                assert proc.poll() is None, (
                    f"Snakemake ended before the job saved a batch: {killed.read_text()[-3000:]}")
                assert time.monotonic() < deadline, "no batch saved in time"
                time.sleep(0.02)
            os.killpg(proc.pid, sig)
            proc.wait(timeout=TIMEOUT)
        finally:
            # Whatever of the group is left (none should be) must not write into the rerun.
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode != 0, killed.read_text()[-3000:]
    # Killed mid-way: some batches saved, not every one, and none of the job's files written.
    saved = _saved_batches(resume, job)
    runs = {k[-1] for k in saved}
    assert 0 < len(runs) < cfg["campaign"]["runs"], sorted(runs)
    assert not list((results / "campaign").glob("*.parquet"))
    # SIGKILL leaves Snakemake's lock behind; SIGINT does not (the README's "after a SIGKILL").
    locks = list((work / ".snakemake" / "locks").glob("*"))
    assert bool(locks) == (sig == signal.SIGKILL), locks

    # The README's "After an interrupt": after a SIGKILL `snakemake --unlock` first, then the
    # same command again with --rerun-incomplete.
    if sig == signal.SIGKILL:
        proc = run_snakemake(work, "--unlock")
        assert proc.returncode == 0, proc.stderr[-3000:]
    proc = run_snakemake(work, *args, "--rerun-incomplete")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not resume.exists()
    if _library() != code:
        # Another code gives another store key (nothing saved is taken) and other files.
        pytest.skip("the library's source was edited while the test ran")

    # The saved batches were not judged again: their rows have the process times measured
    # before the kill (the job logs nothing of what it took from the store), which no other
    # run measures again.
    got = _cpu_times(results, shards)
    assert {k: got[k] for k in saved} == saved
    ref_work, manifest = uninterrupted
    ref = _cpu_times(ref_work / "results", shards)
    assert any(ref[k] != v for k, v in saved.items())
    # Every reproducible file (outcomes and tables included) is an uninterrupted run's.
    _mexfdi("checksums", "--results", str(results), "--manifest", str(manifest))
