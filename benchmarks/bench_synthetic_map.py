"""Mapping stages §4–§7 on the synthetic world, per place (METHODS.md §9; issue 3).

Runs features (cached) -> TF-IDF BoW -> dense similarity -> Louvain once, then compares, for
the best-modularity level (the paper) and every other dendrogram level, the merge methods
(``paper``, ``robust``) and back-merges (the paper's union, ``share`` s > 0), scored against
the world's place labels: per-place mis-clustered % (Balaska Table 2), mean and max, ARI,
NMI, number of regions.

Usage (from the project root)::

    python benchmarks/bench_synthetic_map.py [WORLD] [--backend igraph|python-louvain]
        [--shares 0 0.3 0.5] [--cache /tmp/fcache]

``WORLD`` defaults to /tmp/wf when it exists, else a world rendered with
``topomap.sim.simulate`` into a temporary folder (default parameters).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score

from topomap.communities import BACKENDS, modularity, renumber
from topomap.features import FeatureConfig, extract_features
from topomap.io.sequences import read_sequence
from topomap.mapping import MapConfig
from topomap.merge import back_merge, merge_pieces
from topomap.similarity import dense_graph, similarity_matrix
from topomap.temporal import temporal_split
from topomap.vocabulary import VocabularyTree


def misclustered(labels: np.ndarray, regions: np.ndarray) -> dict[str, float]:
    """Balaska Table 2: % of each place's frames not in the region holding most of them."""
    out = {}
    for place in np.unique(labels):
        _, counts = np.unique(regions[labels == place], return_counts=True)
        out[str(place)] = 100.0 * (1.0 - counts.max() / counts.sum())
    return out


def _world(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    default = Path("/tmp/wf")
    if (default / "labels.txt").exists():
        return default
    from topomap.sim import simulate

    return Path(simulate(Path(tempfile.mkdtemp()) / "w", quiet=True))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("world", nargs="?", help="rendered world folder (default /tmp/wf)")
    ap.add_argument("--backend", default="igraph", choices=("igraph", "python-louvain"))
    ap.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.3, 0.5])
    ap.add_argument("--cache", default="/tmp/fcache", help="feature cache folder")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    seq = read_sequence(_world(args.world))
    if seq.labels is None or seq.positions is None:
        raise SystemExit("the world needs labels and poses")
    labels = np.asarray(seq.labels)
    cfg = MapConfig()
    feats = extract_features(
        seq,
        FeatureConfig(detector=cfg.detector, n_features=cfg.n_features),
        cache_dir=Path(args.cache),
        quiet=True,
    )
    vocab = VocabularyTree(
        cfg.branching,
        cfg.levels,
        seed=cfg.seed,
        max_descriptors=cfg.vocabulary_descriptors,
        quiet=True,
    ).fit(feats.descriptors, feats.offsets)
    graph = dense_graph(similarity_matrix(vocab.transform(feats.descriptors, feats.offsets)))
    levels = [renumber(lv) for lv in BACKENDS.get(args.backend)(graph, resolution=1.0, seed=0)]
    q = [modularity(graph, lv) for lv in levels]
    best = max(range(len(levels)), key=lambda i: (round(q[i], 12), i))
    places = sorted(np.unique(labels).tolist())
    print(f"{len(labels)} frames, places {places}; backend {args.backend}, dense graph")
    head = f"{'level':>9s} {'merge':>6s} {'share':>5s} {'reg':>4s} {'ARI':>6s} {'NMI':>6s}"
    print(head + f" {'mis%':>5s} {'max%':>5s} | " + " ".join(f"{p:>5s}" for p in places))
    for i, comm in enumerate(levels):
        pieces = temporal_split(comm)
        tag = f"{i}{'*' if i == best else ' '}({comm.max() + 1:d})"
        for method in ("paper", "robust"):
            groups = merge_pieces(pieces, seq.positions, method=method).groups
            for share in args.shares:
                regions = back_merge(comm, pieces, groups, share=share)
                mis = misclustered(labels, regions)
                print(
                    f"{tag:>9s} {method:>6s} {share:5.2f} {regions.max() + 1:4d}"
                    f" {adjusted_rand_score(labels, regions):6.3f}"
                    f" {normalized_mutual_info_score(labels, regions):6.3f}"
                    f" {np.mean(list(mis.values())):5.1f} {max(mis.values()):5.1f} | "
                    + " ".join(f"{mis[p]:5.1f}" for p in places)
                )
    print(f"(* = best-modularity level, the paper's choice; {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
