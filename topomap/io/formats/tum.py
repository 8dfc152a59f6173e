"""TUM RGB-D: a trajectory file and images associated by time (``rgb.txt``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    SequenceReader,
    Sidecars,
    assemble,
    check_increasing,
    check_offset,
    check_unmatched,
    data_lines,
    first_row_width,
    list_images,
    locate_images,
    match_times,
    numeric_rows,
    parse_number,
)
from topomap.io.labels import frame_name
from topomap.io.poses import (
    heading_from_rotation,
    quaternion_to_rotation,
)
from topomap.types import Sequence


def read_tum_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Timestamps (N,), positions (N, 3) and quaternions (N, 4, ``qx qy qz qw``) of a TUM file.

    Lines ``timestamp tx ty tz qx qy qz qw`` (spaces or commas), ``#`` comments. Timestamps
    must be strictly increasing; quaternions are normalised.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "groundtruth.txt"
    >>> _ = p.write_text("# t tx ty tz qx qy qz qw\\n1.0 1 2 3 0 0 0 2\\n")
    >>> t, xyz, q = read_tum_trajectory(p)
    >>> t.tolist(), xyz.tolist(), q.tolist()
    ([1.0], [[1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0, 1.0]])
    """
    path = Path(path)
    values, lines = numeric_rows(path, 8, "a TUM pose 'timestamp tx ty tz qx qy qz qw'")
    norm = np.linalg.norm(values[:, 4:], axis=1)
    bad = np.flatnonzero(norm < 1e-9)
    if bad.size:
        raise InputError(path, f"line {lines[bad[0]]}: the quaternion is zero")
    times = values[:, 0].copy()
    check_increasing(times, path, lambda i: f"line {lines[i]}")
    return times, values[:, 1:4].copy(), values[:, 4:] / norm[:, None]


def tum_candidates(folder: Path) -> list[Path]:
    return [
        p
        for p in sorted(folder.glob("*.txt"))
        if p.name not in ("calib.txt", "poses.txt") and first_row_width(p) == 8
    ]


def _find_tum_trajectory(root: Path) -> Path:
    gt = root / "groundtruth.txt"
    if gt.is_file():
        return gt
    found = tum_candidates(root)
    if len(found) == 1:
        return found[0]
    if not found:
        raise InputError(root, "no TUM trajectory (groundtruth.txt, 8 numbers per line)")
    names = ", ".join(p.name for p in found)
    raise InputError(root, f"several TUM trajectories ({names}): pass the one to use")


def _read_rgb_txt(path: Path) -> tuple[np.ndarray, list[Path], Callable[[int], str]]:
    rows = data_lines(path)
    if not rows:
        raise InputError(path, "no 'timestamp filename' lines")
    times = np.empty(len(rows), dtype=np.float64)
    paths: list[Path] = []
    for r, (fields, ln) in enumerate(rows):
        if len(fields) != 2:
            raise InputError(path, f"line {ln}: expected 'timestamp filename'")
        times[r] = parse_number(fields[0], path, f"line {ln}: timestamp")
        p = path.parent / fields[1]
        if not p.is_file():
            raise InputError(path, f"line {ln}: image {fields[1]} does not exist")
        paths.append(p)
    return times, paths, lambda i: f"line {rows[i][1]}"


def _timestamp_named_images(folder: Path) -> tuple[np.ndarray, list[Path], Callable[[int], str]]:
    paths = list_images(folder)
    times = np.empty(len(paths), dtype=np.float64)
    for i, p in enumerate(paths):
        try:
            times[i] = float(frame_name(p.name))
        except ValueError:
            raise InputError(
                p, "no rgb.txt beside the images and this name is not a timestamp"
            ) from None
    order = np.argsort(times, kind="stable")
    paths = [paths[i] for i in order]
    return times[order], paths, lambda i: f"file {paths[i].name}"


def read_tum(
    path: Path,
    trajectory: Path | None = None,
    *,
    max_time_diff: float = 0.02,
    time_offset: float = 0.0,
    unmatched: str = "error",
    forward_axis: str = "x",
    depth_scale: float = 5000.0,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """A TUM trajectory (``timestamp tx ty tz qx qy qz qw``) and images associated by time.

    Image times come from ``rgb.txt`` (``timestamp filename``, relative to its folder) in the
    sequence folder when present, else from image names that are times (``1305031102.17.png``).
    Each image takes the trajectory pose nearest in time, at most ``max_time_diff`` seconds
    away (0.02 s, TUM ``associate.py``). ``trajectory`` defaults to ``groundtruth.txt``, else
    the one ``*.txt`` of the folder with 8 numbers per line.

    Parameters
    ----------
    time_offset : float
        Seconds added to the trajectory's times before the association (the offset of the
        camera's clock from the trajectory's).
    unmatched : {"error", "drop"}
        An image with no pose close enough is an error (default), or is left out.
    forward_axis : {"x", "z"}
        Body axis whose direction is the heading: "x" for robot body frames (yaw), "z" for
        camera optical frames (TUM RGB-D ground truth is the colour camera's optical frame).
    depth_scale : float
        Units per metre of the depth maps of ``sidecars.depth`` (TUM RGB-D: 5000).
    sidecars : Sidecars
        As :func:`~topomap.io.formats.folder.read_image_folder`; ``depth`` is a folder of
        depth maps named like the images. TUM's own ``depth/`` folder is not attached
        automatically: its maps have their own timestamps, so they do not share the images'
        names.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["1.00", "2.00"])
    >>> _ = (d / "groundtruth.txt").write_text("0.99 1 2 0 0 0 0 1\\n2.01 3 4 0 0 0 1 0\\n")
    >>> s = read_tum(d)
    >>> s.timestamps.tolist(), s.positions[:, :2].tolist(), np.round(s.headings, 6).tolist()
    ([1.0, 2.0], [[1.0, 2.0], [3.0, 4.0]], [0.0, 3.141593])
    """
    check_unmatched(unmatched)
    root, image_dir = locate_images(path)
    traj_file = Path(trajectory) if trajectory is not None else _find_tum_trajectory(root)
    ref_t, xyz, quats = read_tum_trajectory(traj_file)
    ref_t = ref_t + check_offset(time_offset)
    rotations = quaternion_to_rotation(quats)
    rgb_txt = root / "rgb.txt"
    if rgb_txt.is_file():
        img_t, paths, where = _read_rgb_txt(rgb_txt)
        source_of_times = rgb_txt
    else:
        img_t, paths, where = _timestamp_named_images(image_dir)
        source_of_times = image_dir
    check_increasing(img_t, source_of_times, where)
    keep, index = match_times(
        img_t,
        ref_t,
        max_time_diff,
        unmatched,
        traj_file,
        lambda i, dt, lost: (
            f"no pose within {max_time_diff} s of image {paths[i].name} (t = {float(img_t[i])!r}, "
            f"nearest pose {dt:.6g} s away); {lost} of {len(paths)} images unmatched "
            "(raise max_time_diff, or unmatched='drop' to leave them out)"
        ),
        f"no image is within {max_time_diff} s of a pose",
    )
    return assemble(
        root=root,
        source=Path(path),
        image_paths=[paths[i] for i in keep],
        timestamps=img_t[keep],
        positions=xyz[index],
        headings=heading_from_rotation(rotations[index], forward_axis),
        sidecars=sidecars,
        auto_depth=False,
        depth_scale=depth_scale,
    )


#: ``fmt="tum"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_tum(
        p,
        o.poses,
        max_time_diff=o.max_time_diff,
        time_offset=o.time_offset,
        unmatched=o.unmatched,
        sidecars=o.sidecars(),
    ),
    "folder",
    takes_poses=True,
    times_poses=True,
    description="TUM RGB-D layout (rgb.txt / groundtruth.txt, time association)",
)
