"""Other machines played on one: the test study under the choices another host's libraries
would make by themselves gives the same bits.

A host's CPU picks OpenBLAS's kernel, numpy's widest code paths and numba's target; the job
environment (``mexfdi.jobenv``) pins all three. Each variant here sets what another machine
would pick in the caller's environment and runs the whole test study; every reproducible file
(``mexfdi.files.checksums``) must equal the plainly run study's. The reference that the variants do
change the bits: the same variable with the pinning switched off changes the models.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from mexfdi import jobenv
from mexfdi.files import checksums

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.workflow

#: What an AVX-only machine's libraries would choose: OpenBLAS's Sandybridge kernels, numpy
#: without its X86_V3 (AVX2) paths, numba's code for that CPU.
OLDER = {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": "X86_V3",
         "NUMBA_CPU_NAME": "sandybridge"}


def _other_pick() -> dict[str, str]:
    """A kernel and target another AVX2 machine picks: AVX-512's where this host has it."""
    if "avx512f" in jobenv.cpu_flags():
        return {"OPENBLAS_CORETYPE": "SkylakeX", "NUMBA_CPU_NAME": "skylake-avx512"}
    return {"OPENBLAS_CORETYPE": "Zen", "NUMBA_CPU_NAME": "host"}


def _needs_avx2() -> None:
    if not {"avx", "avx2", "fma"} <= jobenv.cpu_flags():
        pytest.skip("the pinned kernels need an x86-64 CPU with AVX2 and FMA")


def _study(run_snakemake: Callable, work: Path, env: dict[str, str],
           *targets: str) -> dict[str, str]:
    proc = run_snakemake(work, *targets, "--configfile", str(ROOT / "config" / "test.yaml"),
                         env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return checksums.digest(work / "results")


def _differing(a: dict[str, str], b: dict[str, str]) -> list[str]:
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


@pytest.mark.parametrize("variant", ["older", "other"])
def test_the_study_is_the_same_bits_under_another_machines_choices(
    study: Path, tmp_path: Path, run_snakemake: Callable, variant: str
) -> None:
    _needs_avx2()
    env = OLDER if variant == "older" else _other_pick()
    ref = checksums.digest(study / "results")
    assert len(ref) > 100
    assert _differing(ref, _study(run_snakemake, tmp_path, env)) == []


def test_without_the_pinning_another_machines_choices_change_the_models(
    study: Path, tmp_path: Path, run_snakemake: Callable
) -> None:
    # Shows the variants above would see a difference: unpinned, the identification's BLAS
    # products take the other kernel's summation order.
    _needs_avx2()
    got = _study(run_snakemake, tmp_path, {**OLDER, jobenv.SWITCH: "host"}, "models")
    ref = checksums.digest(study / "results")
    assert any(k.startswith("models/") for k in _differing(ref, got))
    # The simulator needs no pinning: its telemetry is the same bits either way.
    assert all(got[k] == ref[k] for k in got if k.startswith("data/"))
