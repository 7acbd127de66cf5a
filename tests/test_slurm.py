"""The SLURM profile on a real SLURM: the test study through Snakemake's SLURM executor
(``workflow/profiles/slurm``, the cluster config's many small campaign jobs) on the one-node
cluster of ``.ci/slurm/start``, file for file against a local ``-c2`` run of the same config.

It checks that every job was submitted (``sacct`` lists it, with the ``mem_mb`` and
``runtime`` its rule declares), that a campaign job cancelled by SLURM while it runs is
resubmitted (the profile's ``retries``) and the study still completes with the local files,
and that a rerun then finds nothing to do.

Skipped, saying why, where no SLURM cluster answers (no client, no controller, no plugin);
with ``MEXFDI_REQUIRE_SLURM=1`` (``.ci/run`` sets it after starting the cluster) it fails
instead.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import script_module
import yaml

from mexfdi.files import checksums

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "workflow" / "profiles" / "slurm"
CONFIGS = (ROOT / "config" / "test.yaml", ROOT / "config" / "cluster.yaml")
pytestmark = [pytest.mark.slurm, pytest.mark.workflow]


def _names() -> tuple[str, str]:
    """The partition and the account the profile names."""
    res = yaml.safe_load((PROFILE / "config.yaml").read_text())["default-resources"]
    return str(res["slurm_partition"]), str(res["slurm_account"])


def _unavailable() -> str | None:
    """Why no SLURM cluster can run the test here, or None."""
    if importlib.util.find_spec("snakemake_executor_plugin_slurm") is None:
        return "snakemake-executor-plugin-slurm is not installed (the [test] extra has it)"
    if shutil.which("sbatch") is None:
        return ("no SLURM client (sbatch) on this machine: install slurm-wlm and run "
                ".ci/slurm/start as root for a one-node cluster")
    partition, _ = _names()
    try:
        proc = subprocess.run(["sinfo", "-h", "-p", partition, "-o", "%a"],
                              capture_output=True, text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return "no SLURM controller answers sinfo within 20 s: run .ci/slurm/start as root"
    if proc.returncode != 0 or "up" not in proc.stdout.split():
        said = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return f"no SLURM partition {partition!r} is up ({said}): run .ci/slurm/start as root"
    return None


@pytest.fixture(scope="module")
def cluster() -> None:
    reason = _unavailable()
    if reason is not None:
        if os.environ.get("MEXFDI_REQUIRE_SLURM") == "1":
            pytest.fail(f"MEXFDI_REQUIRE_SLURM=1, but {reason}")
        pytest.skip(reason)


resources = script_module.load("benchmarks/resources.py", "bench_resources")


def test_logged_jobs_reads_rules_resources_and_attempts() -> None:
    log = "\n".join([
        "rule dataset:", "    jobid: 3", "    benchmark: results/benchmarks/datasets/ident.tsv",
        "    wildcards: scenario=ident",
        "    resources: tmpdir=<TBD>, mem_mb=2000, mem=2 GB, runtime=10, cpus_per_task=1",
        "Job 3 has been submitted with SLURM jobid 41 (log: x).",
        "localrule all:", "    jobid: 0",
        "Job 3 has been submitted with SLURM jobid 47 (log: x).",
    ])
    jobs = resources.logged_jobs(log)
    assert [(j.jobid, j.rule, j.local, j.benchmark, j.slurm_ids) for j in jobs] == [
        ("3", "dataset", False, "results/benchmarks/datasets/ident.tsv", ("41", "47")),
        ("0", "all", True, None, ()),
    ]
    assert (jobs[0].resources["mem_mb"], jobs[0].resources["runtime"]) == ("2000", "10")


def _sacct(ids: list[str]) -> dict[str, dict[str, str]]:
    """sacct's record of the jobs ``ids`` (allocations only): by job id."""
    fields = ("JobID", "State", "ReqMem", "Timelimit", "Comment", "Partition", "Account")
    proc = subprocess.run(
        ["sacct", "-X", "-n", "-P", "-j", ",".join(ids), "-o", ",".join(fields)],
        capture_output=True, text=True, timeout=60, check=True)
    rows = [dict(zip(fields, line.split("|"), strict=True))
            for line in proc.stdout.splitlines() if line]
    return {r["JobID"]: r for r in rows}


def _minutes(limit: str) -> int:
    """sacct's Timelimit ([D-]HH:MM:SS) in minutes."""
    days, _, hms = limit.rpartition("-")
    h, m, s = (int(x) for x in hms.split(":"))
    return (int(days) if days else 0) * 1440 + h * 60 + m + (1 if s else 0)


def _cancel_a_running_campaign_job(work: Path, timeout: float) -> str:
    """Wait for a campaign job's command to run (its rule's log exists), cancel the job, and
    return its SLURM job id."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        proc = subprocess.run(["squeue", "-h", "-t", "RUNNING", "-o", "%i %k"],
                              capture_output=True, text=True, timeout=30)
        for line in proc.stdout.splitlines():
            jid, _, comment = line.partition(" ")
            # The comment is rule_campaign_<job>; the rule logs to logs/campaign/<job>.log.
            if comment.startswith("rule_campaign_") and (
                work / "results" / "logs" / "campaign" / f"{comment[14:]}.log"
            ).exists():
                subprocess.run(["scancel", jid], check=True, timeout=30)
                return jid
        time.sleep(0.2)
    raise AssertionError(f"no campaign job ran within {timeout} s")


@pytest.fixture(scope="module")
def slurm_study(
    cluster: None, tmp_path_factory: pytest.TempPathFactory,
    subprocess_env: dict[str, str], cluster_config_study: Path,
) -> dict[str, object]:
    """The test study under the cluster config, locally with -c2 and through SLURM with one
    campaign job cancelled while it ran; then the SLURM run again."""
    configs = [str(c) for c in CONFIGS]
    local = cluster_config_study

    work = tmp_path_factory.mktemp("slurm")
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(work),
        "--profile", str(PROFILE), "--configfile", *configs,
        # A real cluster's first status check waits 40 s; this one answers at once.
        "--slurm-init-seconds-before-status-checks", "1",
    ]
    log_path = work / "snakemake-slurm.log"
    with log_path.open("w") as log:
        run = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True,
                               env=subprocess_env, cwd=ROOT)
        try:
            cancelled = _cancel_a_running_campaign_job(work, timeout=420)
            code = run.wait(timeout=900)
        finally:
            if run.poll() is None:
                run.kill()
    rerun = subprocess.run(cmd, capture_output=True, text=True, env=subprocess_env, cwd=ROOT,
                           timeout=600)
    return {"local": local, "work": work, "code": code, "log": log_path.read_text(),
            "cancelled": cancelled, "rerun": rerun}


def test_slurm_run_gives_the_local_files(slurm_study: dict) -> None:
    assert slurm_study["code"] == 0, slurm_study["log"][-3000:]
    local = checksums.digest(slurm_study["local"] / "results")
    remote = checksums.digest(slurm_study["work"] / "results")
    assert len(local) > 100
    assert remote == local
    assert any(k.startswith("campaign/") for k in local)


def test_every_job_went_through_slurm_with_its_declared_resources(slurm_study: dict) -> None:
    logged = resources.logged_jobs(slurm_study["log"])
    # Only the target rule runs on the submitting host; everything else was a SLURM job.
    assert {j.rule for j in logged if j.local} <= {"all"}, logged
    jobs = {j.jobid: j for j in logged if not j.local}
    assert len(jobs) > 20
    assert {j.rule for j in jobs.values()} >= {"dataset", "model_sweep", "design", "tables"}
    assert sum(j.rule.startswith("campaign_") for j in jobs.values()) >= 4
    assert all(j.slurm_ids for j in jobs.values()), [j for j in jobs.values() if not j.slurm_ids]
    acct = _sacct([i for j in jobs.values() for i in j.slurm_ids])
    partition, account = _names()
    for job in jobs.values():
        for jid in job.slurm_ids:
            rec = acct[jid]
            assert rec["Comment"].startswith(f"rule_{job.rule}"), (job, rec)
            assert (rec["Partition"], rec["Account"]) == (partition, account), rec
            assert rec["ReqMem"] == f"{job.resources['mem_mb']}M", (job, rec)
            assert _minutes(rec["Timelimit"]) == int(job.resources["runtime"]), (job, rec)
        assert acct[job.slurm_ids[-1]]["State"] == "COMPLETED", (job, acct[job.slurm_ids[-1]])


def test_a_cancelled_job_is_resubmitted_and_a_rerun_has_nothing_to_do(
    slurm_study: dict,
) -> None:
    cancelled = slurm_study["cancelled"]
    job = next(j for j in resources.logged_jobs(slurm_study["log"]) if cancelled in j.slurm_ids)
    assert job.rule.startswith("campaign_")
    # Cancelled, reported, then submitted again (the profile's retries) and completed.
    assert job.slurm_ids[0] == cancelled and len(job.slurm_ids) == 2, job
    states = _sacct(list(job.slurm_ids))
    assert states[cancelled]["State"].startswith("CANCELLED"), states
    assert states[job.slurm_ids[1]]["State"] == "COMPLETED", states
    assert f"SLURM-job '{cancelled}' failed" in slurm_study["log"]
    rerun = slurm_study["rerun"]
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "Nothing to be done" in rerun.stdout + rerun.stderr
    assert not any(j.slurm_ids for j in resources.logged_jobs(rerun.stdout + rerun.stderr))


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("runuser") is None,
                    reason="needs root and runuser to try the script as another user")
def test_the_cluster_script_refuses_a_user_other_than_root_and_says_so() -> None:
    proc = subprocess.run(["runuser", "-u", "nobody", "--", "bash",
                           str(ROOT / ".ci" / "slurm" / "start")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc
    assert "must run as root" in proc.stderr
