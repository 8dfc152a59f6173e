"""Temporal splitting of Louvain communities into pieces (Balaska §3.1.3, METHODS.md §5).

A community found from appearance alone may hold frames from several parts of the trajectory
(two visits of a room, or two rooms that look alike). Splitting each community into runs of
consecutive frame indices gives *pieces* that are each one stretch of the path, so the odometry
merge (:mod:`topomap.merge`) can reason about where each piece is.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from topomap.errors import InputError

__all__ = ["delay_switches", "refine_boundaries", "temporal_split"]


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


def delay_switches(
    communities: np.ndarray, positions: np.ndarray, *, lead: float = 0.7
) -> np.ndarray:
    """Move every community switch ``lead`` metres of path later: the camera sees ahead.

    A camera looking forward sees the next place before the robot reaches it: approaching a
    door it already sees the room, leaving the room it already sees the corridor. Louvain
    follows the appearance, so its switches lead the door crossings. Each frame takes the
    community of the frame ``lead`` metres of travelled path before it (the first frame at or
    beyond that point), which moves every switch forward by ``lead`` along the path and
    leaves frames that turn on the spot with the community they had when they got there.
    Not in the paper (``lead=0`` returns ``communities`` unchanged); with
    :func:`refine_boundaries` after it the switches land on the crossings.

    On random buildings (world seeds 0-39, 1600 frames, 60-degree camera, default build) the
    raw Louvain switches within 3 m of a place change lead it by a median 0.69 m (10th-90th
    percentile 0.22-1.10 m; 90 % of switches lead, 8 % lag), which gives the default 0.7 m. A
    panorama sees behind as well as ahead: use 0 there (the build does).

    Parameters
    ----------
    communities : (N,) integer array
        Louvain community of each frame, in sequence order.
    positions : (N, 2) or (N, 3) float
        Odometry positions in metres.
    lead : float, default 0.7
        Metres of travelled path by which appearance leads the crossing.

    Returns
    -------
    communities : (N,) int64
        The delayed communities (a subset of the input ids).

    Raises
    ------
    InputError
        Shape mismatches, non-finite positions, negative ``lead``.

    Examples
    --------
    A corridor (x < 5) and a room beyond a door at x = 5, 0.5 m steps; Louvain switched 1 m
    early (at x = 4):

    >>> import numpy as np
    >>> x = np.linspace(0, 10, 21)
    >>> positions = np.column_stack([x, np.zeros(21)])
    >>> delayed = delay_switches((x >= 4).astype(int), positions, lead=1.0)
    >>> float(x[delayed == 1].min())
    5.0
    """
    c, x = _check_labels_positions(communities, positions)
    if not (np.isfinite(lead) and lead >= 0):
        raise InputError(None, f"lead must be a finite number >= 0 metres, got {lead}")
    if lead == 0 or c.size < 2:
        return c
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))]
    return c[np.searchsorted(s, s - lead, side="left")]


def _check_labels_positions(
    communities: np.ndarray, positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) int64 communities and (N, 2|3) finite float64 positions, or InputError."""
    c = np.asarray(communities)
    if c.ndim != 1 or (c.size and not np.issubdtype(c.dtype, np.integer)):
        raise InputError(None, f"communities must be a 1-D integer array, got {c.dtype} {c.shape}")
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != c.size or x.shape[1] not in (2, 3):
        raise InputError(None, f"positions must be (N, 2|3) with N = {c.size}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError(None, "positions hold NaN or inf values")
    return c.astype(np.int64), x


def refine_boundaries(
    communities: np.ndarray, positions: np.ndarray, *, distance: float = 1.25, passes: int = 1
) -> np.ndarray:
    """Give the frames next to a community switch the community of the nearest settled frame.

    Appearance changes a few metres before the robot crosses a door: approaching a door from
    the corridor the camera already sees the room, leaving a room it already sees the corridor.
    Louvain follows the appearance, so every community switch lies off the real crossing, by up
    to a door-approach on either side, and the temporal pieces straddle two places. Frames
    within ``distance`` metres of path from a switch are *unsettled*; each takes the community
    of the settled frame nearest to it in space (odometry), which is on the side of the door it
    is really on. Settled frames keep their community. Not in the paper (``distance=0`` turns
    it off); topomap's default, see ``benchmarks/bench_synthetic_map.py``.

    Parameters
    ----------
    communities : (N,) integer array
        Louvain community of each frame, in sequence order.
    positions : (N, 2) or (N, 3) float
        Odometry positions in metres.
    distance : float, default 1.25
        Half-width, in metres of travelled path, of the unsettled zone around each switch.
        1.25 m is about a door approach at indoor speeds; 0 returns ``communities`` unchanged.
    passes : int, default 1
        Repeat while anything changes, at most this often: a short run left between two
        reassigned stretches is itself next to switches and is absorbed on the next pass
        (otherwise it may become a region of a few frames). More passes also erode long
        communities from both ends: on the synthetic world 3 passes split the corridor
        (ARI 0.80 -> 0.65), so the default is one.

    Returns
    -------
    communities : (N,) int64
        Refined communities (a subset of the input ids). Unchanged when no frame is settled.

    Raises
    ------
    InputError
        Shape mismatches, non-finite positions, negative ``distance``.

    Examples
    --------
    A corridor (x < 5, community 0) and a room beyond a door at x = 5, driven in and back out.
    Louvain switched 1 m early going in (the room is in view at x = 4) and 1 m early coming out
    (the corridor is in view at x = 6):

    >>> import numpy as np
    >>> x = np.r_[np.linspace(0, 10, 21), np.linspace(10, 0, 21)]  # 0.5 m steps
    >>> positions = np.column_stack([x, np.r_[np.zeros(21), np.full(21, 0.2)]])
    >>> communities = np.r_[x[:21] >= 4, x[21:] > 6].astype(int)
    >>> refined = refine_boundaries(communities, positions, distance=1.0)
    >>> float(x[:21][refined[:21] == 1].min()), float(x[21:][refined[21:] == 1].min())
    (5.0, 5.5)
    """
    c, x = _check_labels_positions(communities, positions)
    if not (np.isfinite(distance) and distance >= 0):
        raise InputError(None, f"distance must be a finite number >= 0 metres, got {distance}")
    if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
        raise InputError(None, f"passes must be an integer >= 1, got {passes!r}")
    if distance == 0 or c.size < 2:
        return c
    # travelled path length at each frame
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))]
    for _ in range(passes):
        out = _refine_once(c, x, s, distance)
        if np.array_equal(out, c):
            break
        c = out
    return c


def _refine_once(c: np.ndarray, x: np.ndarray, s: np.ndarray, distance: float) -> np.ndarray:
    switch = np.flatnonzero(c[1:] != c[:-1])
    if switch.size == 0:
        return c
    at = 0.5 * (s[switch] + s[switch + 1])  # path length at each switch
    k = np.searchsorted(at, s)
    gap = np.full(c.size, np.inf)
    gap[k > 0] = s[k > 0] - at[k[k > 0] - 1]
    has_next = k < at.size
    gap[has_next] = np.minimum(gap[has_next], at[k[has_next]] - s[has_next])
    settled = gap > distance
    if not settled.any() or settled.all():
        return c
    _, nearest = cKDTree(x[settled]).query(x[~settled])
    out = c.copy()
    out[~settled] = c[settled][nearest]
    return out
