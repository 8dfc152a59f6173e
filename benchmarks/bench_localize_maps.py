"""Localization through real maps (issue 4 figures): synthetic cross-condition and Corridor.

1. Synthetic world: map from the cloudy traverse 0; queries = traverse 1 under sunny and
   night, and the map's own frames (sanity). % correct per place for feature voting and
   per-region BoW voting (regions mapped to places by the majority of their frames).
2. Corridor (real, ``../shared/data/corridor``): a similarity-only map of ``ref/`` (no
   odometry: ``merge="none"``), then ``query/`` localized; reported: the fraction of queries
   whose region contains one of their ground-truth ref frames.
3. Per-query milliseconds of both methods on the synthetic map, and their ratio.

    python benchmarks/bench_localize_maps.py [--frames 1600] [--work DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from topomap.datasets import shared_data_dir
from topomap.features import extract_features
from topomap.io.sequences import read_sequence
from topomap.localize import MapLocalizer, localization_accuracy, regions_to_places
from topomap.mapping import MapConfig, build_map


def _world(work: Path, name: str, frames: int, **kw) -> Path:
    from topomap.sim import simulate

    out = work / name
    if not (out / "manifest.json").is_file():
        simulate(out, frames=frames, quiet=True, **kw)
    return out


def synthetic(work: Path, frames: int, step: int) -> None:
    seq = read_sequence(_world(work, "map_cloudy", frames))
    t = time.perf_counter()
    topo = build_map(seq, MapConfig(), quiet=True)
    print(f"map: {len(seq)} frames -> {topo.n_regions} regions ({time.perf_counter() - t:.0f} s)")
    places = regions_to_places(topo.regions, seq.labels)
    map_true = read_sequence(work / "map_cloudy", poses=work / "map_cloudy" / "gt_poses.csv")
    every = np.arange(0, frames, step)
    queries = {
        "own frames": seq.subset(every),
        "sunny t1": read_sequence(
            _world(work, "q_sunny", frames, traverse=1, condition="sunny")
        ).subset(every),
        "night t1": read_sequence(
            _world(work, "q_night", frames, traverse=1, condition="night")
        ).subset(every),
    }
    for method in ("feature", "bow"):
        loc = MapLocalizer(topo, method=method)
        for name, q in queries.items():
            feats = extract_features(q, loc.feature_config, quiet=True)
            t = time.perf_counter()
            res = loc.localize_features(feats)
            ms = 1000 * (time.perf_counter() - t) / len(q)
            pred = np.array([r.region for r in res])
            score = localization_accuracy(pred, q.labels, places)
            per = "  ".join(f"{p} {v:.0f}" for p, v in score.per_place.items())
            # independent of how well the map's regions match the places: the region of the
            # map frame nearest to the query's true position
            qtrue = read_sequence(Path(q.source), poses=Path(q.source) / "gt_poses.csv")
            qpos = qtrue.positions[np.isin(qtrue.names, q.names)][:, :2]
            d = np.linalg.norm(qpos[:, None] - map_true.positions[None, :, :2], axis=2)
            agree = 100 * np.mean(pred == topo.regions[np.argmin(d, axis=1)])
            print(
                f"{method:<8}{name:<12}{score.overall:6.1f}% of places, {agree:5.1f}% region of "
                f"the nearest map frame ({ms:.1f} ms/query)  {per}"
            )


def corridor() -> None:
    data = shared_data_dir()
    if data is None:
        print("corridor: ../shared/data absent, skipped")
        return
    from topomap.io.retrieval_files import read_frame_ground_truth

    ref = read_sequence(data / "corridor/ref")
    query = read_sequence(data / "corridor/query")
    truth = read_frame_ground_truth(data / "corridor/ground_truth.csv")
    topo = build_map(ref, MapConfig(merge="none", levels=4), quiet=True)
    sizes = np.bincount(topo.regions) / len(topo.regions)
    # chance: a region drawn with probability = its share of frames holds a true ref
    chance = np.mean(
        [sum(sizes[r] for r in np.unique(topo.regions[truth[i]])) for i in range(len(query))]
    )
    print(
        f"\ncorridor: similarity-only map of ref/: {topo.n_regions} regions "
        f"(chance level {100 * chance:.1f}%)"
    )
    for method in ("feature", "bow"):
        res = MapLocalizer(topo, method=method).localize_sequence(query, quiet=True)
        hits = [
            r.region >= 0 and np.isin(truth[i], np.flatnonzero(topo.regions == r.region)).any()
            for i, r in enumerate(res)
        ]
        print(
            f"{method:<8} {100 * np.mean(hits):.1f}% of queries land in a region holding a true ref"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--work", type=Path, help="keep rendered worlds here (default: temp dir)")
    ap.add_argument("--query-step", type=int, default=4, help="localize every k-th frame")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="topomap-loc-"))
    synthetic(work, args.frames, args.query_step)
    corridor()


if __name__ == "__main__":
    main()
