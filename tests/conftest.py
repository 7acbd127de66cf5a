"""Shared fixtures: the Snakemake workflow on config/test.yaml, run once per session; the plain
innovation-form simulator the residual and isolation tests build their records with; the
identification tests' random systems and model distances."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mexfdi.ident import StateSpaceModel
from mexfdi.ident.model import run_state_recursion

ROOT = Path(__file__).resolve().parents[1]


def _subprocess_env() -> dict[str, str]:
    # The rules call `python -m mexfdi`: put this interpreter first on PATH.
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _snakemake(workdir: Path, *args: str,
               env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(workdir),
        "-c2", *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True,
                          env={**_subprocess_env(), **(env or {})}, timeout=600)


@pytest.fixture(scope="session")
def subprocess_env() -> dict[str, str]:
    """The environment for a subprocess of the project: this interpreter first on PATH."""
    return _subprocess_env()


@pytest.fixture(scope="session")
def run_snakemake() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``run_snakemake(workdir, *args, env=None)``: the workflow run in ``workdir`` with two
    cores, ``env`` added to the environment."""
    return _snakemake


def _run_study(tmp_path_factory: pytest.TempPathFactory, name: str, *configs: str) -> Path:
    """The workflow's default target (every stage) on ``configs`` of ``config/``, in a new
    scratch directory."""
    work = tmp_path_factory.mktemp(name)
    proc = _snakemake(work, "--configfile", *(str(ROOT / "config" / c) for c in configs))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return work


@pytest.fixture(scope="session")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A scratch directory holding every result of the test study (do not modify it)."""
    return _run_study(tmp_path_factory, "study", "test.yaml")


@pytest.fixture(scope="session")
def cluster_config_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test study under the SLURM profile's cluster config (``config/cluster.yaml``: other
    shards, one a job), run locally with two cores (do not modify it)."""
    return _run_study(tmp_path_factory, "cluster-config-study", "test.yaml", "cluster.yaml")


# ------------------------------------------------------------ residual generation (h14-residuals)


@pytest.fixture(scope="session")
def simulate_innovation():
    """A plain simulator of the innovation form, written independently of the library's
    compiled kernel: ``simulate(A, B, C, D, H, u, e, x0=None) -> (y, X)``.

    ``u`` is (runs, N, m), ``e`` (runs, N, l), ``x0`` (n,) or None for zeros; returns the
    outputs ``y`` (runs, N, l) and the states ``X`` (runs, N, n), runs vectorised.
    """

    def simulate(A, B, C, D, H, u, e, x0=None):
        runs, N, _ = u.shape
        n = A.shape[0]
        x = np.zeros((runs, n)) if x0 is None else np.broadcast_to(x0, (runs, n)).copy()
        X = np.empty((runs, N, n))
        for t in range(N):
            X[:, t] = x
            x = x @ A.T + u[:, t] @ B.T + e[:, t] @ H.T
        y = X @ C.T + u @ D.T + e
        return y, X

    return simulate


# ---------------------------------------------------------------- identification helpers
# Factory fixtures shared by the test_ident_* modules. Session scope: they are pure
# functions, and module-scoped fixtures of those modules build their cases with them.


@pytest.fixture(scope="session")
def random_system() -> Callable[..., StateSpaceModel]:
    """``random_system(n, m, l, rng, *, radius=0.9, gain=0.3, feedthrough=False)``: a random
    minimal innovation model with ρ(A) <= radius, a stable predictor and distinct poles."""

    def make(
        n: int, m: int, nl: int, rng: np.random.Generator, *, radius: float = 0.9,
        gain: float = 0.3, feedthrough: bool = False,
    ) -> StateSpaceModel:
        for _ in range(1000):
            # Poles spread in a disc: a mix of real and complex modes, none repeated.
            A = rng.normal(size=(n, n))
            A *= rng.uniform(0.5, 1.0) * radius / np.max(np.abs(np.linalg.eigvals(A)))
            B = rng.normal(size=(n, m))
            C = rng.normal(size=(nl, n))
            H = gain * rng.normal(size=(n, nl))
            D = rng.normal(size=(nl, m)) if feedthrough else np.zeros((nl, m))
            p = np.linalg.eigvals(A)
            gap = np.min(np.abs(p[:, None] - p[None, :]) + np.eye(n) * 10) if n > 1 else 1
            if np.max(np.abs(np.linalg.eigvals(A - H @ C))) < 0.95 and gap > 0.05:
                return StateSpaceModel(A, B, C, D, H, np.zeros(n))
        raise RuntimeError("no suitable random system")

    return make


@pytest.fixture(scope="session")
def innovation_data() -> Callable[[StateSpaceModel, np.ndarray, np.ndarray], np.ndarray]:
    """``innovation_data(model, u, e)``: output (N, l) of the innovation model driven by the
    inputs ``u`` (N, m) and the innovations ``e`` (N, l), from ``model.x0``."""

    def output(model: StateSpaceModel, u: np.ndarray, e: np.ndarray) -> np.ndarray:
        X = run_state_recursion(model.A, u @ model.B.T + e @ model.H.T, np.asarray(model.x0))
        return X @ model.C.T + u @ model.D.T + e

    return output


@pytest.fixture(scope="session")
def markov_close() -> Callable[..., float]:
    """``markov_close(a, b, k=20)``: largest absolute difference of the first ``k`` Markov
    parameters of two models, relative to the largest of ``a``'s."""

    def distance(a: Any, b: Any, k: int = 20) -> float:
        ma, mb = a.markov(k), b.markov(k)
        return float(np.max(np.abs(ma - mb)) / np.max(np.abs(ma)))

    return distance


@pytest.fixture(scope="session")
def poles_close() -> Callable[[Any, Any], float]:
    """``poles_close(a, b)``: largest distance between the poles of ``a`` and their nearest
    unmatched poles of ``b`` (anything with ``poles()``)."""

    def distance(a: Any, b: Any) -> float:
        pa = np.sort_complex(np.asarray(a.poles()))
        # Sorting complex numbers can pair poles badly when real parts tie; match greedily.
        pb = list(np.sort_complex(np.asarray(b.poles())))
        worst = 0.0
        for p in pa:
            j = int(np.argmin([abs(p - q) for q in pb]))
            worst = max(worst, abs(p - pb.pop(j)))
        return worst

    return distance
