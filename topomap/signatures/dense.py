"""Dense SIFT: descriptors on a regular grid instead of at detected keypoints.

Small, plain images (Corridor's 160 x 120 greyish walls) give a detector few and unstable
keypoints; a grid gives every image the same number of descriptors at the same places, so
two views of a place are described region by region. On Corridor, TF-IDF BoW goes from
R@1 0.20 (SIFT at detected keypoints) and 0.40 (ORB) to 0.82 with dense SIFT.

Registered as the detector ``dense-sift`` of :data:`topomap.features.DETECTORS` (so
``FeatureConfig("dense-sift", n)`` and every signature's ``detector=`` accept it). The grid
step is chosen so that about ``n_features`` points fit the image: step = √(H·W / f), with a
margin of half a step. The keypoint size is one step; SIFT's descriptor window is then about
six steps wide (4 x 4 cells of 3σ, σ = size / 2), so neighbouring descriptors overlap. On
Corridor, size = step gave R@1 0.82 at 13 ms per image; half a step 0.49, two steps 0.79 at
43 ms (the window grows with the square of the size).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from topomap.features import Detector, mask_at


class DenseSift:
    """SIFT descriptors on a grid of about ``n_features`` points.

    Examples
    --------
    >>> det = DenseSift(n_features=300)
    >>> img = np.random.default_rng(0).integers(0, 255, (120, 160), dtype=np.uint8)
    >>> kp, resp, size, desc = det.detect(img)
    >>> len(kp), desc.shape[1], float(size[0])  # a 20 x 15 grid, step 8
    (300, 128, 8.0)
    >>> len(det.detect(np.full((120, 160), 128, np.uint8))[0])  # flat: nothing to describe
    0
    >>> mask = np.zeros((120, 160), np.uint8); mask[:, 40:120] = 1  # the grid of the middle
    >>> kp = det.detect(img, mask=mask)[0]  # a 14 x 21 grid, step 5.7
    >>> len(kp), float(kp[:, 0].min()) >= 40, float(kp[:, 0].max()) < 120
    (294, True, True)
    """

    name = "dense-sift"
    binary = False
    descriptor_width = 128
    accepts_mask = True

    def __init__(self, n_features: int = 300) -> None:
        self.n_features = n_features
        self._engine: cv2.SIFT | None = None

    def grid(self, h: int, w: int) -> tuple[np.ndarray, float]:
        """(K, 2) float32 grid points (x, y) for an h x w image, and the step in pixels."""
        step = max(2.0, math.sqrt(h * w / max(1, self.n_features)))
        xs = np.arange(step / 2, w, step)
        ys = np.arange(step / 2, h, step)
        pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        return pts[: self.n_features].astype(np.float32), step

    def detect(
        self, grey: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The grid's descriptors; with a ``mask``, the grid of its non-zero pixels' box
        (about ``n_features`` points there), the points off the mask left out."""
        if self._engine is None:
            self._engine = cv2.SIFT.create()
        if mask is None:
            pts, step = self.grid(*grey.shape[:2])
        else:
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            if len(rows) == 0:
                pts, step = np.zeros((0, 2), np.float32), 2.0
            else:
                y0, x0 = int(rows[0]), int(cols[0])
                pts, step = self.grid(int(rows[-1]) + 1 - y0, int(cols[-1]) + 1 - x0)
                pts = pts + np.array([x0, y0], np.float32)
                pts = pts[mask_at(mask, pts) > 0]
        kps: Sequence[cv2.KeyPoint] = [cv2.KeyPoint(float(x), float(y), step) for x, y in pts]
        kps, desc = self._engine.compute(grey, kps)
        if desc is None or len(kps) == 0:
            return (
                np.zeros((0, 2), np.float32),
                np.zeros(0, np.float32),
                np.zeros(0, np.float32),
                np.zeros((0, 128), np.float32),
            )
        xy = np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2)
        size = np.array([k.size for k in kps], dtype=np.float32)
        desc = np.asarray(desc, np.float32)
        # a flat patch has an all-zero descriptor: it describes nothing, so it is no feature
        # (a blank image has none, as with a detector)
        keep = np.abs(desc).sum(axis=1) > 0
        # no detector response on a grid: every point is equally strong (order = grid order)
        return xy[keep], np.ones(int(keep.sum()), np.float32), size[keep], desc[keep]


def dense_sift(n_features: int = 300) -> Detector:
    """Dense SIFT on a grid of about ``n_features`` points (see :mod:`topomap.signatures.dense`).

    Examples
    --------
    >>> from topomap.features import FeatureConfig, make_detector
    >>> det = make_detector(FeatureConfig("dense-sift", 300))
    >>> det.name, det.binary, det.descriptor_width, det.grid(120, 160)[1]
    ('dense-sift', False, 128, 8.0)
    """
    return DenseSift(n_features)
