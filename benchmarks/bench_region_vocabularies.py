"""Per-region vocabularies: how close their words sit to the map, and how query votes agree.

A map of the synthetic world (cloudy traverse 0) is built once; then its per-region
vocabularies are fitted with each k-means++ seeding rule for binary rows (weights D, DBoW2's
rule, or D^2, the default; ``topomap.kernels.kmeans.BINARY_SEED_POWER``) and several seeds.
Reported per rule and seed: the share of query descriptors (sunny and night traverse 1, every
``--query-step``-th frame) whose nearest word belongs to the region of their exact nearest map
descriptor (what BoW voting approximates), the mean Hamming distance from map descriptors to
the nearest word of their own region, and the fit's CPU seconds (one thread).

    python benchmarks/bench_region_vocabularies.py [--frames 1600] [--seeds 0 1 2] [--work DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from benchcommon import simulated_runs

import topomap.kernels.kmeans as kmeans
from topomap.features import FeatureConfig, extract_features
from topomap.kernels.index import ExactIndex
from topomap.kernels.nn import prep_queries
from topomap.mapping import MapConfig, build_map
from topomap.region_vocabularies import fit_region_vocabularies


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--query-step", type=int, default=12)
    ap.add_argument("--work", type=Path, help="keep rendered worlds here (default: temp dir)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-rv-"))
    seqs = simulated_runs(work, args.frames)
    cache = work / "cache"
    feats = extract_features(seqs["map"], FeatureConfig(), cache_dir=cache, quiet=True)
    topo = build_map(seqs["map"], MapConfig(seed=0), features=feats, quiet=True)
    assert topo.vocabulary is not None
    regions = topo.regions[feats.frame_of_row()]
    paths = topo.vocabulary.ancestors(topo.vocabulary.words(feats.descriptors))
    exact = ExactIndex(feats.descriptors, True)
    queries = {}
    for name in ("sunny", "night"):
        q = extract_features(seqs[name], FeatureConfig(), cache_dir=cache, quiet=True)
        frames = range(0, len(q), args.query_step)
        rows = np.concatenate([np.arange(q.offsets[i], q.offsets[i + 1]) for i in frames])
        prepared = prep_queries(q.descriptors[rows], True)
        queries[name] = (prepared, regions[exact.search(prepared, two=False).i1])
    sample = np.random.default_rng(0).choice(len(regions), min(20000, len(regions)), False)
    print(f"map: {len(topo)} frames, {topo.n_regions} regions, {len(regions)} descriptors")
    print("rule  seed  agree sunny %  agree night %  distance bits  fit s CPU")
    summary = {}
    for power, rule in ((2, "D^2"), (1, "D")):
        kmeans.BINARY_SEED_POWER = power
        rows_out = []
        for seed in args.seeds:
            t0 = time.process_time()
            rv = fit_region_vocabularies(
                feats.descriptors, regions, True, seed=seed, workers=1, paths=paths
            )
            cpu = time.process_time() - t0
            words = ExactIndex(rv.words, True)
            agree = [
                float(np.mean(rv.word_regions[words.search(qd, two=False).i1] == truth))
                for qd, truth in queries.values()
            ]
            dist = []
            for r in rv.region_ids:
                own = sample[regions[sample] == r]
                index = ExactIndex(rv.words[rv.word_regions == r], True)
                dist.append(index.search(prep_queries(feats.descriptors[own], True), False).d1)
            d = float(np.concatenate(dist).mean())
            rows_out.append((*agree, d, cpu))
            print(
                f"{rule:4s}  {seed:4d}  {100 * agree[0]:13.2f}  {100 * agree[1]:13.2f}"
                f"  {d:13.3f}  {cpu:9.2f}"
            )
        summary[rule] = np.mean(rows_out, axis=0)
    kmeans.BINARY_SEED_POWER = 2
    for rule, (a_s, a_n, d, cpu) in summary.items():
        print(
            f"mean {rule:4s}: agree {100 * a_s:.2f} / {100 * a_n:.2f} %, "
            f"distance {d:.3f} bits, fit {cpu:.2f} s"
        )


if __name__ == "__main__":
    main()
