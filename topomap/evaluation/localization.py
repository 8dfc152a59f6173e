"""Localization accuracy against ground-truth places (Balaska et al. 2020 Table 3, METHODS.md §8).

A map region's place is the majority label of its frames (:func:`regions_to_places`); a query
frame is correct when it lands in a region of its true place (:func:`localization_accuracy`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from topomap.errors import InputError

__all__ = ["LocalizationScore", "localization_accuracy", "regions_to_places"]


@dataclass(frozen=True)
class LocalizationScore:
    """Localization accuracy against ground-truth place labels (METHODS.md §8).

    Attributes
    ----------
    per_place : dict str -> float
        % of the query frames of each true place assigned to a region of that place
        (places of the map without query frames are left out).
    overall : float
        % of all query frames assigned correctly (unknown counts as wrong).
    labels : tuple of str
        Row order of ``confusion`` (sorted true and map places).
    confusion : (P, P + 1) int64
        ``confusion[i, j]``: frames of place ``labels[i]`` assigned to a region of place
        ``labels[j]``; the last column counts unknown frames (and regions without a place).
    n_frames : int
    """

    per_place: dict[str, float]
    overall: float
    labels: tuple[str, ...]
    confusion: np.ndarray
    n_frames: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the confusion matrix as nested lists)."""
        return {
            "per_place": dict(self.per_place),
            "overall": self.overall,
            "labels": list(self.labels),
            "columns": [*self.labels, "unknown"],
            "confusion": self.confusion.tolist(),
            "n_frames": self.n_frames,
        }


def regions_to_places(frame_regions: np.ndarray, frame_labels: Any) -> dict[int, str]:
    """Place label of each map region: the majority label of its frames.

    Ties go to the alphabetically first label. Frames of region -1 are ignored.

    Parameters
    ----------
    frame_regions : (N,) int
        Region of every map frame.
    frame_labels : sequence of str, length N
        Ground-truth place of every map frame.

    Returns
    -------
    dict int -> str

    Examples
    --------
    >>> regions_to_places([0, 0, 0, 5, 5], ["hall", "hall", "lab", "lab", "kitchen"])
    {0: 'hall', 5: 'kitchen'}
    """
    regions = np.asarray(frame_regions)
    labels = [str(x) for x in frame_labels]
    if regions.shape != (len(labels),):
        raise InputError(None, f"{regions.shape} frame regions for {len(labels)} frame labels")
    counts: dict[int, dict[str, int]] = {}
    for r, lab in zip(regions.tolist(), labels, strict=True):
        if r < 0:
            continue
        c = counts.setdefault(int(r), {})
        c[lab] = c.get(lab, 0) + 1
    return {r: min(c, key=lambda lab: (-c[lab], lab)) for r, c in sorted(counts.items())}


def localization_accuracy(
    predicted_regions: np.ndarray, true_labels: Any, region_places: dict[int, str]
) -> LocalizationScore:
    """% of query frames localized in a region of their true place (Balaska Table 3).

    Parameters
    ----------
    predicted_regions : (Q,) int
        Region per query frame, -1 for unknown (always wrong).
    true_labels : sequence of str, length Q
        Ground-truth place of every query frame.
    region_places : dict int -> str
        Place of each map region (:func:`regions_to_places`).

    Returns
    -------
    LocalizationScore

    Examples
    --------
    >>> s = localization_accuracy([0, 0, 5, -1], ["hall", "lab", "lab", "lab"],
    ...                           {0: "hall", 5: "lab"})
    >>> s.per_place, s.overall
    ({'hall': 100.0, 'lab': 33.333333333333336}, 50.0)
    >>> s.confusion.tolist()  # rows hall, lab; columns hall, lab, unknown
    [[1, 0, 0], [1, 1, 1]]
    """
    pred = np.asarray(predicted_regions)
    truth = [str(x) for x in true_labels]
    if pred.shape != (len(truth),):
        raise InputError(None, f"{pred.shape} predictions for {len(truth)} true labels")
    if pred.size and pred.dtype.kind not in "iu":
        raise InputError(None, f"predicted regions must be integers, got {pred.dtype}")
    labels = tuple(sorted(set(truth) | set(region_places.values())))
    col = {lab: i for i, lab in enumerate(labels)}
    unknown = len(labels)
    confusion = np.zeros((len(labels), len(labels) + 1), np.int64)
    for p, t in zip(pred.tolist(), truth, strict=True):
        place = region_places.get(int(p))
        confusion[col[t], unknown if place is None else col[place]] += 1
    rows = confusion.sum(axis=1)
    per_place = {
        lab: float(100.0 * confusion[i, i] / rows[i]) for i, lab in enumerate(labels) if rows[i] > 0
    }
    n = len(truth)
    overall = 100.0 * np.trace(confusion[:, :unknown]) / n if n else 0.0
    return LocalizationScore(per_place, float(overall), labels, confusion, n)
