"""Where the shared real data sets live (``../shared/data`` or ``$TOPOMAP_DATA``)."""

from __future__ import annotations

import os
from pathlib import Path


def shared_data_dir() -> Path | None:
    """The real-data folder, or None when it is absent (fresh user machines).

    ``$TOPOMAP_DATA`` wins; otherwise ``shared/data`` beside the project checkout, then
    beside the current directory or any of its parents (so notebooks run from
    ``notebooks/`` of a non-editable install find it too).
    """
    env = os.environ.get("TOPOMAP_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    here = Path(__file__).resolve().parent.parent
    cwd = Path.cwd().resolve()
    candidates = [here.parent / "shared" / "data"]
    candidates += [d.parent / "shared" / "data" for d in (cwd, *cwd.parents)]
    for c in candidates:
        if c.is_dir():
            return c
    return None
