"""Looking at maps: the rerun viewer bridge (:mod:`topomap.viz.rerun`) and static figures
(:mod:`topomap.viz.plot`).

Only :mod:`topomap.viz.rerun` imports rerun, and nothing here imports it at package import, so
``import topomap.viz`` stays cheap and works where rerun is absent.
"""

from __future__ import annotations

from topomap.viz.colors import palette
from topomap.viz.tracks import LocalizationTrack, read_localization_csv

__all__ = ["LocalizationTrack", "palette", "read_localization_csv"]
