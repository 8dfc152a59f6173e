"""Running topomap in a child Python process from the tests."""

from __future__ import annotations

import os
from pathlib import Path

import topomap


def child_env() -> dict[str, str]:
    """The environment of a child Python that imports this very topomap (headless plots)."""
    root = str(Path(topomap.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return {
        **os.environ,
        "MPLBACKEND": "Agg",
        "PYTHONPATH": root + (os.pathsep + path if path else ""),
    }
