"""KITTI odometry: ``poses.txt`` of 3 x 4 camera-to-world poses, ``times.txt``, images."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    Frames,
    SequenceReader,
    Sidecars,
    check_increasing,
    numeric_rows,
    read_located,
)
from topomap.io.poses import (
    kitti_to_topomap,
)
from topomap.types import Sequence


def read_kitti_poses(path: Path) -> np.ndarray:
    """(N, 3, 4) camera-to-world poses of a KITTI ``poses.txt`` (12 numbers per line).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "poses.txt"
    >>> _ = p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0.5 0 1 0 0 0 0 1 2\\n")
    >>> read_kitti_poses(p)[1, :, 3].tolist()
    [0.5, 0.0, 2.0]
    """
    path = Path(path)
    values, lines = numeric_rows(path, 12, "a KITTI pose (3×4 row-major [R|t], 12 numbers)")
    poses = values.reshape(-1, 3, 4)
    # A line of 12 numbers that is not a rotation is a different file, not a KITTI pose.
    det = np.linalg.det(poses[:, :, :3])
    bad = np.flatnonzero(np.abs(det - 1.0) > 1e-2)
    if bad.size:
        raise InputError(
            path,
            f"line {lines[bad[0]]}: the 3×3 part is not a rotation (determinant "
            f"{det[bad[0]]:.4g}); expected KITTI poses [R|t] row-major",
        )
    return poses


def read_kitti(
    path: Path,
    poses: Path | None = None,
    *,
    times: Path | None = None,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """KITTI odometry: images (sorted) and ``poses.txt`` with one 3×4 pose per image.

    ``path`` is the sequence folder (images in it or in ``image_l/``, ``image_0/``,
    ``image_2/``, …) or the image folder. ``poses`` defaults to ``poses.txt`` in the sequence
    folder; ``times`` (one time per line) to its ``times.txt``, else the frame index.
    Axes: see :func:`kitti_to_topomap` (x = tx, y = tz, z = −ty). ``sidecars``: as
    :func:`~topomap.io.formats.folder.read_image_folder`.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["000000", "000001"])
    >>> _ = (d / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0 0 1 0 0 0 0 1 5\\n")
    >>> read_kitti(d).positions.tolist()
    [[0.0, 0.0, 0.0], [0.0, 5.0, 0.0]]
    """

    def frames_of(root: Path, image_dir: Path, paths: list[Path]) -> Frames:
        pose_file = Path(poses) if poses is not None else root / "poses.txt"
        if not pose_file.is_file():
            raise InputError(pose_file, "KITTI pose file does not exist")
        transforms = read_kitti_poses(pose_file)
        if len(transforms) != len(paths):
            raise InputError(
                pose_file,
                f"{len(transforms)} poses for {len(paths)} images in {image_dir} (KITTI needs "
                "one pose per image, in name order)",
            )
        positions, headings = kitti_to_topomap(transforms)
        time_file = Path(times) if times is not None else root / "times.txt"
        timestamps = np.arange(len(paths), dtype=np.float64)
        if times is not None or time_file.is_file():
            values, lines = numeric_rows(time_file, 1, "a time in seconds")
            if len(values) != len(paths):
                raise InputError(time_file, f"{len(values)} times for {len(paths)} images")
            timestamps = values[:, 0].copy()
            check_increasing(timestamps, time_file, lambda i: f"line {lines[i]}")
        return Frames(paths, timestamps, positions, headings)

    return read_located(path, frames_of, sidecars)


#: ``fmt="kitti"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_kitti(p, o.poses, sidecars=o.sidecars()),
    "folder",
    takes_poses=True,
    description="KITTI odometry layout (poses.txt of 3x4 matrices, times.txt)",
)
