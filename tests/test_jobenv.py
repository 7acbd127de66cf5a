"""The job environment: the shell statements of the workflow's prefix set exactly it."""

from __future__ import annotations

import subprocess

from mexfdi import jobenv


def test_exports_set_the_environment_in_a_shell() -> None:
    out = subprocess.run(["bash", "-c", jobenv.exports() + "env"], capture_output=True,
                         text=True, check=True, env={"PATH": "/usr/bin:/bin"}).stdout
    got = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    for k, v in jobenv.ENVIRONMENT.items():
        assert got[k] == v
