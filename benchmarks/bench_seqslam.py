"""SeqSLAM sequence search at the scale of cross-season thumbnail runs (4000 x 4000).

1. Search time on a synthetic 4000 x 4000 float32 difference matrix (ds = 10, 5 velocities
   0.8-1.2, OpenSeqSLAM's enhancement window 10), wall and CPU seconds, peak extra memory,
   and R@1 on a planted noisy trajectory (so the run also shows it finds the route).
2. What building that matrix costs for 64 x 32 thumbnails (2048 values each): the thumbnail
   signature's ``sad_similarity``, SciPy's compiled city-block distance, and a BLAS
   Euclidean distance (timed on a slice and scaled when the full run would be long).

Anchor: a C++ SeqSLAM reaches R@1 0.90 on such data in about 6 s on this machine.

Run::

    python benchmarks/bench_seqslam.py            # both parts
    python benchmarks/bench_seqslam.py --n 2000   # smaller matrices
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.distance import cdist

from topomap.sequence import seqslam
from topomap.signatures.thumbnail import sad_similarity


def planted(n: int, seed: int = 0, structured: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) uniform noise with a route replayed at a speed drifting around 1 db frame per
    query; the valley is 3 db frames wide and hardly visible in single columns.

    ``structured`` adds what real difference matrices have and local contrast enhancement
    is for: smooth stretches of the database that differ from every query more or less
    than the rest (e.g. dark tunnels, open fields), and a scale per query.
    """
    rng = np.random.default_rng(seed)
    d = rng.random((n, n), dtype=np.float32)
    speed = 1.0 + 0.1 * np.sin(np.arange(n) / 150.0)
    line = np.clip(np.cumsum(speed) * (n - 3) / np.sum(speed), 0, n - 2)
    truth = np.rint(line).astype(np.int64)
    cols = np.arange(n)
    for off in (-1, 0, 1):
        rows = np.clip(truth + off, 0, n - 1)
        d[rows, cols] -= (0.45 * np.exp(-0.5 * (rows - line) ** 2)).astype(np.float32)
    if structured:
        hubs = gaussian_filter1d(rng.standard_normal(n), 30) * 8.0  # std ~0.8
        d += hubs[:, None].astype(np.float32)
        d *= np.exp(0.3 * rng.standard_normal(n)).astype(np.float32)[None, :]
    return d, truth


def bench_search(n: int, repeats: int) -> None:
    d, truth = planted(n)
    seqslam(d[:300, :300], ds=10)  # warm up imports and caches
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        seqslam(d, ds=10, v_min=0.8, v_max=1.2, n_velocities=5, enhance_window=10)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    tracemalloc.start()
    seqslam(d, ds=10)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"## SeqSLAM search, {n} x {n} float32 difference matrix ({d.nbytes / 1e6:.0f} MB)")
    print("ds 10, velocities 0.8-1.2 x 5, enhancement window 10, anchor end")
    print(f"wall  s: best {min(walls):.2f}  median {np.median(walls):.2f}  ({repeats} runs)")
    print(f"CPU   s: best {min(cpus):.2f}  median {np.median(cpus):.2f}")
    print(f"peak extra memory: {peak / 1e6:.0f} MB (besides the input)")
    print("planted route, R@1 within 1 frame (ds 10):")
    print(f"{'matrix':<40} {'single':>6} {'window 10':>9} {'window 30':>9} {'whole col':>9}")
    for structured in (False, True):
        dd, tt = (d, truth) if not structured else planted(n, structured=True)
        cells = [np.mean(np.abs(np.argmin(dd, axis=0) - tt) <= 1)]
        for window in (10, 30, None):
            best = seqslam(dd, ds=10, enhance_window=window).best_db
            cells.append(np.mean(np.abs(best - tt) <= 1))
        name = "noise + route" + (" + db stretches, scales" if structured else "")
        print(f"{name:<40} {cells[0]:>6.3f} " + " ".join(f"{c:>9.3f}" for c in cells[1:]))
    for ds in (5, 20):
        t0, c0 = time.perf_counter(), time.process_time()
        seqslam(d, ds=ds)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"ds {ds:>2}: {wall:.2f} s wall, {cpu:.2f} s CPU")
    print()


def _time(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def bench_difference(n: int) -> None:
    rng = np.random.default_rng(1)
    db = rng.standard_normal((n, 2048)).astype(np.float32)
    q = rng.standard_normal((n, 2048)).astype(np.float32)
    print(f"## Difference matrix of {n} x {n} thumbnails (64 x 32 = 2048 values)")
    rows = 200
    t = _time(sad_similarity, db[:rows], q) * n / rows
    print(f"sad_similarity (NumPy, the thumbnail signature): ~{t:.1f} s (from {rows} rows)")
    rows = 1000 if n >= 1000 else n
    t = _time(lambda a, b: cdist(a, b, "cityblock"), db[:rows], q) * n / rows
    print(f"scipy cdist city-block (exact SAD, 1 thread):     ~{t:.1f} s (from {rows} rows)")

    def gemm_l2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        g = a @ b.T
        g *= -2.0
        g += (a * a).sum(1)[:, None]
        g += (b * b).sum(1)[None, :]
        return g

    print(f"Euclidean via BLAS (not SAD):                       {_time(gemm_l2, db, q):.1f} s")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=4000, help="database = query frames")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", choices=("search", "difference"))
    args = ap.parse_args()
    if args.only in (None, "search"):
        bench_search(args.n, args.repeats)
    if args.only in (None, "difference"):
        bench_difference(args.n)


if __name__ == "__main__":
    main()
