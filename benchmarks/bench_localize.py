"""Benchmark of the localization core on real ORB descriptors (no map file involved).

Workload (``../shared/data/bow_bench/orb300_3000.npz``, METHODS.md §2): the first
``--frames`` images form the map. Images 0-272 are real sequences (KITTI, two Corridor
traverses); images 273-2999 are crops / flips / brightness changes of them in random order.
Cutting the file into contiguous blocks would scatter every place over many regions (a
crop of image 40 in region 12, its brightness change in region 3...), so regions follow
places instead: each image takes the place of the base image it matches (see
``place_regions``), and places, in sequence order, are cut into ``--regions`` blocks.

Query frames are revisits simulated from map frames: a random ``--keep`` share of the source
frame's features, plus clutter (a ``--clutter`` share of the query) drawn from random other
images, every bit flipped with probability ``--noise`` (0.1 = 26 bits, a typical ORB match
distance; 0.15 = 38 bits, the default). The truth is the region of the source frame;
sources are frames whose place is resolved (flipped images, whose twins are scattered over
regions, stay in the map as distractors but are not queried).

Timing is one core (BLAS and OpenCV limited to ``--threads``), as METHODS.md's reference
speeds; the methods run interleaved in rounds so that a busy machine slows all alike.
``ms/query`` uses ``localize_many`` (frames searched in batches); ``one-at-a-time`` calls
``localize`` per frame, as a robot streaming frames would.

Run: ``python benchmarks/bench_localize.py [--frames 3000] [--queries 100]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

# runnable from a checkout without installing the package
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from topomap.datasets import shared_data_dir
from topomap.localize import FeatureVotingLocalizer, Localization, RegionBowLocalizer
from topomap.types import FeatureSet


def feature_set(frames: list[np.ndarray]) -> FeatureSet:
    """Binary FeatureSet of the given per-frame descriptors (keypoints are dummies)."""
    counts = np.array([len(f) for f in frames])
    m = int(counts.sum())
    return FeatureSet(
        keypoints=np.zeros((m, 2), np.float32),
        responses=np.zeros(m, np.float32),
        descriptors=np.concatenate(frames),
        offsets=np.r_[0, np.cumsum(counts)].astype(np.int64),
        binary=True,
    )


def make_queries(
    desc: np.ndarray,
    offsets: np.ndarray,
    sources: np.ndarray,
    *,
    keep: float,
    clutter: float,
    noise: float,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """Simulated revisits of the frames ``sources`` (see the module docstring)."""
    out = []
    for i in sources:
        own = desc[offsets[i] : offsets[i + 1]]
        own = own[rng.random(len(own)) < keep]
        n_clutter = round(len(own) * clutter / (1.0 - clutter))
        other = desc[rng.integers(0, len(desc), n_clutter)]
        q = np.vstack([own, other])
        flips = np.packbits(rng.random((len(q), 8 * q.shape[1])) < noise, axis=1)
        out.append(q ^ flips)
    return out


def base_places(
    desc: np.ndarray, offsets: np.ndarray, n: int, n_base: int = 273
) -> tuple[np.ndarray, np.ndarray]:
    """Place of each of the first ``n`` images: the base image (0 .. n_base-1) it matches.

    Feature voting with the base images as 273 candidate places, a vote share >= 0.1 (27x
    the uniform share; the shares are bimodal, with a gap between 0.06 and 0.1). Crops and
    brightness changes match; flips do not (ORB is not mirror-invariant) and stay places of
    their own. Returns the places and a mask of the images whose place is resolved (base
    images and matched variants).
    """
    place = np.arange(n)
    n_base = min(n_base, n)
    resolved = np.arange(n) < n_base
    if n > n_base:
        rows = np.repeat(np.arange(n_base), np.diff(offsets[: n_base + 1]))
        loc = FeatureVotingLocalizer(search="approx").fit(desc[: offsets[n_base]], rows, True)
        found = loc.localize_many(
            feature_set([desc[offsets[i] : offsets[i + 1]] for i in range(n_base, n)])
        )
        for i, r in zip(range(n_base, n), found, strict=True):
            if r.confidence >= 0.1:
                place[i] = r.region
                resolved[i] = True
    return place, resolved


def place_regions(
    desc: np.ndarray, offsets: np.ndarray, n: int, n_regions: int, n_base: int = 273
) -> tuple[np.ndarray, np.ndarray]:
    """Region of each of the first ``n`` images, consistent with places.

    An image's place is the base image it matches (:func:`base_places`). Places, in base
    order (= sequence order), are cut into ``n_regions`` blocks of about equal frame counts.
    Returns the regions and a mask of the images whose place is resolved (base images and
    matched variants); flips of one base are twins of each other that this does not
    resolve, so they make ambiguous queries.
    """
    place, resolved = base_places(desc, offsets, n, n_base)
    _, inverse, counts = np.unique(place, return_inverse=True, return_counts=True)
    start = np.cumsum(counts) - counts  # frames before each place
    place_region = np.minimum(start * n_regions // n, n_regions - 1)
    return place_region[inverse], resolved


def timed_rounds(
    methods: dict[str, FeatureVotingLocalizer | RegionBowLocalizer],
    queries: list[np.ndarray],
    rounds: int,
) -> tuple[dict[str, list[Localization]], dict[str, float]]:
    """Localize ``queries`` with every method, interleaved in ``rounds`` slices of queries,
    so that load changes on a shared machine hit all methods alike. Returns results and
    seconds per method."""
    results: dict[str, list[Localization]] = {name: [] for name in methods}
    seconds = dict.fromkeys(methods, 0.0)
    for part in np.array_split(np.arange(len(queries)), rounds):
        fs = feature_set([queries[i] for i in part])
        for name, loc in methods.items():
            t = time.perf_counter()
            results[name] += loc.localize_many(fs)
            seconds[name] += time.perf_counter() - t
    return results, seconds


def cv2_vs_numpy(desc: np.ndarray, rng: np.random.Generator) -> None:
    """ns per distance of the exact searches (faiss for Hamming, NumPy + BLAS for L2) against
    OpenCV's brute-force matcher."""
    xb = desc[rng.choice(len(desc), min(len(desc), 100_000), replace=False)]
    xf = rng.normal(size=(20_000, 128)).astype(np.float32)
    for what, x, q, norm in (
        ("Hamming (ORB)", xb, desc[:300], cv2.NORM_HAMMING),
        ("L2 (128-D)", xf, xf[:300] + 0.1, cv2.NORM_L2),
    ):
        loc = FeatureVotingLocalizer().fit(x, np.zeros(len(x), np.int64), norm == cv2.NORM_HAMMING)
        bf = cv2.BFMatcher(norm)
        t_np, t_cv = np.inf, np.inf
        for _ in range(3):  # interleaved, best of 3: robust to a busy machine
            t = time.perf_counter()
            loc.localize(q)
            t_np = min(t_np, time.perf_counter() - t)
            t = time.perf_counter()
            bf.match(q, x)
            t_cv = min(t_cv, time.perf_counter() - t)
        n = len(q) * len(x)
        print(
            f"exact {what} kernel: topomap {t_np / n * 1e9:.2f} ns/distance, "
            f"cv2.BFMatcher {t_cv / n * 1e9:.2f} ns/distance"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000, help="map frames (images 0..frames-1)")
    ap.add_argument("--regions", type=int, default=20, help="contiguous blocks of map frames")
    ap.add_argument("--queries", type=int, default=100, help="simulated revisits")
    ap.add_argument("--keep", type=float, default=0.3, help="share of source features kept")
    ap.add_argument("--clutter", type=float, default=0.7, help="share of clutter in a query")
    ap.add_argument("--noise", type=float, default=0.15, help="bit flip probability")
    ap.add_argument("--streamed", type=int, default=10, help="queries timed one at a time")
    ap.add_argument("--threads", type=int, default=1, help="BLAS / OpenCV threads")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", type=Path, default=None, help="orb300_3000.npz")
    args = ap.parse_args(argv)

    path = args.data
    if path is None:
        root = shared_data_dir()
        path = None if root is None else root / "bow_bench" / "orb300_3000.npz"
    if path is None or not path.is_file():
        print("bow_bench/orb300_3000.npz not found (set TOPOMAP_DATA or pass --data)")
        return 1
    cv2.setNumThreads(args.threads)
    with np.load(path) as z:
        desc, offsets = z["descriptors"], z["offsets"]
    n_images = len(offsets) - 1
    n = min(args.frames, n_images)
    m = int(offsets[n])
    x = desc[:m]
    rng = np.random.default_rng(args.seed)
    print(
        f"map: {n} frames, {m} ORB descriptors, {args.regions} regions; "
        f"{args.queries} queries (keep {args.keep}, clutter {args.clutter}, noise {args.noise}); "
        f"{args.threads} thread(s)"
    )

    with threadpool_limits(args.threads):
        cv2_vs_numpy(desc, rng)
        t = time.perf_counter()
        frame_regions, resolved = place_regions(desc, offsets, n, args.regions)
        n_matched = int(resolved[273:].sum())
        row_regions = np.repeat(frame_regions, np.diff(offsets[: n + 1]))
        sizes = np.unique(frame_regions, return_counts=True)[1]
        print(
            f"regions by place: {n_matched} of {max(0, n - 273)} variant images matched to "
            f"their base image ({time.perf_counter() - t:.1f} s); frames per region "
            f"{sizes.min()}-{sizes.max()}"
        )
        # queries: revisits of frames whose place is known (not of unmatched flips)
        eligible = np.flatnonzero(resolved)
        sources = rng.choice(eligible, min(len(eligible), args.queries), replace=False)
        queries = make_queries(
            desc, offsets, sources, keep=args.keep, clutter=args.clutter, noise=args.noise, rng=rng
        )
        truth = frame_regions[sources]

        fitted: dict[str, FeatureVotingLocalizer | RegionBowLocalizer] = {}
        fit_s: dict[str, float] = {}
        for name, loc in {
            "feature exact": FeatureVotingLocalizer(seed=args.seed),
            "feature approx": FeatureVotingLocalizer(search="approx", seed=args.seed),
            "bow exact": RegionBowLocalizer(search="exact", seed=args.seed, workers=args.threads),
        }.items():
            t = time.perf_counter()
            fitted[name] = loc.fit(x, row_regions, True).build_index()
            fit_s[name] = time.perf_counter() - t
        # BoW with its default search reuses the stored vocabularies, as a map load would
        t = time.perf_counter()
        bow = fitted["bow exact"]
        assert isinstance(bow, RegionBowLocalizer)
        default = RegionBowLocalizer.from_arrays(*bow.to_arrays(), seed=args.seed).build_index()
        fitted[f"bow {default.search} (default)"] = default
        fit_s[f"bow {default.search} (default)"] = fit_s["bow exact"] + time.perf_counter() - t
        print(
            f"BoW words: {len(bow.words_)} ({len(bow.words_) / m:.3f} of the map descriptors); "
            f"vocabularies {fit_s['bow exact']:.1f} s ({args.threads} thread(s))"
        )

        results, seconds = timed_rounds(fitted, queries, rounds=4)
        streamed = queries[: args.streamed]
        rows = []
        for name, loc in fitted.items():
            t = time.perf_counter()
            for q in streamed:
                loc.localize(q)
            one_ms = (time.perf_counter() - t) / max(1, len(streamed)) * 1e3
            pred = np.array([r.region for r in results[name]])
            rows.append((name, fit_s[name], seconds[name] / len(queries) * 1e3, one_ms, pred))

    exact_pred = rows[0][4]
    exact_ms = rows[0][2]
    exact_acc = 100.0 * np.mean(exact_pred == truth)
    print()
    print(
        f"{'method':<23}{'fit s':>7}{'ms/query':>10}{'one-at-a-time':>15}"
        f"{'accuracy %':>12}{'agree % w/ exact':>18}{'mean conf':>11}"
    )
    for name, fit, batch_ms, one_ms, pred in rows:
        acc = 100.0 * np.mean(pred == truth)
        agree = 100.0 * np.mean(pred == exact_pred)
        conf = np.mean([r.confidence for r in results[name]])
        print(
            f"{name:<23}{fit:>7.1f}{batch_ms:>10.1f}{one_ms:>15.1f}"
            f"{acc:>12.1f}{agree:>18.1f}{conf:>11.2f}"
        )
    print("\nagainst exact feature voting (acceptance for BoW: >= 5x faster, >= 98% of accuracy)")
    for name, _, batch_ms, _, pred in rows[1:]:
        acc = 100.0 * np.mean(pred == truth)
        print(
            f"{name:<23} {batch_ms:6.1f} vs {exact_ms:6.1f} ms/query = {exact_ms / batch_ms:5.1f}x "
            f"faster; accuracy {acc:5.1f}% vs {exact_acc:5.1f}% = keeps "
            f"{100 * acc / max(exact_acc, 1e-9):5.1f}%"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
