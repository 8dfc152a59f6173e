"""Frame sources: where a sequence's images come from (image files, a video).

A :class:`FrameSource` reads frame ``i`` (:meth:`~FrameSource.read`) or a range of frames in
order (:meth:`~FrameSource.iter_range`), as (H, W, 3) uint8 BGR arrays. :func:`frame_source`
gives the source of a :class:`~topomap.types.Sequence`: its image files, or its video. A
video stays open between reads of single frames (one capture per file, reused; it seeks only
when the frame asked for is not the next one), so reading a video frame by frame costs one
decode per frame instead of opening the file and seeking every time.

Examples
--------
>>> import tempfile, cv2, numpy as np
>>> from topomap.types import Sequence
>>> d = Path(tempfile.mkdtemp())
>>> paths = [d / f"{i}.png" for i in range(2)]
>>> for i, p in enumerate(paths):
...     _ = cv2.imwrite(str(p), np.full((4, 6, 3), 10 * i, np.uint8))
>>> src = frame_source(Sequence(("0", "1"), tuple(paths), np.arange(2.0)))
>>> len(src), src.read(1)[0, 0].tolist(), [f.shape for f in src.iter_range(0, 2)]
(2, [10, 10, 10], [(4, 6, 3), (4, 6, 3)])
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.images import cv_path, imread

if TYPE_CHECKING:
    from topomap.types import Sequence

__all__ = ["FrameSource", "ImageFiles", "VideoFrames", "frame_source"]

# videos kept open for single-frame reads (least recently used closed first)
_OPEN_VIDEOS = 4


class FrameSource(Protocol):
    """Frames of one sequence, by index."""

    def __len__(self) -> int: ...

    def read(self, i: int) -> np.ndarray:
        """Frame ``i`` as (H, W, 3) uint8 BGR."""
        ...

    def iter_range(self, start: int, stop: int) -> Iterator[np.ndarray]:
        """Frames ``start .. stop - 1`` in order."""
        ...


class ImageFiles:
    """One image file per frame."""

    def __init__(self, paths: tuple[Path, ...]) -> None:
        self.paths = paths

    def __len__(self) -> int:
        return len(self.paths)

    def read(self, i: int) -> np.ndarray:
        return imread(self.paths[i], cv2.IMREAD_COLOR)

    def iter_range(self, start: int, stop: int) -> Iterator[np.ndarray]:
        for i in range(start, stop):
            yield self.read(i)


class VideoFrames:
    """The frames of a video file, decoded with OpenCV.

    Single reads share one open capture (thread-safe); :meth:`iter_range` opens its own, so
    ranges can be decoded in parallel.
    """

    def __init__(self, path: Path, n_frames: int) -> None:
        self.path = Path(path)
        self.n_frames = n_frames
        self._lock = threading.Lock()
        self._cap: cv2.VideoCapture | None = None
        self._next = -1  # the frame the open capture decodes next

    def __len__(self) -> int:
        return self.n_frames

    def _decode(self, cap: cv2.VideoCapture, i: int) -> np.ndarray:
        ok, img = cap.read()
        if not ok:
            raise InputError(self.path, f"cannot decode frame {i}")
        return img

    def read(self, i: int) -> np.ndarray:
        with self._lock:
            if self._cap is None:
                self._cap = cv2.VideoCapture(cv_path(self.path))
                self._next = 0
            if i != self._next:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, i)
            try:
                img = self._decode(self._cap, i)
            except InputError:
                self._next = -1  # position unknown: the next read seeks
                raise
            self._next = i + 1
            return img

    def iter_range(self, start: int, stop: int) -> Iterator[np.ndarray]:
        cap = cv2.VideoCapture(cv_path(self.path))
        try:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            for i in range(start, stop):
                yield self._decode(cap, i)
        finally:
            cap.release()

    def close(self) -> None:
        """Release the shared capture (it reopens on the next read)."""
        with self._lock:
            if self._cap is not None:
                self._cap.release()
            self._cap, self._next = None, -1


_videos: OrderedDict[tuple[Path, int], VideoFrames] = OrderedDict()
_videos_lock = threading.Lock()


def frame_source(seq: Sequence) -> FrameSource:
    """The frames of ``seq``: its video (one shared source per file) or its image files."""
    if seq.video_path is None:
        return ImageFiles(seq.image_paths)
    key = (Path(seq.video_path), len(seq))
    with _videos_lock:
        src = _videos.get(key)
        if src is None:
            src = _videos[key] = VideoFrames(key[0], key[1])
            while len(_videos) > _OPEN_VIDEOS:
                _videos.popitem(last=False)[1].close()
        _videos.move_to_end(key)
    return src
