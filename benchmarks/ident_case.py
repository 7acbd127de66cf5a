"""The identification benchmark case of issue 3 and its paired timing, shared by the ident
benchmark scripts.

Random stable innovation model of order 8 with 4 inputs and 3 outputs, white unit inputs,
innovation standard deviation 0.3, N = 10000 samples (seeded).
"""

from __future__ import annotations

import timeit
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import mexfdi.ident as mi
from mexfdi.ident.model import run_state_recursion


@dataclass(frozen=True)
class Case:
    true: mi.StateSpaceModel
    u: np.ndarray  # (N, m)
    y: np.ndarray  # (N, l)


def random_model(n: int, m: int, nl: int, rng: np.random.Generator) -> mi.StateSpaceModel:
    """Random innovation model with ρ(A) = 0.9 and ρ(A - HC) < 0.95."""
    while True:
        A = rng.normal(size=(n, n))
        A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
        B = rng.normal(size=(n, m))
        C = rng.normal(size=(nl, n))
        H = 0.3 * rng.normal(size=(n, nl))
        if np.max(np.abs(np.linalg.eigvals(A - H @ C))) < 0.95:
            return mi.StateSpaceModel(A, B, C, np.zeros((nl, m)), H, np.zeros(n))


def bench_case(n: int = 8, m: int = 4, nl: int = 3, N: int = 10000, seed: int = 2024) -> Case:
    rng = np.random.default_rng(seed)
    true = random_model(n, m, nl, rng)
    u = rng.normal(size=(N, m))
    e = 0.3 * rng.normal(size=(N, nl))
    X = run_state_recursion(true.A, u @ true.B.T + e @ true.H.T, np.zeros(n))
    return Case(true, u, X @ true.C.T + e)


def paired(one: Callable[[], object], many: Callable[[], object],
           repeat: int) -> tuple[float, float, float]:
    """Best times of ``one`` and ``many`` and the median of their ratio over ``repeat``
    back-to-back pairs: on a shared machine the load drifts between separate series, and
    the paired ratio is the stable figure."""
    pairs = [(min(timeit.repeat(one, number=1, repeat=2)),
              min(timeit.repeat(many, number=1, repeat=2))) for _ in range(repeat)]
    return (min(p[0] for p in pairs), min(p[1] for p in pairs),
            float(np.median([b / a for a, b in pairs])))
