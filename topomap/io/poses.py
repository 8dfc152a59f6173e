"""Pose maths shared by the sequence readers: time association, rotations, axis conventions.

Quaternions and rotation matrices go through :class:`scipy.spatial.transform.Rotation`.

Examples
--------
>>> index, dt = associate(np.array([0.0, 1.02]), np.array([0.0, 1.0, 2.0]), 0.05)
>>> index.tolist(), dt.tolist()
([0, 1], [0.0, 0.02])
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from topomap.errors import InputError

__all__ = ["associate", "heading_from_rotation", "kitti_to_topomap", "quaternion_to_rotation"]


def associate(
    query: np.ndarray, reference: np.ndarray, max_diff: float
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest ``reference`` time of every ``query`` time.

    Parameters
    ----------
    query : (N,) float64
    reference : (M,) float64, strictly increasing, M >= 1
    max_diff : float
        Seconds; pairs further apart are reported as unmatched (index −1).

    Returns
    -------
    index : (N,) int64
        Row of ``reference`` per query, −1 when the nearest is more than ``max_diff`` away.
    dt : (N,) float64
        Absolute time difference to the nearest reference time.

    Examples
    --------
    >>> associate(np.array([0.0, 1.04, 5.0]), np.array([0.01, 1.0, 2.0]), 0.05)
    (array([ 0,  1, -1]), array([0.01, 0.04, 3.  ]))
    """
    query = np.asarray(query, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    right = np.clip(np.searchsorted(reference, query), 1, max(len(reference) - 1, 1))
    left = right - 1
    if len(reference) == 1:
        right = left = np.zeros_like(right)
    use_left = np.abs(query - reference[left]) <= np.abs(reference[right] - query)
    index = np.where(use_left, left, right).astype(np.int64)
    dt = np.abs(reference[index] - query)
    dt = np.round(dt, 12)  # keeps 1.04 - 1.0 from printing as 0.040000000000000036
    return np.where(dt <= max_diff, index, -1), dt


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions in TUM order ``qx qy qz qw`` (scipy).

    Examples
    --------
    >>> import math
    >>> s = math.sqrt(0.5)
    >>> np.round(quaternion_to_rotation(np.array([[0.0, 0.0, s, s]]))[0], 6) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if len(q) == 0:
        return np.zeros((0, 3, 3))
    return Rotation.from_quat(q).as_matrix()  # scalar-last, as TUM; normalises


def heading_from_rotation(rotations: np.ndarray, forward_axis: str = "x") -> np.ndarray:
    """Heading (rad, CCW from +x) of a body axis of (N, 3, 3) body-to-world rotations, z up.

    ``forward_axis="x"`` is the usual yaw (ZYX Euler); ``"z"`` is the viewing direction of a
    camera optical frame.

    Examples
    --------
    >>> import math
    >>> float(heading_from_rotation(np.eye(3)[None], "z")[0])  # looking straight up: no heading
    0.0
    >>> round(float(heading_from_rotation(quaternion_to_rotation(
    ...     np.array([[0, 0, math.sin(0.3), math.cos(0.3)]])))[0]), 6)
    0.6
    """
    column = {"x": 0, "y": 1, "z": 2}.get(forward_axis)
    if column is None:
        raise InputError(None, f"forward_axis must be 'x', 'y' or 'z', got {forward_axis!r}")
    r = np.asarray(rotations, dtype=np.float64)
    return np.arctan2(r[:, 1, column], r[:, 0, column])


def kitti_to_topomap(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and headings of (N, 3, 4) KITTI camera-to-world poses in topomap axes.

    KITTI's camera frame is x right, y down, z forward; topomap's ground plane is x/y with z
    up. So position = (tx, tz, −ty) and heading = direction of the camera's forward axis in
    that plane: the identity pose faces +y (π/2), a 90° turn to the right faces +x (0).

    Returns
    -------
    positions : (N, 3) float64
    headings : (N,) float64

    Examples
    --------
    >>> T = np.hstack([np.eye(3), [[1.0], [-2.0], [3.0]]])[None]
    >>> p, h = kitti_to_topomap(T)
    >>> p.tolist(), round(float(h[0]), 6)
    ([[1.0, 3.0, 2.0]], 1.570796)
    """
    poses = np.asarray(poses, dtype=np.float64)
    t = poses[:, :, 3]
    positions = np.stack([t[:, 0], t[:, 2], 0.0 - t[:, 1]], axis=1)  # 0.0 - : no -0.0
    forward = poses[:, :, 2]  # camera z axis in KITTI world coordinates
    headings = np.arctan2(forward[:, 2], forward[:, 0])
    return positions, headings
