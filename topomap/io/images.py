"""Decoding frames, masks and depth maps with errors that name the file.

OpenCV takes file names as UTF-8 text: a name that is not (bytes that Python holds as
surrogate escapes) crashes its converters. So images are read by Python (``np.fromfile``,
which takes any name the file system allows) and decoded from memory (``cv2.imdecode``);
the few OpenCV calls that must open a file themselves (videos) go through :func:`cv_path`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from topomap.errors import InputError

if TYPE_CHECKING:
    from topomap.types import Sequence


def cv_path(path: str | Path) -> str:
    """``path`` as the text OpenCV's file functions take; refuses a name that is not UTF-8.

    Examples
    --------
    >>> cv_path(Path("a") / "b.avi")
    'a/b.avi'
    >>> import os
    >>> try:
    ...     cv_path(os.fsdecode(b"v\\xff.avi"))
    ... except InputError as e:
    ...     print(e.problem)
    OpenCV cannot open a file whose name is not valid UTF-8 (rename it)
    """
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(
            path, "OpenCV cannot open a file whose name is not valid UTF-8 (rename it)"
        ) from None
    return text


def imdecode(data: bytes | np.ndarray, flags: int = cv2.IMREAD_COLOR) -> np.ndarray | None:
    """Decode an encoded image in memory (``cv2.imdecode``); None when it is not one."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, bytes) else data
    if buf.size == 0:
        return None
    try:
        img = cv2.imdecode(buf, flags)
    except cv2.error:
        return None
    return None if img is None or img.size == 0 else img


def imread(path: str | Path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """Read and decode an image, raising :class:`InputError` naming ``path`` when it cannot.

    Works for any file name (see the module docstring).

    Examples
    --------
    >>> import os, tempfile
    >>> p = Path(tempfile.mkdtemp()) / os.fsdecode(b"f\\xff.png")
    >>> _ = p.write_bytes(cv2.imencode(".png", np.zeros((2, 3), np.uint8))[1].tobytes())
    >>> imread(p, cv2.IMREAD_UNCHANGED).shape
    (2, 3)
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file is missing")
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read the image ({exc})") from None
    img = imdecode(data, flags)
    if img is None:
        raise InputError(path, "not a readable image (corrupt or unsupported format)")
    return img


def read_mask(seq: Sequence, i: int) -> np.ndarray:
    """Semantic mask ``i``: (H, W) int32 class ids."""
    if seq.mask_paths is None:
        raise InputError(seq.source or None, "this sequence has no semantic masks (masks/ folder)")
    path = seq.mask_paths[i]
    m = imread(path, cv2.IMREAD_UNCHANGED)
    if m.ndim != 2:
        raise InputError(path, f"a mask must be a single-channel image of class ids, got {m.shape}")
    return m.astype(np.int32)


def read_depth(seq: Sequence, i: int) -> np.ndarray:
    """Depth map ``i``: (H, W) float32 metres (0 = no reading)."""
    if seq.depth_paths is None:
        raise InputError(seq.source or None, "this sequence has no depth maps (depth/ folder)")
    path = seq.depth_paths[i]
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(path, f"unreadable depth array ({exc})") from None
        if d.ndim != 2:
            raise InputError(path, f"depth must be 2-D, got shape {d.shape}")
        return d.astype(np.float32)
    d = imread(path, cv2.IMREAD_UNCHANGED)
    if d.ndim != 2:
        raise InputError(path, f"a depth PNG must be single-channel, got {d.shape}")
    return d.astype(np.float32) / np.float32(seq.depth_scale)
