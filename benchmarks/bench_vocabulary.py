"""Benchmark the vocabulary tree on ``bow_bench`` against the reference speeds of METHODS.md §2.

Like for like with the references: ORB-300 descriptors of 3000 images, K = 10, L = 5, vocabulary
trained on images 0-999, one core (BLAS threads pinned to 1 before NumPy is imported)::

    python benchmarks/bench_vocabulary.py                      # full run, a minute or two
    python benchmarks/bench_vocabulary.py --train-images 200 --images 600 --levels 4   # quick

Every figure is the best of ``--repeats`` runs, as wall-clock time and as this process's CPU
time (the machine may be shared: CPU time is the fairer "one core" figure, wall time the one a
user sees). The flat brute-force baseline is timed on ``--flat-images`` images spread over the
set and extrapolated per image (it costs O(descriptors × words)).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, like the reference measurements

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TypeVar  # noqa: E402

import numpy as np  # noqa: E402

try:
    import topomap  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from topomap.datasets import shared_data_dir  # noqa: E402
from topomap.vocabulary import VocabularyTree, flat_words  # noqa: E402

T = TypeVar("T")

# METHODS.md §2, measured on this machine (one core, same data, vocabulary on images 0-999)
REFERENCE = {
    "train_s": {"DBoW3": 12.0, "FBoW": 8.4, "NumPy": 30.0},
    "transform_ms": {"DBoW3": 0.25, "DBoW2": 0.25, "FBoW": 0.05, "NumPy": 0.38},
    "query_ms": {"DBoW3": 1.8, "NumPy sparse": 0.45},
    "load_ms": {"DBoW3": 23.0, "FBoW": 1.9, "DBoW2 (YAML)": 282_000.0},
}


def timed(fn: Callable[[], T], repeats: int) -> tuple[T, float, float]:
    """``fn()``'s result and its best wall time with the CPU time of that run (seconds)."""
    best = (np.inf, np.inf)
    out: T
    for _ in range(max(1, repeats)):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        w, c = time.perf_counter() - w, time.process_time() - c
        best = min(best, (w, c))
    return out, best[0], best[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="bow_bench .npz (default: shared data)")
    ap.add_argument("--train-images", type=int, default=1000, help="train on images 0..N-1")
    ap.add_argument("--images", type=int, default=3000, help="images transformed / queried")
    ap.add_argument("--branching", type=int, default=10)
    ap.add_argument("--levels", type=int, default=5)
    ap.add_argument("--max-descriptors", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--queries", type=int, default=300, help="query images (spread over the set)")
    ap.add_argument("--flat-images", type=int, default=10, help="images for the flat baseline")
    ap.add_argument("--repeats", type=int, default=3, help="best of N (training: once)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar while training")
    args = ap.parse_args(argv)

    path = args.data
    if path is None:
        root = shared_data_dir()
        if root is None:
            print("bow_bench not found: pass --data or set TOPOMAP_DATA", file=sys.stderr)
            return 1
        path = root / "bow_bench" / "orb300_3000.npz"
    data = np.load(path)
    x_all, off_all = data["descriptors"], data["offsets"]
    n_img = min(args.images, len(off_all) - 1)
    x, off = x_all[: off_all[n_img]], off_all[: n_img + 1]
    n_train = min(args.train_images, n_img)
    x_train, off_train = x[: off[n_train]], off[: n_train + 1]
    print(
        f"bow_bench: {n_img} images, {len(x):,} descriptors; training on images 0-{n_train - 1} "
        f"({len(x_train):,} descriptors); K={args.branching} L={args.levels}"
    )
    print(
        f"numpy {np.__version__}, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} "
        "cores (times: best wall / its CPU)"
    )

    voc = VocabularyTree(
        args.branching,
        args.levels,
        seed=args.seed,
        max_descriptors=args.max_descriptors,
        workers=1,  # one core, like the references (the tree does not depend on it)
        quiet=args.quiet,
    )
    _, train_w, train_c = timed(lambda: voc.fit(x_train, off_train), 1)
    print(f"  {voc.n_words_:,} words (of {args.branching**args.levels:,} possible)")

    # transform, all images in one call and one call per image
    db, tb_w, tb_c = timed(lambda: voc.transform(x, off), args.repeats)
    images = [(x[off[i] : off[i + 1]], np.array([0, off[i + 1] - off[i]])) for i in range(n_img)]

    def per_call() -> None:
        for d, o in images:
            voc.transform(d, o)

    _, tc_w, tc_c = timed(per_call, args.repeats)

    # query: transform one image, score it against every image through the inverted index
    # (words x images, so the product only touches the posting lists of the query's words),
    # then the top 10
    inverted = db.T.tocsr()
    q_ids = np.linspace(0, n_img - 1, min(args.queries, n_img)).astype(int)
    queries = [images[i] for i in q_ids]

    def query_all() -> list[np.ndarray]:
        tops = []
        for d, o in queries:
            scores = (voc.transform(d, o) @ inverted).toarray().ravel()
            top = np.argpartition(-scores, 10)[:10] if len(scores) > 10 else np.arange(len(scores))
            tops.append(top[np.argsort(-scores[top])])
        return tops

    tops, q_w, q_c = timed(query_all, args.repeats)
    self_top1 = np.mean([t[0] == i for t, i in zip(tops, q_ids, strict=True)])

    # load
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "voc.bundle"
        voc.save(p)
        size = p.stat().st_size
        loaded, ld_w, ld_c = timed(lambda: VocabularyTree.load(p), max(5, args.repeats))
        assert loaded.n_words_ == voc.n_words_

    # flat brute force over the same words, on a few images spread over the set
    f_ids = np.linspace(0, n_img - 1, min(args.flat_images, n_img)).astype(int)
    xf = np.concatenate([images[i][0] for i in f_ids])
    centres = voc.level_centres_[-1]
    flat, _, fl_c = timed(lambda: flat_words(xf, centres, voc.binary_), 1)
    tree, _, tr_c = timed(lambda: voc.words(xf), args.repeats)
    agree = float(np.mean(flat == tree))
    if voc.binary_:
        ham = (
            np.unpackbits(centres[tree] ^ xf, axis=1).sum(1),
            np.unpackbits(centres[flat] ^ xf, axis=1).sum(1),
        )
        dist_note = (
            f", mean Hamming to its word: tree {ham[0].mean():.1f} / flat {ham[1].mean():.1f}"
        )
    else:
        dist_note = ""

    full = (n_train, n_img, args.branching, args.levels) == (1000, 3000, 10, 5)
    if not full or args.max_descriptors != 200_000 or path.name != "orb300_3000.npz":
        print("  (not the reference set-up: the ratios below are indicative only)")
    ms = 1e3 / n_img
    rows = [
        ("training (s)", train_w, train_c, "train_s"),
        ("transform, one call for all (ms/image)", tb_w * ms, tb_c * ms, "transform_ms"),
        ("transform, one call per image (ms/image)", tc_w * ms, tc_c * ms, "transform_ms"),
        (f"query vs {n_img} images incl. transform (ms)", q_w * 1e3 / len(q_ids),
         q_c * 1e3 / len(q_ids), "query_ms"),
        (f"vocabulary load (ms, {size / 1e6:.1f} MB file)", ld_w * 1e3, ld_c * 1e3, "load_ms"),
    ]  # fmt: skip
    print()
    head = f"| {'measure':46s} | {'wall':>8s} | {'CPU':>8s} | {'reference':12s} | {'ref':>8s} |"
    print(head + " CPU/ref | wall/ref |")
    print("|" + "|".join("-" * n for n in (48, 10, 10, 14, 10, 9, 10)) + "|")
    for name, w, c, ref in rows:
        for j, (system, v) in enumerate(REFERENCE[ref].items()):
            left = (
                f"| {name:46s} | {w:8.3f} | {c:8.3f} |"
                if j == 0
                else f"| {'':46s} | {'':8s} | {'':8s} |"
            )
            print(f"{left} {system:12s} | {v:8.4g} | {c / v:7.2f} | {w / v:8.2f} |")
    nf = len(f_ids)
    print()
    print(
        f"flat brute force, {voc.n_words_:,} words, on {nf} images ({len(xf):,} descriptors), "
        f"extrapolated per image: {fl_c * 1e3 / nf:.1f} ms/image CPU vs tree words() "
        f"{tr_c * 1e3 / nf:.3f} ms/image on the same images -> tree {fl_c / tr_c:.0f}x faster; "
        f"tree word = exact nearest word for {agree:.1%} of descriptors{dist_note}"
    )
    print(f"query sanity: an image's top-1 is itself for {self_top1:.1%} of {len(q_ids)} queries")
    print(
        "notes: ratio < 1 = faster than the reference (units as in the measure's name). On a "
        "shared machine wall time includes waiting for a core, CPU time does not. DBoW3's query "
        "scores with L1 by default; "
        "here the score is the dot product of L2-normalised tf-idf vectors (cosine)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
