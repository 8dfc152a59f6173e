"""Colours shared by the viewer and the static figures, so a region has one colour everywhere."""

from __future__ import annotations

import numpy as np

# Tableau 20 reordered: the ten saturated colours first, then their light partners, so that
# maps with few regions get strongly distinct colours.
_TAB20 = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
        [174, 199, 232],
        [255, 187, 120],
        [152, 223, 138],
        [255, 152, 150],
        [197, 176, 213],
        [196, 156, 148],
        [247, 182, 210],
        [199, 199, 199],
        [219, 219, 141],
        [158, 218, 229],
    ],
    dtype=np.uint8,
)


def palette(n: int) -> np.ndarray:
    """(n, 3) uint8 RGB colours, one per label 0..n-1, deterministic.

    The first 20 are Tableau 20; beyond that hues step by the golden angle so neighbouring
    labels stay far apart on the colour wheel.

    Examples
    --------
    >>> palette(3).tolist()
    [[31, 119, 180], [255, 127, 14], [44, 160, 44]]
    >>> palette(50).shape
    (50, 3)
    """
    if n <= len(_TAB20):
        return _TAB20[:n].copy()
    extra = n - len(_TAB20)
    hue = (np.arange(extra) * 0.618033988749895 + 0.11) % 1.0
    value = np.where(np.arange(extra) % 2 == 0, 0.85, 0.65)
    return np.concatenate([_TAB20, _hsv_to_rgb(hue, 0.75, value)])


def _hsv_to_rgb(h: np.ndarray, s: float, v: np.ndarray) -> np.ndarray:
    i = np.floor(h * 6).astype(int) % 6
    f = h * 6 - np.floor(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    table = np.stack(
        [
            np.stack([v, t, p], 1),
            np.stack([q, v, p], 1),
            np.stack([p, v, t], 1),
            np.stack([p, q, v], 1),
            np.stack([t, p, v], 1),
            np.stack([v, p, q], 1),
        ]
    )
    rgb = table[i, np.arange(len(h))]
    return np.round(rgb * 255).astype(np.uint8)


def colormap(values: np.ndarray, vmin: float, vmax: float, name: str = "viridis") -> np.ndarray:
    """Map ``values`` (any shape) to uint8 RGB with a matplotlib colormap.

    Examples
    --------
    >>> colormap(np.array([0.0, 1.0]), 0.0, 1.0).shape
    (2, 3)
    """
    import matplotlib

    lut = (matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    span = vmax - vmin if vmax > vmin else 1.0
    idx = np.clip((np.asarray(values, dtype=np.float64) - vmin) / span * 255, 0, 255)
    return lut[np.round(idx).astype(np.intp)]
