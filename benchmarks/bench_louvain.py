"""Louvain backends on one dense similarity graph: time and modularity.

The graph is the complete Balaska-similarity graph of N frames. With the real descriptors in
``../shared/data/bow_bench`` (ORB-300 of 3000 real images and variants) the BoW signatures come
from topomap's vocabulary tree; without them, from the synthetic world.

    python benchmarks/bench_louvain.py [--frames 2000] [--context 6]
        [--backends igraph dense python-louvain]

``--context`` is the temporal context of the default build (``MapConfig.context``; 0 = the
paper's single-frame signatures, a nearly uniform graph).

Times and modularities are relative to the first backend listed (``igraph`` by default);
``dense`` is topomap's NumPy Louvain on the dense matrix, the others are the reference
libraries. Timings include building each library's graph from the edge arrays.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from topomap.communities import BACKENDS, detect_communities
from topomap.datasets import shared_data_dir
from topomap.mapping import MapConfig
from topomap.similarity import context_similarity_matrix, dense_graph
from topomap.vocabulary import VocabularyTree


def signatures(n_frames: int):
    data = shared_data_dir()
    if data is not None and (data / "bow_bench/orb300_3000.npz").is_file():
        z = np.load(data / "bow_bench/orb300_3000.npz")
        desc, off = z["descriptors"], z["offsets"][: n_frames + 1]
        desc = desc[: off[-1]]
        source = f"bow_bench ORB-300, first {n_frames} images"
    else:
        import tempfile
        from pathlib import Path

        from topomap.features import extract_features
        from topomap.io.sequences import read_sequence
        from topomap.sim import simulate

        seq = read_sequence(simulate(Path(tempfile.mkdtemp()) / "w", frames=n_frames, quiet=True))
        f = extract_features(seq, quiet=True)
        desc, off = f.descriptors, f.offsets
        source = f"synthetic world, {n_frames} frames"
    vocab = VocabularyTree(10, 5, seed=0).fit(desc, off)
    return vocab.transform(desc, off), source


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument(
        "--backends", nargs="+", default=["igraph", "dense", "python-louvain", "leiden"]
    )
    ap.add_argument("--context", type=int, default=MapConfig().context)
    args = ap.parse_args()
    sig, source = signatures(args.frames)
    t = time.perf_counter()
    graph = dense_graph(context_similarity_matrix(sig, args.context))
    source += f", temporal context {args.context}"
    print(
        f"graph: {source}; {graph.n_nodes} nodes, {len(graph.weights)} edges "
        f"({time.perf_counter() - t:.1f} s to build)"
    )
    rows = []
    for name in args.backends:
        if name not in BACKENDS:
            raise SystemExit(f"unknown backend {name}")
        t = time.perf_counter()
        c = detect_communities(graph, backend=name, seed=0)
        dt = time.perf_counter() - t
        rows.append((name, dt, c.modularity, int(c.labels.max()) + 1))
    base_t, base_q = rows[0][1], rows[0][2]
    first = rows[0][0]
    print(
        f"{'backend':<16}{'seconds':>10}{'x ' + first:>14}{'modularity':>12}"
        f"{'dQ vs ' + first:>14}{'communities':>13}"
    )
    for name, dt, q, k in rows:
        dq = 100 * (q - base_q) / abs(base_q) if base_q else 0.0
        print(f"{name:<16}{dt:>10.2f}{dt / base_t:>14.2f}{q:>12.6f}{dq:>13.2f}%{k:>13}")
    qs = [r[2] for r in rows]
    print(f"modularity spread: {100 * (max(qs) - min(qs)) / max(qs):.2f}% of the best")


if __name__ == "__main__":
    main()
