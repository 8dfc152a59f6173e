"""Colour histograms: a view-invariant signature of *where* a frame is.

``colour-histogram``
    A joint HSV histogram of the whole image (12 hue x 4 saturation x 4 value bins by
    default), L1-normalised, compared by histogram intersection (the share of colour mass
    two frames have in common, in [0, 1]). It throws away where the colours are in the image,
    so two views of one room in opposite directions, which share its wall paint, floor and
    ceiling but hardly a local feature, score alike; two rooms of other materials do not.
    That is what the map's communities need (frames of one place together, whichever way the
    camera faced), while local-feature bags of words recognise *views*, which is what
    localization and place recognition need. Rooms dressed alike (offices of one kind) share
    a histogram; the temporal split and the odometry merge tell them apart.

Not in Balaska et al., whose communities come from the bag of words (the ``paper`` preset).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from topomap.errors import InputError
from topomap.features import COLOUR_BINS, hsv_histogram
from topomap.signatures.base import FrameData
from topomap.signatures.common import as_dense, image_rows, l1_similarity


def intersection_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(Na, Nb) histogram intersection sum_k min(a_k, b_k) of L1-normalised rows, in [0, 1].

    For rows that sum to 1, sum min(a, b) = 1 - 0.5 * sum |a - b|, so this is the shared L1
    kernel (:func:`topomap.signatures.common.l1_similarity`) rescaled.

    Examples
    --------
    >>> a = np.array([[0.5, 0.5, 0.0]]); b = np.array([[0.5, 0.0, 0.5], [0.5, 0.5, 0.0]])
    >>> intersection_similarity(a, b).round(3).tolist()
    [[0.5, 1.0]]
    """
    a, b = as_dense(a), as_dense(b)
    width = a.shape[1] if a.ndim == 2 else 0
    out = 1.0 + 0.5 * width * l1_similarity(a, b)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


class ColourHistogramSignature:
    """Joint HSV histograms compared by histogram intersection (see the module docstring).

    Parameters
    ----------
    hue_bins, saturation_bins, value_bins : int
        Bins of each channel (default 12, 4, 4: 192 bins).
    quiet : bool

    Examples
    --------
    >>> sig = ColourHistogramSignature(hue_bins=4, saturation_bins=2, value_bins=2)
    >>> sig.to_arrays()
    ({'hue_bins': 4, 'saturation_bins': 2, 'value_bins': 2}, {})
    """

    name: ClassVar[str] = "colour-histogram"
    needs: ClassVar[frozenset[str]] = frozenset()
    #: The similarity falls as the L1 distance of the rows grows (intersection = 1 - L1 / 2
    #: for rows summing to 1, window means included): the approximate kNN graph
    #: (:func:`topomap.similarity.approximate_knn_graph`) finds its candidates by L1.
    neighbour_metric: ClassVar[str] = "l1"

    def __init__(
        self, hue_bins: int = 12, saturation_bins: int = 4, value_bins: int = 4, quiet: bool = True
    ):
        self.bins = (int(hue_bins), int(saturation_bins), int(value_bins))
        if min(self.bins) < 1:
            raise InputError(None, f"colour-histogram bins must be >= 1, got {self.bins}")
        self.quiet = quiet

    def fit(self, data: FrameData) -> ColourHistogramSignature:
        return self  # nothing to learn

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, hue_bins * saturation_bins * value_bins) float32, rows summing to 1.

        Taken from the frames' features when they carry histograms of these bins (computed
        in the feature pass, so the images are not decoded twice), else from the images.
        """
        seq = data.sequence
        f = data.features
        if f is not None and f.histograms is not None and self.bins == COLOUR_BINS:
            if len(f.histograms) == len(seq):
                return np.asarray(f.histograms, dtype=np.float32)
        return image_rows(
            data,
            lambda image: hsv_histogram(image, self.bins),
            int(np.prod(self.bins)),
            desc="colour",
            quiet=self.quiet,
        )

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return intersection_similarity(a, b)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        h, s, v = self.bins
        return {"hue_bins": h, "saturation_bins": s, "value_bins": v}, {}

    @classmethod
    def from_arrays(
        cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> ColourHistogramSignature:
        return cls(int(meta["hue_bins"]), int(meta["saturation_bins"]), int(meta["value_bins"]))
