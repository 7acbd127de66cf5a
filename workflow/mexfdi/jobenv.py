"""The process environment of every pipeline job: the numerics every job computes with, and
the C library's memory thresholds (``workflow/rules/common.smk`` exports it before each job's
command; ``python -m mexfdi`` applies the numerics itself; the benchmarks give it to the
processes they time). This module imports no numpy: its settings must be in place before the
libraries they steer are loaded.

Numerics. The same config gives the same bits on any x86-64 machine with AVX2 only if every
library that picks a code path by the host's CPU is told which one to take:

- ``OPENBLAS_CORETYPE``: the OpenBLAS kernels of numpy's and scipy's wheels (built with
  ``DYNAMIC_ARCH``). Kernels sum in other orders (SkylakeX's AVX-512 against Haswell's AVX2),
  so the identified models, the residuals and the tables move with the host's pick. Haswell's
  run on every AVX2 + FMA CPU.
- ``NPY_DISABLE_CPU_FEATURES``: numpy's runtime dispatch of its loops (``exp``, ``log``,
  ``sin``, sorts, ...) beyond ``X86_V3``, so an AVX-512 host takes the AVX2 paths too.
- ``NUMBA_CPU_NAME``: the compiled kernels are generated for a generic x86-64, not the host,
  so no host picks other instructions (and the on-disk cache is the same everywhere).
- One BLAS and OpenMP thread (what Snakemake sets for a rule's one thread), so no job's
  products are split across threads.

On aarch64 the same settings take OpenBLAS's generic ARMv8 kernels and numba's generic
target: bits that agree between aarch64 machines, not with x86-64's. On a CPU without AVX2
and FMA the numerics are left to the host (:func:`numerics` returns the thread counts only)
and ``provenance.json`` says so. ``MEXFDI_NUMERICS=host`` leaves every choice to the host, to
measure what the settings cost or change.

Memory. glibc serves an allocation above its mmap threshold (dynamic, at most 32 MiB) with
fresh pages from the kernel and unmaps them when it is freed; a job rebuilds arrays of tens
to hundreds of MB for every batch of runs, so it would take a page fault per 4 kB of each of
them again for every batch. With both thresholds at 1 GiB the heap keeps freed memory and
reuses it (``mallopt(3)``, ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD``; other C libraries
ignore the variables). The thresholds move memory, not numbers.
"""

from __future__ import annotations

import os
import platform
import shlex
from collections.abc import Mapping

__all__ = [
    "ENVIRONMENT",
    "SWITCH",
    "THREAD_VARIABLES",
    "apply",
    "cpu_flags",
    "environment",
    "exports",
    "numerics",
    "threads",
]

#: glibc's memory thresholds: variable → value, both strings.
ENVIRONMENT = {
    "MALLOC_MMAP_THRESHOLD_": str(1 << 30),
    "MALLOC_TRIM_THRESHOLD_": str(1 << 30),
}

#: The variable that, set to ``host``, leaves every numerics choice to the host.
SWITCH = "MEXFDI_NUMERICS"

#: The thread-count variables Snakemake sets to a rule's threads for each of its jobs.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "GOTO_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                    "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

#: The pinned choices per architecture (``platform.machine()``), and the CPU flags each needs.
_PINNED = {
    "x86_64": ({"OPENBLAS_CORETYPE": "Haswell",
                "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                "NUMBA_CPU_NAME": "generic"}, ("avx2", "fma")),
    "aarch64": ({"OPENBLAS_CORETYPE": "ARMV8", "NUMBA_CPU_NAME": "generic"}, ()),
}
_MACHINE_ALIASES = {"AMD64": "x86_64", "arm64": "aarch64"}


def threads(n: int) -> dict[str, str]:
    """Every variable of ``THREAD_VARIABLES`` set to ``n`` threads (a job of a rule of
    ``threads: n``); they take effect only in a process that has not loaded its BLAS yet."""
    return dict.fromkeys(THREAD_VARIABLES, str(n))


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str]:
    """The instruction-set flags the kernel reports for the first CPU (empty where the file
    does not exist, as off Linux)."""
    try:
        with open(cpuinfo, encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("flags", "Features"):
                    return frozenset(value.split())
    except OSError:
        pass
    return frozenset()


def numerics(machine: str | None = None, flags: frozenset[str] | None = None,
             env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The numerics settings of a job on this host (module notes): variable → value.

    Parameters
    ----------
    machine : str, optional
        ``platform.machine()`` by default.
    flags : frozenset of str, optional
        The CPU's instruction-set flags, :func:`cpu_flags` by default.
    env : mapping, optional
        The environment whose ``MEXFDI_NUMERICS`` is read, ``os.environ`` by default.

    Returns
    -------
    dict
        One BLAS thread always; the pinned kernels and code paths where the architecture has
        them and the CPU supports them, unless ``MEXFDI_NUMERICS=host``.
    """
    env = os.environ if env is None else env
    out = threads(1)
    if env.get(SWITCH, "") == "host":
        return out
    machine = machine or platform.machine()
    pinned, needs = _PINNED.get(_MACHINE_ALIASES.get(machine, machine), ({}, ()))
    flags = cpu_flags() if flags is None else flags
    if needs and not set(needs) <= flags:
        return out
    return {**out, **pinned}


def environment() -> dict[str, str]:
    """Every variable a job runs with: the memory thresholds and :func:`numerics`."""
    return {**ENVIRONMENT, **numerics()}


def apply() -> dict[str, str]:
    """Set :func:`numerics` in this process's environment, where no numerical library is
    loaded yet (``python -m mexfdi`` does, first); returns what was set."""
    settings = numerics()
    os.environ.update(settings)
    return settings


def exports() -> str:
    """:func:`environment` as shell ``export`` statements, each followed by ``; ``."""
    return "".join(f"export {k}={shlex.quote(v)}; " for k, v in environment().items())
