"""Real-time localization: per-frame latency of streamed frames, batch throughput, accuracy.

Workload (built in ``--work`` unless ``--map`` / ``--query`` are given): the map of a
``--frames``-frame cloudy traverse 0 of the synthetic ``freiburg`` world (default
``MapConfig``), and the night traverse 1 of the same length as queries, every ``--step``-th
frame. Methods (``--methods``): BoW voting (``topomap localize``'s default, approximate
search over the per-region words), exact feature voting, and BoW voting with exact search
(``bow-exact``), each with the kernels in use ("faiss") and with the NumPy Hamming kernels
("numpy": the same cells and rows, the NumPy blocks of ``topomap.kernels.nn``, and that
version's streamed path through a one-frame batch with the colour histogram).

- **stream**: ``MapLocalizer.localize_image`` on frames already in memory, one call per frame
  (ORB extraction included), as a robot would call it; the two kernels alternate frame by
  frame, so that load on a shared machine hits both alike. Wall-clock median, p90, p99 and
  median CPU time of the calling thread, in ms; "extract" is the ORB extraction alone.
- **batch**: ``localize_features`` over the query frames' features (extracted once), ms per
  frame, the kernels interleaved in rounds.
- **accuracy**: % of query frames in a region of their true place (regions named by the
  majority place of their map frames), % of frames where the two kernels give the same region
  and the same whole result (region, confidence, runner-up, votes); streamed results are
  checked to equal the batch ones.

``--kernels`` adds the kernel comparison behind the choice of faiss for binary rows and the
NumPy kernels for float rows: the map's ORB words and SIFT rows of the map run, flat and
inverted file, faiss against NumPy, one core.

Timing is one core: BLAS, OpenMP (faiss) and OpenCV limited to ``--threads``.

    python benchmarks/bench_realtime.py --work /tmp/realtime [--frames 1600] [--step 4]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

# runnable from a checkout without installing the package
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchcommon import interleaved_batches

from topomap.features import extract_features, extract_image, make_detector, to_grey
from topomap.io.mapfile import load_map, save_map
from topomap.io.sequences import read_sequence
from topomap.kernels.index import BLOCK, ExactIndex, IVFIndex, cell_distances, probed_cells
from topomap.kernels.nn import Best, Rows, distances
from topomap.localize import MapLocalizer, localization_accuracy, regions_to_places
from topomap.mapping import MapConfig, build_map

METHODS = {
    "bow": {"method": "bow"},
    "feature": {"method": "feature"},
    "bow-exact": {"method": "bow", "search": "exact"},
}


# ---------------------------------------------------------------- the NumPy binary search


class NumpyExact:
    """Brute force over binary rows in NumPy blocks (the NumPy version of the search)."""

    def __init__(self, index: ExactIndex) -> None:
        self.rows = Rows(index.flat.codes, True)

    def search(self, q: np.ndarray, two: bool) -> Best:
        n = self.rows.n
        chunk = min(4096, max(n, 1))
        qb = max(16, BLOCK // chunk)
        best = Best.empty(len(q))
        for s in range(0, n, chunk):
            e = min(n, s + chunk)
            for a in range(0, len(q), qb):
                sl = slice(a, min(len(q), a + qb))
                best.update(sl, distances(q[sl], self.rows, s, e), np.arange(s, e), two)
        return best


class NumpyIVF:
    """The inverted file's cells searched in NumPy, one block per probed cell (the NumPy version;
    probes from ``argpartition``, whose choice among cells tied at the last probe differs
    from the lower-cell rule)."""

    def __init__(self, index: IVFIndex) -> None:
        self.centres, self.order, self.starts = index.centres, index.order, index.starts
        self.rows, self.n_probe = index.rows, index.n_probe

    def _probed(self, q: np.ndarray) -> Iterator[tuple[np.ndarray, int, int]]:
        if len(q) == 0:
            return
        n_cells = self.centres.n
        p = min(self.n_probe, n_cells)
        if p < n_cells:
            probes = np.argpartition(cell_distances(q, self.centres), p - 1, axis=1)[:, :p]
        else:
            probes = np.broadcast_to(np.arange(n_cells), (len(q), n_cells))
        yield from probed_cells(probes, self.starts)

    def search(self, q: np.ndarray, two: bool) -> Best:
        best = Best.empty(len(q))
        for sel, s, e in self._probed(q):
            best.update(sel, distances(q[sel], self.rows, s, e), self.order[s:e], two)
        return best


def numpy_localizer(topo: Any, kw: dict[str, Any]) -> MapLocalizer:
    """A MapLocalizer whose binary index searches with the NumPy kernels."""
    loc = MapLocalizer(topo, **kw)
    voting = loc._localizer
    index = voting.index
    voting._built = NumpyExact(index) if isinstance(index, ExactIndex) else NumpyIVF(index)  # type: ignore[assignment]
    return loc


def numpy_stream(loc: MapLocalizer) -> Callable[[np.ndarray], Any]:
    """The NumPy version's streamed path: a one-frame batch with the colour histogram."""
    return lambda image: loc.localize_features(extract_image(image, loc.feature_config))[0]


# ---------------------------------------------------------------- workload


def workload(args: argparse.Namespace) -> tuple[Any, Any, Path | None]:
    """(map, query sequence, feature cache) from the options, simulating and building as
    needed."""
    from topomap.sim import simulate

    cache = None if args.no_cache else args.work / "cache"
    if args.map is not None and args.query is not None:
        return load_map(args.map), read_sequence(args.query), cache
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    runs = {"map": {}, "query": {"condition": "night", "traverse": 1}}
    for name, kw in runs.items():
        if not (work / name / "manifest.json").is_file():
            simulate(work / name, frames=args.frames, quiet=True, **kw)
    map_path = work / "map.topomap"
    if not map_path.is_file():
        t = time.perf_counter()
        save_map(build_map(read_sequence(work / "map"), MapConfig(), quiet=True), map_path)
        print(f"built {map_path} in {time.perf_counter() - t:.0f} s")
    return load_map(map_path), read_sequence(work / "query"), cache


# ---------------------------------------------------------------- timing


def pct(v: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(v), q))


def stream(
    fns: dict[str, Callable[[np.ndarray], Any]], images: list[np.ndarray]
) -> tuple[dict[str, list[Any]], dict[str, list[float]], dict[str, list[float]]]:
    """Each function on every image, one call per frame, alternating which goes first."""
    out: dict[str, list[Any]] = {k: [] for k in fns}
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    names = list(fns)
    for j, image in enumerate(images):
        for name in names if j % 2 == 0 else names[::-1]:
            c, t = time.thread_time(), time.perf_counter()
            res = fns[name](image)
            wall[name].append(1e3 * (time.perf_counter() - t))
            cpu[name].append(1e3 * (time.thread_time() - c))
            out[name].append(res)
    return out, wall, cpu


# ---------------------------------------------------------------- kernels


def kernels(topo: Any, map_path: Path | None, seq_path: Path, cache: Path | None) -> None:
    """faiss against the NumPy kernels on the map's binary words and on SIFT rows."""
    import faiss

    from topomap.features import FeatureConfig
    from topomap.kernels.nn import prep_queries
    from topomap.region_vocabularies import RegionVocabularies

    def best_of(f: Callable[[], Any], reps: int = 3) -> float:
        t_min = np.inf
        for _ in range(reps):
            c = time.thread_time()
            f()
            t_min = min(t_min, time.thread_time() - c)
        return 1e3 * t_min

    words = RegionVocabularies.from_arrays(topo.region_vocabularies).words
    query_seq = read_sequence(seq_path)
    q_orb = extract_features(
        query_seq.subset(np.arange(0, len(query_seq), 40)), cache_dir=cache, quiet=True
    )
    q = q_orb.descriptors[q_orb.offsets[0] : q_orb.offsets[1]]  # one frame
    ex, ivf = ExactIndex(words, True), IVFIndex(words, True, 16, 0)
    p = prep_queries(q, True)
    print(f"\nkernels, CPU ms for one frame ({len(q)} descriptors), best of 3")
    print(f"ORB words ({len(words)} x 32 bytes):")
    print(f"  exact  faiss {best_of(lambda: ex.search(p, False)):8.2f}", end="")
    print(f"   numpy {best_of(lambda: NumpyExact(ex).search(p, False), 1):8.2f}")
    np_ivf = NumpyIVF(ivf)
    print(f"  ivf16  faiss {best_of(lambda: ivf.search(p, False)):8.2f}", end="")
    print(f"   numpy {best_of(lambda: np_ivf.search(p, False)):8.2f}")

    sift = FeatureConfig(detector="sift")
    # database: SIFT rows of every 3rd frame of the map run (about the size of the words)
    db_seq = read_sequence(map_path) if map_path is not None else query_seq
    db = extract_features(
        db_seq.subset(np.arange(1, len(db_seq), 3)), sift, cache_dir=cache, quiet=True
    ).descriptors
    qf = extract_features(query_seq.subset([0]), sift, cache_dir=cache, quiet=True).descriptors
    xb = np.ascontiguousarray(db, np.float32)
    fex, fivf = ExactIndex(xb, False), IVFIndex(xb, False, 16, 0)
    pf = prep_queries(qf, False)
    flat = faiss.IndexFlatL2(xb.shape[1])
    flat.add(xb)
    cells = np.empty(len(xb), np.int64)
    for c in range(fivf.centres.n):
        cells[fivf.order[fivf.starts[c] : fivf.starts[c + 1]]] = c
    quantizer = faiss.IndexFlatL2(xb.shape[1])
    quantizer.add(np.ascontiguousarray(fivf.centres.x))
    fi = faiss.IndexIVFFlat(quantizer, xb.shape[1], fivf.centres.n)
    fi.is_trained = True
    ids = np.arange(len(xb), dtype=np.int64)
    fi.add_core(len(xb), faiss.swig_ptr(xb), faiss.swig_ptr(ids), faiss.swig_ptr(cells))
    fi.nprobe = 16

    def faiss_ivf() -> None:
        _, probes = quantizer.search(qf, 16)
        fi.search_preassigned(qf, 2, probes, None)

    print(f"SIFT rows ({len(xb)} x {xb.shape[1]} float32, {len(qf)} queries):")
    print(f"  exact  faiss {best_of(lambda: flat.search(qf, 2)):8.2f}", end="")
    print(f"   numpy {best_of(lambda: fex.search(pf, False)):8.2f}")
    print(f"  ivf16  faiss {best_of(faiss_ivf):8.2f}", end="")
    print(f"   numpy {best_of(lambda: fivf.search(pf, False)):8.2f}  ({fivf.centres.n} cells)")


# ---------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/topomap-realtime"))
    ap.add_argument("--frames", type=int, default=1600, help="frames of the map and query runs")
    ap.add_argument("--map", type=Path, help="a saved map (with --query: no simulation)")
    ap.add_argument("--query", type=Path, help="the query sequence of --map")
    ap.add_argument("--step", type=int, default=4, help="localize every k-th query frame")
    ap.add_argument(
        "--feature-step", type=int, default=32, help="every k-th frame for exact feature voting"
    )
    ap.add_argument("--methods", nargs="+", default=["bow", "feature"], choices=list(METHODS))
    ap.add_argument("--threads", type=int, default=1, help="BLAS / OpenMP / OpenCV threads")
    ap.add_argument("--kernels", action="store_true", help="also the kernel comparison")
    ap.add_argument("--no-cache", action="store_true", help="do not cache query features")
    args = ap.parse_args(argv)

    cv2.setNumThreads(args.threads)
    with threadpool_limits(args.threads):
        topo, query, cache = workload(args)
        places = regions_to_places(topo.regions, topo.labels)
        n_words = len(topo.region_vocabularies["words"]) if topo.region_vocabularies else 0
        print(
            f"map: {len(topo.regions)} frames, {topo.n_regions} regions, "
            f"{len(topo.features.descriptors) if topo.features else 0} descriptors, "
            f"{n_words} words; queries: {len(query)} night frames; {args.threads} thread(s)"
        )
        rows = []
        for method in args.methods:
            step = args.step if method == "bow" else args.feature_step
            sub = query.subset(np.arange(0, len(query), step))
            t = time.perf_counter()
            locs = {
                "numpy": numpy_localizer(topo, METHODS[method]),
                "faiss": MapLocalizer(topo, **METHODS[method]),
            }
            ready = time.perf_counter() - t
            images = [sub.image(i) for i in range(len(sub))]
            det = make_detector(locs["faiss"].feature_config)
            fns: dict[str, Callable[[np.ndarray], Any]] = {
                "numpy": numpy_stream(locs["numpy"]),
                "faiss": locs["faiss"].localize_image,
                "extract": lambda image, det=det: det.detect(to_grey(image)),
            }
            for image in images[:2]:  # first calls: OpenCV and faiss set-up
                for f in fns.values():
                    f(image)
            streamed, wall, cpu = stream(fns, images)
            feats = extract_features(sub, locs["faiss"].feature_config, cache_dir=cache, quiet=True)
            batched, b_wall, b_cpu = interleaved_batches(locs, feats)
            assert streamed["faiss"] == batched["faiss"], "streamed and batch results differ"
            preds = {k: np.array([r.region for r in v]) for k, v in batched.items()}
            agree = 100.0 * float(np.mean(preds["numpy"] == preds["faiss"]))
            same = 100.0 * float(
                np.mean([a == b for a, b in zip(batched["numpy"], batched["faiss"], strict=True)])
            )
            for kernel in ("numpy", "faiss"):
                score = localization_accuracy(preds[kernel], sub.labels, places)
                rows.append(
                    (
                        f"{method} ({locs[kernel].search})",
                        kernel,
                        len(sub),
                        np.median(wall[kernel]),
                        pct(wall[kernel], 90),
                        pct(wall[kernel], 99),
                        np.median(cpu[kernel]),
                        np.median(cpu["extract"]),
                        b_wall[kernel],
                        b_cpu[kernel],
                        score.overall,
                        agree,
                        same,
                        score.per_place,
                    )
                )
            print(f"{method}: both localizers ready in {ready:.1f} s", flush=True)

    print(
        "\n| method | kernel | frames | stream median | p90 | p99 | stream CPU | extract CPU "
        "| batch ms/frame | batch CPU | % by place | same region / result as numpy % |"
    )
    print("|" + "---|" * 12)
    for r in rows:
        print(
            f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.2f} | {r[4]:.2f} | {r[5]:.2f} | {r[6]:.2f} "
            f"| {r[7]:.2f} | {r[8]:.2f} | {r[9]:.2f} | {r[10]:.1f} | {r[11]:.1f} / {r[12]:.1f} |"
        )
    print("\nper place (% of frames):")
    for r in rows:
        print(f"  {r[0]:<16} {r[1]:<6} " + "  ".join(f"{p} {v:.0f}" for p, v in r[13].items()))
    speed = {(r[0], r[1]): r for r in rows}
    for method in {r[0] for r in rows}:
        a, b = speed[(method, "numpy")], speed[(method, "faiss")]
        print(
            f"{method}: faiss / numpy stream median {a[3] / b[3]:.1f}x faster (CPU "
            f"{a[6] / b[6]:.1f}x), batch {a[8] / b[8]:.1f}x (CPU {a[9] / b[9]:.1f}x)"
        )
    if args.kernels:
        with threadpool_limits(args.threads):
            map_run = None if args.map is not None else args.work / "map"
            kernels(topo, map_run, args.query or args.work / "query", cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
