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


@pytest.fixture(scope="session")
def small_world(tmp_path_factory) -> Path:
    """A small synthetic traverse (cloudy, 600 frames of 160 x 120), rendered once per session."""
    from topomap.sim import simulate

    return simulate(
        tmp_path_factory.mktemp("world") / "w", frames=600, width=160, height=120, quiet=True
    )


@pytest.fixture(scope="session")
def small_map(small_world):
    """The map of :func:`small_world` (small vocabulary to stay fast)."""
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map

    return build_map(read_sequence(small_world), MapConfig(levels=3), quiet=True)
