"""Scores against ground truth: clustering of a map, localization of query frames.

- :mod:`topomap.evaluation.clustering`: mis-clustered % per place, ARI, NMI of a map's regions.
- :mod:`topomap.evaluation.localization`: % of query frames in a region of their place.
- :mod:`topomap.evaluation.retrieval`: Recall@K, precision-recall, AR@1 within d metres.
- :mod:`topomap.evaluation.transitions`: transition detection per frame, place confusion.
- :mod:`topomap.evaluation.simulated`: simulated Louvain output from place labels, and the
  post-Louvain stages in one call (benchmarks and tests of the merge on trajectories).
"""

from topomap.evaluation.clustering import ClusteringReport, PlaceScore, clustering_report
from topomap.evaluation.localization import (
    LocalizationScore,
    localization_accuracy,
    regions_to_places,
)

__all__ = [
    "ClusteringReport",
    "LocalizationScore",
    "PlaceScore",
    "clustering_report",
    "localization_accuracy",
    "regions_to_places",
]
