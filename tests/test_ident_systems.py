"""Shared fixtures for the identification tests: random systems and data generators.

The helpers live in a test module (the brief allows only ``tests/test_ident_*.py``); the
other ``test_ident_*`` modules import them by name, which works with pytest's default
``prepend`` import mode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mexfdi.ident import StateSpaceModel
from mexfdi.ident.model import run_state_recursion

DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "daisy"


def daisy(name: str) -> np.ndarray:
    """Load a DaISy record or skip the test with the reason."""
    path = DATA_DIR / f"{name}.dat"
    if not path.is_file():
        pytest.skip(f"DaISy file {name}.dat not found in ../shared/data/daisy (repo-relative)")
    return np.loadtxt(path)


def random_system(
    n: int, m: int, nl: int, rng: np.random.Generator, *, radius: float = 0.9,
    gain: float = 0.3, feedthrough: bool = False,
) -> StateSpaceModel:
    """Random minimal innovation model with ρ(A) <= radius and a stable predictor."""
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


def innovation_data(
    model: StateSpaceModel, u: np.ndarray, e: np.ndarray
) -> np.ndarray:
    """Output of the innovation model driven by ``u`` and innovations ``e``."""
    X = run_state_recursion(model.A, u @ model.B.T + e @ model.H.T, np.asarray(model.x0))
    return X @ model.C.T + u @ model.D.T + e


def markov_close(a: StateSpaceModel, b, k: int = 20) -> float:
    """Largest absolute difference of the first ``k`` Markov parameters, relative."""
    ma, mb = a.markov(k), b.markov(k)
    return float(np.max(np.abs(ma - mb)) / np.max(np.abs(ma)))


def poles_close(a, b) -> float:
    """Largest distance between matched pole sets (sorted matching is enough here)."""
    pa = np.sort_complex(np.asarray(a.poles()))
    pb = np.sort_complex(np.asarray(b.poles()))
    # Sorting complex numbers can pair poles badly when real parts tie; match greedily.
    pb = list(pb)
    worst = 0.0
    for p in pa:
        j = int(np.argmin([abs(p - q) for q in pb]))
        worst = max(worst, abs(p - pb.pop(j)))
    return worst


def test_random_system_is_stable_and_minimal() -> None:
    rng = np.random.default_rng(0)
    M = random_system(4, 2, 2, rng)
    assert np.max(np.abs(M.poles())) <= 0.9 + 1e-12
    assert np.max(np.abs(M.predictor_poles())) < 0.95
    obs = np.vstack([M.C @ np.linalg.matrix_power(M.A, k) for k in range(4)])
    ctr = np.hstack([np.linalg.matrix_power(M.A, k) @ M.B for k in range(4)])
    assert np.linalg.matrix_rank(obs) == 4
    assert np.linalg.matrix_rank(ctr) == 4


def test_innovation_data_matches_model_predictor() -> None:
    # The true predictor recovers the innovations exactly: a check of the generator.
    rng = np.random.default_rng(1)
    M = random_system(3, 1, 2, rng)
    u = rng.normal(size=(300, 1))
    e = rng.normal(size=(300, 2))
    y = innovation_data(M, u, e)
    np.testing.assert_allclose(y - M.predict(u, y), e, atol=1e-10)
