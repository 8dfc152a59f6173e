"""The vocabulary tree's k-means++ seeding rule: DBoW2's D against D^2 for binary nodes.

The tree seeds its binary nodes with weights D (``topomap.kernels.kmeans.TREE_SEED_POWER``
= 1, DBoW2's rule); every other seeder uses D^2. This script fits the tree with each rule
(the exponent switched for the run, nothing else changes) and several seeds, and reports:

* ``bow_bench`` (``../shared/data/bow_bench/orb300_3000.npz``, METHODS.md §2; K = 10, L = 5,
  trained on images 0-999 as there): the tree's words, the training CPU seconds, the mean
  Hamming distance from held-out descriptors (images 1000-2999, a sample) to the word the
  tree gives them and to the exact nearest word of the same vocabulary, the share for which
  those agree, and BoW retrieval: every held-out image whose place is resolved (it matches
  a base image 0-272 by feature voting, ``bench_localize.base_places``) queries the 273 base
  images with TF-IDF rows; Recall@1 = its top match is its base image.
* ``freiburg`` (the synthetic world, ``--frames`` frames; skipped with ``--frames 0``): a
  map of the cloudy traverse 0 built with each ``--presets`` configuration (``default``: the
  tree gives the node descriptor and the per-region vocabularies' paths; ``bow``: its words
  make the communities too) and each rule (the map's seed = the tree's seed), its ARI
  against the rooms, and BoW localization (the map's
  per-region vocabularies, whose leaves follow the tree) of every ``--query-step``-th frame
  of traverse 1, sunny and night: % of frames in a region of their room.

    python benchmarks/bench_tree_seeding.py [--seeds 0 1 2] [--frames 1600] [--work DIR]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, like bench_vocabulary.py

import argparse  # noqa: E402
import itertools  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_localize import base_places  # noqa: E402
from benchcommon import simulated_runs  # noqa: E402

import topomap.kernels.kmeans as kmeans  # noqa: E402
from topomap.datasets import shared_data_dir  # noqa: E402
from topomap.vocabulary import VocabularyTree, flat_words  # noqa: E402

RULES = ((1, "D"), (2, "D^2"))


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.unpackbits(a ^ b, axis=1).sum(axis=1)


def bow_bench(path: Path, seeds: list[int], sample: int, flat_sample: int) -> None:
    data = np.load(path)
    x, off = data["descriptors"], data["offsets"]
    n_img, n_base, n_train = len(off) - 1, 273, 1000
    place, resolved = base_places(x, off, n_img, n_base)
    held = np.arange(n_train, n_img)
    held = held[resolved[held] & (place[held] != held)]
    rng = np.random.default_rng(0)
    rows = np.sort(rng.choice(np.arange(off[n_train], len(x)), sample, replace=False))
    flat_rows = rows[rng.choice(len(rows), flat_sample, replace=False)]
    print(
        f"bow_bench: trained on images 0-{n_train - 1} ({off[n_train]:,} descriptors), "
        f"{len(held)} held-out queries with a resolved base image, {sample:,} held-out "
        f"descriptors ({flat_sample:,} for the exact nearest word)"
    )
    print("rule  seed  words    train s CPU  to tree word  to nearest word  same word %  R@1 %")
    summary: dict[str, list[tuple[float, ...]]] = {}
    for power, rule in RULES:
        kmeans.TREE_SEED_POWER = power
        for seed in seeds:
            voc = VocabularyTree(10, 5, seed=seed, max_descriptors=200_000, workers=1)
            t0 = time.process_time()
            voc.fit(x[: off[n_train]], off[: n_train + 1])
            cpu = time.process_time() - t0
            centres = voc.level_centres_[-1]
            to_tree = float(hamming(centres[voc.words(x[rows])], x[rows]).mean())
            tree_w = voc.words(x[flat_rows])
            flat_w = flat_words(x[flat_rows], centres, True)
            to_flat = float(hamming(centres[flat_w], x[flat_rows]).mean())
            same = float(np.mean(tree_w == flat_w))
            db = voc.transform(x[: off[n_base]], off[: n_base + 1])
            q_off = np.r_[0, np.cumsum(off[held + 1] - off[held])]
            q_x = np.concatenate([x[off[i] : off[i + 1]] for i in held])
            scores = (voc.transform(q_x, q_off) @ db.T).toarray()
            r1 = float(np.mean(scores.argmax(axis=1) == place[held]))
            row = (voc.n_words_, cpu, to_tree, to_flat, 100 * same, 100 * r1)
            summary.setdefault(rule, []).append(row)
            print(
                f"{rule:4s}  {seed:4d}  {row[0]:6d}  {cpu:12.1f}  {to_tree:12.3f}  "
                f"{to_flat:15.3f}  {row[4]:11.2f}  {row[5]:5.2f}"
            )
    kmeans.TREE_SEED_POWER = 1
    for rule, rows_out in summary.items():
        m = np.mean(rows_out, axis=0)
        print(
            f"mean {rule:4s}: {m[0]:.0f} words, train {m[1]:.1f} s, to tree word {m[2]:.3f} "
            f"bits, to nearest word {m[3]:.3f} bits, same word {m[4]:.2f} %, R@1 {m[5]:.2f} %"
        )


def freiburg(
    frames: int, seeds: list[int], query_step: int, presets: list[str], work: Path
) -> None:
    from topomap.evaluation import clustering_report
    from topomap.evaluation.localization import localization_accuracy, regions_to_places
    from topomap.features import FeatureConfig, extract_features
    from topomap.localize.maplocalizer import MapLocalizer
    from topomap.mapping import PRESETS, build_map

    seqs = simulated_runs(work / f"freiburg-{frames}", frames)
    cache = work / "cache"
    feats = {
        n: extract_features(s, FeatureConfig(), cache_dir=cache, quiet=True)
        for n, s in seqs.items()
    }
    picks = {n: np.arange(0, len(seqs[n]), query_step) for n in ("sunny", "night")}
    queries = {n: feats[n].subset(p) for n, p in picks.items()}
    truth = {n: [seqs[n].labels[i] for i in p] for n, p in picks.items()}
    print(
        f"\nfreiburg: map of {frames} frames (cloudy traverse 0), {len(picks['sunny'])} sunny "
        f"and {len(picks['night'])} night queries (traverse 1), BoW localization"
    )
    print("preset   rule  seed  regions  ARI     sunny %  night %  build s CPU")
    summary: dict[tuple[str, str], list[tuple[float, ...]]] = {}
    for preset, (power, rule) in itertools.product(presets, RULES):
        kmeans.TREE_SEED_POWER = power
        for seed in seeds:
            config = replace(PRESETS[preset], seed=seed)
            t0 = time.process_time()
            topo = build_map(seqs["map"], config, features=feats["map"], quiet=True)
            cpu = time.process_time() - t0
            ari = clustering_report(topo.regions, seqs["map"].labels).ari
            places = regions_to_places(topo.regions, seqs["map"].labels)
            loc = MapLocalizer(topo, method="bow")
            acc = []
            for name in ("sunny", "night"):
                found = np.array([r.region for r in loc.localize_features(queries[name])])
                acc.append(localization_accuracy(found, truth[name], places).overall)
            row = (topo.n_regions, ari, *acc, cpu)
            summary.setdefault((preset, rule), []).append(row)
            print(
                f"{preset:7s}  {rule:4s}  {seed:4d}  {topo.n_regions:7d}  {ari:.3f}  "
                f"{acc[0]:7.2f}  {acc[1]:7.2f}  {cpu:11.1f}"
            )
    kmeans.TREE_SEED_POWER = 1
    for (preset, rule), rows_out in summary.items():
        m = np.mean(rows_out, axis=0)
        print(
            f"mean {preset} {rule}: {m[0]:.1f} regions, ARI {m[1]:.3f}, localized "
            f"{m[2]:.2f} % sunny, {m[3]:.2f} % night, build {m[4]:.1f} s"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--sample", type=int, default=100_000, help="held-out descriptors")
    ap.add_argument("--flat-sample", type=int, default=5_000, help="of them, for exact words")
    ap.add_argument("--frames", type=int, default=1600, help="freiburg map frames (0: skip)")
    ap.add_argument("--presets", nargs="+", default=["default", "bow"], help="map presets")
    ap.add_argument("--query-step", type=int, default=12)
    ap.add_argument("--work", type=Path, help="keep rendered worlds here (default: temp dir)")
    ap.add_argument("--skip-bow-bench", action="store_true")
    args = ap.parse_args()
    if not args.skip_bow_bench:
        root = shared_data_dir()
        if root is None or not (root / "bow_bench" / "orb300_3000.npz").is_file():
            print("bow_bench not found: skipped (set TOPOMAP_DATA)")
        else:
            bow_bench(
                root / "bow_bench" / "orb300_3000.npz", args.seeds, args.sample, args.flat_sample
            )
    if args.frames > 0:
        work = args.work or Path(tempfile.mkdtemp(prefix="bench-tree-seeding-"))
        freiburg(args.frames, args.seeds, args.query_step, args.presets, work)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
