"""Holistic whole-image signatures for images too small or too plain for local features.

``colour-thumbnail``
    A tiny CIE-Lab thumbnail (16 x 12 by default), each channel standardised over the image
    (zero mean, unit variance), compared by the mean absolute difference, taking the best of
    small shifts (±1 thumbnail pixel by default). Standardising each channel keeps *where*
    the colours are and throws away exposure and white balance; Lab separates lightness from
    the two chroma axes, so a coloured wall or door stays visible when a camera's exposure
    saturates it; the shift search absorbs the lateral offset between two traverses.
``hog``
    A dense histogram-of-oriented-gradients grid (Dalal & Triggs: 9 unsigned bins, 8 px cells,
    2 x 2-cell blocks L2-Hys normalised) of the grey image resized to a fixed size, compared
    by L1 (default) or cosine. This is the descriptor VPR-Bench's HOG uses, computed in NumPy
    (OpenCV 5 no longer ships ``HOGDescriptor``).

The ``holistic`` preset (:mod:`topomap.signatures.combinators`) fuses the two: the colour
layout says which part of the building this is, the gradient grid where the edges are.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from topomap.errors import InputError
from topomap.features import to_grey
from topomap.io.checks import meta_int
from topomap.progress import progress
from topomap.signatures.base import FrameData, cosine_similarity
from topomap.signatures.common import as_dense, check_choice, image_rows, l1_similarity


def _bgr(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(to_grey(image), cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return image if image.dtype == np.uint8 else cv2.convertScaleAbs(image)
    raise InputError(None, f"an image must be (H, W) or (H, W, 3), got shape {image.shape}")


def lab_thumbnail(image: np.ndarray, width: int = 16, height: int = 12) -> np.ndarray:
    """(height, width, 3) float32 Lab thumbnail, each channel to zero mean and unit variance.

    A flat channel (e.g. the chroma of a grey image) becomes all zeros.

    Examples
    --------
    >>> img = np.zeros((24, 32, 3), np.uint8); img[:, 16:] = (0, 0, 255)  # red right half
    >>> t = lab_thumbnail(img, 4, 3)
    >>> t.shape, bool(np.allclose(t.mean(axis=(0, 1)), 0, atol=1e-5))
    ((3, 4, 3), True)
    >>> bool(t[0, 0, 1] < 0 < t[0, 3, 1])  # a* (green-red) is low left, high right
    True
    """
    small = cv2.resize(_bgr(image), (width, height), interpolation=cv2.INTER_AREA)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB).astype(np.float32)
    mean = lab.mean(axis=(0, 1), keepdims=True)
    std = lab.std(axis=(0, 1), keepdims=True)
    return np.divide(lab - mean, std, out=np.zeros_like(lab), where=std > 1e-3)


def shifted_l1_similarity(
    a: np.ndarray, b: np.ndarray, shape: tuple[int, int, int], shift: int
) -> np.ndarray:
    """(Na, Nb) best negative mean absolute difference over shifts of up to ``shift`` pixels.

    Rows of ``a`` and ``b`` are images of ``shape`` (H, W, C) flattened. For each shift
    (dx, dy) only the overlap of the two images is compared, so the result is symmetric.

    Examples
    --------
    >>> x = np.zeros((1, 4, 4, 1)); x[0, 1, 1] = 1.0
    >>> y = np.roll(x, 1, axis=2)  # the same dot, one pixel to the right
    >>> float(shifted_l1_similarity(x.reshape(1, -1), y.reshape(1, -1), (4, 4, 1), 0)[0, 0])
    -0.125
    >>> float(shifted_l1_similarity(x.reshape(1, -1), y.reshape(1, -1), (4, 4, 1), 1)[0, 0])
    -0.0
    """
    h, w, c = shape
    if shift < 0 or 2 * shift >= min(h, w):
        raise InputError(None, f"shift {shift} does not fit a {w}x{h} thumbnail")
    a = np.asarray(a, np.float32).reshape(-1, h, w, c)
    b = np.asarray(b, np.float32).reshape(-1, h, w, c)
    best = np.full((len(a), len(b)), -np.inf, dtype=np.float32)
    for dy in range(-shift, shift + 1):
        for dx in range(-shift, shift + 1):
            ca = a[:, max(0, dy) : h + min(0, dy), max(0, dx) : w + min(0, dx)]
            cb = b[:, max(0, -dy) : h + min(0, -dy), max(0, -dx) : w + min(0, -dx)]
            s = l1_similarity(ca.reshape(len(a), -1), cb.reshape(len(b), -1))
            np.maximum(best, s, out=best)
    return best


class ColourThumbnailSignature:
    """Standardised Lab thumbnails compared by shifted mean absolute difference.

    Parameters
    ----------
    width, height : int
        Thumbnail size; 16 x 12 keeps the colour layout and little else (scores on Corridor
        drop with 32 x 24 and more: the extra detail is mostly viewpoint change).
    shift : int
        Largest shift, in thumbnail pixels, tried when comparing two thumbnails.
    quiet : bool

    Examples
    --------
    >>> sig = ColourThumbnailSignature(width=8, height=6)
    >>> sig.similarity(np.ones((2, 144)), np.ones((3, 144))).shape
    (2, 3)
    """

    name: ClassVar[str] = "colour-thumbnail"
    needs: ClassVar[frozenset[str]] = frozenset()
    #: a frame's row depends on its image alone (signatures.state.transform_frames)
    frame_local: ClassVar[bool] = True

    def __init__(self, width: int = 16, height: int = 12, shift: int = 1, quiet: bool = True):
        self.width = width
        self.height = height
        self.shift = shift
        self.quiet = quiet

    def fit(self, data: FrameData) -> ColourThumbnailSignature:
        return self  # nothing to learn

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, height * width * 3) float32 standardised Lab thumbnails."""
        return image_rows(
            data,
            lambda image: lab_thumbnail(image, self.width, self.height).ravel(),
            self.width * self.height * 3,
            desc="colour thumbnails",
            quiet=self.quiet,
        )

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        shape = (self.height, self.width, 3)
        return shifted_l1_similarity(as_dense(a), as_dense(b), shape, self.shift)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"width": self.width, "height": self.height, "shift": self.shift}, {}

    @classmethod
    def from_arrays(
        cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> ColourThumbnailSignature:
        what = "colour-thumbnail"
        width, height = (meta_int(meta, k, 1, 4096, what=what) for k in ("width", "height"))
        return cls(width, height, meta_int(meta, "shift", 0, 4096, what=what))


def hog_cells(grey: np.ndarray, cell: int = 8, bins: int = 9) -> np.ndarray:
    """(H // cell, W // cell, bins) float32 cell histograms of unsigned gradient orientation.

    Central-difference gradients; each pixel votes its magnitude into the two nearest
    orientation bins (linear interpolation), as in Dalal & Triggs.

    Examples
    --------
    >>> g = np.tile(np.arange(16, dtype=np.float32), (16, 1))  # a horizontal ramp
    >>> h = hog_cells(g, cell=8, bins=9)
    >>> h.shape, int(h[0, 0].argmax())  # all votes at orientation 0 (horizontal gradient)
    ((2, 2, 9), 0)
    """
    g = np.asarray(grey, dtype=np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1)
    ch, cw = g.shape[0] // cell, g.shape[1] // cell
    if ch < 1 or cw < 1:
        raise InputError(None, f"image {g.shape[1]}x{g.shape[0]} is smaller than one {cell}px cell")
    gx, gy = gx[: ch * cell, : cw * cell], gy[: ch * cell, : cw * cell]
    # OpenCV's polar conversion is ~10x faster than np.hypot + np.arctan2 (angle to ~0.3°)
    mag, ang = cv2.cartToPolar(np.ascontiguousarray(gx), np.ascontiguousarray(gy))
    pos = (ang % np.pi) * (bins / np.pi)
    b0 = np.floor(pos).astype(np.int64)
    frac = (pos - b0).astype(np.float32)
    b0 %= bins
    key = _cell_index(ch, cw, cell) * bins
    n = ch * cw * bins
    hist = np.bincount((key + b0).ravel(), weights=(mag * (1 - frac)).ravel(), minlength=n)
    hist += np.bincount((key + (b0 + 1) % bins).ravel(), weights=(mag * frac).ravel(), minlength=n)
    return hist.reshape(ch, cw, bins).astype(np.float32)


@lru_cache(maxsize=16)
def _cell_index(ch: int, cw: int, cell: int) -> np.ndarray:
    """(ch * cell, cw * cell) int64 cell number of every pixel (cached: same for every frame)."""
    rows = np.arange(ch * cell) // cell
    cols = np.arange(cw * cell) // cell
    out = rows[:, None] * cw + cols[None, :]
    out.flags.writeable = False
    return out


def hog_descriptor(
    image: np.ndarray,
    width: int = 160,
    height: int = 120,
    cell: int = 8,
    block: int = 2,
    bins: int = 9,
) -> np.ndarray:
    """Flat HOG of ``image`` resized to ``width`` x ``height``: overlapping block histograms.

    Blocks of ``block`` x ``block`` cells at a one-cell stride, each L2-Hys normalised
    (L2, clip at 0.2, L2 again).

    Examples
    --------
    >>> img = np.random.default_rng(0).integers(0, 255, (120, 160), dtype=np.uint8)
    >>> hog_descriptor(img).shape  # (15 - 1) * (20 - 1) blocks * 2 * 2 * 9
    (9576,)
    """
    grey = to_grey(image)
    if grey.shape != (height, width):
        grey = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
    cells = hog_cells(grey, cell, bins)
    if cells.shape[0] < block or cells.shape[1] < block:
        raise InputError(None, f"{width}x{height} holds fewer than {block}x{block} HOG cells")
    win = sliding_window_view(cells, (block, block), axis=(0, 1))  # (by, bx, bins, bl, bl)
    v = win.reshape(win.shape[0] * win.shape[1], -1).astype(np.float32)
    eps = 1e-6
    v = v / np.sqrt((v**2).sum(axis=1, keepdims=True) + eps)
    v = np.minimum(v, 0.2)
    v = v / np.sqrt((v**2).sum(axis=1, keepdims=True) + eps)
    return v.ravel()


class HogSignature:
    """Dense HOG grid of the whole image.

    Parameters
    ----------
    width, height : int
        Size the grey image is resized to (every frame gets the same grid).
    cell, block, bins : int
        Cell size in pixels, block size in cells, orientation bins.
    metric : {"l1", "cosine"}
        L1 (mean absolute difference) is more robust to a few saturated blocks than cosine
        (Corridor R@1 0.61 vs 0.50 with the defaults).
    quiet : bool

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = HogSignature(width=64, height=48).fit(data)
    >>> v = sig.transform(data)
    >>> v.shape  # (6 - 1) x (8 - 1) blocks of 2 x 2 cells x 9 bins
    (6, 1260)
    >>> sig.similarity(v, v).argmax(axis=1).tolist()  # every frame finds itself
    [0, 1, 2, 3, 4, 5]
    """

    name: ClassVar[str] = "hog"
    needs: ClassVar[frozenset[str]] = frozenset()
    #: a frame's row depends on its image alone (signatures.state.transform_frames)
    frame_local: ClassVar[bool] = True

    def __init__(
        self,
        width: int = 160,
        height: int = 120,
        cell: int = 8,
        block: int = 2,
        bins: int = 9,
        metric: str = "l1",
        quiet: bool = True,
    ):
        check_choice("hog metric", metric, ("l1", "cosine"))
        self.width = width
        self.height = height
        self.cell = cell
        self.block = block
        self.bins = bins
        self.metric = metric
        self.quiet = quiet

    def fit(self, data: FrameData) -> HogSignature:
        return self  # nothing to learn

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, n_blocks * block * block * bins) float32."""
        seq = data.sequence
        args = (self.width, self.height, self.cell, self.block, self.bins)
        bar = progress(range(len(seq)), desc="hog", total=len(seq), quiet=self.quiet)
        rows = [hog_descriptor(seq.image(i), *args) for i in bar]
        if not rows:
            blocks = (self.height // self.cell - self.block + 1) * (
                self.width // self.cell - self.block + 1
            )
            return np.zeros((0, blocks * self.block**2 * self.bins), np.float32)
        return np.array(rows, dtype=np.float32)

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if self.metric == "cosine":
            return cosine_similarity(as_dense(a), as_dense(b))
        return l1_similarity(as_dense(a), as_dense(b))

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta = {
            "width": self.width,
            "height": self.height,
            "cell": self.cell,
            "block": self.block,
            "bins": self.bins,
            "metric": self.metric,
        }
        return meta, {}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> HogSignature:
        bounds = {"width": 8192, "height": 8192, "cell": 1024, "block": 64, "bins": 360}
        ints = {k: meta_int(meta, k, 1, hi, what="hog") for k, hi in bounds.items()}
        return cls(
            width=ints["width"],
            height=ints["height"],
            cell=ints["cell"],
            block=ints["block"],
            bins=ints["bins"],
            metric=str(meta["metric"]),
        )
