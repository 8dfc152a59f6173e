"""Retrieval and its metrics: hand-computed values, files (good and bad), plots, Corridor."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.evaluation.retrieval import (
    evaluate_retrieval,
    judge_by_distance,
    plot_distance_distributions,
    plot_pr_curves,
    precision_recall,
    recall_at_full_precision,
)
from topomap.io.retrieval_files import (
    read_frame_ground_truth,
    read_matches,
    write_matches,
)
from topomap.retrieval import Matches, retrieve, search, top_k
from topomap.types import Sequence


def _matches(indices, scores, *, n_db=10, distances=None, nearest=None) -> Matches:
    indices = np.asarray(indices, np.int64)
    return Matches(
        query_names=tuple(f"q{i}" for i in range(len(indices))),
        indices=indices,
        scores=np.asarray(scores, np.float32),
        db_names=np.char.add("d", indices.astype(str)),
        n_db=n_db,
        distances=None if distances is None else np.asarray(distances, float),
        nearest_distances=None if nearest is None else np.asarray(nearest, float),
        signature="test",
    )


def _images(root: Path, n: int, seed: int, positions: bool = True) -> Sequence:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (60, 80 + 10 * n, 3), dtype=np.uint8)
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        noisy = np.clip(base[:, 10 * i : 10 * i + 80] + rng.normal(0, 8, (60, 80, 3)), 0, 255)
        paths.append(root / f"{i:03d}.png")
        cv2.imwrite(str(paths[-1]), noisy.astype(np.uint8))
    return Sequence(
        names=tuple(p.stem for p in paths),
        image_paths=tuple(paths),
        timestamps=np.arange(n, dtype=float),
        positions=np.stack([np.arange(n) * 1.0, np.zeros(n), np.zeros(n)], 1)
        if positions
        else None,
    )


# ------------------------------------------------------------------------------- retrieval


def test_top_k_breaks_ties_by_index():
    idx, sc = top_k(np.array([[0.5, 0.7, 0.7, 0.1], [0.0, 0.0, 0.0, 1.0]]), 3)
    assert idx.tolist() == [[1, 2, 0], [3, 0, 1]]
    assert np.allclose(sc, [[0.7, 0.7, 0.5], [1.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="NaN"):
        top_k(np.array([[np.nan, 1.0]]), 1)


def test_top_k_equals_a_full_stable_sort_with_many_ties():
    rng = np.random.default_rng(4)
    s = rng.integers(-3, 4, (40, 500)).astype(np.float32)  # 7 values: ties everywhere
    s[:, ::7] = -0.0  # and -0.0 tied with 0.0
    for k in (1, 5, 60, 200, 500):
        full = np.argsort(-s, axis=1, kind="stable")[:, :k]
        idx, sc = top_k(s, k)
        assert np.array_equal(idx, full), k
        assert np.array_equal(sc, np.take_along_axis(s, full, axis=1)), k


def test_search_blocks_give_the_result_of_one_block():
    from topomap.signatures import create_signature

    rng = np.random.default_rng(5)
    db = rng.standard_normal((300, 64)).astype(np.float32)
    q = np.concatenate([db[::7] + 0.01, rng.standard_normal((20, 64)).astype(np.float32)])
    sig = create_signature("thumbnail")
    idx1, sc1 = search(sig, q, db, 4, block=len(q))
    assert np.array_equal(idx1[:43, 0], np.arange(0, 300, 7))  # each finds its own row
    for block in (1, 7, 64):
        idx, sc = search(sig, q, db, 4, block=block)
        assert np.array_equal(idx, idx1) and np.array_equal(sc, sc1), block
    with pytest.raises(InputError, match="k must be"):
        search(sig, q, db, 0)


def test_retrieve_finds_the_same_place(tmp_path):
    db = _images(tmp_path / "db", 6, seed=1)
    # queries: the same panorama, other noise, positions shifted 0.2 m
    q = _images(tmp_path / "q", 6, seed=1)
    q = Sequence(
        names=q.names,
        image_paths=q.image_paths,
        timestamps=q.timestamps,
        positions=q.positions + np.array([0.2, 0.0, 0.0]),
    )
    m = retrieve(db, q, "thumbnail", k=3, width=16, height=8, patch=8)
    assert m.indices.shape == (6, 3) and m.signature == "thumbnail"
    assert m.indices[:, 0].tolist() == list(range(6))
    assert np.all(np.diff(m.scores, axis=1) <= 0)
    assert m.db_names[2, 0] == db.names[m.indices[2, 0]]
    assert np.allclose(m.distances[:, 0], 0.2) and np.allclose(m.nearest_distances, 0.2)
    assert m.ms_per_query is not None and m.ms_per_query > 0
    big = retrieve(db, q, "thumbnail", k=50, width=16, height=8, patch=8)
    assert big.k == 6  # never more than the database


def test_retrieve_without_poses_has_no_distances(tmp_path):
    seq = _images(tmp_path, 3, seed=2, positions=False)
    m = retrieve(seq, seq, "colour-thumbnail", k=2)
    assert m.distances is None and m.nearest_distances is None
    with pytest.raises(InputError, match="no poses"):
        judge_by_distance(m, 1.0)


def test_retrieve_rejects_bad_k(tmp_path):
    seq = _images(tmp_path, 2, seed=3)
    with pytest.raises(InputError, match="k must be"):
        retrieve(seq, seq, "thumbnail", k=0)


# --------------------------------------------------------------------------------- metrics


def test_metrics_against_hand_computed_values():
    # 5 queries, truth by frame lists; query 4 has no true match
    m = _matches(
        [[1, 2, 3], [5, 4, 0], [7, 8, 9], [0, 6, 2], [1, 2, 3]],
        [[0.9, 0.5, 0.1], [0.8, 0.7, 0.6], [0.7, 0.6, 0.5], [0.6, 0.5, 0.4], [0.95, 0.2, 0.1]],
    )
    truth = [[1], [4], [9], [5], []]
    r = evaluate_retrieval(m, truth=truth, ks=(1, 2, 3, 5))
    assert (r.n_queries, r.n_evaluated, r.n_excluded) == (5, 4, 1)
    assert r.recall_at == {1: 0.25, 2: 0.5, 3: 0.75, 5: None}  # 5 > k retrieved
    # top-1: correct only for query 0 (score 0.9, the highest): precision 1 at recall 1
    assert r.auc_pr == pytest.approx(1.0)
    assert r.recall_at_100_precision == pytest.approx(1.0)
    assert r.ar1_within == {}  # no poses


def test_precision_recall_hand_computed():
    # top-1 correct at scores 4, 2, 1; wrong at 3. Thresholds 1..4:
    # t=1: P 3/4 R 1; t=2: P 2/3 R 2/3; t=3: P 1/2 R 1/3; t=4: P 1 R 1/3; end (R 0, P 1)
    p, r, _, area = precision_recall(np.array([1, 0, 1, 1], bool), np.array([4.0, 3, 2, 1]))
    assert p.tolist() == pytest.approx([0.75, 2 / 3, 0.5, 1.0, 1.0])
    assert r.tolist() == pytest.approx([1.0, 2 / 3, 1 / 3, 1 / 3, 0.0])
    trapezoids = (1 / 3) * (0.75 + 2 / 3) / 2 + (1 / 3) * (2 / 3 + 0.5) / 2 + (1 / 3) * 1.0
    assert area == pytest.approx(trapezoids)
    assert recall_at_full_precision(p, r) == pytest.approx(1 / 3)
    # the best-scored match is wrong: no recall at 100% precision
    p, r, _, _ = precision_recall(np.array([0, 1], bool), np.array([2.0, 1.0]))
    assert recall_at_full_precision(p, r) == 0.0
    # nothing correct: area 0, no crash
    assert precision_recall(np.zeros(3, bool), np.arange(3.0))[3] == 0.0


def test_distance_truth_and_ar1():
    m = _matches(
        [[0, 1], [1, 0], [2, 1], [0, 2]],
        [[0.9, 0.1], [0.8, 0.2], [0.7, 0.3], [0.6, 0.4]],
        n_db=3,
        distances=[[0.5, 3.0], [4.0, 1.5], [25.0, 19.0], [2.0, 8.0]],
        nearest=[0.5, 1.5, 19.0, 2.0],
    )
    r = evaluate_retrieval(m, radius=2.0, ks=(1, 2))
    # query 2 has nothing within 2 m: excluded; top-1 within 2 m: q0, q3; top-2: + q1
    assert (r.n_evaluated, r.n_excluded) == (3, 1)
    assert r.recall_at == {1: pytest.approx(2 / 3), 2: 1.0}
    # Flores AR@1: strictly closer than d, over all queries with poses
    assert r.ar1_within == {2.0: 0.25, 20.0: 0.75}
    r = evaluate_retrieval(m, radius=2.0, within=(4.0,))
    assert r.ar1_within == {4.0: 0.5}
    s = r.distance_summary()
    assert s["median"] == pytest.approx(3.0) and s["max"] == 25.0
    assert r.top1_distances.tolist() == [0.5, 4.0, 25.0, 2.0]
    assert "AR@1 <4 m 0.500" in r.table()


def test_evaluate_needs_exactly_one_truth():
    m = _matches([[0]], [[1.0]])
    with pytest.raises(InputError, match="exactly one"):
        evaluate_retrieval(m)
    with pytest.raises(InputError, match="nothing to score"):
        evaluate_retrieval(m, truth=[[]])
    with pytest.raises(InputError, match="out of range"):
        evaluate_retrieval(m, truth=[[10]])


def test_report_dict_is_json_ready():
    import json

    r = evaluate_retrieval(_matches([[0, 1]], [[0.5, 0.4]]), truth=[[0]], ks=(1,))
    d = json.loads(json.dumps(r.to_dict()))
    assert d["recall_at"] == {"1": 1.0} and "pr_curve" in d


# ---------------------------------------------------------------------------------- files


def test_matches_csv_round_trip(tmp_path):
    m = _matches(
        [[3, 1], [0, 2]],
        [[0.9, 0.5], [-0.25, -1.5]],
        n_db=4,
        distances=[[1.0, 2.5], [0.0, 7.25]],
        nearest=[0.5, 0.0],
    )
    back = read_matches(write_matches(tmp_path / "m.csv", m))
    assert back.indices.tolist() == m.indices.tolist()
    assert np.array_equal(back.scores, m.scores)
    assert back.db_names.tolist() == m.db_names.tolist()
    assert np.array_equal(back.distances, m.distances)
    assert np.array_equal(back.nearest_distances, m.nearest_distances)
    assert back.n_db == 4 and back.signature == "test" and back.query_names == m.query_names
    plain = read_matches(write_matches(tmp_path / "p.csv", _matches([[1]], [[0.5]])))
    assert plain.distances is None


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("a,b\n", "line 1: expected the header"),
        ("{h}\n0,q,1,x,d,0.5,,\n", "line 2: db_index 'x' is not an integer"),
        ("{h}\n0,q,1,1,d,abc,,\n", "line 2: score 'abc' is not a number"),
        ("{h}\n0,q,2,1,d,0.5,,\n", "line 2: rank 2 of query 0 is out of order"),
        ("{h}\n1,q,1,1,d,0.5,,\n", "line 2: query_index 1 out of order"),
        ("{h}\n0,q,1,1,d,0.5\n", "line 2: 6 fields, expected 8"),
        ("{h}\n0,q,1,1,d,0.5,1.0,0.5\n1,r,1,1,d,0.5,,\n", "some rows only"),
        ("# n_db: 2\n{h}\n0,q,1,5,d,0.5,,\n", "line 3: db_index 5 >= n_db 2"),
        ("", "no header"),
        ("# n_db: many\n{h}\n", "the n_db header must be a positive integer"),
    ],
)
def test_bad_matches_files(tmp_path, body, message):
    head = "query_index,query_name,rank,db_index,db_name,score,distance,nearest_distance"
    p = tmp_path / "bad.csv"
    p.write_text(body.format(h=head))
    with pytest.raises(InputError, match=message) as err:
        read_matches(p)
    assert "bad.csv" in str(err.value)


def test_ground_truth_file(tmp_path):
    p = tmp_path / "gt.csv"
    p.write_text("query_index,matching_ref_indices\n0,0 1 2\n1,3\n\n2,\n")
    assert read_frame_ground_truth(p) == {0: [0, 1, 2], 1: [3], 2: []}
    m = _matches([[2, 0], [1, 3], [0, 1]], [[0.5, 0.4], [0.3, 0.2], [0.9, 0.1]], n_db=4)
    r = evaluate_retrieval(m, truth=read_frame_ground_truth(p, n_queries=3, n_db=4), ks=(1, 2))
    assert r.recall_at == {1: 0.5, 2: 1.0} and r.n_excluded == 1


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("", "empty ground-truth file"),
        ("query,refs\n0,1\n", "line 1: expected the header"),
        ("query_index,matching_ref_indices\n0,1 x\n", "line 2: indices must be integers"),
        ("query_index,matching_ref_indices\n0,1\n0,2\n", "line 3: query 0 is listed twice"),
        ("query_index,matching_ref_indices\n0,1,2\n", "line 2: expected 2 fields, found 3"),
        ("query_index,matching_ref_indices\n-1,2\n", "line 2: indices must be >= 0"),
        ("query_index,matching_ref_indices\n0,1\n1,9\n", r"line 3: database index 9 out of range"),
        ("query_index,matching_ref_indices\n7,1\n", r"line 2: query 7 out of range"),
    ],
)
def test_bad_ground_truth_files(tmp_path, body, message):
    p = tmp_path / "truth.csv"
    p.write_text(body)
    with pytest.raises(InputError, match=message) as err:
        read_frame_ground_truth(p, n_queries=5, n_db=5)
    assert "truth.csv" in str(err.value)


def test_missing_and_binary_ground_truth_files(tmp_path):
    with pytest.raises(InputError, match="missing"):
        read_frame_ground_truth(tmp_path / "nope.csv")
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(InputError, match="not a text file"):
        read_frame_ground_truth(p)


# ---------------------------------------------------------------------------------- plots


def test_plots_write_png(tmp_path):
    m = _matches(
        [[0, 1], [1, 0], [2, 1]],
        [[0.9, 0.1], [0.8, 0.2], [0.7, 0.3]],
        n_db=3,
        distances=[[0.5, 3.0], [4.0, 1.5], [2.0, 1.0]],
        nearest=[0.5, 1.5, 1.0],
    )
    r = evaluate_retrieval(m, radius=2.0)
    pr = plot_pr_curves({"a": r, "b": r}, tmp_path / "pr.png")
    dd = plot_distance_distributions({"a": r, "b": np.array([1.0, 2.0, 3.0])}, tmp_path / "d.png")
    bx = plot_distance_distributions({"a": r}, tmp_path / "b.png", kind="box")
    for p in (pr, dd, bx):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InputError, match="kind"):
        plot_distance_distributions({"a": r}, tmp_path / "x.png", kind="pie")


# ------------------------------------------------------------------------------ real data


@pytest.mark.slow
def test_corridor_holistic_recall(shared_data):
    from topomap.io.sequences import read_sequence

    root = shared_data / "corridor"
    db, q = read_sequence(root / "ref"), read_sequence(root / "query")
    truth = read_frame_ground_truth(root / "ground_truth.csv", n_queries=len(q), n_db=len(db))
    r = evaluate_retrieval(retrieve(db, q, "holistic", k=10), truth=truth)
    # measured 0.856 (95 / 111); anchors: VPR-Bench HOG 0.486, CoHOG 0.631, denseVLAD 0.703
    assert r.n_evaluated == 111
    assert r.recall_at[1] >= 0.85
    assert r.recall_at[5] >= 0.97
    assert r.auc_pr >= 0.85
