"""Shared fixtures: the real-data folder (skips when absent) and seeded generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from topomap.datasets import shared_data_dir


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip on machines without it."""
    d = shared_data_dir()
    if d is None:
        pytest.skip("real data (../shared/data or $TOPOMAP_DATA) is not on this machine")
    return d


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
