"""What the viewer and the static figures both derive from a map."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np

from topomap.types import TopoMap

#: The four pipeline stages in the paper's order (Fig. 2 a-d): key -> title.
STAGES: dict[str, str] = {
    "a_communities": "Louvain communities",
    "b_pieces": "temporal pieces",
    "c_groups": "merged groups",
    "d_regions": "final regions",
}


def stage_labels(topo: TopoMap) -> dict[str, np.ndarray]:
    """Per-frame labels of each pipeline stage, keyed like :data:`STAGES`.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> {k: v.tolist()[:3] for k, v in stage_labels(demo_map(30)).items()}["d_regions"]
    [0, 0, 0]
    """
    return {
        "a_communities": np.asarray(topo.communities, dtype=np.int64),
        "b_pieces": np.asarray(topo.pieces, dtype=np.int64),
        "c_groups": np.asarray(topo.groups, dtype=np.int64),
        "d_regions": np.asarray(topo.regions, dtype=np.int64),
    }


def region_names(topo: TopoMap) -> list[str]:
    """``R<r>`` per region, with the majority ground-truth place when the map has labels.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> region_names(demo_map(30))[:2]
    ['R0 · A', 'R1 · B']
    """
    out = [f"R{r}" for r in range(topo.n_regions)]
    if topo.labels is not None:
        for r in range(topo.n_regions):
            frames = topo.region_frames(r)
            if frames.size:
                label, _ = Counter(topo.labels[i] for i in frames).most_common(1)[0]
                out[r] = f"R{r} · {label}"
    return out


def similarity_image(topo: TopoMap, max_size: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """The map's similarity matrix (Balaska Eq. 4) on at most ``max_size`` evenly spaced frames.

    Returns
    -------
    S : (M, M) float32
    frames : (M,) int64
        The frames kept, increasing.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> S, frames = similarity_image(demo_map(60), max_size=20)
    >>> S.shape, frames[:3].tolist()
    ((20, 20), [0, 3, 6])
    """
    from topomap.similarity import similarity_matrix

    frames = subsample(len(topo), max_size)
    sig = topo.signatures
    sub = sig[frames] if hasattr(sig, "__getitem__") else np.asarray(sig)[frames]
    return similarity_matrix(sub), frames


def subsample(n: int, max_size: int) -> np.ndarray:
    """At most ``max_size`` evenly spaced indices of ``range(n)``, first and last included.

    Examples
    --------
    >>> subsample(10, 4).tolist()
    [0, 3, 6, 9]
    """
    if n <= max_size:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, max_size).round().astype(np.int64))


def runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each maximal run of equal consecutive labels.

    Examples
    --------
    >>> runs(np.array([0, 0, 1, 0]))
    [(0, 2), (2, 3), (3, 4)]
    """
    labels = np.asarray(labels)
    cut = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    edges = np.concatenate([[0], cut, [len(labels)]]).astype(np.int64)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]
