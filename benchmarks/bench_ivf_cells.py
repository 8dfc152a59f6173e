"""BoW voting's inverted file: cells and probed cells against accuracy and time.

The default index over the per-region words has round(sqrt(K)) cells and scans the 16
nearest (``RegionBowLocalizer.n_probe``). Each setting below replaces it (the same seeded
cells for a given count) and localizes, one core:

- **synthetic**: the 1600-frame cloudy map of ``bench_realtime.py`` (``--work``, built there)
  and every 2nd frame of its own run, of the night traverse 1 and of a sunny traverse 1
  (rendered here); % by place and % of frames in the region exact BoW search gives;
- **bow_bench**: 300 simulated revisits of the 3000-image ORB set (``bench_localize.py``'s
  workload, 20 regions by place); % in their true region;
- **Corridor**: the similarity-only map of ``ref/`` (``bench_localize_maps.py``); % of queries
  in a region holding one of their true ref frames.

Also the rows scanned per query descriptor and the CPU ms per frame (batch).

    python benchmarks/bench_ivf_cells.py --work /tmp/realtime
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

# runnable from a checkout without installing the package
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from topomap.datasets import shared_data_dir
from topomap.features import extract_features
from topomap.io.mapfile import load_map
from topomap.io.sequences import read_sequence
from topomap.kernels.index import IVFIndex
from topomap.kernels.nn import prep_queries
from topomap.localize import MapLocalizer, localization_accuracy, regions_to_places

# (cells as a multiple of sqrt(K), cells probed); the first is the default
SETTINGS = [(1, 16), (1, 8), (2, 16), (2, 24), (2, 32), (4, 32)]


def use_cells(voting: Any, factor: int, n_probe: int) -> IVFIndex:
    """Replace the localizer's index by an inverted file of ``factor`` sqrt(K) cells."""
    words = voting.words_
    index = IVFIndex(
        words, True, n_probe, voting.seed, n_cells=round(factor * float(np.sqrt(len(words))))
    )
    voting._built = index
    return index


def rows_scanned(index: IVFIndex, q: np.ndarray) -> float:
    assert index.hamming is not None
    probes = index.hamming.probes(prep_queries(q, True).view(np.uint8), index.n_probe)
    return float(np.diff(index.starts)[probes].sum(axis=1).mean())


def synthetic(work: Path, cache: Path) -> None:
    from topomap.sim import simulate

    sunny = work / "query_sunny"
    if not (sunny / "manifest.json").is_file():
        simulate(sunny, frames=1600, condition="sunny", traverse=1, quiet=True)
    topo = load_map(work / "map.topomap")
    places = regions_to_places(topo.regions, topo.labels)
    sets = {}
    for name, path in (("own", work / "map"), ("night", work / "query"), ("sunny", sunny)):
        seq = read_sequence(path)
        seq = seq.subset(np.arange(0, len(seq), 2))
        sets[name] = (seq, extract_features(seq, cache_dir=cache, quiet=True))
    exact = MapLocalizer(topo, method="bow", search="exact")
    ref = {
        n: np.array([r.region for r in exact.localize_features(f)]) for n, (_, f) in sets.items()
    }
    line = "  exact search:"
    for n, (seq, _) in sets.items():
        line += f"  {n} {localization_accuracy(ref[n], seq.labels, places).overall:.2f}"
    print(f"synthetic ({len(topo.regions)}-frame map, {topo.n_regions} regions)\n{line}")
    loc = MapLocalizer(topo, method="bow")
    for factor, p in SETTINGS:
        index = use_cells(loc._localizer, factor, p)
        line = f"  {index.centres.n:5d} cells, {p:2d} probed:"
        for n, (seq, feats) in sets.items():
            c = time.thread_time()
            pred = np.array([r.region for r in loc.localize_features(feats)])
            ms = 1e3 * (time.thread_time() - c) / len(feats)
            acc = localization_accuracy(pred, seq.labels, places).overall
            line += f"  {n} {acc:.2f} (= exact {100 * np.mean(pred == ref[n]):.1f}, {ms:.2f} ms)"
        q = sets["night"][1].descriptors[:20000]
        print(f"{line}  rows/descriptor {rows_scanned(index, q):.0f}", flush=True)


def bow_bench(data: Path) -> None:
    import bench_localize as BL

    from topomap.localize import RegionBowLocalizer

    with np.load(data / "bow_bench" / "orb300_3000.npz") as z:
        desc, offsets = z["descriptors"], z["offsets"]
    n, rng = 3000, np.random.default_rng(0)
    frame_regions, resolved = BL.place_regions(desc, offsets, n, 20)
    rows = np.repeat(frame_regions, np.diff(offsets[: n + 1]))
    eligible = np.flatnonzero(resolved)
    sources = rng.choice(eligible, min(len(eligible), 300), replace=False)
    queries = BL.make_queries(desc, offsets, sources, keep=0.3, clutter=0.7, noise=0.15, rng=rng)
    truth, fs = frame_regions[sources], BL.feature_set(queries)
    exact = RegionBowLocalizer(search="exact", seed=0, workers=1).fit(
        desc[: offsets[n]], rows, True
    )
    ref = np.array([r.region for r in exact.localize_many(fs)])
    print(f"bow_bench (3000 images, 20 regions): exact search {100 * np.mean(ref == truth):.1f}")
    loc = RegionBowLocalizer.from_arrays(exact.to_arrays(), seed=0)
    for factor, p in SETTINGS:
        index = use_cells(loc, factor, p)
        c = time.thread_time()
        pred = np.array([r.region for r in loc.localize_many(fs)])
        ms = 1e3 * (time.thread_time() - c) / len(queries)
        print(
            f"  {index.centres.n:5d} cells, {p:2d} probed: {100 * np.mean(pred == truth):.1f} "
            f"(= exact {100 * np.mean(pred == ref):.1f}, {ms:.2f} ms)",
            flush=True,
        )


def corridor(data: Path, cache: Path) -> None:
    from topomap.io.retrieval_files import read_frame_ground_truth
    from topomap.mapping import PRESETS, build_map_timed

    ref_seq = read_sequence(data / "corridor/ref")
    query = read_sequence(data / "corridor/query")
    truth = read_frame_ground_truth(data / "corridor/ground_truth.csv")
    topo = build_map_timed(ref_seq, replace(PRESETS["bow"], merge="none", levels=4), quiet=True).map
    feats = extract_features(query, cache_dir=cache, quiet=True)

    def share(loc: MapLocalizer) -> float:
        res = loc.localize_features(feats)
        hits = [
            r.region >= 0 and np.isin(truth[i], np.flatnonzero(topo.regions == r.region)).any()
            for i, r in enumerate(res)
        ]
        return 100 * float(np.mean(hits))

    exact = share(MapLocalizer(topo, method="bow", search="exact"))
    print(f"Corridor ({topo.n_regions} regions, {len(query)} queries): exact search {exact:.1f}")
    loc = MapLocalizer(topo, method="bow")
    for factor, p in SETTINGS:
        index = use_cells(loc._localizer, factor, p)
        print(f"  {index.centres.n:5d} cells, {p:2d} probed: {share(loc):.1f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/topomap-realtime"))
    args = ap.parse_args(argv)
    cache = args.work / "cache"
    data = shared_data_dir()
    with threadpool_limits(1):
        if (args.work / "map.topomap").is_file():
            synthetic(args.work, cache)
        else:
            print(f"{args.work / 'map.topomap'} absent: run bench_realtime.py --work first")
        if data is None:
            print("../shared/data absent: bow_bench and Corridor skipped")
            return 0
        bow_bench(data)
        corridor(data, cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
