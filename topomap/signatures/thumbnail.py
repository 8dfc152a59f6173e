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
from topomap.io.checks import meta_int
from topomap.signatures.base import FrameData
from topomap.signatures.common import image_rows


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
    """(height * width,) float32 patch-normalised grey thumbnail of ``image``.

    Examples
    --------
    >>> img = np.random.default_rng(0).integers(0, 255, (120, 160, 3), np.uint8)
    >>> t = thumbnail(img, width=16, height=8, patch=8)
    >>> patches = t.reshape(8, 2, 8)  # rows, patch, columns within the patch
    >>> mean, std = patches.mean(axis=(0, 2)), patches.std(axis=(0, 2))
    >>> t.shape, bool(np.allclose(mean, 0, atol=1e-5)), std.round(4).tolist()
    ((128,), True, [1.0, 1.0])
    """
    grey = to_grey(image)
    small = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
    return patch_normalise(small.astype(np.float32), patch).ravel()


# Queries per cv2.batchDistance call (its K). batchDistance only returns the K nearest of each
# row, sorted, and its Python binding refuses K = 0 ("all, unsorted"); with K = the block size
# it returns every distance plus the permutation to undo. Its insertion sort is O(K^2) per row,
# so small blocks win: 8 measured fastest here (4 and 16 within ~10%, 64 ~50% slower).
_QUERY_BLOCK = 8


def power_of_two_grid(lo: float, hi: float) -> tuple[float, int]:
    """Finest power-of-two step ``h`` and integer origin ``o`` with ``rint(x / h) - o`` in
    0..255 for every ``x`` in [lo, hi]."""
    # a power of two makes x / h exact and puts the grid points on the lattice h * Z whatever
    # the origin, so a value always rounds to the same point whatever else is in the batch.
    # no step below (hi - lo) / 256 can fit 256 levels, so start there and coarsen until it
    # fits: the first fit is the finest. Any step >= (hi - lo) / 254 fits (at most
    # span / h + 1.5 levels), so the result is < 2 (hi - lo) / 254 = (hi - lo) / 127.
    k = int(np.ceil(np.log2((hi - lo) / 256.0))) if hi > lo else 0
    while True:
        h = float(np.ldexp(1.0, k))
        o = int(np.floor(lo / h))
        if np.rint(hi / h) - o <= 255:
            return h, o
        k += 1


def _quantise(x: np.ndarray, h: float, o: int, block: int) -> np.ndarray:
    """uint8 ``rint(x / h) - o``, ``block`` rows at a time to bound the float64 temporary."""
    q = np.empty(x.shape, dtype=np.uint8)
    for s in range(0, len(x), block):
        # float64: x / h and the subtraction of the integer origin are then exact, so each
        # value lands on its nearest grid point (error <= h / 2)
        v = x[s : s + block].astype(np.float64)
        v /= h
        np.rint(v, out=v)
        v -= o
        q[s : s + block] = v
    return q


def sad_similarity(a: np.ndarray, b: np.ndarray, *, block: int = 1024) -> np.ndarray:
    """(Na, Nb) float32 negative mean absolute difference (higher = more similar), rows = ``a``.

    The values are rounded to a shared grid of 256 levels and the sums of absolute differences
    of the uint8 codes are taken exactly by OpenCV's SIMD ``cv2.batchDistance``: 4000 x 4000
    thumbnails of 2048 values take ~1.5 s of CPU, against ~20 s for SciPy's float ``cdist``
    and ~250 s for float NumPy (``benchmarks/bench_thumbnail_sad.py``). The grid step ``h`` is
    the finest power of two that spans ``[min, max]`` of ``a`` and ``b`` together in 256
    levels, so:

    * **Error bound**: every entry is within ``h`` of the exact float ``-mean |a - b|``
      (each value moves by at most ``h / 2``), and ``h < (max - min) / 127``; for
      patch-normalised thumbnails (patch 8, so ``|x| <= sqrt(63)``) ``h <= 1 / 16``. The
      rounding errors of 2048 pixels mostly cancel, so the actual error is far smaller: on
      real 64 x 32 thumbnails (h = 1/16) mean 5e-4 and max 3e-3, i.e. 0.07% and 0.4% of a
      typical entry (~0.75), and the best match per query was unchanged.
    * Inputs already on a power-of-two grid spanning at most 256 levels (integer pixels
      0..255, halves, ...) give the exact result.

    Parameters
    ----------
    a, b : (Na, W), (Nb, W) array_like
        Float thumbnails (e.g. from :func:`thumbnail`); must be finite.
    block : int
        Rows of the longer operand per OpenCV call and per quantisation step: bounds the
        temporaries to about ``block * W * 8`` bytes (besides the uint8 copies of ``a`` and
        ``b``, a quarter of their float32 size, and the output).

    Returns
    -------
    (Na, Nb) float32

    Raises
    ------
    InputError
        If ``a`` and ``b`` are not 2-D with the same positive width, or hold NaN or inf.

    Examples
    --------
    >>> sad_similarity(np.array([[0.0, 1.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])).tolist()
    [[-0.0, -0.5]]
    >>> rng = np.random.default_rng(0)
    >>> a, b = rng.standard_normal((3, 2048)), rng.standard_normal((4, 2048))
    >>> exact = -np.abs(a[:, None] - b[None]).mean(axis=2)
    >>> bool(np.abs(sad_similarity(a, b) - exact).max() < 1e-3)
    True
    """
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    if a.ndim != 2 or b.ndim != 2:
        raise InputError(None, f"thumbnails must be 2-D (N, W) arrays, got {a.shape}, {b.shape}")
    width = a.shape[1]
    if width != b.shape[1]:
        raise InputError(None, f"thumbnail sizes differ: {a.shape[1]} vs {b.shape[1]} pixels")
    if width == 0:
        raise InputError(None, "thumbnails have no pixels")
    out = np.empty((len(a), len(b)), dtype=np.float32)
    if out.size == 0:
        return out
    lo = float(min(a.min(), b.min()))
    hi = float(max(a.max(), b.max()))
    if not (np.isfinite(lo) and np.isfinite(hi)):  # max/min propagate NaN
        raise InputError(None, "thumbnails hold NaN or inf values")
    block = max(1, int(block))
    h, o = power_of_two_grid(lo, hi)
    qa, qb = _quantise(a, h, o, block), _quantise(b, h, o, block)
    # OpenCV parallelises over the rows of its first operand: give it the longer one
    rows, cols, target = (qa, qb, out) if len(qa) >= len(qb) else (qb, qa, out.T)
    for r in range(0, len(rows), block):
        part = rows[r : r + block]
        dest = target[r : r + block]
        for c in range(0, len(cols), _QUERY_BLOCK):
            group = cols[c : c + _QUERY_BLOCK]
            # CV_32S: exact integer sums (<= 255 * W); CV_32F output takes a slow scalar path
            dist, order = cv2.batchDistance(
                part, group, cv2.CV_32S, normType=cv2.NORM_L1, K=len(group)
            )
            # distances come sorted per row; order[i, k] = column of the k-th smallest
            # (the stubs type every output Mat as integer-or-float; the index output is CV_32S)
            np.put_along_axis(dest[:, c : c + len(group)], order, dist, axis=1)  # type: ignore[arg-type]
    # one division by the exact -W / h: correctly rounded float32 (a multiply by -h / W would
    # round twice when W is not a power of two)
    out /= np.float32(-width / h)
    return out


class ThumbnailSignature:
    """Patch-normalised grey thumbnails compared by SAD.

    Parameters
    ----------
    width, height : int
        Thumbnail size (SeqSLAM: 64 x 32).
    patch : int
        Patch-normalisation block size in thumbnail pixels.
    quiet : bool

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = ThumbnailSignature(width=32, height=16).fit(data)
    >>> v = sig.transform(data)
    >>> v.shape, sig.similarity(v, v).argmax(axis=1).tolist()
    ((6, 512), [0, 1, 2, 3, 4, 5])
    """

    name: ClassVar[str] = "thumbnail"
    needs: ClassVar[frozenset[str]] = frozenset()
    #: a frame's row depends on its image alone (signatures.state.transform_frames)
    frame_local: ClassVar[bool] = True

    def __init__(self, width: int = 64, height: int = 32, patch: int = 8, quiet: bool = True):
        self.width = width
        self.height = height
        self.patch = patch
        self.quiet = quiet

    def fit(self, data: FrameData) -> ThumbnailSignature:
        return self  # nothing to learn

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, height * width) float32."""
        return image_rows(
            data,
            lambda image: thumbnail(image, self.width, self.height, self.patch),
            self.width * self.height,
            desc="thumbnails",
            quiet=self.quiet,
        )

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return sad_similarity(a, b)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"width": self.width, "height": self.height, "patch": self.patch}, {}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> ThumbnailSignature:
        # stored sizes drive allocations: bounded (a thumbnail is a few thousand pixels)
        size = {
            k: meta_int(meta, k, 1, 4096, what="thumbnail") for k in ("width", "height", "patch")
        }
        return cls(size["width"], size["height"], size["patch"])
