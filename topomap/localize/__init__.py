"""Localize query frames in the regions of a map (Balaska et al. 2020 §3.2, METHODS.md §8).

- :mod:`topomap.localize.voting`: :class:`FeatureVotingLocalizer` (nearest map descriptor
  votes) and :class:`RegionBowLocalizer` (nearest per-region word votes), array-level.
- :mod:`topomap.localize.maplocalizer`: :class:`MapLocalizer`, a saved map in
  localization-only mode (query images or sequences in, one :class:`Localization` each).
- :mod:`topomap.localize.results`: :class:`Localization`.

Scoring against ground truth lives in :mod:`topomap.evaluation.localization` (re-exported
here: :func:`regions_to_places`, :func:`localization_accuracy`, :class:`LocalizationScore`).
"""

from topomap.evaluation.localization import (
    LocalizationScore,
    localization_accuracy,
    regions_to_places,
)
from topomap.localize.maplocalizer import MapLocalizer, warn_size_mismatch
from topomap.localize.results import Localization
from topomap.localize.voting import FeatureVotingLocalizer, RegionBowLocalizer

__all__ = [
    "FeatureVotingLocalizer",
    "Localization",
    "LocalizationScore",
    "MapLocalizer",
    "RegionBowLocalizer",
    "localization_accuracy",
    "regions_to_places",
    "warn_size_mismatch",
]
