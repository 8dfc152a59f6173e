"""Odometry merge of temporal pieces and back-merge into regions (METHODS.md §6–§7).

Balaska §3.1.4 merges the pieces of :func:`topomap.temporal.temporal_split` by clustering
their mean positions (hierarchical, single linkage, cut by the inconsistency coefficient), and
§3.1.5 joins, into one final region, pieces of one agglomerative group *or* one Louvain
community. That union amplifies any mistake: one wrong centroid link joins two whole rooms.

``merge_pieces`` offers three methods:

``"paper"``
    The paper's procedure, as in its reference MATLAB code: centroids, ``linkage`` (single),
    ``fcluster(criterion="inconsistent", depth=2, t=0.78)``.
``"distance"``
    Same dendrogram, cut at a plain distance in metres.
``"robust"`` (default)
    Pieces are joined only where the *path* of one retraces the path of the other, judged on
    all their frames, not on two centroids, by passes near each other along the path (odometry
    drifts), or inside one visit of a room. See :func:`merge_pieces`.

After the merge, :func:`back_merge` (the paper's union, or a share of overlap) and
:func:`split_regions` (a region whose parts neither touch nor follow each other in time is
split) give the regions; :func:`regions_from_communities` runs the four stages as the pipeline
does. Every scale is a fraction of the pieces' own extents and path lengths, except three in
metres that are properties of a robot in a building, not of a data set: ``max_offset`` and
``contact`` (1 m: two passes through one place lie closer, paths in two rooms farther apart)
and ``min_extent`` / ``visit_depth`` (0.5 m / 1 m: a turn in a doorway is no place). None
counts frames, so the frame rate does not matter.

Evaluating this stage on real trajectories without images (``tests/test_cold_trajectories.py``,
``benchmarks/bench_cold_merge.py``, ``benchmarks/bench_merge_synthetic.py``) uses the
simulated Louvain output and :func:`regions_from_communities` of
:mod:`topomap.evaluation.simulated`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.cluster import hierarchy
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.distance import pdist, squareform

from topomap.communities import renumber
from topomap.errors import InputError

__all__ = [
    "BACK_MERGE_TIES",
    "LINKAGES",
    "MERGE_METHODS",
    "ROBUST_CONTACT",
    "ROBUST_DEFAULTS",
    "ROBUST_SHARE",
    "ROBUST_TIES",
    "MergeResult",
    "as_labels",
    "back_merge",
    "merge_pieces",
    "split_regions",
]

#: Parameters of the ``"robust"`` method (keyword arguments of :func:`merge_pieces`).
ROBUST_DEFAULTS: dict[str, float] = {
    # A piece retraces another when half its path lies within this fraction of its own extent
    # of the other. 1/2 is what a path merely touching the other at one end scores (a doorway),
    # 1/4 what a straight path crossing the other at its middle scores (which happens only
    # inside one room, at a junction or a loop); 1/3 sits between, nearer the crossing bound to
    # leave margin for label fuzz and dwell at doorways.
    "offset_fraction": 1.0 / 3.0,
    # ... but never farther than this (metres): two passes along one corridor or room differ
    # laterally by well under a metre, paths in neighbouring rooms or parallel corridors are
    # at least a wall plus clearance on both sides apart. Caps the test for long pieces.
    "max_offset": 1.0,
    # Pieces that span less than this (metres) cast no link: a turn in place in a doorway or a
    # second of mislabelled frames says nothing reliable about which room it is in. They still
    # join a region through their community.
    "min_extent": 0.5,
    # Loop link: the two halves of a loop driven round a room (Louvain splits it by heading)
    # sit side by side without retracing each other. A piece that follows another in time,
    # ends where the other started and has its centroid near the other's, both within this
    # fraction of the smaller extent, is linked. Halves of a loop round a rectangular room:
    # centroid gap ~0.47 of the extent (semicircles 0.64); a corridor piece and the room piece
    # after it (an L at the door): >= 0.71, and the loop does not close. 0.6 sits between;
    # it leaves the COLD family unchanged, 0.7 does not (bench_cold_merge.py --family).
    # 0 disables.
    "centroid_fraction": 0.6,
    # Excursion link: a round trip into a room through one door comes back out on the side
    # it went in. Pieces a and c around a single piece b (a -> b -> c in time, short pieces
    # that cast no link skipped) are linked when the robot leaves a and re-enters c at the
    # same spot: gap |end(a) - start(c)| within this fraction of b's depth (its farthest
    # frame from that spot) and within max_offset. A corridor split at a room's door by two
    # passes that both turn into the room is joined; a doorway piece between a corridor and
    # a room (b shallow: depth ~ gap) is not. 0 disables.
    "excursion_fraction": 0.25,
    # Odometry drifts with the distance driven, so two passes far apart along the path may
    # overlap in odometry without being in one place (a later corridor pass drifted onto a room
    # visited long before). A retrace or counter-pass link from piece a needs its extent to be
    # at least this fraction of the path driven between the two passes (path-weighted median
    # over a's frames that retrace b): a 2 m piece may retrace passes up to 50 m of path away,
    # a 20 m corridor piece passes 500 m away. 0 disables.
    "path_fraction": 0.04,
    # Counter-pass link: two passes along one corridor in opposite directions lie farther
    # apart than max_offset when the robot keeps to one side or the odometry drifts a metre
    # over the corridor. A piece a retraces a longer piece b driven the other way (motion
    # antiparallel, cosine below -0.8, on half a's path) within min(offset_fraction *
    # extent(a), max(max_offset, counter_fraction * extent(b), counter_drift * G)), G the path
    # driven between the two passes: beside a 20 m pass 2 m, and 0.01 m per metre driven
    # between them (a metre after 100 m), never more than a third of a's extent. 0 disables.
    "counter_fraction": 0.1,
    "counter_drift": 0.01,
    # Visit link: a visit into a room through one door leaves and re-enters the rest of the
    # building at the same spot. The pieces between two piece switches that close such a loop
    # (gap within visit_fraction of its depth and within max_offset; depth at least
    # visit_depth metres) are one place, when no shorter closed loop lies inside (a room
    # behind the room is its own visit). Joins the halves of a room that Louvain split by
    # heading and that neither retrace nor close a loop pairwise. 0 disables.
    "visit_fraction": 0.35,
    "visit_depth": 1.0,
}

MERGE_METHODS = ("robust", "paper", "distance")
BACK_MERGE_TIES = ("largest", "any", "overlap")
#: Default ``along`` of :func:`back_merge` with ``ties="overlap"``: the share of the smaller
#: side's path that must lie within ``contact`` of the other side for a group to bridge two
#: communities. Chosen on random buildings (world seeds 0-39, the default build's communities,
#: boundaries and groups): 0.1-0.25 / 0.3 / 0.35-0.5 / 0.6 give mean ARI 0.834 / 0.840 /
#: 0.856 / 0.854 against 0.834 with ``"any"`` (0.6: one building worse); 0.4 lies inside the
#: plateau. The five COLD trajectories, clean and with 5 % of frames in wrong runs, are
#: unchanged; over COLD's 24 heading over-segmentations saarbruecken seq2 falls from 0.945
#: to 0.918 (mean), the other four are unchanged.
BRIDGE_ALONG = 0.4
#: With ``ties="overlap"`` a frame whose nearest frame of the other side is driven the other way
#: (headings' cosine below -0.8) lies along it within this many times ``contact``: the two
#: directions of a corridor lie farther apart than one pass lies from itself (drift, keeping
#: right). On the simulated Louvain output of ``benchmarks/bench_merge_synthetic.py`` (world
#: seeds 0-199) it mends about half of the corridors that 1 x ``contact`` alone cut.
BRIDGE_COUNTER = 2.0
LINKAGES = ("single", "complete", "average", "weighted", "centroid", "median", "ward")
# Stand-in for "never link" in a dissimilarity handed to scipy, which wants finite values.
_FAR = 1e9


@dataclass(frozen=True)
class MergeResult:
    """Output of :func:`merge_pieces`.

    Attributes
    ----------
    groups : (P,) int64
        Agglomerative group of each piece, numbered 0, 1, ... in order of first piece (the group
        of piece 0 is 0, the next new group met in piece order is 1, ...).
    method : str
        ``"robust"``, ``"paper"`` or ``"distance"``.
    linkage_matrix : (P-1, 4) float64
        The scipy dendrogram that was cut: over centroid distances (m) for ``"paper"`` and
        ``"distance"``, over the dimensionless retrace dissimilarity for ``"robust"`` (groups
        are its clusters at height <= 1; "never" links appear at height 1e9). (0, 4) when P < 2.
    centroids : (P, 3) float64
        Mean position of each piece (metres).
    inconsistency : (P-1, 4) float64 or None
        ``"paper"`` only: scipy/MATLAB ``inconsistent`` matrix (mean, std, count, coefficient)
        of each link, at the depth used.
    dissimilarity : (P, P) float64 or None
        ``"robust"`` only: the retrace dissimilarity (median offset of the smaller piece from
        the larger, over the allowed offset); <= 1 means linked. ``inf`` where the pair cannot
        link: the smaller piece is shorter than ``min_extent``, or its median offset exceeds
        ``max_offset`` (such offsets are not measured).
    extents : (P,) float64 or None
        ``"robust"`` only: each piece's extent, the largest distance between two of its frames.
    """

    groups: np.ndarray
    method: str
    linkage_matrix: np.ndarray
    centroids: np.ndarray
    inconsistency: np.ndarray | None = None
    dissimilarity: np.ndarray | None = None
    extents: np.ndarray | None = None

    @property
    def n_groups(self) -> int:
        """Number of agglomerative groups."""
        return int(self.groups.max()) + 1 if self.groups.size else 0


# --------------------------------------------------------------------------------------------
# validation and small helpers
# --------------------------------------------------------------------------------------------


def as_labels(x: np.ndarray, what: str, n: int | None = None) -> np.ndarray:
    """``x`` as (N,) int64 labels (InputError naming ``what`` otherwise)."""
    a = np.asarray(x)
    if a.ndim != 1:
        raise InputError(None, f"{what} must be a 1-D array, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise InputError(None, f"{what} must be integer labels, got dtype {a.dtype}")
    if n is not None and a.size != n:
        raise InputError(None, f"{what} has {a.size} entries for {n} frames")
    return a.astype(np.int64, copy=False)


def _check_pieces(pieces: np.ndarray) -> tuple[np.ndarray, int]:
    p = as_labels(pieces, "pieces")
    if p.size == 0:
        return p, 0
    if p.min() < 0:
        raise InputError(None, "piece ids must be >= 0")
    n_pieces = int(p.max()) + 1
    if np.unique(p).size != n_pieces:
        raise InputError(None, f"piece ids must be 0..{n_pieces - 1} without gaps")
    return p, n_pieces


def _check_positions(positions: np.ndarray | None, n: int) -> np.ndarray:
    if positions is None:
        raise InputError(None, "odometry merge needs poses: positions is None")
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != n or x.shape[1] not in (2, 3):
        raise InputError(None, f"positions must be (N, 3) for N = {n} frames, got {x.shape}")
    if not np.isfinite(x).all():
        bad = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
        raise InputError(None, f"positions must be finite: frame {bad} is {x[bad].tolist()}")
    if x.shape[1] == 2:  # planar odometry: z = 0, as the reference code does
        x = np.column_stack([x, np.zeros(n)])
    return x


def _members(pieces: np.ndarray, n_pieces: int) -> list[np.ndarray]:
    """Frame indices of each piece, in frame order."""
    order = np.argsort(pieces, kind="stable")
    bounds = np.searchsorted(pieces[order], np.arange(n_pieces + 1))
    return [order[bounds[k] : bounds[k + 1]] for k in range(n_pieces)]


def _centroids(x: np.ndarray, pieces: np.ndarray, n_pieces: int) -> np.ndarray:
    counts = np.bincount(pieces, minlength=n_pieces).astype(np.float64)
    sums = np.stack([np.bincount(pieces, weights=x[:, k], minlength=n_pieces) for k in range(3)])
    return (sums / counts).T


# --------------------------------------------------------------------------------------------
# merge
# --------------------------------------------------------------------------------------------


def merge_pieces(
    pieces: np.ndarray,
    positions: np.ndarray,
    *,
    method: str = "robust",
    threshold: float = 0.78,
    linkage: str = "single",
    depth: int = 2,
    distance: float | None = None,
    similarity: np.ndarray | None = None,
    **robust_params: float,
) -> MergeResult:
    """Group temporal pieces that are in the same place, from odometry.

    Parameters
    ----------
    pieces : (N,) int
        Piece of each frame, ids 0..P-1 (from :func:`topomap.temporal.temporal_split`).
    positions : (N, 3) float64
        Frame positions in metres ((N, 2) is read as planar, z = 0). Required: frames without
        poses cannot be merged by odometry.
    method : {"robust", "paper", "distance"}
        ``"paper"``: Balaska §3.1.4 — mean position of each piece, hierarchical clustering of
        the centroids (``linkage``), cut by the inconsistency coefficient c = (d - mean) / std
        over the links within ``depth`` levels below, MATLAB's ``cluster(Z, 'cutoff', r)``
        semantics as in ``scipy.cluster.hierarchy.fcluster(criterion='inconsistent')``: a link
        and all links below it with c <= ``threshold`` stay in one group; links whose children
        are both single pieces have c = 0. ``"distance"``: the same dendrogram cut at
        ``distance`` metres. ``"robust"``: see Notes.
    threshold : float, default 0.78
        Inconsistency cut r of ``"paper"`` (paper 0.78, reference code 0.71, meaningful
        0.71–1.2). Not used by the other methods.
    linkage : str, default "single"
        scipy linkage method of the dendrogram (the reference code used single). For
        ``"robust"`` it links over the retrace dissimilarity instead of centroid distances
        (single, complete, average or weighted only); ``"single"`` makes groups the connected
        components of the retrace links.
    depth : int, default 2
        Depth of the inconsistency statistics (``"paper"``; MATLAB's default is 2).
    distance : float, optional
        Cut height in metres for ``"distance"`` (required there).
    similarity : (N, N) float array, optional
        Frame appearance similarity (values in about [0.29, 1]). Checked for shape but not used
        by any method: the pieces the merge must join are, by construction, those that Louvain
        found to look different (the same room seen from opposite directions), so appearance
        cannot tell a good join from a bad one here.
    **robust_params
        ``offset_fraction`` (default 1/3), ``max_offset`` (metres, default 1.0),
        ``min_extent`` (metres, default 0.5), ``centroid_fraction`` (default 0.6),
        ``excursion_fraction`` (0.25), ``path_fraction`` (0.04), ``counter_fraction`` (0.1),
        ``counter_drift`` (0.01), ``visit_fraction`` (0.35), ``visit_depth`` (metres, 1.0):
        see Notes and :data:`ROBUST_DEFAULTS`.

    Returns
    -------
    MergeResult
        ``groups`` (P,) plus diagnostics (dendrogram, centroids, inconsistency or retrace
        dissimilarity).

    Raises
    ------
    InputError
        Missing or non-finite positions, length mismatches, unknown method / linkage / robust
        parameter, ``"distance"`` without ``distance``.

    Notes
    -----
    The ``"robust"`` method (topomap's default, not in the paper) joins two pieces only when one
    *retraces* the other, which two rooms cannot do: their paths meet only at a doorway.

    For pieces a (the one of smaller extent) and b, let D be the median, weighted by path
    length, of the distance from a's frames to the nearest frame of b. Weighting by path length
    rather than by frame makes the statistic a property of the path: a robot dwelling or turning
    in a doorway adds many frames but no path. a and b are linked when

        D <= min(offset_fraction * extent(a), max_offset)  and  extent(a) >= min_extent,

    where extent is the largest distance between two frames of a piece. Half of a's path then
    lies alongside b. A straight piece that only touches b at one end has D = extent / 2, one
    crossing b at its middle D = extent / 4; retracing pieces have D near their lateral offset.
    ``offset_fraction`` = 1/3 separates touching (doorways) from retracing and crossing (same
    room); the test is scale-free, so it works for a 1 m turn and a 20 m corridor alike, and
    ``max_offset`` caps it for long pieces (parallel corridors). Groups are the clusters of
    ``linkage`` over D / allowed offset cut at 1 (with single linkage: connected components).

    A *loop link* joins a piece b that directly follows a in time when b ends near where a
    started and their mean positions are close, both within ``centroid_fraction`` times the
    smaller extent: a loop driven round a room, which Louvain splits by heading into two
    halves side by side that do not retrace each other. A room piece and the corridor piece
    before it (an L or a T at the door) fail the centroid test. On the COLD trajectories (which
    retrace) this link changes nothing (``bench_cold_merge.py --family``, same ARI to 3 digits);
    on the synthetic world it keeps the kitchen's loop in one region.

    An *excursion link* joins pieces a and c around one piece b (a -> b -> c in time, pieces
    too short to cast links skipped, no odometry jump) when the robot leaves a and re-enters
    c at the same spot: gap within ``excursion_fraction`` of b's depth and within
    ``max_offset``. A round trip through one door comes back out on the side it went in, so
    a corridor that two passes both leave at a room's door (Louvain switching into the room
    on both) is not cut in two there; a doorway piece between a corridor and a room is too
    shallow to count. On the synthetic world's sunny run it mended the two builds of seeds
    0-3 that split the corridor (ARI 0.71 -> 0.86) and changed no other; the COLD family
    is unchanged (``bench_cold_merge.py --family``).

    Odometry drifts with the distance driven, so a pass driven long after another may lie on
    it in odometry without being in the same place: on random buildings a late corridor pass
    drifted onto an early room visit was the most common wrong link. With ``path_fraction``
    p > 0 a retrace (or counter-pass) link from a also needs extent(a) >= p * G, G being the
    path-weighted median, over a's frames within the allowed offset of b, of the path length
    driven between each frame and its nearest frame of b. A short piece is trusted against
    passes near it along the path only; a long one (a corridor) against any, since nothing
    else in a building retraces 20 m of it.

    A *counter-pass link* handles the two directions of one corridor when they lie farther
    apart than ``max_offset`` (a wide corridor driven on the right, a metre of drift over
    70 m): a's frames whose nearest frame of b is driven the other way (cosine of the two
    headings below -0.8) count, the others do not, and the path-weighted median of those
    offsets must be within min(offset_fraction * extent(a), max(max_offset,
    counter_fraction * extent(b), counter_drift * G)), b the longer piece and G the
    path-weighted median path driven between a's frames and their antiparallel nearest frames
    of b: 1 m beside passes up to 10 m long, 2 m beside a 20 m pass, 1 m more per 100 m driven
    in between, still at most a third of a's own extent. Two rooms' paths side by side are
    short and rarely driven against each other over half their length.

    A *visit link* joins the pieces of one visit to a room. Leaving the rest of the building
    through a door and coming back through it, the robot passes the same spot twice: two
    switches between pieces (the midpoint between one piece's last frame and the next one's
    first frame; pieces that cast no link are skipped) within min(visit_fraction * depth,
    max_offset) of each other, depth (the farthest frame in between from their middle) at
    least ``visit_depth``. Among such pairs, shortest (in path) first, only the innermost
    count (no shorter closed loop inside): a room behind a room is its own visit, and the outer
    room's pieces around it are not joined by it. A visit whose path is longer than pi times
    its diameter (the longest a convex loop can be) is a wander through several places (a
    corridor and rooms driven through by two doors) and joins nothing. The pieces inside a visit
    are one place: the sides of a loop round a room that Louvain split by heading, which
    neither retrace nor close a loop pairwise. On the training set below the pi bound lifts the
    mean ARI from 0.885 to 0.897 and the real Louvain dumps of training worlds from 0.466 to
    0.485.

    Compared with ``"paper"``, a group can no longer form from one pair of centroids that
    happen to be close (a room's centroid next to a corridor piece's centroid): it needs half
    of one piece's path to lie along the other's. It is still a single link in the sense that
    one passing pair joins two rooms in the back-merge, so the criterion is kept strict;
    ``min_extent`` keeps very short pieces (which noisy communities create) from linking.

    On the five COLD trajectories of ``data/cold_labels`` (rooms split by heading as Louvain
    would, ``benchmarks/bench_cold_merge.py``) ARI goes from 0.26 / 0.85 / 1.00 / 1.00 / 0.57
    (``"paper"``) to 0.99 / 1.00 / 1.00 / 1.00 / 1.00 with the paper's union back-merge. With
    noisy communities the union in :func:`back_merge` remains the weak point whatever the
    merge: a community holding a few frames of another room bridges the two rooms as soon as
    those frames are grouped, correctly, with that room; :func:`regions_from_communities`
    (share and region split) takes 5 % of frames in wrong runs from 0.59 / 0.78 / 0.46 /
    0.86 / 0.41 to 0.95 / 0.90 / 0.88 / 0.92 / 0.97 (mean of 5 draws).

    The path, counter-pass and visit links are topomap's, chosen on simulated Louvain output of
    random buildings (``benchmarks/bench_merge_synthetic.py``, even world seeds 0-198, seven
    stand-ins for Louvain; mean ARI over them with the stages of
    :func:`regions_from_communities`, one value changed at a time). From visit_fraction 0.25
    and no counter_drift (0.882): path_fraction 0 / 0.02 / 0.03 / 0.05 / 0.06 give 0.722 /
    0.837 / 0.870 / 0.882 / 0.879 (without it late passes drifted onto rooms join them to
    corridors); visit_fraction 0 / 0.15 / 0.35: 0.833 / 0.866 / 0.884; visit_depth 0.5 m
    equal, 1.5 m 0.876; counter_fraction 0 / 0.15 / 0.2: 0.882 / 0.878 / 0.856. Then with
    visit_fraction 0.35, counter_drift 0 / 0.01 / 0.02 / 0.03 / 0.05: 0.884 / 0.885 / 0.879
    / 0.874 / 0.861. The counter-pass terms change little there (its corridors are driven
    close to both ways); they are for corridors whose directions lie apart, see their tests.

    Examples
    --------
    Two passes along one corridor in opposite directions, and a room off its end:

    >>> import numpy as np
    >>> x = np.r_[np.linspace(0, 6, 31), np.linspace(6, 0, 31), np.full(21, 6.0)]
    >>> y = np.r_[np.zeros(31), np.full(31, 0.3), np.linspace(0.5, 4.5, 21)]
    >>> positions = np.column_stack([x, y, np.zeros(x.size)])
    >>> pieces = np.repeat([0, 1, 2], [31, 31, 21])
    >>> merge_pieces(pieces, positions).groups.tolist()
    [0, 0, 1]
    >>> merge_pieces(pieces, positions, method="distance", distance=5.0).groups.tolist()
    [0, 0, 0]
    """
    if method not in MERGE_METHODS:
        raise InputError(None, f"method must be one of {MERGE_METHODS}, got {method!r}")
    if linkage not in LINKAGES:
        raise InputError(None, f"linkage must be one of {LINKAGES}, got {linkage!r}")
    if method == "robust" and linkage in ("centroid", "median", "ward"):
        raise InputError(None, f"linkage {linkage!r} needs Euclidean distances; robust is not")
    p, n_pieces = _check_pieces(pieces)
    x = _check_positions(positions, p.size)
    if similarity is not None:
        s = np.asarray(similarity)
        if s.shape != (p.size, p.size):
            raise InputError(None, f"similarity must be (N, N) = {(p.size,) * 2}, got {s.shape}")
    if method != "robust" and robust_params:
        raise InputError(None, f"{sorted(robust_params)} apply to method='robust' only")
    if method == "paper" and not (np.isfinite(threshold) and threshold >= 0):
        raise InputError(None, f"threshold must be a finite number >= 0, got {threshold}")
    if method == "paper" and (isinstance(depth, bool) or int(depth) != depth or depth < 1):
        raise InputError(None, f"depth must be an integer >= 1, got {depth}")
    if method == "distance" and (distance is None or not np.isfinite(distance) or distance < 0):
        raise InputError(None, f"method='distance' needs distance >= 0 in metres, got {distance}")

    centroids = _centroids(x, p, n_pieces) if n_pieces else np.zeros((0, 3))
    if method == "robust":
        return _merge_robust(p, x, n_pieces, centroids, linkage, robust_params)

    if n_pieces < 2:  # nothing to merge
        return MergeResult(
            groups=np.zeros(n_pieces, dtype=np.int64),
            method=method,
            linkage_matrix=np.zeros((0, 4)),
            centroids=centroids,
            inconsistency=np.zeros((0, 4)) if method == "paper" else None,
        )
    z = hierarchy.linkage(centroids, method=linkage, metric="euclidean")
    if method == "paper":
        r = hierarchy.inconsistent(z, d=int(depth))
        labels = hierarchy.fcluster(z, t=threshold, criterion="inconsistent", depth=depth, R=r)
    else:
        r = None
        labels = hierarchy.fcluster(z, t=distance, criterion="distance")
    return MergeResult(
        groups=renumber(labels),
        method=method,
        linkage_matrix=z,
        centroids=centroids,
        inconsistency=r,
    )


def _robust_params(params: dict[str, Any]) -> dict[str, float]:
    unknown = sorted(set(params) - set(ROBUST_DEFAULTS))
    if unknown:
        raise InputError(
            None, f"unknown robust parameter(s) {unknown}; known: {sorted(ROBUST_DEFAULTS)}"
        )
    out = {**ROBUST_DEFAULTS, **params}
    for key, value in out.items():
        if not np.isfinite(value) or value < 0:
            raise InputError(None, f"{key} must be a finite number >= 0, got {value}")
    if out["offset_fraction"] <= 0 or out["max_offset"] <= 0:
        raise InputError(None, "offset_fraction and max_offset must be > 0")
    return out


def _diameter(x: np.ndarray) -> float:
    """Largest distance between two rows of ``x`` (exact)."""
    if len(x) < 2:
        return 0.0
    if len(x) > 1024:
        # The two farthest points are hull vertices; the hull of a path has few of them.
        # Constant coordinates (z = 0 on planar odometry) would make the hull degenerate.
        varying = np.ptp(x, axis=0) > 0
        if not varying.any():
            return 0.0
        if varying.sum() == 1:
            return float(np.ptp(x[:, varying]))
        if varying.sum() >= 2:
            # "QJ" joggles (near-)collinear input; the vertices it returns are input points.
            hull = ConvexHull(x[:, varying], qhull_options="QJ")
            x = x[hull.vertices]
    return float(pdist(x).max()) if len(x) > 1 else 0.0


#: Cosine of two frames' directions of travel below which they are driven opposite ways.
_ANTIPARALLEL = -0.8


def _directions(x: np.ndarray) -> np.ndarray:
    """(N, D) unit directions of travel along the positions (zero where the robot stands)."""
    d = np.gradient(x, axis=0) if x.shape[0] > 1 else np.zeros_like(x)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return d


def _path_weights(x: np.ndarray) -> np.ndarray:
    """Path length each frame stands for: half of each adjacent step."""
    if len(x) < 2:
        return np.ones(len(x))
    step = np.linalg.norm(np.diff(x, axis=0), axis=1)
    w = np.zeros(len(x))
    w[1:] += step / 2
    w[:-1] += step / 2
    # A piece that never moves has no path to weigh by; count its frames instead.
    return w if w.sum() > 0 else np.ones(len(x))


def _weighted_medians(d: np.ndarray, w: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """Lower weighted median of ``d`` within each ``owner`` group (inf for empty groups).

    The lower median m is the smallest value with weight(d <= m) >= half the group's weight,
    so m <= t exactly when at least half of the group's weight lies within t.
    """
    out = np.full(n, np.inf)
    if d.size == 0:
        return out
    order = np.lexsort((d, owner))
    o, dd, ww = owner[order], d[order], w[order]
    cum = np.cumsum(ww)
    starts = np.flatnonzero(np.r_[True, o[1:] != o[:-1]])
    ends = np.r_[starts[1:], o.size]
    before = np.where(starts > 0, cum[starts - 1], 0.0)
    half = before + 0.5 * (cum[ends - 1] - before)
    # Relative slack so that an exact half (e.g. two equal weights) is not lost to rounding.
    k = np.searchsorted(cum, half * (1 - 1e-12), side="left")
    out[o[starts]] = dd[np.minimum(k, ends - 1)]
    return out


def _loop_links(
    p: np.ndarray,
    x: np.ndarray,
    members: list[np.ndarray],
    extents: np.ndarray,
    casts: np.ndarray,
    centroids: np.ndarray,
    prm: dict[str, float],
) -> np.ndarray:
    """Dissimilarity (<= 1: linked) of piece b following piece a round one loop, else inf.

    b must start where a ends (consecutive in time), end near where a started (the loop
    closes) and have its centroid near a's, both within ``centroid_fraction`` of the smaller
    extent.
    """
    n = len(members)
    out = np.full((n, n), np.inf)
    step = np.flatnonzero(p[1:] != p[:-1])
    for a, b in zip(p[step], p[step + 1], strict=True):
        if not (casts[a] and casts[b]):
            continue
        allowed = prm["centroid_fraction"] * min(extents[a], extents[b])
        gap = float(np.linalg.norm(centroids[a] - centroids[b]))
        closure = float(np.linalg.norm(x[members[a][0]] - x[members[b][-1]]))
        d = max(gap, closure)
        out[a, b] = out[b, a] = min(out[a, b], d / allowed)
    return out


def _excursion_links(
    p: np.ndarray,
    x: np.ndarray,
    members: list[np.ndarray],
    casts: np.ndarray,
    prm: dict[str, float],
) -> np.ndarray:
    """Dissimilarity (<= 1: linked) of pieces a and c around a one-piece excursion b, else inf.

    Over the pieces that cast links, in time order: a -> b -> c with c != a, driven without
    a jump of more than ``max_offset`` from a to b and from b to c; the gap from a's last
    frame to c's first must be within ``excursion_fraction`` of b's depth (its farthest frame
    from the gap's midpoint) and within ``max_offset``.
    """
    n = len(members)
    out = np.full((n, n), np.inf)
    starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    runs = [int(q) for q in p[starts] if casts[q]]
    for a, b, c in zip(runs, runs[1:], runs[2:], strict=False):
        if a == c or b in (a, c):
            continue
        leave, enter = x[members[a][-1]], x[members[c][0]]
        # the robot must drive a -> b -> c, not jump (odometry gaps, joined recordings)
        jumps = (x[members[b][0]] - leave, enter - x[members[b][-1]])
        if max(float(np.linalg.norm(j)) for j in jumps) > prm["max_offset"]:
            continue
        gap = float(np.linalg.norm(leave - enter))
        depth = float(np.linalg.norm(x[members[b]] - 0.5 * (leave + enter), axis=1).max())
        allowed = min(prm["excursion_fraction"] * depth, prm["max_offset"])
        if allowed > 0:
            out[a, c] = out[c, a] = min(out[a, c], gap / allowed)
    return out


class _MinTree:
    """Segment tree over positions 0..n-1 holding, per position, the smallest value inserted
    there; answers the smallest value over a range in O(log n)."""

    def __init__(self, n: int) -> None:
        self.size = 1
        while self.size < max(n, 1):
            self.size *= 2
        self.tree = np.full(2 * self.size, np.iinfo(np.int64).max, dtype=np.int64)

    def insert(self, i: int, value: int) -> None:
        i += self.size
        while i >= 1 and value < self.tree[i]:
            self.tree[i] = value
            i //= 2

    def min(self, lo: int, hi: int) -> int:
        """Smallest value at positions lo..hi (inclusive)."""
        out = int(np.iinfo(np.int64).max)
        lo += self.size
        hi += self.size + 1
        while lo < hi:
            if lo & 1:
                out = min(out, int(self.tree[lo]))
                lo += 1
            if hi & 1:
                hi -= 1
                out = min(out, int(self.tree[hi]))
            lo //= 2
            hi //= 2
        return out


def _visits(
    p: np.ndarray,
    x: np.ndarray,
    s: np.ndarray,
    solid: np.ndarray,
    fraction: float,
    max_gap: float,
    min_depth: float,
) -> list[tuple[np.ndarray, float]]:
    """Innermost closed excursions between piece switches: ``(pieces inside, gap / allowed)``.

    Only runs (maximal stretches of one piece) of ``solid`` pieces count; others (a frame or
    two Louvain gave another community, a turn in place) are skipped, as if the robot passed
    straight from the solid run before to the one after. A switch is the midpoint between the
    last frame of a solid run and the first frame of the next solid run of another piece.
    Switches k < l close an excursion when they lie within ``min(fraction * depth, max_gap)``
    of each other, depth being the largest distance of the frames in between from the middle
    of the two switches, and depth >= ``min_depth``. Pairs are taken shortest (in path length)
    first; one that contains an excursion already found is not innermost and is skipped. The
    pieces of the solid runs between the two switches lie inside, and are returned when the
    path between the switches is at most pi times the diameter of its frames (a tour of one
    room; a longer closed path still counts as found, so no excursion around it is innermost).
    """
    starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    ends = np.r_[starts[1:], p.size] - 1
    keep = solid[p[starts]]
    starts, ends = starts[keep], ends[keep]
    run_piece = p[starts]
    new = np.r_[True, run_piece[1:] != run_piece[:-1]]  # solid runs of one piece in a row
    first_run = np.flatnonzero(new)
    if first_run.size < 3:
        return []
    last_frame = ends[np.r_[first_run[1:] - 1, run_piece.size - 1]]
    first_frame = starts[first_run]
    run_piece = run_piece[first_run]
    # switch k: between solid run k and solid run k + 1
    a_frame, b_frame = last_frame[:-1], first_frame[1:]
    q = 0.5 * (x[a_frame] + x[b_frame])
    pairs = cKDTree(q).query_pairs(max_gap, output_type="ndarray")
    if pairs.size == 0:
        return []
    pairs = np.sort(pairs, axis=1)
    length = s[b_frame[pairs[:, 1]]] - s[a_frame[pairs[:, 0]]]
    found = _MinTree(q.shape[0])
    out = []
    for k in np.lexsort((pairs[:, 0], length)):
        a, b = int(pairs[k, 0]), int(pairs[k, 1])
        if found.min(a, b) <= b:  # an excursion already found lies inside: not innermost
            continue
        mid = 0.5 * (q[a] + q[b])
        depth = float(np.linalg.norm(x[b_frame[a] : a_frame[b] + 1] - mid, axis=1).max())
        allowed = min(fraction * depth, max_gap)
        gap = float(np.linalg.norm(q[a] - q[b]))
        if depth >= min_depth and allowed > 0 and gap <= allowed:
            found.insert(a, b)
            # One tour of one room: a convex loop is at most pi times its diameter long
            # (Barbier); a longer closed path wandered through several places.
            inside = slice(b_frame[a], a_frame[b] + 1)
            if s[a_frame[b]] - s[b_frame[a]] <= np.pi * _diameter(x[inside]):
                out.append((np.unique(run_piece[a + 1 : b + 1]), gap / allowed))
    return out


def _visit_links(
    p: np.ndarray, x: np.ndarray, s: np.ndarray, casts: np.ndarray, prm: dict[str, float]
) -> np.ndarray:
    """Dissimilarity (<= 1: linked) of pieces inside one innermost closed excursion, else inf.

    Pieces that cast no link (shorter than ``min_extent``) neither bound nor join a visit.
    """
    n = int(p.max()) + 1
    out = np.full((n, n), np.inf)
    for inside, ratio in _visits(
        p, x, s, casts, prm["visit_fraction"], prm["max_offset"], prm["visit_depth"]
    ):
        if inside.size > 1:
            block = np.ix_(inside, inside)
            out[block] = np.minimum(out[block], ratio)
    return out


def _merge_robust(
    p: np.ndarray,
    x: np.ndarray,
    n_pieces: int,
    centroids: np.ndarray,
    linkage: str,
    params: dict[str, Any],
) -> MergeResult:
    prm = _robust_params(params)
    members = _members(p, n_pieces)
    extents = np.array([_diameter(x[m]) for m in members])
    weights = np.empty(p.size)
    for m in members:
        weights[m] = _path_weights(x[m])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))]  # path length
    allowed = np.minimum(prm["offset_fraction"] * extents, prm["max_offset"])
    casts = (extents >= prm["min_extent"]) & (allowed > 0)
    heading = _directions(x)

    # median[a, b]: path-weighted median distance from a's frames to b's nearest frame, only
    # computed where a may link to b (a casts links, b is at least as large); distances beyond
    # max_offset are inf. cmedian[a, b]: the same counting only frames that b's nearest frame
    # passes the other way. gaps[a, b] / cgaps[a, b]: path-weighted median path length between
    # a's frames and those nearest frames, over the frames that support each link.
    median = np.full((n_pieces, n_pieces), np.inf)
    cmedian = np.full((n_pieces, n_pieces), np.inf)
    gaps = np.zeros((n_pieces, n_pieces))
    cgaps = np.zeros((n_pieces, n_pieces))
    lo = np.array([x[m].min(axis=0) for m in members])
    hi = np.array([x[m].max(axis=0) for m in members])
    counter = np.zeros((n_pieces, n_pieces))  # counter-pass allowance of a towards b
    top = prm["offset_fraction"] * extents  # no allowance exceeds a third of a's extent
    for b in range(n_pieces):
        # Counter-pass allowance of a towards b: max_offset, counter_fraction of the longer
        # piece b, or counter_drift of the path driven between the two passes, whichever is
        # largest, but at most a third of a's extent. Only pieces for which it can exceed the
        # retrace allowance test it.
        floor = max(prm["max_offset"], prm["counter_fraction"] * extents[b])
        cap = top if prm["counter_drift"] > 0 else np.minimum(top, floor)
        counters = casts & (cap > allowed)
        # offsets are measured up to max_offset (beyond, inf), or up to the counter allowance
        reach = np.where(counters, np.maximum(cap, prm["max_offset"]), prm["max_offset"])
        # sources: pieces that cast links, no larger than b, whose box comes within reach of
        # b's box (O(P) per b); then their frames within reach of b's box
        pad = reach[:, None]
        owners = np.flatnonzero(
            casts
            & (extents <= extents[b])
            & (np.arange(n_pieces) != b)
            & np.all((hi >= lo[b] - pad) & (lo <= hi[b] + pad), axis=1)
        )
        if owners.size == 0:
            continue
        frames = np.concatenate([members[a] for a in owners])
        fpad = reach[p[frames]][:, None]
        near = np.all((x[frames] >= lo[b] - fpad) & (x[frames] <= hi[b] + fpad), axis=1)
        if not near.any():
            continue
        d = np.full(frames.size, np.inf)
        j = np.zeros(frames.size, dtype=np.int64)
        d[near], j[near] = cKDTree(x[members[b]]).query(
            x[frames[near]], distance_upper_bound=float(reach[owners].max())
        )
        j = members[b][np.minimum(j, members[b].size - 1)]
        owner, w = p[frames], weights[frames]
        dd = np.where(d <= prm["max_offset"], d, np.inf)
        median[:, b] = _weighted_medians(dd, w, owner, n_pieces)
        gap = np.abs(s[frames] - s[j])
        ok = dd <= allowed[owner]
        gaps[:, b] = _weighted_medians(gap[ok], w[ok], owner[ok], n_pieces)
        anti = counters[owner] & (d <= cap[owner])
        anti &= np.einsum("ij,ij->i", heading[frames], heading[j]) < _ANTIPARALLEL
        cnt = np.minimum(cap, floor)
        if prm["counter_drift"] > 0 and anti.any():
            driven = _weighted_medians(gap[anti], w[anti], owner[anti], n_pieces)
            with np.errstate(invalid="ignore"):
                cnt = np.minimum(cap, np.maximum(floor, prm["counter_drift"] * driven))
        counter[:, b] = cnt
        anti &= d <= cnt[owner]
        if anti.any():
            cmedian[:, b] = _weighted_medians(np.where(anti, d, np.inf), w, owner, n_pieces)
            cgaps[:, b] = _weighted_medians(gap[anti], w[anti], owner[anti], n_pieces)

    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(casts[:, None], median / allowed[:, None], np.inf)
        cratio = np.where(counter > allowed[:, None], cmedian / counter, np.inf)
    if prm["path_fraction"] > 0:  # passes far apart along the path: odometry may have drifted
        near_in_path = extents[:, None] >= prm["path_fraction"] * gaps
        ratio = np.where(near_in_path, ratio, np.inf)
        cratio = np.where(extents[:, None] >= prm["path_fraction"] * cgaps, cratio, np.inf)
    if prm["counter_fraction"] > 0:
        ratio = np.minimum(ratio, cratio)
    # The smaller piece decides (both directions were computed only for equal extents).
    dissim = np.minimum(ratio, ratio.T)
    if prm["centroid_fraction"] > 0 and n_pieces > 1:
        dissim = np.minimum(dissim, _loop_links(p, x, members, extents, casts, centroids, prm))
    if prm["excursion_fraction"] > 0 and n_pieces > 2:
        dissim = np.minimum(dissim, _excursion_links(p, x, members, casts, prm))
    if prm["visit_fraction"] > 0 and n_pieces > 1:
        dissim = np.minimum(dissim, _visit_links(p, x, s, casts, prm))
    np.fill_diagonal(dissim, 0.0)

    if n_pieces < 2:
        z = np.zeros((0, 4))
        groups = np.zeros(n_pieces, dtype=np.int64)
    else:
        finite = np.where(np.isfinite(dissim), np.minimum(dissim, _FAR), _FAR)
        z = hierarchy.linkage(squareform(finite, checks=False), method=linkage)
        groups = renumber(hierarchy.fcluster(z, t=1.0, criterion="distance"))
    return MergeResult(
        groups=groups,
        method="robust",
        linkage_matrix=z,
        centroids=centroids,
        dissimilarity=dissim,
        extents=extents,
    )


# --------------------------------------------------------------------------------------------
# back-merge
# --------------------------------------------------------------------------------------------


def back_merge(
    communities: np.ndarray,
    pieces: np.ndarray,
    groups: np.ndarray,
    *,
    share: float = 0.0,
    ties: str = "any",
    positions: np.ndarray | None = None,
    along: float = BRIDGE_ALONG,
    contact: float = 1.0,
) -> np.ndarray:
    """Final regions: pieces join when in one agglomerative group or one Louvain community.

    Balaska §3.1.5: the union of the two relations, closed transitively (connected components
    of the graph whose nodes are pieces and whose edges join pieces sharing a group or a
    community). This undoes the temporal split, so a region can span several visits.

    Parameters
    ----------
    communities : (N,) int
        Louvain community of each frame (the input of ``temporal_split``).
    pieces : (N,) int
        Piece of each frame, ids 0..P-1, each piece within one community.
    groups : (P,) int
        Agglomerative group of each piece (``merge_pieces(...).groups``).
    share : float in [0, 1], default 0.0
        0 is the paper's union (above). With s > 0 a community and a group are joined only
        where their overlap (frames in both) is at least s times the community's frames *or*
        s times the group's frames: a group joins the community it mostly consists of, a
        community joins the group holding most of it, and a community's few stray pieces in
        another room no longer bridge the two rooms. Regions are then the connected components
        of the community--group graph with those edges; every piece goes with its group, so
        "same group => same region" still holds, "same community => same region" only for
        edges kept. See Notes.
    ties : {"any", "largest"}, default "any"
        With ``share`` > 0, which communities a group ties to from its own side: ``"any"``
        every community holding at least ``share`` of the group's frames, ``"largest"`` only
        the community holding most of them (if at least ``share``). A community still ties to
        every group holding at least ``share`` of the community. Under ``"any"`` a group that
        is half one community and half another (a room whose frames Louvain gave partly to
        the corridor's community) bridges the two communities and every place of both; under
        ``"largest"`` it joins one side only, but a corridor cut by the merge into several
        groups, each half one direction's community and half the other's, may then come
        apart into one region per direction. Measured: random buildings (world seeds 0-39,
        default build with ``"largest"``) mean ARI 0.834 -> 0.854, 10th percentile 0.566 ->
        0.701; COLD with 5 % of frames in wrong runs (``benchmarks/bench_cold_merge.py``)
        saarbruecken 1 / 2 fall from 0.92 / 0.97 to 0.33 / 0.74.

        ``"overlap"`` keeps both where they are right: a group ties to its largest community,
        and to each other community holding ``share`` of it only where that bridge joins two
        sides that lie along each other in space — at least ``along`` of the smaller side's
        path (frames thinned to one per ``contact / 4`` metres) within ``contact`` metres of
        the other side's frames, the sides being the regions the group and the community
        belong to without the bridge. Both directions of one corridor lie along each other
        over their length; a room and the corridor, or the offices of one decor family, meet
        only at doors; a frame whose nearest frame of the other side is driven the other way
        counts within :data:`BRIDGE_COUNTER` times ``contact`` (the two directions of a wide
        corridor). Bridges are tried largest overlap first. Needs ``positions``.
    positions : (N, 2) or (N, 3) float, optional
        Odometry positions in metres; required by ``ties="overlap"`` when a group spans
        communities.
    along : float in [0, 1], default 0.4
        ``ties="overlap"``: share of the smaller side's path that must lie along the other
        (:data:`BRIDGE_ALONG`).
    contact : float, default 1.0
        ``ties="overlap"``: metres within which a frame lies along the other side (the
        :func:`split_regions` scale).

    Returns
    -------
    regions : (N,) int64
        Final region of each frame, numbered 0, 1, ... in order of first frame.

    Raises
    ------
    InputError
        Length mismatches, or a piece whose frames belong to different communities.

    Notes
    -----
    Why ``share``: Louvain on a nearly uniform complete graph (METHODS.md §3: S >= 0.293 for
    every pair) returns communities that are mostly one place but hold a few pieces of other
    places (on the default synthetic world a "doorway" community gathers the door passages of
    five rooms; on COLD, runs of mislabelled frames). Under the union each such piece joins its
    whole room to the community's room. Requiring the overlap to be a large share of one side
    keeps the useful joins (a group that is one community's piece; a community that is mostly
    one retraced group) and drops the bridges (a few frames that are a small share of both).
    s = 0.25 (``ROBUST_SHARE``) is the measured choice (``benchmarks/bench_synthetic_map.py``,
    ``benchmarks/bench_cold_merge.py --share``): clean COLD over-segmentations are unchanged at
    0.1-0.3 and degrade from 0.5, where a community spread over three or more retraced groups
    no longer joins any of them.

    Examples
    --------
    >>> import numpy as np
    >>> communities = np.array([0, 0, 1, 1, 0, 2, 2])
    >>> pieces = np.array([0, 0, 1, 1, 2, 3, 3])
    >>> back_merge(communities, pieces, np.array([0, 1, 2, 1])).tolist()
    [0, 0, 1, 1, 0, 1, 1]

    One stray frame of community 0 inside room B (group 1) bridges A and B under the union,
    not with ``share``:

    >>> communities = np.array([0, 0, 0, 0, 1, 1, 0, 1])
    >>> pieces = np.array([0, 0, 0, 0, 1, 1, 2, 3])
    >>> groups = np.array([0, 1, 1, 1])
    >>> back_merge(communities, pieces, groups).tolist()
    [0, 0, 0, 0, 0, 0, 0, 0]
    >>> back_merge(communities, pieces, groups, share=0.3).tolist()
    [0, 0, 0, 0, 1, 1, 1, 1]

    A room (group 1) whose first frames Louvain gave to the corridor's community 0: with
    ``ties="any"`` it ties the corridor to the offices' community 1, with ``"largest"`` only
    to community 1:

    >>> communities = np.repeat([0, 0, 1, 1], [10, 3, 5, 4])
    >>> pieces = np.repeat([0, 1, 2, 3], [10, 3, 5, 4])
    >>> groups = np.array([0, 1, 1, 2])
    >>> np.unique(back_merge(communities, pieces, groups, share=0.25)).tolist()
    [0]
    >>> back_merge(communities, pieces, groups, share=0.25, ties="largest").tolist() == (
    ...     [0] * 10 + [1] * 12
    ... )
    True

    With ``ties="overlap"`` the room's bridge is tried on the positions: the corridor
    (x from 0 to 9) and the offices (y from 2 up) meet only at the room's door, so the room
    goes with its largest community, as under ``"largest"``:

    >>> x = np.r_[np.arange(10.0), np.zeros(12)]
    >>> y = np.r_[np.zeros(10), 2.0 + np.arange(12.0)]
    >>> positions = np.column_stack([x, y])
    >>> back_merge(
    ...     communities, pieces, groups, share=0.25, ties="overlap", positions=positions
    ... ).tolist() == [0] * 10 + [1] * 12
    True
    """
    c = as_labels(communities, "communities")
    p, n_pieces = _check_pieces(pieces)
    if p.size != c.size:
        raise InputError(None, f"pieces has {p.size} entries for {c.size} communities")
    g = as_labels(groups, "groups", n_pieces)
    if not (np.isfinite(share) and 0.0 <= share <= 1.0):
        raise InputError(None, f"share must be in [0, 1], got {share}")
    if ties not in BACK_MERGE_TIES:
        raise InputError(None, f"ties must be one of {BACK_MERGE_TIES}, got {ties!r}")
    if not (np.isfinite(along) and 0.0 <= along <= 1.0):
        raise InputError(None, f"along must be in [0, 1], got {along}")
    if not (np.isfinite(contact) and contact > 0):
        raise InputError(None, f"contact must be a finite number > 0 metres, got {contact}")
    x = None if positions is None else _check_positions(positions, p.size)
    if n_pieces == 0:
        return np.zeros(0, dtype=np.int64)

    piece_comm = np.full(n_pieces, -1, dtype=np.int64)
    piece_comm[p] = c  # any frame's community; checked next
    mixed = np.flatnonzero(piece_comm[p] != c)
    if mixed.size:
        f = int(mixed[0])
        raise InputError(
            None,
            f"piece {p[f]} spans communities {piece_comm[p[f]]} and {c[f]} (frame {f}); "
            "pieces must come from temporal_split of these communities",
        )
    # Bipartite graph: piece nodes 0..P-1, then one node per group, then one per community.
    _, gi = np.unique(g, return_inverse=True)
    _, ci = np.unique(piece_comm, return_inverse=True)
    gi, ci = gi.ravel(), ci.ravel()
    n_g = int(gi.max()) + 1
    n_c = int(ci.max()) + 1
    size = n_pieces + n_g + n_c
    if share == 0.0:  # the paper: every piece ties its group to its community
        rows = np.r_[np.arange(n_pieces), np.arange(n_pieces)]
        cols = np.r_[n_pieces + gi, n_pieces + n_g + ci]
    else:
        # Overlap in frames of every (community, group) pair; an edge where it is a large share
        # of either side. A piece always ties to its group, never directly to its community.
        frames = np.bincount(p, minlength=n_pieces).astype(np.float64)
        overlap = coo_matrix((frames, (ci, gi)), shape=(n_c, n_g)).toarray()
        of_comm = overlap.sum(axis=1, keepdims=True)
        of_group = overlap.sum(axis=0, keepdims=True)
        of_group_side = overlap >= share * of_group
        secondary = np.zeros_like(of_group_side)
        if ties != "any":  # a group ties to its largest community only ...
            largest = overlap == overlap.max(axis=0, keepdims=True)
            secondary = (overlap > 0) & of_group_side & ~largest
            of_group_side &= largest
        keep = (overlap > 0) & ((overlap >= share * of_comm) | of_group_side)
        if ties == "overlap" and np.any(secondary & ~keep):
            # ... and to its other communities where the bridge joins sides along each other
            if x is None:
                raise InputError(None, "ties='overlap' needs positions: a group spans communities")
            fg = gi[p]
            keep |= _bridges(keep, secondary & ~keep, overlap, fg, p, x, along, contact)
        kc, kg = np.nonzero(keep)
        rows = np.r_[np.arange(n_pieces), n_pieces + kg]
        cols = np.r_[n_pieces + gi, n_pieces + n_g + kc]
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(size, size))
    _, component = connected_components(graph, directed=False)
    return renumber(component[:n_pieces][p])


def _path_samples(p: np.ndarray, x: np.ndarray, step: float) -> np.ndarray:
    """(N,) bool: one frame per ``step`` metres of path, and every piece's first and last."""
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))]
    cell = np.floor(s / max(step, 1e-6)).astype(np.int64)
    cut = np.r_[True, p[1:] != p[:-1]]
    keep = cut | np.r_[True, cell[1:] != cell[:-1]]
    keep[np.r_[np.flatnonzero(cut[1:]), p.size - 1]] = True  # last frame of every run
    return keep


def _bridges(
    keep: np.ndarray,
    candidates: np.ndarray,
    overlap: np.ndarray,
    fg: np.ndarray,
    p: np.ndarray,
    x: np.ndarray,
    along: float,
    contact: float,
) -> np.ndarray:
    """(C, G) bool: the candidate community--group ties whose two sides lie along each other.

    ``keep`` holds the ties already made, ``candidates`` the bridges to try (largest overlap
    first, then by community and group id); a bridge is made when the region of its group and
    the region of its community, both as the ties so far make them, are one already, when the
    community's side holds no frame, or when ``along`` of the smaller side's path samples lie
    within ``contact`` of the other side's.
    """
    n_c, n_g = keep.shape
    parent = np.arange(n_c + n_g)  # communities, then groups

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    for k, j in zip(*np.nonzero(keep), strict=True):
        parent[find(int(k))] = find(n_c + int(j))
    samples = _path_samples(p, x, contact / 4)
    heading = _directions(x)
    made = np.zeros_like(keep)
    kc, kg = np.nonzero(candidates)
    for i in np.lexsort((kg, kc, -overlap[kc, kg])):
        k, j = int(kc[i]), int(kg[i])
        a, b = find(n_c + j), find(k)
        if a == b:
            made[k, j] = True
            continue
        root = np.array([find(n_c + g) for g in range(n_g)])[fg]
        side_a = np.flatnonzero(samples & (root == a))
        side_b = np.flatnonzero(samples & (root == b))
        if side_b.size:
            small, big = sorted((side_a, side_b), key=len)
            d, nn = cKDTree(x[big]).query(x[small], distance_upper_bound=BRIDGE_COUNTER * contact)
            near = d <= contact
            far = np.isfinite(d) & ~near
            if far.any():  # a pass the other way may lie farther off (drift, keeping right)
                cos = np.einsum("ij,ij->i", heading[small[far]], heading[big[nn[far]]])
                near[np.flatnonzero(far)[cos < _ANTIPARALLEL]] = True
            if np.mean(near) < along:
                continue
        made[k, j] = True
        parent[a] = b
    return made


def split_regions(
    regions: np.ndarray,
    pieces: np.ndarray,
    groups: np.ndarray,
    positions: np.ndarray,
    *,
    contact: float = 1.0,
) -> np.ndarray:
    """Split every region into parts whose frames touch in space or follow each other in time.

    A region of :func:`back_merge` is a union of agglomerative groups, some joined only
    because they share a Louvain community. Rooms that look alike (offices of one kind) share
    communities, and so do a room and the few frames of it that Louvain gave another room's
    community: the union joins places that lie apart. Within each region, two groups are
    connected when a frame of one lies within ``contact`` metres of a frame of the other or
    when the sequence passes directly from one to the other; the region is split into the
    connected components. One place is connected (its paths overlap or follow on), two rooms
    joined only by a community are not. Not in the paper (``contact=0`` returns ``regions``).

    Parameters
    ----------
    regions : (N,) int
        Region of each frame (``back_merge``).
    pieces : (N,) int
        Piece of each frame, ids 0..P-1.
    groups : (P,) int
        Agglomerative group of each piece; each group lies within one region.
    positions : (N, 2) or (N, 3) float
        Odometry positions in metres.
    contact : float, default 1.0
        Metres; the same scale as the robust merge's ``max_offset`` (two passes through one
        place lie within it, paths in two rooms are a wall and two clearances apart). Frames
        are thinned to one per ``contact / 4`` metres of path per group (plus every piece's
        first and last frame) before the pairs within ``contact`` are found, so a contact is
        missed only by less than ``contact / 8``.

    Returns
    -------
    regions : (N,) int64
        Refined regions, numbered 0, 1, ... in order of first frame. Every new region lies
        within one input region; groups are never split.

    Raises
    ------
    InputError
        Length mismatches, a group spanning two regions, a negative ``contact``.

    Examples
    --------
    Two rooms (pieces 0 and 2) that share a community and so one region, with a corridor piece
    between them in another region:

    >>> import numpy as np
    >>> x = np.r_[np.linspace(0, 2, 5), np.linspace(2, 8, 13), np.linspace(8, 10, 5)]
    >>> positions = np.column_stack([x, np.zeros(x.size)])
    >>> pieces = np.repeat([0, 1, 2], [5, 13, 5])
    >>> regions = np.repeat([0, 1, 0], [5, 13, 5])
    >>> split_regions(regions, pieces, np.array([0, 1, 2]), positions).tolist() == (
    ...     np.repeat([0, 1, 2], [5, 13, 5]).tolist()
    ... )
    True
    """
    r = as_labels(regions, "regions")
    p, n_pieces = _check_pieces(pieces)
    if p.size != r.size:
        raise InputError(None, f"pieces has {p.size} entries for {r.size} regions")
    g = as_labels(groups, "groups", n_pieces)
    x = _check_positions(positions, r.size)
    if not (np.isfinite(contact) and contact >= 0):
        raise InputError(None, f"contact must be a finite number >= 0 metres, got {contact}")
    if r.size == 0:
        return np.zeros(0, dtype=np.int64)
    _, gi = np.unique(g, return_inverse=True)
    fg = gi.ravel()[p]  # group of each frame
    n_g = int(fg.max()) + 1
    region_of = np.full(n_g, -1, dtype=np.int64)
    region_of[fg] = r
    if np.any(region_of[fg] != r):
        f = int(np.flatnonzero(region_of[fg] != r)[0])
        raise InputError(None, f"group of frame {f} spans regions {region_of[fg[f]]} and {r[f]}")
    if contact == 0:
        return renumber(r)

    # temporal adjacency: the sequence passes from one group to another of the same region
    step = np.flatnonzero(fg[1:] != fg[:-1])
    step = step[r[step] == r[step + 1]]
    rows, cols = [fg[step]], [fg[step + 1]]
    # spatial contact, on frames thinned along the path of each piece
    keep = _path_samples(p, x, contact / 4)
    for k in np.unique(r):
        idx = np.flatnonzero(keep & (r == k))
        if np.unique(fg[idx]).size < 2:
            continue
        pairs = cKDTree(x[idx]).query_pairs(contact, output_type="ndarray")
        a, b = fg[idx[pairs[:, 0]]], fg[idx[pairs[:, 1]]]
        rows.append(a[a != b])
        cols.append(b[a != b])
    u, v = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(u.size), (u, v)), shape=(n_g, n_g))
    _, part = connected_components(graph, directed=False)
    return renumber(part[fg])


#: Back-merge share of :func:`regions_from_communities` with the robust merge (the paper's is
#: 0, the union). Chosen on random buildings (``benchmarks/bench_merge_synthetic.py``, the
#: even world seeds 0-198, seven Louvain stand-ins; mean ARI over them 0.869 / 0.879 / 0.882
#: / 0.875 / 0.858 at 0.15 / 0.2 / 0.25 / 0.3 / 0.4): low shares keep the stray runs that
#: bridge two rooms, high ones drop the joins of a place that Louvain cut into many
#: communities.
ROBUST_SHARE = 0.25
#: Back-merge ties of :func:`regions_from_communities` with the robust merge and of the default
#: build (:func:`back_merge`, ``ties``; the paper's union has no ties to choose).
ROBUST_TIES = "overlap"
#: Contact (metres) of :func:`split_regions` in :func:`regions_from_communities`: the robust
#: merge's ``max_offset`` scale. Same training set: 0.864 / 0.875 / 0.880 at 0.5 / 1 / 1.5 m,
#: but 1.5 m lowers the real Louvain dumps of training worlds 0-9 (0.454 -> 0.441).
ROBUST_CONTACT = 1.0
