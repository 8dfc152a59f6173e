"""A hand-made map for examples, tests and the docs pictures (no pipeline needed)."""

from __future__ import annotations

import numpy as np

from topomap.types import TopoMap


def demo_map(n: int = 200, *, seed: int = 0) -> TopoMap:
    """A hand-made map of ``n`` frames round a loop of four places (examples, tests, docs).

    The robot drives a 10 m x 6 m ellipse twice through places A-D (one per quadrant); the
    signatures are sparse random words drawn from a per-place subset of a 64-word vocabulary,
    so the similarity matrix shows the places as blocks.

    Examples
    --------
    >>> m = demo_map(100)
    >>> len(m), m.n_regions, m.transitions.shape[1]
    (100, 4, 3)
    """
    import scipy.sparse as sp

    from topomap.mapping import region_keyframes, region_transitions

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0 * np.pi, n, endpoint=False)  # two laps
    pos = np.column_stack([5.0 * np.cos(t), 3.0 * np.sin(t), np.zeros(n)])
    pos[:, :2] += rng.normal(scale=0.05, size=(n, 2))
    place = (np.floor((t % (2 * np.pi)) / (np.pi / 2))).astype(np.int64)  # quadrant A-D
    regions = place.copy()
    # each stage differs from the next, as in the paper: communities mix both laps of a place
    # (and split place D by lap), pieces are their temporal runs, groups merge the pieces of a
    # place except the last one, which the back-merge then folds into its place
    communities = np.where((place == 3) & (t > 2 * np.pi), 4, place)
    pieces = np.concatenate([[0], np.cumsum(communities[1:] != communities[:-1])])
    piece_groups = np.array([int(regions[pieces == p][0]) for p in range(pieces.max() + 1)])
    piece_groups[-1] = piece_groups.max() + 1
    vocab = 64
    rows, cols, vals = [], [], []
    for i in range(n):
        words = rng.choice(16, size=6, replace=False) + 16 * place[i]
        rows += [i] * len(words)
        cols += list(words % vocab)
        vals += list(rng.random(len(words)) + 0.5)
    sig = sp.csr_matrix((vals, (rows, cols)), shape=(n, vocab), dtype=np.float32)
    norms = np.sqrt(np.asarray(sig.multiply(sig).sum(axis=1))).ravel()
    sig = sp.csr_matrix(sp.diags(1.0 / norms) @ sig, dtype=np.float32)
    return TopoMap(
        names=tuple(f"frame_{i:05d}" for i in range(n)),
        timestamps=np.arange(n, dtype=np.float64) * 0.5,
        positions=pos,
        headings=(t + np.pi / 2) % (2 * np.pi),
        communities=communities,
        pieces=pieces,
        piece_groups=piece_groups,
        regions=regions,
        keyframes=region_keyframes(regions, sig),
        transitions=region_transitions(regions),
        signatures=sig,
        features=None,
        vocabulary=None,
        region_vocabularies=None,
        modularity=0.5,
        config={},
        versions={},
        labels=tuple("ABCD"[p] for p in place),
        source="demo loop",
    )
