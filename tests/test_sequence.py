"""Sequence matching: distances, DTW / IV-DTW, transition detection, SeqSLAM search."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import InputError
from topomap.sequence import (
    IncrementalDTW,
    TransitionCurve,
    compare_pruning,
    confusion_matrix,
    detect_transitions,
    detected_mask,
    detection_table,
    dtw,
    enhance_contrast,
    histogram_intersection,
    histogram_transitions,
    intersection_difference,
    label_changes,
    seqslam,
    sequence_retrieve,
    similarity_to_difference,
    transition_curve,
    transition_mask,
    transition_templates,
    window_dtw,
)
from topomap.sequence.search import window_offsets
from topomap.sequence.synthetic import toy_traverse, toy_world

# ----------------------------------------------------------------------------- references


def dtw_reference(d: np.ndarray) -> float:
    """Textbook DTW, one Python step per cell."""
    m, n = d.shape
    c = np.full((m + 1, n + 1), np.inf)
    c[0, 0] = 0.0
    for i in range(m):
        for j in range(n):
            c[i + 1, j + 1] = d[i, j] + min(c[i, j + 1], c[i + 1, j], c[i, j])
    return float(c[m, n])


def seqslam_reference(d, *, ds, v_min, v_max, n_velocities, enhance_window, anchor):
    """(db, Q) brute-force trajectory scores: every query, db frame, velocity, offset."""
    e = enhance_contrast(d, enhance_window).astype(np.float64)
    n_db, n_q = d.shape
    ks = window_offsets(ds, anchor)
    vs = np.linspace(v_min, v_max, n_velocities) if n_velocities > 1 else np.array([v_min])
    out = np.full((n_db, n_q), np.inf)
    for q in range(n_q):
        for i in range(n_db):
            for v in vs:
                total, count = 0.0, 0
                for k in ks:
                    if 0 <= q + k < n_q:
                        count += 1
                        r = i + int(np.rint(v * k))
                        total += e[r, q + k] if 0 <= r < n_db else 0.0
                out[i, q] = min(out[i, q], total / count)
    return out


# ----------------------------------------------------------------------------- distances


def test_histogram_intersection_exact_values_and_normaliser():
    db = np.array([[1.0, 1.0, 0.0], [0.0, 2.0, 2.0]])
    q = np.array([[1.0, 0.0, 1.0]])
    s = histogram_intersection(db, q)
    assert s.shape == (2, 1)
    # Σ min / Σ s_d: the database histogram is the normaliser (Eq. 1), so it is asymmetric
    assert s[:, 0].tolist() == [0.5, 0.25]
    assert histogram_intersection(q, db[1:])[0, 0] == 0.5


def test_histogram_intersection_matches_loop_and_accepts_sparse(rng):
    a = rng.random((7, 13)) * (rng.random((7, 13)) > 0.5)
    b = rng.random((5, 13))
    loop = np.array([[np.minimum(x, y).sum() / x.sum() for y in b] for x in a])
    assert np.allclose(histogram_intersection(a, b, block=2), loop)
    assert np.allclose(histogram_intersection(sp.csr_matrix(a), b), loop)
    assert np.all(histogram_intersection(np.zeros((1, 13)), b) == 0)  # empty db row: 0, no NaN


def test_histogram_intersection_rejects_bad_input():
    with pytest.raises(InputError):
        histogram_intersection(np.ones((2, 3)), np.ones((2, 4)))
    with pytest.raises(InputError):
        histogram_intersection(-np.ones((2, 3)), np.ones((2, 3)))


def test_intersection_difference_direction():
    # the paper's Eq. 2 as written: exp(-k sim^2) is 1 for unrelated frames and falls with sim
    sim = np.linspace(0, 1, 11)
    diff = intersection_difference(sim)
    assert diff[0] == 1.0 and np.all(np.diff(diff) < 0)
    assert diff[2] == pytest.approx(np.exp(-40 * 0.04))
    assert intersection_difference(np.array([0.5]), k=4.0)[0] == pytest.approx(np.exp(-1.0))


def test_similarity_to_difference_keeps_ranking():
    s = np.array([[0.9, 0.1], [0.2, 0.8]])
    d = similarity_to_difference(s)
    assert d.dtype == np.float32 and d.min() == 0
    assert np.array_equal(np.argsort(d, axis=0), np.argsort(-s, axis=0))
    assert np.allclose(similarity_to_difference(s, kind="gaussian"), np.exp(-40 * s**2))
    with pytest.raises(InputError):
        similarity_to_difference(s, kind="cosine")


# ----------------------------------------------------------------------------- DTW


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 9), n=st.integers(1, 9), seed=st.integers(0, 10_000))
def test_dtw_equals_textbook_recursion(m, n, seed):
    d = np.random.default_rng(seed).random((m, n))
    assert dtw(d) == dtw_reference(d)  # exact: each cell is the same d + min(three)
    assert dtw(d.T) == dtw(d)  # the recursion is symmetric in its axes


def test_dtw_known_values_batch_and_errors():
    assert dtw(np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.0]])) == 1.0
    assert dtw(np.array([[3.0]])) == 3.0
    batch = np.random.default_rng(0).random((3, 4, 6))
    assert dtw(batch).tolist() == [dtw(b) for b in batch]
    # a time-warped copy matches at zero cost
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 0.0, 1.0, 2.0, 2.0, 3.0])
    assert dtw(np.abs(x[:, None] - y[None, :])) == 0.0
    with pytest.raises(InputError):
        dtw(np.zeros((0, 3)))
    with pytest.raises(InputError):
        dtw(np.array([[np.nan]]))


def test_iv_dtw_equals_plain_dtw_exactly_at_paper_buffer(rng):
    # B = 80, windows of 10..80 frames, templates of different lengths, on a traverse longer
    # than the buffer, so windows that leave the buffer are dropped correctly too
    n = 95
    diffs = [rng.random((k, n)) for k in (12, 20)]
    inc = window_dtw(diffs, buffer=80, min_window=10)
    full = window_dtw(diffs, buffer=80, min_window=10, method="full")
    assert inc.shape == (n, 2, 71)
    assert np.array_equal(inc, full)  # bitwise, inf pattern included
    assert np.isinf(inc[8]).all() and np.isfinite(inc[9, :, 0]).all()
    assert np.isfinite(inc[94]).all()


@settings(max_examples=25, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 7), min_size=1, max_size=3),
    n=st.integers(1, 25),
    buffer=st.integers(1, 9),
    seed=st.integers(0, 10_000),
)
def test_iv_dtw_equals_plain_dtw_property(lengths, n, buffer, seed):
    rng = np.random.default_rng(seed)
    min_window = int(rng.integers(1, buffer + 1))
    diffs = [rng.random((k, n)) for k in lengths]
    a = window_dtw(diffs, buffer=buffer, min_window=min_window)
    b = window_dtw(diffs, buffer=buffer, min_window=min_window, method="full")
    assert np.array_equal(a, b)


def test_incremental_dtw_streaming_api(rng):
    inc = IncrementalDTW([3, 5], buffer=6, min_window=2)
    assert inc.window_lengths.tolist() == [2, 3, 4, 5, 6]
    d3, d5 = rng.random((3, 8)), rng.random((5, 8))
    for i in range(8):
        out = inc.push([d3[:, i], d5[:, i]])
    assert out.shape == (2, 5)
    assert out[1, 4] == dtw(d5[:, 2:8])  # the 6-frame window ending at frame 7
    assert inc.n_frames == 8
    with pytest.raises(InputError):
        inc.push([d3[:, 0]])  # one template missing
    with pytest.raises(InputError):
        inc.push([d3[:2, 0], d5[:, 0]])  # wrong length
    with pytest.raises(InputError):
        IncrementalDTW([3], buffer=5, min_window=6)


# ----------------------------------------------------------------------------- transitions


def test_label_changes_masks_and_templates():
    labels = ["a"] * 30 + ["b"] * 30 + ["a"] * 4 + ["c"] * 30
    assert label_changes(labels).tolist() == [30, 60, 64]
    mask = transition_mask(labels, 3)
    assert np.flatnonzero(mask).tolist() == [*range(27, 33), *range(57, 67)]
    tm = transition_templates(labels, half_width=5)
    # the b->a and a->c changes 4 frames apart merge into one template b -> c
    assert [(t.start, t.stop, t.before, t.after) for t in tm] == [
        (25, 35, "a", "b"),
        (55, 69, "b", "c"),
    ]
    assert len(tm[1]) == 14 and tm[1].frames[0] == 55
    short = transition_templates(labels, half_width=4, min_length=9)  # 8 frames < 9: dropped
    assert [(t.start, t.stop) for t in short] == [(56, 68)]
    with pytest.raises(InputError):
        transition_templates(labels, half_width=0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), sep=st.integers(1, 20), thr=st.floats(0.1, 1.0))
def test_detect_transitions_properties(seed, sep, thr):
    rng = np.random.default_rng(seed)
    n = 120
    dist = rng.random(n)
    dist[:3] = np.inf
    curve = TransitionCurve(dist, np.zeros(n, dtype=np.int64), np.full(n, 5, dtype=np.int64))
    det = detect_transitions(curve, threshold=thr, min_separation=sep)
    frames = np.array([d.frame for d in det])
    assert all(d.distance < thr for d in det)
    assert np.all(np.diff(frames) >= sep)
    for f in frames:  # each detection is the minimum of its neighbourhood of radius sep - 1
        lo, hi = max(0, f - sep + 1), f + sep
        assert dist[f] == np.min(dist[lo:hi]) or any(
            abs(g - f) < sep and dist[g] < dist[f] for g in range(lo, min(n, hi))
        )
    # nothing below the threshold is left farther than sep from every detection
    left = np.flatnonzero(np.isfinite(dist) & (dist < thr))
    for i in left:
        assert np.any(np.abs(frames - i) < sep)
    assert detected_mask(det, n).sum() <= 5 * len(det)
    few = detect_transitions(curve, threshold=thr, min_separation=sep, max_detections=2)
    assert len(few) == min(2, len(det))


def test_detection_table_and_confusion_matrix():
    p = np.array([1, 1, 0, 0, 1, 0], dtype=bool)
    t = np.array([1, 0, 0, 1, 1, 0], dtype=bool)
    tab = detection_table(p, t)
    assert (tab.tp, tab.fp, tab.tn, tab.fn, tab.total) == (2, 1, 2, 1, 6)
    assert sum(tab.rates().values()) == pytest.approx(100.0)
    assert "TP%" in tab.table() and "33.3" in tab.table()
    cm = confusion_matrix(["a", "a", "b", "c"], ["a", "b", "b", "c"])
    assert cm.labels == ("a", "b", "c") and cm.counts.tolist() == [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    assert cm.normalised()[0].tolist() == [0.5, 0.5, 0.0] and cm.accuracy == 0.75
    assert "accuracy 0.7500" in cm.table()
    with pytest.raises(InputError):
        detection_table(p, t[:3])


def _toy_run(condition: float, seed: int, **kw):
    world = toy_world(seed=0)
    train = toy_traverse(world, seed=1, condition=0.0)
    test = toy_traverse(world, seed=seed, condition=condition, **kw)
    templates = transition_templates(train.labels, half_width=15)
    curve, det = histogram_transitions(train.histograms, test.histograms, templates)
    return world, train, test, templates, curve, det


@pytest.mark.parametrize(("condition", "seed", "kw"), [(0.0, 2, {}), (0.6, 4, {"n_features": 150})])
def test_transition_detection_on_toy_world(condition, seed, kw):
    _, _, test, templates, curve, det = _toy_run(condition, seed, **kw)
    assert len(templates) == 8  # 8 doorways on the default route
    changes = label_changes(test.labels)
    # every doorway is found: a detection whose window ends within 40 frames after it
    for c in changes:
        assert any(0 <= d.frame - c <= 40 for d in det), (c, [d.frame for d in det])
    tab = detection_table(detected_mask(det, len(test.labels)), transition_mask(test.labels, 15))
    assert tab.rates()["fp"] < 8.0 and tab.recall > 0.6
    # the curve is low at transitions, high elsewhere
    far = ~transition_mask(test.labels, 40) & np.isfinite(curve.distance)
    assert np.median(curve.distance[far]) > 2 * max(d.distance for d in det)


def test_vtbl_beats_vtm_on_toy_world():
    _, train, test, _, _, det = _toy_run(0.3, 3)
    cmp = compare_pruning(
        histogram_intersection,
        train.histograms,
        train.labels,
        test.histograms,
        test.labels,
        train_transitions=transition_mask(train.labels, 15),
        test_transitions=detected_mask(det, len(test.labels)),
    )
    assert cmp.vtm.n == len(test.labels) and cmp.vtbl.n == len(test.labels) - cmp.skipped_test
    assert cmp.vtm_kept.n == cmp.vtbl.n
    assert cmp.vtm.labels == cmp.vtbl.labels == ("1PO", "2PO", "CR", "KT", "PA")
    # the paper's hypothesis: misclassifications sit at transitions; VTBL (Algorithm 3: prune
    # the training set, do not classify detected transitions) beats VTM
    assert cmp.vtm_kept.accuracy > cmp.vtm.accuracy
    assert cmp.vtbl.accuracy > cmp.vtm.accuracy
    assert 1 - cmp.vtbl.accuracy < 0.5 * (1 - cmp.vtm.accuracy)
    # pruning the training set by itself does not hurt on this world (on the rendered one
    # it does: see benchmarks/bench_sequence.py)
    assert cmp.vtbl.accuracy >= cmp.vtm_kept.accuracy - 0.005
    assert "VTBL" in cmp.table()


@pytest.mark.slow
def test_transitions_on_synthetic_world():
    """Doorways of the rendered synthetic world, found by thumbnails + IV-DTW."""
    from scipy.spatial.distance import cdist

    import topomap.sim as sim
    from topomap.signatures.thumbnail import thumbnail

    world = sim.build_world()
    renderer = sim.Renderer(world, sim.Camera(width=64, height=48))

    def run(traverse: int, condition: str):
        # 800 frames over the route (about 2.5 Hz): the paper's 60 frames at 5 Hz become 30
        tr = sim.trajectory(world, 800, seed=0, traverse=traverse)
        rows = [thumbnail(renderer.render(p, condition).rgb, 32, 16, 8) for p in tr.poses]
        return np.array(rows), tr.labels

    def sad(a, b):
        return -cdist(a, b, "cityblock") / a.shape[1]

    train, train_labels = run(0, "cloudy")
    test, test_labels = run(1, "night")
    templates = transition_templates(train_labels, half_width=8)
    assert len(templates) == len(label_changes(train_labels)) >= 10
    diffs = [
        similarity_to_difference(sad(train[t.start : t.stop], test), offset=0.0) for t in templates
    ]
    curve = transition_curve(diffs, buffer=40, min_window=5)
    det = detect_transitions(curve, min_separation=30, max_detections=len(templates))
    tab = detection_table(detected_mask(det, len(test)), transition_mask(test_labels, 8))
    changes = label_changes(test_labels)
    found = sum(any(0 <= d.frame - c <= 20 for d in det) for c in changes)
    # measured (cloudy -> night): 12 of 14 doorways, TP 16.8 %, FP 2.9 %
    assert found >= 10 and tab.rates()["fp"] < 5.0 and tab.rates()["tp"] > 10.0


# ----------------------------------------------------------------------------- SeqSLAM


@pytest.mark.parametrize(
    ("anchor", "v", "n_v", "window", "ds"),
    [
        ("end", (0.8, 1.2), 5, 10, 6),
        ("centre", (0.8, 1.2), 3, None, 5),
        ("end", (-1.2, -0.8), 4, 4, 7),
        ("centre", (0.5, 2.0), 6, 10, 1),
        ("end", (1.0, 1.0), 1, None, 11),
    ],
)
def test_seqslam_equals_brute_force(anchor, v, n_v, window, ds):
    rng = np.random.default_rng(ds)
    d = rng.random((37, 29)).astype(np.float32)
    ref = seqslam_reference(
        d, ds=ds, v_min=v[0], v_max=v[1], n_velocities=n_v, enhance_window=window, anchor=anchor
    )
    m = seqslam(
        d,
        ds=ds,
        v_min=v[0],
        v_max=v[1],
        n_velocities=n_v,
        enhance_window=window,
        anchor=anchor,
        block=4,
    )
    cols = np.arange(29)
    assert np.allclose(m.score, ref.min(axis=0), atol=1e-5)
    assert np.allclose(ref[m.best_db, cols], ref.min(axis=0), atol=1e-5)
    # margin: best score outside +-5 db frames of the best, minus the best
    for q in range(29):
        far = np.abs(np.arange(37) - m.best_db[q]) > 5
        assert m.margin[q] == pytest.approx(ref[far, q].min() - ref[:, q].min(), abs=1e-5)


def test_seqslam_shapes_blocks_and_ranking(rng):
    d = rng.random((60, 45)).astype(np.float32)
    a = seqslam(d, ds=5, top_k=4)
    assert np.array_equal(seqslam(d.astype(np.float64), ds=5, top_k=4).best_db, a.best_db)
    b = seqslam(d, ds=5, top_k=4, block=7)
    assert (
        a.best_db.dtype == np.int64 and a.score.dtype == np.float32 and a.ranked_db.shape == (45, 4)
    )
    assert len(a) == 45 and a.ds == 5
    for field in ("best_db", "score", "velocity", "margin", "ranked_db", "ranked_similarity"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field  # blocks change nothing
    assert np.array_equal(a.ranked_db[:, 0], a.best_db)
    assert np.array_equal(a.ranked_similarity[:, 0], -a.score)
    assert np.all(np.diff(a.ranked_similarity, axis=1) <= 0)
    assert np.all(a.margin >= 0) and np.array_equal(a.similarity, -a.score)
    assert seqslam(d, ds=5, top_k=1000).ranked_db.shape == (45, 60)
    speeds = np.linspace(0.8, 1.2, 5).astype(np.float32)
    assert np.all(np.isin(a.velocity, speeds))


def test_seqslam_recovers_a_warped_noisy_replay(rng):
    # queries replay db frames 40.. at 0.9 db frames per query; as with real images, the
    # match is a valley a few db frames wide, barely visible in single columns
    n_db, n_q, ds = 400, 150, 16
    d = rng.random((n_db, n_q)).astype(np.float32)
    line = 40 + 0.9 * np.arange(n_q)
    truth = np.rint(line).astype(int)
    for off in (-2, -1, 0, 1, 2):
        d[truth + off, np.arange(n_q)] -= 0.4 * np.exp(-0.5 * (truth + off - line) ** 2)
    single = np.mean(np.abs(d.argmin(axis=0) - truth) <= 1)
    # the enhancement window must be several times the valley width (10 would flatten it)
    m = seqslam(d, ds=ds, v_min=0.8, v_max=1.2, n_velocities=5, enhance_window=30)
    ok = np.abs(m.best_db - truth) <= 1
    assert single < 0.75 and ok[ds:].mean() > 0.97  # once a full sequence is available
    assert np.median(m.velocity[ds:]) == pytest.approx(0.9, abs=1e-6)
    # a database driven the other way is found with negative velocities
    rev = seqslam(d[::-1], ds=ds, v_min=-1.2, v_max=-0.8, enhance_window=30)
    assert np.mean(np.abs(rev.best_db - (n_db - 1 - truth))[ds:] <= 1) > 0.97
    assert np.median(rev.velocity[ds:]) == pytest.approx(-0.9, abs=1e-6)


def test_seqslam_rejects_bad_input():
    with pytest.raises(InputError):
        seqslam(np.zeros((0, 3)))
    with pytest.raises(InputError):
        seqslam(np.array([[np.nan, 1.0]]))
    with pytest.raises(InputError):
        seqslam(np.ones((4, 4)), ds=0)
    with pytest.raises(InputError):
        seqslam(np.ones((4, 4)), anchor="middle")
    with pytest.raises(InputError):
        enhance_contrast(np.ones((4, 4)), window=0)


def test_enhance_contrast_matches_windowed_z_score(rng):
    d = rng.random((30, 4))
    e = enhance_contrast(d, window=6)
    for i in (0, 2, 15, 29):
        w = d[max(0, i - 3) : i + 4]
        assert e[i] == pytest.approx((d[i] - w.mean(0)) / w.std(0), abs=1e-4)
    whole = enhance_contrast(d, window=None)
    assert whole == pytest.approx((d - d.mean(0)) / d.std(0), abs=1e-5)


def test_sequence_retrieve_with_any_signature(rng):
    from topomap.signatures.thumbnail import sad_similarity

    db = rng.standard_normal((80, 32)).astype(np.float32)
    q = db[10:70] + 1.2 * rng.standard_normal((60, 32)).astype(np.float32)
    truth = np.arange(10, 70)
    single = np.mean(np.argmax(sad_similarity(db, q), axis=0) == truth)
    m = sequence_retrieve(db, q, sad_similarity, ds=10, anchor="centre")
    assert np.mean(m.best_db == truth) > max(0.95, single)
    assert "ds" in inspect.signature(sequence_retrieve).parameters
    from topomap.signatures.thumbnail import ThumbnailSignature

    by_object = sequence_retrieve(db, q, ThumbnailSignature(), ds=10, anchor="centre")
    assert np.array_equal(by_object.best_db, m.best_db)  # a Signature works as well


def test_sequence_retrieve_calls_similarity_with_queries_first(rng):
    """Signatures score (queries, database); asymmetric ones (rerank) rely on that order."""
    from topomap.signatures.thumbnail import sad_similarity

    db = rng.standard_normal((50, 16)).astype(np.float32)
    q = db[5:35] + 0.5 * rng.standard_normal((30, 16)).astype(np.float32)
    calls = []

    def queries_first(a, b):
        calls.append((a is q, b is db))
        return sad_similarity(a, b)

    m = sequence_retrieve(db, q, queries_first, ds=8, anchor="centre")
    assert calls == [(True, True)]
    assert m.best_db.shape == (30,)
    assert np.mean(m.best_db == np.arange(5, 35)) > 0.9


def test_seqslam_handles_large_matrices_in_float32_blocks():
    # 3000 x 3000 float32 is 36 MB; the search must not build (db, Q, velocities) tensors
    import tracemalloc

    d = np.random.default_rng(0).random((3000, 3000), dtype=np.float32)
    tracemalloc.start()
    m = seqslam(d, ds=10)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(m) == 3000
    assert peak < 60e6, f"peak {peak / 1e6:.0f} MB"


# ----------------------------------------------------------------------------- Corridor


def _corridor(root: Path, **thumb):
    from topomap.signatures.base import FrameData
    from topomap.signatures.thumbnail import ThumbnailSignature
    from topomap.types import Sequence

    sig = ThumbnailSignature(**thumb)
    vec = {}
    for part in ("ref", "query"):
        paths = tuple(sorted((root / "corridor" / part).glob("*.jpg")))
        seq = Sequence(
            names=tuple(p.stem for p in paths),
            image_paths=paths,
            timestamps=np.arange(len(paths), dtype=np.float64),
            source=str(root / "corridor" / part),
        )
        vec[part] = sig.transform(FrameData(seq))
    truth = {}
    for line in (root / "corridor" / "ground_truth.csv").read_text().splitlines()[1:]:
        if line.strip():
            q, refs = line.split(",")
            truth[int(q)] = {int(r) for r in refs.split()}
    return sig, vec["ref"], vec["query"], truth


def _recall_at_1(best: np.ndarray, truth: dict[int, set[int]]) -> float:
    return float(np.mean([int(best[q]) in truth[q] for q in range(len(best))]))


@pytest.mark.slow
def test_corridor_sequence_retrieval(shared_data):
    sig, ref, query, truth = _corridor(shared_data, patch=4)
    assert ref.shape == (111, 2048) and query.shape == (111, 2048)
    single = _recall_at_1(np.argmax(sig.similarity(ref, query), axis=0), truth)
    m = sequence_retrieve(ref, query, sig.similarity, ds=20, anchor="centre", enhance_window=None)
    seq = _recall_at_1(m.best_db, truth)
    # measured: single-image 0.559, sequence (d_s = 20) 0.973
    assert single < 0.65
    assert seq >= 0.96
