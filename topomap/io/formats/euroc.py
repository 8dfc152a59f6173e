"""EuRoC / ASL dataset folders: ``mav0/cam0/data.csv`` images with nanosecond stamps.

Layout (the EuRoC MAV dataset, and the ASL format other recorders write)::

    <sequence>/mav0/cam0/data.csv        #timestamp [ns],filename
    <sequence>/mav0/cam0/data/<ns>.png
    <sequence>/mav0/state_groundtruth_estimate0/data.csv   (or vicon0/ or leica0/)
        #timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], ...

Frames are the camera's rows in time order (seconds = nanoseconds / 1e9); each gets the pose
nearest in time, at most ``max_time_diff`` away. Poses come from
``state_groundtruth_estimate0``, else ``vicon0``, else ``leica0`` (position only: no heading),
else the sequence has none. Quaternions are ``w x y z`` in these files. Heading = yaw of the
body x axis.

Examples
--------
>>> import tempfile, cv2, numpy as np
>>> d = Path(tempfile.mkdtemp())
>>> (d / "mav0/cam0/data").mkdir(parents=True)
>>> for t in (1_000_000_000, 1_050_000_000):
...     _ = cv2.imwrite(str(d / f"mav0/cam0/data/{t}.png"), np.zeros((20, 20), np.uint8))
>>> _ = (d / "mav0/cam0/data.csv").write_text(
...     "#timestamp [ns],filename\\n1000000000,1000000000.png\\n1050000000,1050000000.png\\n")
>>> (d / "mav0/state_groundtruth_estimate0").mkdir()
>>> _ = (d / "mav0/state_groundtruth_estimate0/data.csv").write_text(
...     "#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\\n"
...     "1000000000,0,0,0,1,0,0,0\\n1050000000,1,2,0,0.7071068,0,0,0.7071068\\n")
>>> s = read_euroc(d)
>>> s.timestamps.tolist(), s.positions[:, :2].tolist(), np.round(s.headings, 4).tolist()
([1.0, 1.05], [[0.0, 0.0], [1.0, 2.0]], [0.0, 1.5708])
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    ReadOptions,
    SequenceReader,
    Sidecars,
    assemble,
    check_increasing,
    check_offset,
    check_unmatched,
    match_times,
)
from topomap.io.poses import heading_from_rotation, quaternion_to_rotation
from topomap.io.tables import read_csv_rows
from topomap.types import Sequence

__all__ = ["READER", "find_euroc_root", "is_euroc", "read_euroc"]

# pose sources in order of preference: (folder, whether it holds a quaternion)
_POSE_SOURCES = (("state_groundtruth_estimate0", True), ("vicon0", True), ("leica0", False))


def find_euroc_root(path: Path) -> Path | None:
    """The ``mav0`` folder of ``path`` (the sequence folder or ``mav0`` itself), if any."""
    path = Path(path)
    for mav in (path / "mav0", path):
        if (mav / "cam0" / "data.csv").is_file():
            return mav
    return None


def is_euroc(path: Path) -> bool:
    """A folder in the EuRoC / ASL layout."""
    return Path(path).is_dir() and find_euroc_root(path) is not None


def _ns(cell: str, path: Path, line: int) -> int:
    try:
        value = int(cell.strip())
    except ValueError:
        raise InputError(
            path, f"line {line}: timestamp {cell!r} is not whole nanoseconds"
        ) from None
    if value < 0:
        raise InputError(path, f"line {line}: negative timestamp {value}")
    return value


def _numbers(row: list[str], count: int, path: Path, line: int) -> list[float]:
    if len(row) < count:
        raise InputError(path, f"line {line}: {len(row)} columns, expected at least {count}")
    try:
        out = [float(c) for c in row[:count]]
    except ValueError as exc:
        raise InputError(path, f"line {line}: {exc}") from None
    if not np.all(np.isfinite(out)):
        raise InputError(path, f"line {line}: a value is not finite")
    return out


def read_euroc(
    path: str | Path,
    *,
    camera: str = "cam0",
    max_time_diff: float = 0.02,
    time_offset: float = 0.0,
    unmatched: str = "error",
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """Read a EuRoC / ASL sequence folder (module docstring).

    Parameters
    ----------
    path : path
        The sequence folder (holding ``mav0/``) or its ``mav0`` folder.
    camera : str
        Camera folder under ``mav0`` (``cam0``, ``cam1``).
    max_time_diff : float
        Seconds between a frame and its pose, at most.
    time_offset : float
        Seconds added to the pose times before the association (camera-to-pose clock offset).
    unmatched : {"error", "drop"}
        Frames without a pose that close: an error naming the first, or left out.
    sidecars : Sidecars
        A label file and mask / depth folders (matched by frame name, the nanosecond stamp),
        and whether to check every file up front
        (:class:`~topomap.io.formats.common.Sidecars`).
    """
    path = Path(path)
    check_unmatched(unmatched)
    mav = find_euroc_root(path)
    if mav is None or not (mav / camera / "data.csv").is_file():
        raise InputError(path, f"not a EuRoC / ASL folder (no mav0/{camera}/data.csv)")
    table = mav / camera / "data.csv"
    stamps, paths = [], []
    for row, line in read_csv_rows(table, what="camera table", comments=True):
        if len(row) < 2:
            raise InputError(table, f"line {line}: expected 'timestamp [ns],filename'")
        stamps.append(_ns(row[0], table, line))
        image = mav / camera / "data" / row[1].strip()
        if not image.is_file():
            raise InputError(table, f"line {line}: image {row[1].strip()} does not exist")
        paths.append(image)
    if not stamps:
        raise InputError(table, "no frames")
    times = np.asarray(stamps, dtype=np.float64) / 1e9
    check_increasing(times, table, lambda i: f"frame {stamps[i]}")
    positions = headings = None
    keep = np.arange(len(times))
    source = next(
        ((mav / d / "data.csv", q) for d, q in _POSE_SOURCES if (mav / d / "data.csv").is_file()),
        None,
    )
    if source is not None:
        pose_file, has_q = source
        width = 8 if has_q else 4
        pt, values = [], []
        for row, line in read_csv_rows(pose_file, what="pose table", comments=True):
            pt.append(_ns(row[0], pose_file, line))
            values.append(_numbers(row[1:], width - 1, pose_file, line))
        if not pt:
            raise InputError(pose_file, "no poses")
        order = np.argsort(pt, kind="stable")
        ref = np.asarray(pt, dtype=np.float64)[order] / 1e9 + check_offset(time_offset)
        arr = np.asarray(values, dtype=np.float64)[order]
        keep, index = match_times(
            times,
            ref,
            max_time_diff,
            unmatched,
            pose_file,
            lambda i, dt, lost: (
                f"no pose within {max_time_diff} s of frame {stamps[i]} (nearest {dt:.6g} s "
                f"away); {lost} of {len(times)} frames unmatched (unmatched='drop' leaves "
                "them out)"
            ),
            f"no frame is within {max_time_diff} s of a pose",
        )
        picked = arr[index]
        positions = picked[:, :3]
        if has_q:
            wxyz = picked[:, 3:7]
            if (np.linalg.norm(wxyz, axis=1) < 1e-9).any():
                raise InputError(pose_file, "a pose has a zero quaternion")
            xyzw = np.column_stack([wxyz[:, 1:], wxyz[:, 0]])
            headings = heading_from_rotation(quaternion_to_rotation(xyzw), "x")
    return assemble(
        root=mav.parent,
        source=path,
        image_paths=[paths[i] for i in keep],
        timestamps=times[keep],
        positions=positions,
        headings=headings,
        sidecars=sidecars,
    )


def _read(path: Path, o: ReadOptions) -> Sequence:
    return read_euroc(
        path, max_time_diff=o.max_time_diff, time_offset=o.time_offset, unmatched=o.unmatched,
        sidecars=o.sidecars(),
    )  # fmt: skip


#: ``fmt="euroc"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    _read,
    "folder",
    takes_poses=False,
    times_poses=True,
    description="EuRoC / ASL folder (mav0/cam0/data.csv, nanosecond stamps, ground truth)",
)
