"""Video files: every frame, with an optional pose CSV (by frame name or in frame order)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    SequenceReader,
    Sidecars,
    assemble,
    check_increasing,
)
from topomap.io.formats.csv_poses import (
    poses_by_name,
    read_pose_csv,
)
from topomap.io.images import cv_path
from topomap.types import Sequence

VIDEO_SUFFIXES = frozenset(
    {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".mjpeg"}
)


def read_video(
    path: Path,
    *,
    poses: Path | None = None,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """A video file; frames are named ``frame_000000``, ``frame_000001``, ….

    The file is scanned once (``grab``, no decoding) to count frames exactly. Timestamps are
    the container's frame times (``CAP_PROP_POS_MSEC``), else index / fps, else the index.
    ``poses`` is a CSV with one row per frame: matched by ``name`` when it has that column,
    else in row order; its ``timestamp`` column, when present, replaces the video times (it
    is the robot's clock). ``sidecars`` (:class:`~topomap.io.formats.common.Sidecars`):
    labels, masks and depth by frame name.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> p = Path(tempfile.mkdtemp()) / "v.avi"
    >>> w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (32, 24))
    >>> for i in range(3):
    ...     _ = w.write(np.full((24, 32, 3), 60 * i, np.uint8))
    >>> w.release()
    >>> s = read_video(p)
    >>> s.names, s.timestamps.tolist(), s.image(2).shape
    (('frame_000000', 'frame_000001', 'frame_000002'), [0.0, 0.1, 0.2], (24, 32, 3))
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "video file does not exist")
    cap = cv2.VideoCapture(cv_path(path))
    try:
        if not cap.isOpened():
            raise InputError(path, "cannot open the video (not a video, or an unsupported codec)")
        msec = []
        while cap.grab():
            msec.append(cap.get(cv2.CAP_PROP_POS_MSEC))
        fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    n = len(msec)
    if n == 0:
        raise InputError(path, "the video has no decodable frames")
    times = np.round(np.asarray(msec, dtype=np.float64) / 1000.0, 9)
    # Some backends report 0 or the next frame's time: trust the clock only if it is sane.
    if not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        ok_fps = math.isfinite(fps) and fps > 0
        times = np.arange(n, dtype=np.float64) / (fps if ok_fps else 1.0)
    names = tuple(f"frame_{i:06d}" for i in range(n))
    positions = headings = None
    if poses is not None:
        table = read_pose_csv(poses, require_name=False)
        fake_paths = [Path(nm) for nm in names]
        t: np.ndarray | None
        if table.names is not None:
            t, positions, headings = poses_by_name(table, fake_paths)
        else:
            if len(table) != n:
                raise InputError(table.path, f"{len(table)} pose rows for {n} video frames")
            t, positions, headings = table.timestamps, table.positions, table.headings
            if t is not None:
                check_increasing(t, table.path, lambda i: f"line {table.lines[i]}")
        if table.timestamps is not None:
            assert t is not None  # the table's own timestamps, or reordered by name
            times = t
    return assemble(
        root=None,
        source=path,
        image_paths=[],
        names=names,
        timestamps=times,
        positions=positions,
        headings=headings,
        sidecars=sidecars,
        video_path=path,
    )


#: ``fmt="video"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_video(p, poses=o.poses, sidecars=o.sidecars()),
    "file",
    takes_poses=True,
    description="a video file (every frame; poses from a pose file)",
)
