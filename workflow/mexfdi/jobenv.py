"""The process environment of every pipeline job (``workflow/rules/common.smk`` exports it
before each job's command; the benchmarks give it to the processes they time).

glibc serves an allocation above its mmap threshold (dynamic, at most 32 MiB) with fresh
pages from the kernel and unmaps them when it is freed. A job rebuilds arrays of tens to
hundreds of MB for every batch of runs (draws, telemetry, residuals, statistics), so with the
defaults it takes a page fault per 4 kB of each of them again for every batch: a campaign job
of three shards spent 3.4-4.4 s of its 20-24 s in the kernel, 430 000 faults, on the 2-core
machine of ``README.md``'s timings. With both thresholds at 1 GiB the heap keeps freed memory
and reuses it: 54 000 faults, 0.8 s, and the peak RSS about one batch's arrays higher (700 →
795 MB). The thresholds move memory, not numbers: every output is the same.

The variables are glibc's (``mallopt(3)``, ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD``);
other C libraries ignore them.

Snakemake itself sets a job's BLAS and OpenMP thread counts to its rule's threads (1: no rule
declares any). A process that stands in for a job, as the benchmarks' do, takes them from
:func:`threads`: with the libraries' default of one thread per core, a single-threaded job's
CPU time also counts the idle BLAS threads' spinning (``benchmarks/bench_campaign.py``'s
per-run CPU read 31 instead of 25 ms).
"""

from __future__ import annotations

import shlex

__all__ = ["ENVIRONMENT", "THREAD_VARIABLES", "exports", "threads"]

#: Variable → value, both strings.
ENVIRONMENT = {
    "MALLOC_MMAP_THRESHOLD_": str(1 << 30),
    "MALLOC_TRIM_THRESHOLD_": str(1 << 30),
}


#: The thread-count variables Snakemake sets to a rule's threads for each of its jobs.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "GOTO_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                    "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def threads(n: int) -> dict[str, str]:
    """Every variable of ``THREAD_VARIABLES`` set to ``n`` threads (a job of a rule of
    ``threads: n``); they take effect only in a process that has not loaded its BLAS yet."""
    return dict.fromkeys(THREAD_VARIABLES, str(n))


def exports() -> str:
    """``ENVIRONMENT`` as shell ``export`` statements, each followed by ``; ``."""
    return "".join(f"export {k}={shlex.quote(v)}; " for k, v in ENVIRONMENT.items())
