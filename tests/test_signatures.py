"""Signatures: one conformance suite over every registered signature, then exact behaviour.

The tiny world: frames are 160 x 120 crops, sliding right, of one textured panorama whose
semantic mask has vertical class bands over a floor band, and whose depth grows to the right.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.signatures import (
    SIGNATURES,
    FrameData,
    create_signature,
    signature_from_arrays,
    signature_to_arrays,
    transform_database,
)
from topomap.signatures.bow import patch_fraction, resolve_classes
from topomap.signatures.combinators import rerank_choice
from topomap.signatures.holistic import hog_cells, lab_thumbnail, shifted_l1_similarity
from topomap.signatures.semantic import BosvwSignature, BosvwStarSignature, BoswSignature
from topomap.signatures.vsa import (
    VsaSceneSignature,
    adjacent_pairs,
    bind,
    fractional_power,
    involution,
    segments,
    unbind,
    unitary_vector,
)
from topomap.types import FeatureSet, Sequence

CLASSES = {0: "unlabelled", 1: "wall", 2: "floor", 3: "door", 4: "window"}
W, H = 160, 120


def _panorama(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    width = 160 + 20 * 12
    img = (rng.random((H, width, 3)) * 60 + 90).astype(np.uint8)
    mask = np.ones((H, width), np.int32)
    x0 = 0
    for cls in [1, 3, 1, 4, 1, 3, 0, 1, 4, 1]:
        x1 = x0 + int(rng.integers(30, 60))
        mask[:90, x0:x1] = cls
        colour = rng.integers(0, 255, 3)
        img[:90, x0:x1] = (0.6 * img[:90, x0:x1] + 0.4 * colour).astype(np.uint8)
        for _ in range(6):  # corners and blobs for the detectors
            cx, cy = int(rng.integers(x0, max(x0 + 1, x1))), int(rng.integers(5, 85))
            cv2.rectangle(img, (cx, cy), (cx + 6, cy + 9), tuple(int(v) for v in colour[::-1]), -1)
        x0 = x1
        if x0 >= width:
            break
    mask[90:] = 2
    depth = np.tile(np.linspace(1.0, 6.0, width, dtype=np.float32), (H, 1))
    return img, mask, depth


def make_sequence(
    root: Path, n: int = 8, *, masks: bool = True, depth: bool = True, step: int = 20, seed: int = 0
) -> Sequence:
    img, mask, dep = _panorama(seed)
    for sub in ("images", "masks", "depth"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    names, ip, mp, dp = [], [], [], []
    for i in range(n):
        x = i * step
        name = f"{i:04d}"
        names.append(name)
        ip.append(root / "images" / f"{name}.png")
        mp.append(root / "masks" / f"{name}.png")
        dp.append(root / "depth" / f"{name}.png")
        cv2.imwrite(str(ip[-1]), img[:, x : x + W])
        cv2.imwrite(str(mp[-1]), mask[:, x : x + W].astype(np.uint8))
        cv2.imwrite(str(dp[-1]), (dep[:, x : x + W] * 1000).astype(np.uint16))
    return Sequence(
        names=tuple(names),
        image_paths=tuple(ip),
        timestamps=np.arange(n, dtype=np.float64),
        positions=np.stack([np.arange(n) * 0.5, np.zeros(n), np.zeros(n)], axis=1),
        mask_paths=tuple(mp) if masks else None,
        depth_paths=tuple(dp) if depth else None,
        classes=dict(CLASSES),
        source=str(root),
    )


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Sequence:
    return make_sequence(tmp_path_factory.mktemp("world"))


@pytest.fixture(scope="module")
def bare_world(world) -> Sequence:
    """The same frames without masks and depth."""
    return Sequence(
        names=world.names,
        image_paths=world.image_paths,
        timestamps=world.timestamps,
        positions=world.positions,
        source=world.source,
    )


# small settings so the suite stays fast; every other parameter is the default
FAST = {
    "tfidf-bow": {"levels": 3},
    "semantic-pruned-bow": {"levels": 3},
    "vsa-scene": {"dim": 256},
    "rerank": {"base_params": {"levels": 3}, "semantic_params": {"dim": 256}},
    "fusion": {"a_params": {"levels": 3}, "b_params": {"dim": 256}},
}
NAMES = sorted(SIGNATURES)


def _dense(m) -> np.ndarray:
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


# ------------------------------------------------------------------------ conformance suite


@pytest.mark.parametrize("name", NAMES)
def test_conformance(name, world):
    sig = create_signature(name, **FAST.get(name, {}))
    assert sig.name == name
    assert set(sig.needs) <= {"features", "masks", "depth"}
    db = FrameData(world)
    assert sig.fit(db) is sig
    v_db = transform_database(sig, db)
    v_q = sig.transform(FrameData(world))
    n = len(world)
    assert v_db.ndim == 2 and v_db.shape[0] == n
    assert v_q.shape == (n, v_db.shape[1])
    assert np.all(np.isfinite(_dense(v_q)))

    # orientation: rows are the first argument; a frame scores itself at least as high as
    # any other database frame
    pick = [3, 0]
    s = np.asarray(sig.similarity(v_q[pick], v_db))
    assert s.shape == (2, n) and np.all(np.isfinite(s))
    for row, i in enumerate(pick):
        assert s[row, i] >= s[row].max() - 1e-5

    # determinism: a fresh instance gives the same vectors and scores
    again = create_signature(name, **FAST.get(name, {})).fit(FrameData(world))
    assert np.array_equal(_dense(again.transform(FrameData(world))), _dense(v_q))
    assert np.array_equal(
        np.asarray(again.similarity(v_q, v_db)), np.asarray(sig.similarity(v_q, v_db))
    )

    # stored state: plain JSON + arrays, and identical similarities after the round trip
    meta, arrays = signature_to_arrays(sig)
    json.dumps(meta)
    assert all(isinstance(a, np.ndarray) for a in arrays.values())
    back = signature_from_arrays(
        json.loads(json.dumps(meta)), {k: a.copy() for k, a in arrays.items()}
    )
    # storing the restored signature gives the very same state (what load_map insists on)
    meta2, arrays2 = signature_to_arrays(back)
    assert json.loads(json.dumps(meta2)) == json.loads(json.dumps(meta))
    assert set(arrays2) == set(arrays)
    for k, a in arrays.items():
        assert arrays2[k].dtype == a.dtype and np.array_equal(arrays2[k], a), k
    w_q = back.transform(FrameData(world))
    w_db = transform_database(back, FrameData(world))
    assert np.array_equal(_dense(w_q), _dense(v_q))
    assert np.array_equal(
        np.asarray(back.similarity(w_q, w_db)), np.asarray(sig.similarity(v_q, v_db))
    )


@pytest.mark.parametrize("name", [n for n in NAMES if "masks" in create_signature(n).needs])
def test_clear_error_without_masks(name, bare_world):
    sig = create_signature(name, **FAST.get(name, {}))
    with pytest.raises(InputError, match=r"signature '[a-z-]+' needs semantic masks"):
        sig.fit(FrameData(bare_world))


def test_error_names_signature_and_masks(bare_world):
    with pytest.raises(InputError, match=r"'bosw' needs semantic masks"):
        create_signature("bosw").fit(FrameData(bare_world))


def test_sebd_needs_depth(world):
    no_depth = Sequence(
        names=world.names,
        image_paths=world.image_paths,
        timestamps=world.timestamps,
        mask_paths=world.mask_paths,
        classes=world.classes,
    )
    sig = create_signature("vsa-scene", variant="sebd", dim=64)
    assert sig.needs == {"masks", "depth"}
    with pytest.raises(InputError, match="depth"):
        sig.fit(FrameData(no_depth))
    assert create_signature("vsa-scene", variant="seb").needs == {"masks"}


def test_unknown_signature_lists_choices():
    with pytest.raises(InputError, match="holistic"):
        create_signature("no-such-signature")


# ------------------------------------------------------------------------- exact behaviour


def _hand_world(tmp_path: Path, masks: list[np.ndarray]) -> Sequence:
    """Frames whose images are never read (features are given), masks as PNGs."""
    paths, mpaths = [], []
    for i, m in enumerate(masks):
        p, mp = tmp_path / f"{i}.png", tmp_path / f"m{i}.png"
        cv2.imwrite(str(p), np.zeros((m.shape[0], m.shape[1], 3), np.uint8))
        cv2.imwrite(str(mp), m.astype(np.uint8))
        paths.append(p)
        mpaths.append(mp)
    n = len(masks)
    return Sequence(
        names=tuple(str(i) for i in range(n)),
        image_paths=tuple(paths),
        timestamps=np.arange(n, dtype=float),
        mask_paths=tuple(mpaths),
        classes=dict(CLASSES),
    )


def _features(frames: list[tuple[np.ndarray, np.ndarray]]) -> FeatureSet:
    """Float (SIFT-width) features from per-frame (keypoints (K, 2), descriptors (K, 128))."""
    counts = [len(k) for k, _ in frames]
    return FeatureSet(
        keypoints=np.concatenate([k for k, _ in frames]).astype(np.float32).reshape(-1, 2),
        responses=np.ones(sum(counts), np.float32),
        descriptors=np.concatenate([d for _, d in frames]).astype(np.float32).reshape(-1, 128),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        binary=False,
    )


def _desc(*rows: dict[int, float]) -> np.ndarray:
    out = np.zeros((len(rows), 128), np.float32)
    for i, r in enumerate(rows):
        for j, v in r.items():
            out[i, j] = v
    return out


def test_bosw_rows_are_class_means(tmp_path):
    mask = np.ones((20, 20), np.int32)
    mask[:, 10:] = 3  # left wall (1), right door (3)
    mask[15:, :] = 0  # bottom unlabelled
    kp = np.array([[2, 2], [5, 5], [15, 3], [5, 18]], float)  # wall, wall, door, unlabelled
    d = _desc({0: 1.0}, {0: 3.0, 1: 2.0}, {2: 4.0}, {3: 100.0})
    seq = _hand_world(tmp_path, [mask])
    data = FrameData(seq, _features([(kp, d)]))
    sig = BoswSignature(detector="sift").fit(data)
    assert sig.classes_.tolist() == [1, 3]  # unlabelled (0) is excluded
    v = sig.transform(data)[0].reshape(2, 128)
    wall_mean = (d[0] + d[1]) / 2
    expected = np.stack([wall_mean, d[2]])
    expected /= np.abs(expected).sum()  # rows concatenated, L1-normalised
    assert np.allclose(v, expected)
    assert np.isclose(np.abs(v).sum(), 1.0)


def test_bosvw_bins_count_assignments(tmp_path):
    mask = np.ones((20, 20), np.int32)
    mask[:, 10:] = 3
    # database: 2 wall descriptors and 1 door descriptor -> k = n words per class
    db_kp = np.array([[1, 1], [2, 2], [15, 15]], float)
    db_d = _desc({0: 1.0}, {1: 1.0}, {2: 1.0})
    seq = _hand_world(tmp_path, [mask])
    db = FrameData(seq, _features([(db_kp, db_d)]))
    # query frame: three wall descriptors near word 0, one near word 1, one door descriptor
    q_kp = np.array([[1, 1], [3, 3], [4, 4], [5, 5], [15, 2]], float)
    q_d = _desc({0: 0.9}, {0: 1.1, 1: 0.1}, {0: 0.8}, {1: 0.7}, {2: 2.0})
    query = FrameData(seq, _features([(q_kp, q_d)]))
    sig = BosvwSignature(detector="sift").fit(db)
    assert sig.word_offsets_.tolist() == [0, 2, 3]  # wall 2 words, door 1 word
    assert np.array_equal(sig.words_, db_d)  # fewer than k = 10: the descriptors are the words
    v = sig.transform(query)[0]
    assert np.allclose(v, np.array([3, 1, 1]) / 5)

    star = BosvwStarSignature(detector="sift").fit(db)
    cos = q_d[:4, :2] @ np.eye(2)
    cos = cos / np.linalg.norm(q_d[:4], axis=1, keepdims=True)
    bins = np.array(
        [
            (1 - cos[0, 0]) + (1 - cos[1, 0]) + (1 - cos[2, 0]),
            1 - cos[3, 1],
            0.0,  # the door descriptor is parallel to its word: cosine distance 0
        ]
    )
    assert np.allclose(star.transform(query)[0], bins / bins.sum(), atol=1e-6)


def test_bosvw_cosine_assignment_differs(tmp_path):
    mask = np.ones((20, 20), np.int32)
    seq = _hand_world(tmp_path, [mask])
    db = FrameData(
        seq, _features([(np.array([[1, 1], [2, 2]], float), _desc({0: 1.0}, {0: 3.0, 1: 3.0}))])
    )
    # near word 0, parallel to word 1
    q = FrameData(seq, _features([(np.array([[1, 1]], float), _desc({0: 0.9, 1: 0.9}))]))
    eu = BosvwSignature(detector="sift", assignment="euclidean").fit(db).transform(q)[0]
    co = BosvwSignature(detector="sift", assignment="cosine").fit(db).transform(q)[0]
    assert eu.tolist() == [1.0, 0.0] and co.tolist() == [0.0, 1.0]


def test_given_features_of_the_wrong_kind_are_refused(tmp_path):
    mask = np.ones((20, 20), np.int32)
    seq = _hand_world(tmp_path, [mask])
    data = FrameData(seq, _features([(np.array([[1, 1]], float), _desc({0: 1.0}))]))
    with pytest.raises(InputError, match="'orb' descriptors"):
        BoswSignature(detector="orb").fit(data)


def test_vsa_binding_unbinding_recovers_at_d1000():
    rng = np.random.default_rng(0)
    key, value, other = (unitary_vector(rng, 1000) for _ in range(3))
    bound = bind(key, value)
    cos = lambda a, b: float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))  # noqa: E731
    assert cos(unbind(bound, key), value) > 0.9
    assert abs(cos(bound, value)) < 0.15  # binding hides the value
    # a bundle of two bindings still decodes each value well above chance
    bundle = bound + bind(other, unitary_vector(rng, 1000))
    assert cos(unbind(bundle, key), value) > 0.6
    assert np.allclose(involution(involution(value)), value)
    # random Gaussian (non-unitary) keys decode only approximately
    g = rng.standard_normal(1000) / np.sqrt(1000)
    assert cos(unbind(bind(g, value), g), value) < cos(unbind(bound, key), value)


def test_fractional_binding():
    x = unitary_vector(np.random.default_rng(3), 1000)
    assert np.allclose(fractional_power(x, 1.0), x)
    assert np.allclose(
        bind(fractional_power(x, 0.4), fractional_power(x, 0.9)), fractional_power(x, 1.3)
    )
    near = float(fractional_power(x, 1.0) @ fractional_power(x, 1.1))
    far = float(fractional_power(x, 1.0) @ fractional_power(x, 2.0))
    assert near > 0.9 and abs(far) < 0.2  # similar depths, similar vectors


def test_segments_and_borders():
    m = np.array([[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 3, 1]], np.int32)
    labels, classes = segments(m, ignore=set(), min_area=0.0)
    assert classes == [1, 1, 2, 3]  # two separate class-1 segments
    pairs = adjacent_pairs(labels).tolist()
    # big 1 touches 2 and 3; 2 touches the small 1 and 3; the small 1 touches 3
    assert pairs == [[0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    labels, classes = segments(m, ignore={3}, min_area=0.2)  # drop class 3 and tiny segments
    assert classes == [1, 2]


def test_vsa_scene_vectors_exact():
    mask = np.array([[1, 1, 2, 2]] * 4, np.int32)
    se = VsaSceneSignature("se", dim=1000)
    c1, c2 = se.class_vector(1), se.class_vector(2)
    assert np.allclose(se.encode(mask), (c1 + c2) / np.linalg.norm(c1 + c2))
    seb = VsaSceneSignature("seb", dim=1000)
    e = bind(bind(c1, seb.near), c2)
    assert np.allclose(seb.encode(mask), e / np.linalg.norm(e))
    # SEBD: objects carry their depth; the same layout at other depths drifts away smoothly
    sebd = VsaSceneSignature("sebd", dim=1000, max_depth=4.0)
    depth = np.ones((4, 4), np.float32)
    base = sebd.encode(mask, depth)
    o1 = bind(c1, fractional_power(sebd.depth_axis, 0.5))
    o2 = bind(c2, fractional_power(sebd.depth_axis, 0.5))
    e = bind(bind(o1, sebd.near), o2)
    assert np.allclose(base, e / np.linalg.norm(e))
    assert float(base @ sebd.encode(mask, depth * 1.05)) > float(
        base @ sebd.encode(mask, depth * 3)
    )


def test_semantic_pruning_keeps_database_features_on_kept_classes(tmp_path):
    mask = np.full((40, 40), 2, np.int32)  # floor ...
    mask[:, 20:] = 1  # ... and a wall on the right
    kp = np.array([[5, 5], [30, 5], [20, 20], [18, 20]], float)
    frac = patch_fraction(mask, np.array([1]), kp, 7)
    assert np.allclose(frac, [0.0, 1.0, 4 / 7, 2 / 7])
    seq = _hand_world(tmp_path, [mask, mask])
    rng = np.random.default_rng(0)
    d = rng.random((4, 128)).astype(np.float32)
    data = FrameData(seq, _features([(kp, d), (kp, d)]))
    sig = create_signature("semantic-pruned-bow", detector="sift", levels=1, branching=4).fit(data)
    assert sig.kept_ids_.tolist() == [1, 3, 4]  # wall, door, window: the man-made defaults
    assert sig.keep(data).tolist() == [False, True, True, False] * 2
    db = _dense(transform_database(sig, data))
    q = _dense(sig.transform(data))
    voc = sig.vocabulary_
    expected = _dense(voc.transform(d[[1, 2]], np.array([0, 2])))
    assert np.allclose(db[0], expected[0]) and not np.allclose(db[0], q[0])


def test_resolve_classes_error_lists_what_exists():
    with pytest.raises(InputError, match=r"classes: floor, wall"):
        resolve_classes(
            ("building",), {1: "wall", 2: "floor"}, who="semantic-pruned-bow", source=None
        )


def test_rerank_choice_walks_the_list():
    base = np.array([0.90, 0.86, 0.85, 0.70, 0.2])
    sem = np.array([0.10, 0.30, 0.55, 0.99, 0.0])
    # 1: +0.2 sem (< 0.4) stays; 2: −0.05 base, +0.45 sem -> switch; 3: −0.15 base too much
    choice, order = rerank_choice(base, sem, top_n=5, gamma1=0.06, gamma2=0.4, relative=False)
    assert int(choice) == 2 and order.tolist() == [2, 0, 1, 3, 4]
    choice, _ = rerank_choice(base, sem, top_n=2, relative=False)
    assert int(choice) == 0  # the switch candidate is outside the top 2
    # relative γ₁: a fraction of the spread (top-1 − median = 0.90 − 0.85 = 0.05)
    assert int(rerank_choice(base, sem, gamma1=0.06)[0]) == 0  # 0.05 drop > 0.003
    assert int(rerank_choice(base, sem, gamma1=1.01)[0]) == 2  # 0.05 drop < 0.0505
    assert int(rerank_choice(base + 7.0, sem, gamma1=1.01)[0]) == 2  # offset-invariant
    assert int(rerank_choice(base * 3.0, sem, gamma1=1.01)[0]) == 2  # scale-invariant


def test_rerank_scores_put_the_choice_first(world):
    sig = create_signature("rerank", base="hog", semantic="vsa-scene", gamma2=-1.0, gamma1=10.0)
    data = FrameData(world)
    sig.fit(data)
    v = sig.transform(data)
    s = sig.similarity(v, transform_database(sig, data))
    base = sig.first_.similarity(v[:, : sig.width_first_], v[:, : sig.width_first_])
    for q in range(len(world)):
        # every candidate beats the current one here (γ₂ < 0, γ₁ huge): the last of the top 5
        order = np.argsort(-base[q], kind="stable")[:5]
        assert int(np.argmax(s[q])) == int(order[-1])
        assert np.allclose(np.sort(s[q, order])[::-1], np.sort(base[q, order])[::-1], atol=1e-5)
    never = create_signature("rerank", base="hog", semantic="vsa-scene", gamma2=5.0).fit(data)
    assert np.array_equal(never.similarity(v, v), base)  # no switch possible: the base scores


def test_fusion_is_the_weighted_sum(world):
    data = FrameData(world)
    sig = create_signature("fusion", a="thumbnail", b="hog", alpha=0.25).fit(data)
    v = sig.transform(data)
    a = sig.first_.similarity(v[:, : sig.width_first_], v[:, : sig.width_first_])
    b = sig.second_.similarity(v[:, sig.width_first_ :], v[:, sig.width_first_ :])
    assert np.allclose(sig.similarity(v, v), 0.75 * a + 0.25 * b, atol=1e-6)
    std = create_signature("fusion", a="thumbnail", b="hog", alpha=0.25, normalise="std").fit(data)
    iu = np.triu_indices(len(world), 1)
    (ma, _), (_, sb) = std.scale_
    assert np.isclose(ma, a[iu].mean(), atol=1e-5) and np.isclose(sb, b[iu].std(), atol=1e-5)
    with pytest.raises(InputError, match="alpha"):
        create_signature("fusion", alpha=1.5)


def test_holistic_parts():
    ramp = np.tile(np.arange(32, dtype=np.float32) * 4, (16, 1))
    h = hog_cells(ramp, cell=8, bins=9)
    assert h.shape == (2, 4, 9) and np.all(h[..., 1:] == 0) and np.all(h[..., 0] > 0)
    img = np.zeros((30, 40, 3), np.uint8)
    img[:, 20:] = (255, 0, 0)  # blue right half
    t = lab_thumbnail(img, 4, 3)
    assert np.allclose(t.mean(axis=(0, 1)), 0, atol=1e-5)
    assert np.allclose(t.std(axis=(0, 1)), 1, atol=1e-3)
    x = np.zeros((1, 6, 6, 3), np.float32)
    x[0, 2:4, 2:4] = 1
    y = np.roll(x, 1, axis=1)
    flat = lambda a: a.reshape(1, -1)  # noqa: E731
    assert shifted_l1_similarity(flat(x), flat(y), (6, 6, 3), 1)[0, 0] == 0.0
    assert shifted_l1_similarity(flat(x), flat(y), (6, 6, 3), 0)[0, 0] < 0.0
    s = shifted_l1_similarity(
        np.vstack([flat(x), flat(y)]), np.vstack([flat(y), flat(x)]), (6, 6, 3), 1
    )
    assert np.allclose(s, s.T[::-1, ::-1])  # symmetric in its arguments


def test_dense_sift_grid(world):
    from topomap.features import FeatureConfig, extract_features

    fs = extract_features(world, FeatureConfig("dense-sift", 300), quiet=True)
    assert fs.counts().tolist() == [300] * len(world)  # a 20 x 15 grid on 160 x 120
    assert np.array_equal(fs.frame_keypoints(0), fs.frame_keypoints(1))  # same places
    assert not fs.binary and fs.descriptors.shape[1] == 128


def test_tfidf_scorings_rank_alike(world):
    data = FrameData(world)
    bal = create_signature("tfidf-bow", levels=3).fit(data)
    cos = create_signature("tfidf-bow", levels=3, scoring="cosine").fit(data)
    v = bal.transform(data)
    s, c = bal.similarity(v, v), cos.similarity(v, v)
    assert np.allclose(s, 1 - 0.5 * np.sqrt(np.clip(2 - 2 * c, 0, 4)), atol=1e-3)  # Balaska Eq. 4
    assert np.array_equal(
        np.argsort(-s, axis=1, kind="stable"), np.argsort(-c, axis=1, kind="stable")
    )


def test_l1_kernel_does_not_depend_on_threads():
    from topomap.signatures.common import l1_similarity

    rng = np.random.default_rng(3)
    a = rng.random((700, 24))
    b = rng.random((300, 24))
    one = l1_similarity(a, b, block=64, workers=1)
    assert np.array_equal(one, l1_similarity(a, b, block=64, workers=3))
    expect = -np.abs(a[:, None] - b[None]).mean(axis=2)
    assert np.allclose(one, expect, atol=1e-6)
