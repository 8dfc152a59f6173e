"""Holistic thumbnail signature (SeqSLAM family, METHODS.md §10h).

Grey image downsampled to a small thumbnail (64 x 32 by default), patch-normalised (each
P x P patch to zero mean and unit variance, which removes local illumination changes),
compared by the sum of absolute differences. Needs no keypoints, so it works on images far
too small for local features.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.features import to_grey
from topomap.progress import progress
from topomap.signatures.base import SIGNATURES, FrameData


def patch_normalise(img: np.ndarray, patch: int) -> np.ndarray:
    """Each ``patch`` x ``patch`` block to zero mean, unit std (flat blocks -> 0).

    Examples
    --------
    >>> x = patch_normalise(np.arange(16, dtype=np.float32).reshape(4, 4), 2)
    >>> np.allclose(x.reshape(2, 2, 2, 2).transpose(0, 2, 1, 3).reshape(4, 4).mean(1), 0)
    True
    """
    h, w = img.shape
    if h % patch or w % patch:
        raise InputError(None, f"thumbnail {w}x{h} is not a multiple of the patch size {patch}")
    blocks = img.reshape(h // patch, patch, w // patch, patch).astype(np.float32)
    mean = blocks.mean(axis=(1, 3), keepdims=True)
    std = blocks.std(axis=(1, 3), keepdims=True)
    out = np.divide(blocks - mean, std, out=np.zeros_like(blocks), where=std > 1e-6)
    return out.reshape(h, w)


def thumbnail(image: np.ndarray, width: int = 64, height: int = 32, patch: int = 8) -> np.ndarray:
    """(height * width,) float32 patch-normalised grey thumbnail of ``image``."""
    grey = to_grey(image)
    small = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
    return patch_normalise(small.astype(np.float32), patch).ravel()


def sad_similarity(a: np.ndarray, b: np.ndarray, *, block: int = 512) -> np.ndarray:
    """(Na, Nb) negative mean absolute difference (higher = more similar), in row blocks.

    Examples
    --------
    >>> sad_similarity(np.array([[0.0, 1.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])).tolist()
    [[-0.0, -0.5]]
    """
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    if a.shape[1] != b.shape[1]:
        raise InputError(None, f"thumbnail sizes differ: {a.shape[1]} vs {b.shape[1]} pixels")
    out = np.empty((len(a), len(b)), dtype=np.float32)
    # chunk over the pairs so the (block, Nb, W) temporary stays ~100 MB at most
    step = max(1, min(block, int(2.5e7 // max(1, len(b) * a.shape[1]))))
    for s in range(0, len(a), step):
        out[s : s + step] = -np.abs(a[s : s + step, None, :] - b[None, :, :]).mean(axis=2)
    return out


@SIGNATURES.register("thumbnail")
class ThumbnailSignature:
    """Patch-normalised grey thumbnails compared by SAD.

    Parameters
    ----------
    width, height : int
        Thumbnail size (SeqSLAM: 64 x 32).
    patch : int
        Patch-normalisation block size in thumbnail pixels.
    quiet : bool
    """

    name: ClassVar[str] = "thumbnail"
    needs: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, width: int = 64, height: int = 32, patch: int = 8, quiet: bool = True):
        self.width = width
        self.height = height
        self.patch = patch
        self.quiet = quiet

    def fit(self, data: FrameData) -> ThumbnailSignature:
        return self  # nothing to learn

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, height * width) float32."""
        seq = data.sequence
        rows = [
            thumbnail(seq.image(i), self.width, self.height, self.patch)
            for i in progress(range(len(seq)), desc="thumbnails", total=len(seq), quiet=self.quiet)
        ]
        return np.array(rows, dtype=np.float32).reshape(len(seq), self.width * self.height)

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return sad_similarity(a, b)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"width": self.width, "height": self.height, "patch": self.patch}, {}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> ThumbnailSignature:
        return cls(int(meta["width"]), int(meta["height"]), int(meta["patch"]))
