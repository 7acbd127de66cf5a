"""The identification tests' shared generators (``tests/conftest.py``) checked themselves."""

from __future__ import annotations

import numpy as np


def test_random_system_is_stable_and_minimal(random_system) -> None:
    rng = np.random.default_rng(0)
    M = random_system(4, 2, 2, rng)
    assert np.max(np.abs(M.poles())) <= 0.9 + 1e-12
    assert np.max(np.abs(M.predictor_poles())) < 0.95
    obs = np.vstack([M.C @ np.linalg.matrix_power(M.A, k) for k in range(4)])
    ctr = np.hstack([np.linalg.matrix_power(M.A, k) @ M.B for k in range(4)])
    assert np.linalg.matrix_rank(obs) == 4
    assert np.linalg.matrix_rank(ctr) == 4


def test_innovation_data_matches_model_predictor(random_system, innovation_data) -> None:
    # The true predictor recovers the innovations exactly: a check of the generator.
    rng = np.random.default_rng(1)
    M = random_system(3, 1, 2, rng)
    u = rng.normal(size=(300, 1))
    e = rng.normal(size=(300, 2))
    y = innovation_data(M, u, e)
    np.testing.assert_allclose(y - M.predict(u, y, M.x0), e, atol=1e-10)
