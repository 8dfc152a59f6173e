"""Sequence matching: IV-DTW cost, transition detection, VTM vs VTBL, Corridor retrieval.

1. **IV-DTW per-frame cost** (landmark paper, B = 80, windows 10..80, 8 templates of 30
   frames, 3000-word histograms): the paper's "traditional DTW" (for every window length and
   template, compute the distances and run DTW from scratch), the same with distances
   buffered (DP recomputed for every window with the incremental kernel: equal footing), and
   IV-DTW (one new distance column, one new DP row per window). Also checks that IV-DTW's
   distances equal plain DTW's bitwise on the frames timed.
2. **Transitions on the toy world** (:mod:`topomap.sequence.synthetic`, signature level):
   templates from a labelled training traverse, detection on traverses under other
   conditions: TP/FP/TN/FN % per condition (the paper's Table II) and doorways found;
   VTM vs VTBL confusion matrices (Table I).
3. **Transitions on the rendered synthetic world** (``topomap.sim.simulate``, thumbnails),
   when that module exists.
4. **Corridor** (real, ``../shared/data/corridor``): R@1 of single-image thumbnails vs
   SeqSLAM sequence search for several d_s.

Run::

    python benchmarks/bench_sequence.py                 # everything available
    python benchmarks/bench_sequence.py --only ivdtw    # one part: ivdtw, toy, sim, corridor
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from topomap.datasets import shared_data_dir
from topomap.sequence import (
    Detection,
    IncrementalDTW,
    PruningComparison,
    compare_pruning,
    detect_transitions,
    detected_mask,
    detection_table,
    dtw,
    histogram_intersection,
    histogram_transitions,
    intersection_difference,
    label_changes,
    sequence_retrieve,
    similarity_to_difference,
    transition_curve,
    transition_mask,
    transition_templates,
)
from topomap.sequence.synthetic import toy_traverse, toy_world

HALF_WIDTH = 15  # template = 30 frames around each label change
B, MIN_WINDOW = 80, 10


def bench_ivdtw(frames: int = 12) -> None:
    world = toy_world(seed=0)
    train = toy_traverse(world, seed=1, condition=0.0)
    test = toy_traverse(world, seed=3, condition=0.3).histograms
    templates = [train.histograms[t.start : t.stop] for t in transition_templates(train.labels)]
    stacked = np.concatenate(templates)
    cuts = np.cumsum([len(t) for t in templates])[:-1]
    lengths = [len(t) for t in templates]

    def column(i: int) -> list[np.ndarray]:
        d = intersection_difference(histogram_intersection(stacked, test[i : i + 1]))[:, 0]
        return np.split(d, cuts)

    start = 2 * B  # buffer full
    # IV-DTW over the traverse, timing the frames after the buffer filled
    inc = IncrementalDTW(lengths, buffer=B, min_window=MIN_WINDOW)
    outs, t_inc = {}, []
    for i in range(start + 200):
        t0 = time.perf_counter()
        out = inc.push(column(i))
        if i >= start:
            t_inc.append(time.perf_counter() - t0)
            outs[i] = out
    # the paper's traditional DTW: every window, every template, distances and DP from scratch
    t_full = []
    for i in range(start, start + frames):
        t0 = time.perf_counter()
        full = np.empty((len(templates), B - MIN_WINDOW + 1))
        for w, length in enumerate(range(MIN_WINDOW, B + 1)):
            window = test[i - length + 1 : i + 1]
            for t, tmpl in enumerate(templates):
                full[t, w] = dtw(intersection_difference(histogram_intersection(tmpl, window)))
        t_full.append(time.perf_counter() - t0)
        assert np.array_equal(full, outs[i]), "IV-DTW differs from plain DTW"
    # equal footing: distances buffered, every window's DP rebuilt with the same kernel
    cols = {
        i: np.stack([np.pad(c, (0, max(lengths) - len(c))) for c in column(i)])
        for i in range(start - B, start + frames)
    }
    t_buf = []
    for i in range(start, start + frames):
        t0 = time.perf_counter()
        fresh = IncrementalDTW(lengths, buffer=B, min_window=MIN_WINDOW)
        for j in range(i - B + 1, i + 1):
            out = fresh.push(cols[j])
        t_buf.append(time.perf_counter() - t0)
        assert np.array_equal(out, outs[i])
    k = len(stacked)
    cells_full = sum(L * k for L in range(MIN_WINDOW, B + 1))
    cells_inc = B * max(lengths) * len(templates)
    dist_full = sum(L for L in range(MIN_WINDOW, B + 1)) * k
    print(f"## IV-DTW per frame: B = {B}, windows {MIN_WINDOW}..{B}, {len(templates)} templates")
    print(
        f"   of {lengths[0]} frames, {test.shape[1]}-word histograms, histogram-intersection diff"
    )
    print(f"{'method':<42} {'ms/frame':>9} {'DP cells':>9} {'distances':>10}")
    rows = [
        ("traditional DTW (recompute everything)", np.median(t_full), cells_full, dist_full),
        ("distances buffered, DP recomputed", np.median(t_buf), cells_full, k),
        ("IV-DTW (one new row per window)", np.median(t_inc), cells_inc, k),
    ]
    for name, t, cells, dist in rows:
        print(f"{name:<42} {1e3 * t:>9.2f} {cells:>9} {dist:>10}")
    print(
        f"cost ratio full / incremental: {np.median(t_full) / np.median(t_inc):.0f}x "
        f"(traditional), {np.median(t_buf) / np.median(t_inc):.0f}x (buffered distances); "
        f"DP cells {cells_full / cells_inc:.0f}x"
    )
    print(f"IV-DTW == plain DTW bitwise on the {frames} frames compared: yes\n")


CONDITIONS = {
    "same lighting": {"condition": 0.0, "seed": 2},
    "lighting 0.3": {"condition": 0.3, "seed": 3},
    "lighting 0.6, 150 words/frame": {"condition": 0.6, "n_features": 150, "seed": 4},
    "slow (0.08 m/frame)": {"condition": 0.3, "step": 0.08, "seed": 5},
    "fast (0.13 m/frame)": {"condition": 0.3, "step": 0.13, "seed": 6},
}


def score_row(
    name: str,
    width: int,
    det: tuple[Detection, ...],
    labels: Sequence[str],
    cmp: PruningComparison,
    gap: int,
) -> str:
    """A test's row: detection rates, doorways found, accuracy of VTM, VTM* and VTBL."""
    n = len(labels)
    r = detection_table(detected_mask(det, n), transition_mask(labels, HALF_WIDTH)).rates()
    changes = label_changes(labels)
    found = sum(any(0 <= d.frame - c <= 2 * HALF_WIDTH + 10 for d in det) for c in changes)
    return (
        f"{name:<{width}} {r['tp']:>5.1f} {r['fp']:>5.1f} {r['tn']:>5.1f} {r['fn']:>5.1f} {n:>6}"
        f"  {found}/{len(changes)}{' ' * gap}{cmp.vtm.accuracy:.3f}  {cmp.vtm_kept.accuracy:.3f}"
        f"  {cmp.vtbl.accuracy:.3f}"
    )


def bench_toy(show_confusion: bool) -> None:
    world = toy_world(seed=0)
    train = toy_traverse(world, seed=1, condition=0.0)
    templates = transition_templates(train.labels, half_width=HALF_WIDTH)
    prune = transition_mask(train.labels, HALF_WIDTH)
    print(f"## Transitions on the toy world: {len(templates)} doorway templates of 30 frames")
    print("   threshold 0.5 x median curve, at most one detection per template, >= 60 apart")
    head = f"{'test':<30} {'TP%':>5} {'FP%':>5} {'TN%':>5} {'FN%':>5} {'frames':>6}"
    print(head + "  doors  VTM    VTM*   VTBL")
    tables = []
    for name, kw in CONDITIONS.items():
        test = toy_traverse(world, **kw)
        _, det = histogram_transitions(train.histograms, test.histograms, templates)
        cmp = compare_pruning(
            histogram_intersection,
            train.histograms,
            train.labels,
            test.histograms,
            test.labels,
            train_transitions=prune,
            test_transitions=detected_mask(det, len(test.labels)),
        )
        print(score_row(name, 30, det, test.labels, cmp, gap=4))
        tables.append((name, cmp))
    print("VTM* = VTM on the test frames VTBL classifies (not flagged as transitions)\n")
    if show_confusion:
        name, cmp = tables[1]
        print(f"### Confusion matrices, test '{name}' (rows: true place)")
        print(cmp.table())
        print()


def bench_sim(frames: int) -> None:
    try:
        from topomap.sim import Camera, Renderer, build_world, trajectory
    except ImportError:
        print("## Rendered synthetic world: skipped (topomap.sim is not available)\n")
        return
    from scipy.spatial.distance import cdist

    from topomap.signatures.thumbnail import thumbnail

    world = build_world()
    renderer = Renderer(world, Camera(width=128, height=96))

    def run(traverse: int, condition: str) -> tuple[np.ndarray, tuple[str, ...]]:
        tr = trajectory(world, frames, seed=0, traverse=traverse)
        rows = [thumbnail(renderer.render(p, condition).rgb) for p in tr.poses]
        return np.array(rows), tr.labels

    def sad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        # the thumbnail signature's similarity (negative mean absolute difference), compiled
        return -cdist(a, b, "cityblock") / a.shape[1]

    train, train_labels = run(0, "cloudy")
    templates = transition_templates(train_labels, half_width=HALF_WIDTH)
    print(
        f"## Rendered synthetic world: {frames} frames/run, 64x32 thumbnails (SAD), "
        f"{len(templates)} doorway templates from cloudy traverse 0"
    )
    print("   the paper's protocol: B 80, windows 10..80, one detection per template, >= 60 apart")
    head = f"{'test (traverse 1)':<18} {'TP%':>5} {'FP%':>5} {'TN%':>5} {'FN%':>5} {'frames':>6}"
    print(head + "  doors  VTM    VTM*   VTBL")
    shown = None
    for condition in ("cloudy", "sunny", "night"):
        test, labels = run(1, condition)
        diffs = [
            similarity_to_difference(sad(train[t.start : t.stop], test), offset=0.0)
            for t in templates
        ]
        curve = transition_curve(diffs)
        det = detect_transitions(curve, max_detections=len(templates))
        cmp = compare_pruning(
            sad,
            train,
            train_labels,
            test,
            labels,
            train_transitions=transition_mask(train_labels, HALF_WIDTH),
            test_transitions=detected_mask(det, len(test)),
        )
        print(score_row(condition, 18, det, labels, cmp, gap=2))
        shown = shown or (condition, cmp)
    print("VTM* = VTM on the test frames VTBL classifies (not flagged as transitions)\n")
    if shown is not None:
        print(f"### Confusion matrices, rendered world, test '{shown[0]}' (rows: true place)")
        print(shown[1].table())
        print()


def bench_corridor() -> None:
    root = shared_data_dir()
    if root is None or not (root / "corridor").is_dir():
        print("## Corridor: skipped (../shared/data/corridor not found)\n")
        return
    from topomap.signatures.base import FrameData
    from topomap.signatures.thumbnail import ThumbnailSignature
    from topomap.types import Sequence

    truth = {}
    for line in (root / "corridor" / "ground_truth.csv").read_text().splitlines()[1:]:
        if line.strip():
            q, refs = line.split(",")
            truth[int(q)] = {int(r) for r in refs.split()}

    def r1(best: np.ndarray) -> float:
        return float(np.mean([int(best[q]) in truth[q] for q in range(len(best))]))

    print("## Corridor (111 ref + 111 query), R@1 (query i matches ref i-2..i+2)")
    print(
        f"{'thumbnail':<18} {'search':<34} {'single':>6}  "
        + "  ".join(f"ds{d:<3}" for d in (5, 10, 15, 20, 25))
    )
    for label, params in (("64x32, patch 8", {}), ("64x32, patch 4", {"patch": 4})):
        sig = ThumbnailSignature(**params)
        vec = {}
        for part in ("ref", "query"):
            paths = tuple(sorted((root / "corridor" / part).glob("*.jpg")))
            seq = Sequence(tuple(p.stem for p in paths), paths, np.arange(len(paths), dtype=float))
            vec[part] = sig.transform(FrameData(seq))
        single = r1(np.argmax(sig.similarity(vec["ref"], vec["query"]), axis=0))
        for search in (
            {"anchor": "centre", "enhance_window": None},
            {"anchor": "centre", "enhance_window": 10},
            {"anchor": "end", "enhance_window": None},
        ):
            cells = []
            for ds in (5, 10, 15, 20, 25):
                m = sequence_retrieve(vec["ref"], vec["query"], sig.similarity, ds=ds, **search)
                cells.append(f"{r1(m.best_db):.3f}")
            desc = f"{search['anchor']}, enhance {search['enhance_window'] or 'whole column'}"
            print(f"{label:<18} {desc:<34} {single:>6.3f}  " + "  ".join(cells))
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", choices=("ivdtw", "toy", "sim", "corridor"))
    ap.add_argument("--frames", type=int, default=12, help="frames timed for the slow baselines")
    ap.add_argument("--sim-frames", type=int, default=1600, help="frames per run (1600 ~ 5 Hz)")
    ap.add_argument("--no-confusion", action="store_true")
    args = ap.parse_args()
    if args.only in (None, "ivdtw"):
        bench_ivdtw(args.frames)
    if args.only in (None, "toy"):
        bench_toy(not args.no_confusion)
    if args.only in (None, "sim"):
        bench_sim(args.sim_frames)
    if args.only in (None, "corridor"):
        bench_corridor()


if __name__ == "__main__":
    main()
