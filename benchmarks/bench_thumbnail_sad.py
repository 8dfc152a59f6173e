"""Thumbnail SAD matrix at SeqSLAM scale: 4000 x 4000 thumbnails of 64 x 32 = 2048 values.

Times the exact float SAD of SciPy's compiled ``cdist(..., "cityblock")`` (one thread) against
:func:`topomap.signatures.thumbnail.sad_similarity` (values rounded to a shared 256-level grid,
uint8 SAD in OpenCV's SIMD ``batchDistance``, OpenCV's threads), wall and CPU seconds, the
ratio, and the whole SeqSLAM job (matrix + trajectory search). The machine may be shared, so
CPU seconds are the steadier figure. Then the error of the quantised matrix against the exact
one (max absolute, max relative) on these thumbnails, and, when the shared real data is
present, on the corridor traverses with the per-query best match.

Inputs are random log-normal images (heavy-tailed, like edges and highlights) patch-normalised
like real thumbnails (8 x 8 patches), so they span the range real thumbnails do (up to
|x| = sqrt(63)) and get the same grid step, 1/16 (uniform noise would get a finer one, 1/32).
The SAD kernel's speed does not depend on the values.

Run (from the project root, topomap installed or ``PYTHONPATH=.``)::

    python benchmarks/bench_thumbnail_sad.py              # 4000 x 4000, cdist in full (~20-30 s)
    python benchmarks/bench_thumbnail_sad.py --rows 500   # cdist on 500 rows, scaled
"""

from __future__ import annotations

import argparse
import glob
import time
from collections.abc import Callable

import cv2
import numpy as np
from scipy.spatial.distance import cdist

from topomap.datasets import shared_data_dir
from topomap.sequence import seqslam
from topomap.signatures.thumbnail import (
    patch_normalise,
    power_of_two_grid,
    sad_similarity,
    thumbnail,
)


def random_thumbnails(n: int, seed: int, width: int = 64, height: int = 32) -> np.ndarray:
    """(n, height * width) float32 patch-normalised log-normal noise images."""
    rng = np.random.default_rng(seed)
    imgs = rng.lognormal(0.0, 1.0, (n, height, width)).astype(np.float32)
    # patch-normalise all at once (same arithmetic as patch_normalise, which takes one image)
    blocks = imgs.reshape(n, height // 8, 8, width // 8, 8)
    blocks = (blocks - blocks.mean(axis=(2, 4), keepdims=True)) / blocks.std(
        axis=(2, 4), keepdims=True
    )
    out = blocks.reshape(n, height * width).astype(np.float32)
    np.testing.assert_allclose(out[0], patch_normalise(imgs[0], 8).ravel(), atol=1e-5)
    return out


def timed(fn: Callable[[], np.ndarray], repeats: int) -> tuple[np.ndarray, float, float]:
    """Result, best wall and best CPU seconds over ``repeats`` runs."""
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return result, min(walls), min(cpus)


def exact_sad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The previous exact float32 answer via SciPy (float64 inside)."""
    return (-cdist(a, b, "cityblock") / a.shape[1]).astype(np.float32)


def errors(new: np.ndarray, exact: np.ndarray) -> str:
    err = np.abs(new.astype(np.float64) - exact)
    nonzero = exact != 0
    rel = err[nonzero] / np.abs(exact[nonzero])
    return f"max abs error {err.max():.2e} (mean {err.mean():.1e}), max relative {rel.max():.2e}"


def bench(n: int, rows: int, repeats: int) -> None:
    db, q = random_thumbnails(n, 1), random_thumbnails(n, 2)
    print(
        f"## SAD matrix, {n} x {n} thumbnails of {db.shape[1]} values ({cv2.getNumThreads()} "
        "OpenCV threads)"
    )
    rows = min(rows, n)
    exact, wall_old, cpu_old = timed(lambda: exact_sad(db[:rows], q), 1)
    wall_old, cpu_old = wall_old * n / rows, cpu_old * n / rows
    scaled = "" if rows == n else f" (from {rows} rows)"
    print(
        f"exact float, scipy cdist city-block:  wall {wall_old:6.2f} s  CPU {cpu_old:6.2f} s"
        + scaled
    )
    sad_similarity(db[:50], q[:50])  # warm up OpenCV's thread pool
    new, wall_new, cpu_new = timed(lambda: sad_similarity(db, q), repeats)
    print(
        f"sad_similarity (uint8 grid, OpenCV):  wall {wall_new:6.2f} s  CPU {cpu_new:6.2f} s"
        f"  (best of {repeats})"
    )
    print(f"speed-up: wall x{wall_old / wall_new:.1f}, CPU x{cpu_old / cpu_new:.1f}")

    def matrix_and_search() -> np.ndarray:
        return seqslam(-sad_similarity(db, q), ds=10).best_db

    _, wall, cpu = timed(matrix_and_search, 1)
    print(
        f"matrix + SeqSLAM search (ds 10):     wall {wall:6.2f} s  CPU {cpu:6.2f} s"
        "  (C++ SeqSLAM anchor: ~6 s)"
    )
    lo, hi = min(db.min(), q.min()), max(db.max(), q.max())
    print(f"error vs exact on {rows} x {n}: {errors(new[:rows], exact.astype(np.float64))}")
    print(
        f"(values in [{lo:.2f}, {hi:.2f}], grid step {power_of_two_grid(float(lo), float(hi))[0]})"
    )
    print()


def bench_corridor() -> None:
    data = shared_data_dir()
    if data is None or not (data / "corridor").is_dir():
        print("(corridor data not found: skipping the real-data check)")
        return
    root = data / "corridor"
    ref = np.array([thumbnail(cv2.imread(p)) for p in sorted(glob.glob(str(root / "ref/*.jpg")))])
    qry = np.array([thumbnail(cv2.imread(p)) for p in sorted(glob.glob(str(root / "query/*.jpg")))])
    new = sad_similarity(ref, qry)
    exact = -cdist(ref, qry, "cityblock") / ref.shape[1]
    agree = np.mean(np.argmax(new, axis=0) == np.argmax(exact, axis=0))
    print(f"## Real corridor traverses, {len(ref)} database x {len(qry)} query thumbnails")
    print(errors(new, exact))
    print(f"best database frame per query equal to exact SAD's: {agree:.1%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=4000, help="database = query thumbnails")
    ap.add_argument("--rows", type=int, default=4000, help="rows for the (slow) exact cdist")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    bench(args.n, args.rows, args.repeats)
    bench_corridor()


if __name__ == "__main__":
    main()
