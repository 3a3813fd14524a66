"""Shared test fixtures: random mass arrays and the path of the shared recordings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


def random_masses(rng: np.random.Generator, shape, n: int, *, sparsity: float = 0.5,
                  empty: bool = False) -> np.ndarray:
    """Random mass arrays (*shape, 2**n): Dirichlet weights with some focal sets zeroed."""
    size = 1 << n
    m = rng.dirichlet(np.ones(size), size=shape)
    m = np.where(rng.random(m.shape) < sparsity, 0.0, m)
    if not empty:
        m[..., 0] = 0.0
    m[..., -1] += 1e-3  # never all-zero
    return m / m.sum(axis=-1, keepdims=True)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared recordings not found at {SHARED_DATA}")
    return SHARED_DATA
