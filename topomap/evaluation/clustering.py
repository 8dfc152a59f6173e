"""Clustering quality of a map against ground-truth places (METHODS.md §9).

Balaska Table 2 reports, for each ground-truth place, the % of its frames that are not in
the map region holding most of them ("mis-clustered"). ARI and NMI (scikit-learn) complete
the picture: mis-clustered % alone rewards one giant region; ARI does not.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from dataclasses import asdict, dataclass

import numpy as np
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score

from topomap.errors import InputError


@dataclass(frozen=True)
class PlaceScore:
    """One ground-truth place: its frames, the region holding most of them, mis-clustered %."""

    place: str
    n_frames: int
    majority_region: int
    misclustered_pct: float


@dataclass(frozen=True)
class ClusteringReport:
    """Scores of a region labelling against place labels.

    Examples
    --------
    >>> r = clustering_report(np.array([0, 0, 0, 1, 1, 2]), ["a", "a", "b", "b", "b", "b"])
    >>> print(r.table())
    place  frames  region  mis-clustered %
    a           2       0              0.0
    b           4       1             50.0
    mean mis-clustered 25.0%  max 50.0%  ARI 0.037  NMI 0.386  regions 3  places 2
    """

    places: tuple[PlaceScore, ...]
    mean_misclustered_pct: float
    max_misclustered_pct: float
    ari: float
    nmi: float
    n_regions: int
    n_places: int

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        """A plain-text table, one row per place, then the summary."""
        w = max([5, *(len(p.place) for p in self.places)])
        lines = [f"{'place':<{w}}  frames  region  mis-clustered %"]
        for p in self.places:
            row = f"{p.place:<{w}}  {p.n_frames:>6}  {p.majority_region:>6}"
            lines.append(f"{row}  {p.misclustered_pct:>15.1f}")
        lines.append(
            f"mean mis-clustered {self.mean_misclustered_pct:.1f}%  "
            f"max {self.max_misclustered_pct:.1f}%  ARI {self.ari:.3f}  NMI {self.nmi:.3f}  "
            f"regions {self.n_regions}  places {self.n_places}"
        )
        return "\n".join(lines)


def clustering_report(regions: np.ndarray, labels: Seq[str] | np.ndarray) -> ClusteringReport:
    """Score ``regions`` (N,) int against ground-truth ``labels`` (N,) str.

    Examples
    --------
    >>> r = clustering_report(np.array([0, 0, 0, 1, 1, 2]), ["a", "a", "b", "b", "b", "b"])
    >>> [(p.place, p.majority_region, round(p.misclustered_pct, 1)) for p in r.places]
    [('a', 0, 0.0), ('b', 1, 50.0)]
    """
    regions = np.asarray(regions)
    labels = np.asarray(labels, dtype=str)
    if regions.ndim != 1 or regions.shape != labels.shape:
        raise InputError(
            None, f"{len(regions)} region labels for {len(labels)} ground-truth labels"
        )
    if regions.size == 0:
        raise InputError(None, "nothing to evaluate: no frames")
    places = []
    for place in sorted(set(labels.tolist())):
        mine = regions[labels == place]
        ids, counts = np.unique(mine, return_counts=True)
        best = int(np.argmax(counts))  # np.unique sorts ids: ties go to the lowest id
        places.append(
            PlaceScore(
                place=place,
                n_frames=int(mine.size),
                majority_region=int(ids[best]),
                misclustered_pct=float(100.0 * (1.0 - counts[best] / mine.size)),
            )
        )
    mis = np.array([p.misclustered_pct for p in places])
    return ClusteringReport(
        places=tuple(places),
        mean_misclustered_pct=float(mis.mean()),
        max_misclustered_pct=float(mis.max()),
        ari=float(adjusted_rand_score(labels, regions)),
        nmi=float(normalized_mutual_info_score(labels, regions)),
        n_regions=int(np.unique(regions).size),
        n_places=len(places),
    )
