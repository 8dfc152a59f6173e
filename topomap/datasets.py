"""Where the shared real data sets live (``../shared/data`` or ``$TOPOMAP_DATA``)."""

from __future__ import annotations

import os
from pathlib import Path


def shared_data_dir() -> Path | None:
    """The real-data folder, or None when it is absent (fresh user machines).

    ``$TOPOMAP_DATA`` wins; otherwise ``../shared/data`` next to the project checkout,
    then next to the current directory.
    """
    env = os.environ.get("TOPOMAP_DATA")
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve().parent.parent
    candidates += [here.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c
    return None
