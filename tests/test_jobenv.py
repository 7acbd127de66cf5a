"""The job environment: the shell statements of the workflow's prefix set exactly it, and the
thread variables are those Snakemake sets for a job."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from mexfdi import jobenv


def test_exports_set_the_environment_in_a_shell() -> None:
    out = subprocess.run(["bash", "-c", jobenv.exports() + "env"], capture_output=True,
                         text=True, check=True, env={"PATH": "/usr/bin:/bin"}).stdout
    got = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    want = jobenv.environment()
    assert set(jobenv.ENVIRONMENT) | set(jobenv.numerics()) == set(want)
    for k, v in want.items():
        assert got[k] == v


def test_threads_are_the_variables_snakemake_sets_for_a_job(tmp_path: Path) -> None:
    # The reference is Snakemake itself: the thread variables a rule of one thread's shell
    # job sees (stand-ins for jobs, as the benchmarks', take theirs from jobenv.threads).
    (tmp_path / "Snakefile").write_text('rule env:\n    output: "env.txt"\n'
                                        '    shell: "env > {output}"\n')
    clean = {k: v for k, v in os.environ.items() if not k.endswith("THREADS")}
    subprocess.run([sys.executable, "-m", "snakemake", "-c1", "--quiet", "all"],
                   cwd=tmp_path, check=True, capture_output=True, env=clean)
    lines = (tmp_path / "env.txt").read_text().splitlines()
    got = dict(line.split("=", 1) for line in lines if "=" in line)
    set_by_snakemake = {k: v for k, v in got.items() if k not in clean}
    threads = {k: v for k, v in set_by_snakemake.items() if "THREADS" in k}
    assert threads == jobenv.threads(1)
