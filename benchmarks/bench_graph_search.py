"""The default kNN graph's neighbours: exact (every pair scored) against HNSW candidates.

The graph the default map's communities come from: each frame's 50 nearest frames by
histogram intersection of its colour histogram averaged over the temporal context (the
``MapConfig()`` defaults), over ``freiburg`` traverses joined into one sequence as
``bench_scale.py --stream`` stores them (``WORK/stream``; run that first). Per size: CPU
seconds of :func:`topomap.similarity.knn_graph` (exact, up to ``--exact-max`` frames) and of
:func:`topomap.similarity.approximate_knn_graph`; recall@k of the approximate neighbour lists
(the share of each frame's exact k nearest that its approximate k hold, averaged over the
frames; ties in the exact lists go to the lower frame index); the share of the exact
symmetrised graph's edges the approximate one has, and of its edges that are exact ones.

Usage (from the project root)::

    python benchmarks/bench_graph_search.py [--sizes 3200 8000 16000 49600]
        [--exact-max 16000] [--knn 50] [--work /tmp/scale] [--ef 128] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_scale import ROUTE, load_streamed


def histograms(work: Path, frames: int) -> np.ndarray:
    """The colour histograms of the first ``frames`` frames of the stored traverses."""
    parts = []
    for i in range(-(-frames // ROUTE)):
        _, fs = load_streamed(work / "stream" / f"fr_cloudy_t{i}_f{ROUTE}.bundle")
        parts.append(np.asarray(fs.histograms, dtype=np.float32))
    return np.concatenate(parts)[:frames]


def exact_lists(x: np.ndarray, k: int, block: int = 1024) -> np.ndarray:
    """(N, k) each frame's exact k nearest by the default's kernel (ties: lower index)."""
    from topomap.kernels.nn import top_k_mask
    from topomap.signatures.colour import intersection_similarity

    out = np.empty((len(x), k), np.int64)
    for start in range(0, len(x), block):
        stop = min(start + block, len(x))
        s = intersection_similarity(x[start:stop], x)
        s[np.arange(stop - start), np.arange(start, stop)] = -np.inf
        _, c = np.nonzero(top_k_mask(s, k))
        out[start:stop] = c.reshape(stop - start, k)
    return out


def measure(x: np.ndarray, k: int, exact: bool, ef: int) -> dict[str, Any]:
    import topomap.kernels.hnsw as hnsw
    from topomap.signatures.colour import intersection_similarity
    from topomap.similarity import approximate_knn_graph, approximate_knn_lists, knn_graph

    hnsw.EF_SEARCH = ef
    row: dict[str, Any] = {"frames": len(x), "ef_search": ef}
    t, w = time.process_time(), time.perf_counter()
    g = approximate_knn_graph(x, k, intersection_similarity, metric="l1")
    row["approx_cpu_s"], row["approx_wall_s"] = time.process_time() - t, time.perf_counter() - w
    row["approx_edges"] = len(g.edges)
    if not exact:
        return row
    t, w = time.process_time(), time.perf_counter()
    e = knn_graph(x, k, similarity=intersection_similarity)
    row["exact_cpu_s"], row["exact_wall_s"] = time.process_time() - t, time.perf_counter() - w
    row["exact_edges"] = len(e.edges)
    ke = e.edges[:, 0] * len(x) + e.edges[:, 1]
    ka = g.edges[:, 0] * len(x) + g.edges[:, 1]
    common = len(np.intersect1d(ke, ka))
    row["edge_recall"], row["edge_precision"] = common / len(ke), common / len(ka)
    ids, _ = approximate_knn_lists(x, k, intersection_similarity, metric="l1")
    true = exact_lists(x, k)
    hits = [len(np.intersect1d(a, b)) for a, b in zip(ids, true, strict=True)]
    row["recall_at_k"] = float(np.mean(hits)) / k
    row["frames_below_0_9"] = float(np.mean(np.asarray(hits) < 0.9 * k))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3200, 8000, 16000, 49600])
    ap.add_argument("--exact-max", type=int, default=16000)
    ap.add_argument("--knn", type=int, default=50)
    ap.add_argument("--ef", type=int, nargs="+", default=[128], help="efSearch values")
    ap.add_argument("--work", type=Path, default=Path("/tmp/scale"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from topomap.mapping import MapConfig
    from topomap.similarity import temporal_context

    context = MapConfig().context
    rows = []
    for size in args.sizes:
        h = histograms(args.work, size)
        x = np.asarray(temporal_context(h, context, normalise=False), dtype=np.float32)
        for ef in args.ef:
            row = measure(x, args.knn, size <= args.exact_max, ef)
            rows.append(row)
            if not args.json:
                print(
                    " ".join(
                        f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}"
                        for k, v in row.items()
                    ),
                    flush=True,
                )
    if args.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
