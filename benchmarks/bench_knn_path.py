"""ARI of the default map of one sequence folder with and without ``MapConfig.knn_path``.

For runs at a higher frame rate than the default's ~5 Hz: the graph's k is raised to span
``--knn-path`` metres of odometry path (``topomap.mapping.knn_for``). Prints the frames'
mean spacing, then per build the k, ARI against the place labels, regions / places and
mapping CPU seconds. Features are cached in ``--cache``.

Usage (from the project root)::

    topomap simulate /tmp/rand1000_f8000 --building random --world-seed 1000 --frames 8000
    python benchmarks/bench_knn_path.py /tmp/rand1000_f8000 [--knn-path 2.78] [--cache DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

STAGES = ("vocabulary+bow", "graph", "communities", "temporal", "merge", "region_vocabularies")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--knn-path", type=float, default=2.78)
    ap.add_argument("--cache", type=Path, default=None)
    args = ap.parse_args()
    from topomap.evaluation import clustering_report
    from topomap.features import FeatureConfig, extract_features
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map_timed, knn_for

    seq = read_sequence(args.folder)
    assert seq.positions is not None and seq.labels is not None
    steps = np.linalg.norm(np.diff(seq.positions, axis=0), axis=1)
    print(f"{len(seq)} frames, {steps.mean():.4f} m apart on the odometry path")
    features = extract_features(seq, FeatureConfig(), cache_dir=args.cache, quiet=True)
    labels = list(seq.labels)
    for config in (MapConfig(), MapConfig(knn_path=args.knn_path)):
        res = build_map_timed(seq, config, features=features, quiet=True)
        cpu = sum(res.cpu_timings.get(k, 0.0) for k in STAGES)
        print(
            f"knn_path {config.knn_path}: k {knn_for(config, seq.positions)}, ARI "
            f"{clustering_report(res.map.regions, labels).ari:.3f}, regions "
            f"{res.map.n_regions} / {len(set(labels))}, mapping {cpu:.1f} CPU s"
        )


if __name__ == "__main__":
    main()
