"""Simulated Louvain output, and the post-Louvain stages in one call, for evaluation.

Benchmarks and tests score the temporal split, odometry merge and back-merge on trajectories
with ground-truth places but no images (the COLD label lists, procedural buildings):
:func:`oversegment_by_heading` turns place labels into the communities Louvain would find
(each room split by viewing direction), :func:`perturb_communities` adds Louvain's mistakes,
and :func:`regions_from_communities` runs §5-§7 of METHODS.md as the mapping pipeline does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from topomap.communities import renumber
from topomap.errors import InputError
from topomap.merge import (
    MERGE_METHODS,
    ROBUST_CONTACT,
    ROBUST_SHARE,
    ROBUST_TIES,
    MergeResult,
    as_labels,
    back_merge,
    merge_pieces,
    split_regions,
)
from topomap.temporal import temporal_split

__all__ = [
    "RegionResult",
    "oversegment_by_heading",
    "perturb_communities",
    "regions_from_communities",
]


@dataclass(frozen=True)
class RegionResult:
    """Output of :func:`regions_from_communities`.

    Attributes
    ----------
    pieces : (N,) int64
        Temporal piece of each frame (``temporal_split``).
    merge : MergeResult
        The odometry merge of the pieces; ``merge.groups`` is the group of each piece.
    regions : (N,) int64
        Final region of each frame, numbered 0, 1, ... in order of first frame.
    """

    pieces: np.ndarray
    merge: MergeResult
    regions: np.ndarray

    @property
    def n_regions(self) -> int:
        """Number of regions."""
        return int(self.regions.max()) + 1 if self.regions.size else 0


def regions_from_communities(
    communities: np.ndarray,
    positions: np.ndarray,
    *,
    method: str = "robust",
    tolerance: int = 0,
    share: float | None = None,
    contact: float | None = None,
    ties: str | None = None,
    threshold: float = 0.78,
    linkage: str = "single",
    depth: int = 2,
    distance: float | None = None,
    **robust_params: float,
) -> RegionResult:
    """Regions from Louvain communities and odometry: temporal split, merge, back-merge, split.

    The stages after Louvain (METHODS.md §5-§7) in one call:
    :func:`topomap.temporal.temporal_split` (``tolerance``), :func:`merge_pieces`
    (``method`` and its parameters), :func:`back_merge` (``share``) and, with the robust
    merge, :func:`split_regions` (``contact``). Boundary refinement
    (:func:`topomap.temporal.refine_boundaries`) comes before, on the communities.

    Parameters
    ----------
    communities : (N,) int
        Louvain community of each frame, in sequence order.
    positions : (N, 2) or (N, 3) float
        Odometry positions in metres.
    method : {"robust", "paper", "distance"}
        Merge method (:func:`merge_pieces`).
    tolerance : int, default 0
        ``temporal_split`` tolerance in frames (0 = paper).
    share : float, optional
        Back-merge share; default :data:`ROBUST_SHARE` with ``"robust"``, 0 (the paper's union)
        otherwise.
    contact : float, optional
        :func:`split_regions` contact in metres; default :data:`ROBUST_CONTACT` with
        ``"robust"``, 0 (no split, the paper) otherwise.
    ties : str, optional
        Back-merge ties (:func:`back_merge`); default :data:`ROBUST_TIES` with ``"robust"``,
        ``"any"`` otherwise. ``"overlap"`` measures its bridges within ``contact`` metres
        (:data:`ROBUST_CONTACT` where ``contact`` is 0).
    threshold, linkage, depth, distance, **robust_params
        Passed to :func:`merge_pieces`.

    Returns
    -------
    RegionResult
        Pieces, merge result and regions.

    Raises
    ------
    InputError
        As the stages it calls.

    Notes
    -----
    ``method="paper"`` with the defaults is exactly Balaska §3.1.3-§3.1.5 (union back-merge,
    no split). The robust defaults were chosen on simulated Louvain output of random
    buildings (world seeds 0-199, ``benchmarks/bench_merge_synthetic.py``); held out: world
    seeds 1000-1099 and the five COLD trajectories (``benchmarks/bench_cold_merge.py``).

    Examples
    --------
    Two passes along a corridor in opposite directions (communities 0 and 1, as Louvain splits
    a corridor by viewing direction) with a room visit (community 2) between them:

    >>> import numpy as np
    >>> x = np.r_[np.linspace(0, 6, 31), np.full(21, 6.0), np.linspace(6, 0, 31)]
    >>> y = np.r_[np.zeros(31), np.r_[np.linspace(0.2, 4, 11), np.linspace(4, 0.2, 10)],
    ...           np.full(31, 0.3)]
    >>> communities = np.repeat([0, 2, 1], [31, 21, 31])
    >>> res = regions_from_communities(communities, np.column_stack([x, y]))
    >>> res.n_regions, res.regions[0] == res.regions[-1]
    (2, np.True_)
    """
    if method not in MERGE_METHODS:
        raise InputError(None, f"method must be one of {MERGE_METHODS}, got {method!r}")
    robust = method == "robust"
    share = (ROBUST_SHARE if robust else 0.0) if share is None else share
    contact = (ROBUST_CONTACT if robust else 0.0) if contact is None else contact
    if not (np.isfinite(contact) and contact >= 0):
        raise InputError(None, f"contact must be a finite number >= 0 metres, got {contact}")
    c = as_labels(communities, "communities")
    pieces = temporal_split(c, tolerance=tolerance)
    merged = merge_pieces(
        pieces,
        positions,
        method=method,
        threshold=threshold,
        linkage=linkage,
        depth=depth,
        distance=distance,
        similarity=None,
        **robust_params,
    )
    ties = (ROBUST_TIES if robust else "any") if ties is None else ties
    regions = back_merge(
        c,
        pieces,
        merged.groups,
        share=share,
        ties=ties,
        positions=positions,
        contact=contact if contact > 0 else ROBUST_CONTACT,
    )
    if contact > 0:
        regions = split_regions(regions, pieces, merged.groups, positions, contact=contact)
    return RegionResult(pieces=pieces, merge=merged, regions=regions)


# --------------------------------------------------------------------------------------------
# evaluation helpers: simulated Louvain output (never used to build a map)
# --------------------------------------------------------------------------------------------


def oversegment_by_heading(
    labels: np.ndarray | list[str],
    headings: np.ndarray,
    *,
    n_bins: int = 2,
    offset: float = np.pi / 2,
    hysteresis: float = 0.0,
) -> np.ndarray:
    """Simulated Louvain communities: each ground-truth room split by viewing direction.

    For evaluation only (METHODS.md §7). Louvain on appearance splits a room seen from
    opposite directions, but groups all visits of a room seen the same way; this helper does
    the same from labels: community = (room, heading sector), over the whole sequence. The
    temporal split then separates the visits and the direction changes, and a correct merge +
    back-merge must rebuild the rooms.

    Parameters
    ----------
    labels : (N,) str or int
        Ground-truth place of each frame.
    headings : (N,) float
        Heading (yaw) of each frame, radians.
    n_bins : int, default 2
        Heading sectors of 2π / n_bins each.
    offset : float, default π/2
        Start of sector 0. With n_bins = 2 and offset = π/2 (the set-up of METHODS.md §7's
        figures) sector 0 is "facing -x" ([π/2, 3π/2)) and sector 1 "facing +x".
    hysteresis : float, default 0.0
        Radians a heading must pass beyond its sector's edge before the frame changes sector
        (0 = plain binning, which flickers while the heading hovers at an edge). Reset at every
        change of room.

    Returns
    -------
    communities : (N,) int64
        Community ids 0, 1, ... in order of first frame.

    Examples
    --------
    >>> import numpy as np
    >>> headings = np.array([0.0, 3.1, 0.1, 0.0, 3.0])
    >>> oversegment_by_heading(["A", "A", "A", "B", "A"], headings).tolist()
    [0, 1, 0, 2, 1]
    """
    lab = np.asarray(labels)
    a = np.asarray(headings, dtype=np.float64)
    if lab.ndim != 1 or a.shape != lab.shape:
        raise InputError(None, f"labels {lab.shape} and headings {a.shape} must be (N,) each")
    if not np.isfinite(a).all():
        raise InputError(None, "headings must be finite")
    if isinstance(n_bins, bool) or int(n_bins) != n_bins or n_bins < 1:
        raise InputError(None, f"n_bins must be an integer >= 1, got {n_bins}")
    if not (np.isfinite(hysteresis) and 0 <= hysteresis < np.pi / n_bins):
        raise InputError(None, f"hysteresis must be in [0, pi / n_bins), got {hysteresis}")
    if lab.size == 0:
        return np.zeros(0, dtype=np.int64)
    _, room = np.unique(lab, return_inverse=True)
    width = 2 * np.pi / n_bins
    u = np.mod(a - offset, 2 * np.pi) / width  # position in sector units, [0, n_bins)
    sector = np.floor(u).astype(np.int64) % n_bins
    if hysteresis > 0:
        h = hysteresis / width
        for i in range(1, lab.size):
            if room[i] != room[i - 1]:
                continue
            prev = sector[i - 1]
            # Offset, in sector units, of u[i] from the previous sector's centre (wrapped).
            off_centre = np.mod(u[i] - prev - 0.5 + n_bins / 2, n_bins) - n_bins / 2
            if abs(off_centre) < 0.5 + h:
                sector[i] = prev
    return renumber(room.ravel() * n_bins + sector)


def perturb_communities(
    communities: np.ndarray,
    *,
    fraction: float = 0.05,
    mode: str = "random",
    run_length: tuple[int, int] = (5, 25),
    seed: int = 0,
) -> np.ndarray:
    """Simulated Louvain mistakes: a copy of ``communities`` with some frames relabelled.

    For evaluation only. ``"random"``: ``round(fraction * N)`` distinct frames, drawn
    uniformly, each get a different community drawn uniformly from the others. ``"runs"``: runs
    of consecutive frames (length uniform in ``run_length``, inclusive) at uniform starts, each
    run given one community other than that of its first frame, until at least
    ``fraction * N`` frames have been overwritten (runs may overlap).

    Examples
    --------
    >>> import numpy as np
    >>> c = np.repeat([0, 1, 2], 100)
    >>> noisy = perturb_communities(c, fraction=0.05, seed=1)
    >>> int((noisy != c).sum()), int((c != np.repeat([0, 1, 2], 100)).sum())
    (15, 0)
    """
    c = as_labels(communities, "communities")
    if not (0 <= fraction <= 1):
        raise InputError(None, f"fraction must be in [0, 1], got {fraction}")
    if mode not in ("random", "runs"):
        raise InputError(None, f"mode must be 'random' or 'runs', got {mode!r}")
    lo, hi = run_length
    if not (1 <= lo <= hi):
        raise InputError(None, f"run_length must be (lo, hi) with 1 <= lo <= hi, got {run_length}")
    ids = np.unique(c)
    out = c.copy()
    if c.size == 0 or ids.size < 2 or fraction == 0:
        return out
    rng = np.random.default_rng(seed)

    def other(k: np.ndarray) -> np.ndarray:
        # A uniform draw among the ids other than k: draw among n - 1 and skip k's slot.
        pos = np.searchsorted(ids, k)
        r = rng.integers(0, ids.size - 1, size=np.shape(k))
        return ids[r + (r >= pos)]

    if mode == "random":
        idx = rng.choice(c.size, size=round(fraction * c.size), replace=False)
        out[idx] = other(c[idx])
        return out
    target = int(np.ceil(fraction * c.size))
    changed = np.zeros(c.size, dtype=bool)
    while changed.sum() < target:
        length = int(rng.integers(lo, hi + 1))
        start = int(rng.integers(0, max(c.size - length, 0) + 1))
        stop = min(start + length, c.size)
        out[start:stop] = other(np.asarray(c[start]))
        changed[start:stop] = True
    return out
