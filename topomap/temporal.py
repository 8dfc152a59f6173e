"""Temporal splitting of Louvain communities into pieces (Balaska §3.1.3, METHODS.md §5).

A community found from appearance alone may hold frames from several parts of the trajectory
(two visits of a room, or two rooms that look alike). Splitting each community into runs of
consecutive frame indices gives *pieces* that are each one stretch of the path, so the odometry
merge (:mod:`topomap.merge`) can reason about where each piece is.
"""

from __future__ import annotations

import numpy as np

from topomap.errors import InputError

__all__ = ["temporal_split"]


def temporal_split(communities: np.ndarray, *, tolerance: int = 0) -> np.ndarray:
    """Split every community into maximal runs of (nearly) consecutive frames.

    Parameters
    ----------
    communities : (N,) integer array
        Louvain community of each frame, frames in sequence order. Any integer ids (they need
        not be contiguous or sorted).
    tolerance : int, default 0
        Longest interruption, in frames, that does not split a community. With 0 (the paper and
        its reference code) a piece is a maximal run of consecutive frame indices: the community
        is cut wherever two of its successive frame indices differ by more than 1. With t > 0
        it is cut only where they differ by more than t + 1, i.e. when more than t frames of
        other communities come in between. The interrupting frames are not absorbed: they keep
        their own community and form (or extend) that community's pieces. So with t > 0 a
        piece is still one community, but its frames may have gaps of at most t frames, and
        pieces may interleave in time.

    Returns
    -------
    pieces : (N,) int64
        Piece id of each frame, numbered 0, 1, ... in order of each piece's first frame. Every
        piece lies within one community.

    Raises
    ------
    InputError
        If ``communities`` is not a 1-D integer array or ``tolerance`` is negative.

    Examples
    --------
    >>> import numpy as np
    >>> temporal_split(np.array([0, 0, 1, 1, 0, 0, 2, 0])).tolist()
    [0, 0, 1, 1, 2, 2, 3, 4]
    >>> temporal_split(np.array([0, 0, 1, 1, 0, 0, 2, 0]), tolerance=1).tolist()
    [0, 0, 1, 1, 2, 2, 3, 2]
    """
    c = np.asarray(communities)
    if c.ndim != 1:
        raise InputError(None, f"communities must be a 1-D array, got shape {c.shape}")
    if c.size and not np.issubdtype(c.dtype, np.integer):
        raise InputError(None, f"communities must be integer labels, got dtype {c.dtype}")
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, np.integer)):
        raise InputError(None, f"tolerance must be an integer number of frames, got {tolerance!r}")
    if tolerance < 0:
        raise InputError(None, f"tolerance must be >= 0 frames, got {tolerance}")
    n = c.size
    if n == 0:
        return np.zeros(0, dtype=np.int64)

    # A stable sort by community lists each community's frames in frame order, so a piece is a
    # stretch of this order where the community stays and the index gap stays small.
    order = np.argsort(c, kind="stable")
    cs = c[order]
    starts = np.ones(n, dtype=bool)
    starts[1:] = (cs[1:] != cs[:-1]) | (np.diff(order) > tolerance + 1)
    piece_sorted = np.cumsum(starts) - 1

    # Number pieces by their first frame: the first frame of a piece is where it starts in the
    # sorted order, and those frames ranked in time give the final ids.
    first_frames = order[starts]
    rank = np.empty(first_frames.size, dtype=np.int64)
    rank[np.argsort(first_frames)] = np.arange(first_frames.size)
    pieces = np.empty(n, dtype=np.int64)
    pieces[order] = rank[piece_sorted]
    return pieces
