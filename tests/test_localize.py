"""Localization core: feature voting, per-region BoW voting, evaluation helpers."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

import topomap.region_vocabularies as RV
from topomap.errors import InputError
from topomap.kernels import index as IX
from topomap.kernels import kmeans as KM
from topomap.kernels import nn as NN
from topomap.localize import (
    FeatureVotingLocalizer,
    Localization,
    RegionBowLocalizer,
    localization_accuracy,
    regions_to_places,
    voting,
)
from topomap.types import FeatureSet

LOCALIZERS = [
    pytest.param(lambda **kw: FeatureVotingLocalizer(**kw), id="feature"),
    pytest.param(lambda **kw: FeatureVotingLocalizer(search="approx", **kw), id="feature-approx"),
    pytest.param(lambda **kw: RegionBowLocalizer(alpha=1.0, **kw), id="bow"),  # approx
    pytest.param(lambda **kw: RegionBowLocalizer(alpha=1.0, search="exact", **kw), id="bow-exact"),
]


def feature_set(frames: list[np.ndarray], binary: bool) -> FeatureSet:
    """A FeatureSet of the given per-frame descriptor arrays (keypoints are dummies)."""
    width = next((f.shape[1] for f in frames if f.ndim == 2 and f.shape[1]), 32)
    dtype = np.uint8 if binary else np.float32
    frames = [f.reshape(-1, width).astype(dtype) for f in frames]
    counts = np.array([len(f) for f in frames])
    m = int(counts.sum())
    return FeatureSet(
        keypoints=np.zeros((m, 2), np.float32),
        responses=np.zeros(m, np.float32),
        descriptors=np.concatenate(frames) if m else np.zeros((0, width), dtype),
        offsets=np.r_[0, np.cumsum(counts)].astype(np.int64),
        binary=binary,
    )


def with_bits(n_set: int, width: int = 32) -> np.ndarray:
    """One packed descriptor whose first ``n_set`` bits are 1."""
    bits = np.zeros(8 * width, np.uint8)
    bits[:n_set] = 1
    return np.packbits(bits)


def two_region_binary_map() -> tuple[np.ndarray, np.ndarray]:
    """Region 3 near all-zero bits, region 8 near all-one bits (4 descriptors each)."""
    low = np.stack([with_bits(i) for i in (0, 1, 2, 3)])
    high = np.stack([~with_bits(i) for i in (0, 1, 2, 3)])
    return np.vstack([low, high]), np.array([3] * 4 + [8] * 4)


def clustered(
    rng: np.random.Generator, n_regions: int, per_region: int, binary: bool, width: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Region r's descriptors scatter around a random centre of its own.

    Returns descriptors, region ids (1, 11, 21, ...: not contiguous) and the centres.
    """
    if binary:
        centres = rng.integers(0, 256, (n_regions, width), dtype=np.uint8)
        x = np.repeat(centres, per_region, axis=0)
        noise = np.packbits(rng.random((len(x), 8 * width)) < 0.05, axis=1)
        x = x ^ noise
    else:
        centres = rng.normal(size=(n_regions, width)).astype(np.float32) * 5
        x = np.repeat(centres, per_region, axis=0)
        x = x + rng.normal(size=x.shape).astype(np.float32) * 0.5
    return x, np.repeat(np.arange(n_regions) * 10 + 1, per_region), centres


def brute_force(q: np.ndarray, x: np.ndarray, binary: bool) -> np.ndarray:
    """Reference (n_q, M) distance matrix: Hamming on unpacked bits, or squared L2."""
    if binary:
        qb = np.unpackbits(q, axis=1).astype(np.int64)
        xb = np.unpackbits(x, axis=1).astype(np.int64)
        return (qb[:, None, :] != xb[None, :, :]).sum(-1)
    diff = q.astype(np.float64)[:, None, :] - x.astype(np.float64)[None, :, :]
    return (diff**2).sum(-1)


# ----------------------------------------------------------------------------- exact cases


def test_binary_vote_shares_exact():
    x, regions = two_region_binary_map()
    loc = FeatureVotingLocalizer().fit(x, regions, binary=True)
    q = np.stack([with_bits(1), with_bits(5), ~with_bits(2), with_bits(0)])
    r = loc.localize(q)
    assert r == Localization(
        region=3, confidence=0.75, runner_up=8, runner_up_confidence=0.25, n_votes=4, unknown=False
    )
    assert loc.region_ids_.tolist() == [3, 8]


def test_float_vote_shares_exact():
    x = np.array([[0, 0], [0, 1], [10, 10], [10, 11], [-10, 5]], np.float32)
    regions = np.array([0, 0, 7, 7, 4])
    loc = FeatureVotingLocalizer().fit(x, regions, binary=False)
    r = loc.localize(np.array([[9, 9], [11, 12], [0.2, 0.1], [10, 10.4], [-9, 5]]))
    assert (r.region, r.runner_up, r.n_votes) == (7, 0, 5)
    assert r.confidence == pytest.approx(0.6)
    assert r.runner_up_confidence == pytest.approx(0.2)  # 0 and 4 tie: lowest id is runner-up


def test_vote_ties_go_to_lowest_region_id():
    x, regions = two_region_binary_map()
    regions = np.where(regions == 3, 9, 2)  # low bits -> region 9, high bits -> region 2
    loc = FeatureVotingLocalizer().fit(x, regions, binary=True)
    r = loc.localize(np.stack([with_bits(1), ~with_bits(1)]))
    assert (r.region, r.runner_up, r.confidence, r.runner_up_confidence) == (2, 9, 0.5, 0.5)


def test_nearest_neighbour_ties_go_to_lowest_region_id():
    d = with_bits(10)[None]
    # the same descriptor stored in regions 6 and 1 (given in that order)
    loc = FeatureVotingLocalizer().fit(np.vstack([d, d]), np.array([6, 1]), binary=True)
    assert loc.localize(d).region == 1
    approx = FeatureVotingLocalizer(search="approx").fit(
        np.vstack([d, d]), np.array([6, 1]), binary=True
    )
    assert approx.localize(d).region == 1


def test_min_confidence_flags_unknown_but_keeps_the_share():
    x, regions = two_region_binary_map()
    q = np.stack([with_bits(1), with_bits(2), ~with_bits(2)])
    loose = FeatureVotingLocalizer(min_confidence=0.6).fit(x, regions, binary=True).localize(q)
    strict = FeatureVotingLocalizer(min_confidence=0.7).fit(x, regions, binary=True).localize(q)
    assert (loose.region, loose.unknown) == (3, False)
    assert (strict.region, strict.unknown) == (-1, True)
    assert strict.confidence == pytest.approx(2 / 3)
    assert strict.runner_up == 8


def test_single_region_map_has_no_runner_up():
    x = np.stack([with_bits(i) for i in range(5)])
    r = FeatureVotingLocalizer().fit(x, np.full(5, 4), binary=True).localize(x[:2])
    assert (r.region, r.confidence, r.runner_up, r.runner_up_confidence) == (4, 1.0, -1, 0.0)


# ----------------------------------------------------------------------------- ratio test


@pytest.mark.parametrize("search", ["exact", "approx"])
def test_ratio_test_binary(search):
    # map: a = bits 0-9 set (region 0), b = bits 0-29 set (region 1)
    x = np.stack([with_bits(10), with_bits(30)])
    regions = np.array([0, 1])
    clear = with_bits(9)  # d(a) = 1, d(b) = 21: passes any ratio
    ambiguous = with_bits(22)  # d(a) = 12, d(b) = 8: 8 / 12 = 0.67
    q = np.stack([clear, ambiguous])
    plain = FeatureVotingLocalizer(search=search).fit(x, regions, True).localize(q)
    strict = FeatureVotingLocalizer(search=search, ratio=0.6).fit(x, regions, True).localize(q)
    loose = FeatureVotingLocalizer(search=search, ratio=0.7).fit(x, regions, True).localize(q)
    assert (plain.n_votes, plain.confidence) == (2, 0.5)
    assert (strict.n_votes, strict.region, strict.confidence, strict.runner_up) == (1, 0, 1.0, -1)
    assert loose.n_votes == 2


def test_ratio_test_float_uses_distances_not_squares():
    x = np.array([[0.0, 0.0], [10.0, 0.0]], np.float32)
    loc = FeatureVotingLocalizer(ratio=0.7).fit(x, np.array([0, 1]), binary=False)
    # distances 4 and 6: ratio 0.667 passes 0.7 (the squares, 0.444, would pass 0.5 too)
    assert loc.localize(np.array([[4.0, 0.0]])).n_votes == 1
    loc = FeatureVotingLocalizer(ratio=0.6).fit(x, np.array([0, 1]), binary=False)
    assert loc.localize(np.array([[4.0, 0.0]])).n_votes == 0


def test_all_features_failing_the_ratio_test_is_unknown():
    x = np.stack([with_bits(10), with_bits(30)])
    loc = FeatureVotingLocalizer(ratio=0.5).fit(x, np.array([0, 1]), binary=True)
    r = loc.localize(with_bits(20)[None])  # equidistant
    assert (r.region, r.unknown, r.n_votes, r.confidence) == (-1, True, 0, 0.0)


def test_ratio_test_with_equal_duplicates_abstains():
    d = with_bits(3)[None]
    loc = FeatureVotingLocalizer(ratio=0.8).fit(np.vstack([d, d]), np.array([0, 1]), True)
    assert loc.localize(d).n_votes == 0  # d1 == d2: ambiguous


@pytest.mark.parametrize("search", ["exact", "approx"])
def test_region_ratio_scope_ignores_same_region_neighbours(search):
    # region 0 holds one landmark seen in two consecutive frames (a, a'); region 1 holds b
    x = np.stack([with_bits(10), with_bits(11), with_bits(40)])
    regions = np.array([0, 0, 1])
    q = np.stack([with_bits(15), with_bits(25)])  # near a and a'; halfway between a' and b
    lowe = FeatureVotingLocalizer(search=search, ratio=0.8).fit(x, regions, True).localize(q)
    scope = FeatureVotingLocalizer(search=search, ratio=0.8, ratio_scope="region")
    by_region = scope.fit(x, regions, True).localize(q)
    assert lowe.n_votes == 0  # d(a') = 4, d(a) = 5: "ambiguous" for Lowe's test
    assert (by_region.n_votes, by_region.region) == (1, 0)  # other region: d(b) = 25


@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("search", ["exact", "approx"])
def test_region_ratio_scope_votes_like_the_nearest_neighbour(binary, search):
    rng = np.random.default_rng(13)
    # unstructured descriptors and regions: plenty of ambiguous features
    if binary:
        x = rng.integers(0, 256, (750, 32), dtype=np.uint8)
        q = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    else:
        x = rng.normal(size=(750, 8)).astype(np.float32)
        q = rng.normal(size=(200, 8)).astype(np.float32)
    regions = rng.choice([1, 11, 21, 31, 41], len(x))
    plain = FeatureVotingLocalizer(search=search).fit(x, regions, binary)
    scoped = FeatureVotingLocalizer(search=search, ratio=0.9, ratio_scope="region")
    scoped.fit(x, regions, binary)
    v_plain, v_scoped = plain.votes(q), scoped.votes(q)
    voted = v_scoped >= 0
    assert 0 < voted.sum() < len(q)
    np.testing.assert_array_equal(v_scoped[voted], v_plain[voted])
    # the per-region minima agree with brute force
    g = scoped.index.group_minima(NN.prep_queries(q, binary), scoped.row_regions_, 5)
    ref = brute_force(q, np.asarray(x)[np.argsort(regions, kind="stable")], binary)
    if not binary:
        ref = ref - (q.astype(np.float64) ** 2).sum(1)[:, None]
    ref_g = np.stack([ref[:, scoped.row_regions_ == r].min(1) for r in range(5)], axis=1)
    if search == "exact":
        np.testing.assert_allclose(g, ref_g, rtol=1e-4, atol=1e-2)
    else:  # probed cells only: never below the true minimum
        assert (g >= ref_g - 1e-2).all()


# ----------------------------------------------------------------------------- zero keypoints


@pytest.mark.parametrize("make", LOCALIZERS)
def test_zero_keypoint_query_is_unknown(make):
    x, regions = two_region_binary_map()
    loc = make().fit(x, regions, True)
    expected = Localization(-1, 0.0, -1, 0.0, 0, True)
    assert loc.localize(None) == expected  # what cv2 detectAndCompute returns
    assert loc.localize(np.zeros((0, 32), np.uint8)) == expected
    assert loc.localize(np.zeros((0, 0), np.uint8)) == expected
    fs = feature_set([x[:2], np.zeros((0, 32)), x[5:]], binary=True)
    out = loc.localize_many(fs)
    assert [r.region for r in out] == [3, -1, 8]
    assert out[1] == expected
    assert loc.localize_many(feature_set([np.zeros((0, 32))] * 3, binary=True)) == [expected] * 3
    assert loc.localize_many(feature_set([], binary=True)) == []


# ----------------------------------------------------------------------------- search backends


@pytest.mark.parametrize("binary,width", [(True, 32), (True, 61), (False, 16)])
def test_exact_search_matches_brute_force(binary, width):
    rng = np.random.default_rng(1)
    if binary:
        x = rng.integers(0, 256, (300, width), dtype=np.uint8)
        q = rng.integers(0, 256, (40, width), dtype=np.uint8)
    else:
        x = rng.normal(size=(300, width)).astype(np.float32)
        q = rng.normal(size=(40, width)).astype(np.float32)
    ref = brute_force(q, x, binary)
    best = IX.ExactIndex(x, binary).search(NN.prep_queries(q, binary), two=True)
    d1, d2 = best.d1, best.d2
    if not binary:
        qq = (q.astype(np.float64) ** 2).sum(1)
        d1, d2 = d1 + qq, d2 + qq
    s = np.sort(ref, axis=1)
    np.testing.assert_allclose(d1, s[:, 0], rtol=1e-4)
    np.testing.assert_allclose(d2, s[:, 1], rtol=1e-4)
    np.testing.assert_allclose(ref[np.arange(len(q)), best.i1], s[:, 0], rtol=1e-4)
    if binary:  # integer distances: the lowest index among ties
        assert (best.i1 == ref.argmin(axis=1)).all()


@pytest.mark.parametrize("binary", [True, False])
def test_approx_with_all_cells_probed_is_exact(binary):
    rng = np.random.default_rng(2)
    x, _, _ = clustered(rng, 5, 80, binary, 32 if binary else 8)
    q = x[rng.choice(len(x), 60, replace=False)]
    q = q ^ 1 if binary else q + 0.1
    exact = IX.ExactIndex(x, binary).search(NN.prep_queries(q, binary), two=True)
    ivf = IX.IVFIndex(x, binary, n_probe=10_000, seed=0).search(NN.prep_queries(q, binary), True)
    assert (exact.i1 == ivf.i1).all()
    np.testing.assert_allclose(exact.d1, ivf.d1, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(exact.d2, ivf.d2, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("binary", [True, False])
def test_exact_and_approx_agree_on_easy_data(binary):
    rng = np.random.default_rng(3)
    x, regions, _ = clustered(rng, 6, 200, binary, 32 if binary else 16)
    ids = np.unique(regions)
    frames = []
    for r in rng.choice(ids, 30):  # each query frame: 20 perturbed descriptors of one region
        f = x[regions == r][rng.choice(200, 20, replace=False)]
        frames.append(f ^ 5 if binary else f + rng.normal(size=f.shape).astype(np.float32) * 0.1)
    fs = feature_set(frames, binary)
    exact = FeatureVotingLocalizer().fit(x, regions, binary).localize_many(fs)
    approx = FeatureVotingLocalizer(search="approx", n_probe=2).fit(x, regions, binary)
    assert [r.region for r in exact] == [r.region for r in approx.localize_many(fs)]
    assert all(r.confidence > 0.9 for r in exact)


def test_approx_recall_on_random_descriptors():
    rng = np.random.default_rng(4)
    x = rng.integers(0, 256, (5000, 32), dtype=np.uint8)
    q = x[:500] ^ np.packbits(rng.random((500, 256)) < 0.1, axis=1)  # ~26 bits of noise
    exact = IX.ExactIndex(x, True).search(NN.prep_queries(q, True), two=False)
    ivf = IX.IVFIndex(x, True, n_probe=8, seed=0).search(NN.prep_queries(q, True), False)
    assert (exact.i1 == np.arange(500)).all()
    assert np.mean(ivf.i1 == exact.i1) > 0.5  # uniform random bits: the worst case for cells


# ----------------------------------------------------------------------------- BoW vocabularies


def test_vocabulary_sizes_per_region():
    rng = np.random.default_rng(5)
    sizes = {0: 1, 4: 5, 5: 7, 9: 40, 12: 2600}  # 2600 > _LEAF: the partition path
    x = rng.integers(0, 256, (sum(sizes.values()), 32), dtype=np.uint8)
    regions = np.repeat(list(sizes), list(sizes.values()))
    perm = rng.permutation(len(x))  # region order in the input must not matter
    bow = RegionBowLocalizer(alpha=0.3).fit(x[perm], regions[perm], binary=True)
    expected = {r: max(1, int(np.floor(0.3 * n + 0.5))) for r, n in sizes.items()}
    assert expected == {0: 1, 4: 2, 5: 2, 9: 12, 12: 780}
    got = dict(zip(*np.unique(bow.word_regions_, return_counts=True), strict=True))
    assert got == expected
    assert bow.words_.shape == (sum(expected.values()), 32) and bow.words_.dtype == np.uint8
    assert bow.region_sizes_.tolist() == list(sizes.values())
    assert (np.diff(bow.word_regions_) >= 0).all()


def test_allocation_of_words_to_cells():
    k = RV.allocate(10, np.array([1, 3, 30, 6]))
    assert k.sum() == 10 and (k >= 1).all() and (k <= [1, 3, 30, 6]).all()
    assert k.tolist() == [1, 1, 7, 1]
    assert RV.allocate(4, np.array([1, 1, 1, 100])).tolist() == [1, 1, 1, 1]


def test_allocation_properties():
    rng = np.random.default_rng(14)
    for _ in range(20):
        sizes = rng.integers(1, 300, rng.integers(1, 200))
        total = int(rng.integers(len(sizes), sizes.sum() + 1))
        k = RV.allocate(total, sizes)
        assert k.sum() == total and (k >= 1).all() and (k <= sizes).all()
        share = total * sizes / sizes.sum()
        assert (k <= np.maximum(np.ceil(share), 1)).all()  # never more than rounded up
        assert (k >= np.floor(share) - 1).all()


@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("leaf", [7, 64])
def test_partition_is_a_partition_into_small_leaves(binary, leaf):
    rng = np.random.default_rng(15)
    x, _, _ = clustered(rng, 5, 120, binary, 32 if binary else 8)
    x = np.vstack([x, np.repeat(x[:1], 50, axis=0)])  # 50 duplicates: splits must still end
    leaves = RV.partition(x, binary, np.random.default_rng(0), leaf)
    rows = np.concatenate(leaves)
    assert np.array_equal(np.sort(rows), np.arange(len(x)))
    assert all(0 < len(c) <= leaf for c in leaves)


def test_partition_keeps_tight_clusters_together():
    rng = np.random.default_rng(16)
    x, _, _ = clustered(rng, 8, 30, True, 32)  # 8 clusters of 30, far apart
    leaves = RV.partition(x, True, np.random.default_rng(1), 30)
    assert sorted(len(c) for c in leaves) == [30] * 8
    assert all(len(np.unique(c // 30)) == 1 for c in leaves)


def test_partition_along_exact_case():
    # level 1: node 0 holds rows 0-5 (too many for a leaf of 4), node 1 rows 6-7
    paths = np.array(
        [[0, 0], [0, 0], [0, 1], [0, 1], [0, 2], [0, 3], [1, 4], [1, 4]], dtype=np.int64
    )
    leaves, big = RV.partition_along(paths, 4)
    # node 1 fits whole; node 0 is cut by level 2 and its children packed in sibling order
    assert [c.tolist() for c in leaves] == [[6, 7], [0, 1, 2, 3], [4, 5]]
    assert big == []
    # a word holding more rows than a leaf is handed back for the k-means partition
    leaves, big = RV.partition_along(np.zeros((5, 2), np.int64), 3)
    assert leaves == [] and [b.tolist() for b in big] == [[0, 1, 2, 3, 4]]


@pytest.mark.parametrize("leaf", [1, 5, 40])
def test_partition_along_properties(leaf):
    rng = np.random.default_rng(30)
    level1 = rng.integers(0, 4, 300)
    paths = np.stack([level1, level1 * 10 + rng.integers(0, 10, 300)], axis=1)
    paths = np.hstack([paths, paths[:, 1:] * 7 + rng.integers(0, 7, (300, 1))])
    leaves, big = RV.partition_along(paths, leaf)
    rows = np.concatenate(leaves + big)
    assert np.array_equal(np.sort(rows), np.arange(300))  # a partition of the rows
    assert all(0 < len(c) <= leaf for c in leaves)
    for c in leaves:  # a leaf never spans two nodes of level 1 (the tree's coarsest cut)
        assert len(np.unique(paths[c, 0])) == 1
    for b in big:  # only whole last-level nodes above the leaf size come back
        assert len(b) > leaf and len(np.unique(paths[b, -1])) == 1


def test_bow_fit_along_a_vocabulary_tree():
    from topomap.vocabulary import VocabularyTree

    rng = np.random.default_rng(31)
    x, _, _ = clustered(rng, 12, 100, True, 32)  # 1200 rows: several leaves per region
    regions = np.repeat([3, 8], 600)
    offsets = np.arange(0, 1201, 50)
    voc = VocabularyTree(4, 3, seed=0)
    _, words = voc.fit_transform(x, offsets, return_words=True)
    paths = voc.ancestors(words)
    a = RegionBowLocalizer(alpha=0.3, seed=2).fit(x, regions, True, paths=paths)
    b = RegionBowLocalizer(alpha=0.3, seed=2).fit(x, regions, True, paths=paths)
    assert np.array_equal(a.words_, b.words_)  # seeded
    # same word budget per region as without a tree
    own = RegionBowLocalizer(alpha=0.3, seed=2).fit(x, regions, True)
    assert np.array_equal(np.bincount(a.word_regions_), np.bincount(own.word_regions_))
    assert a.localize(x[610:640]).region == 8 and a.localize(x[10:40]).region == 3
    with pytest.raises(InputError, match="paths must be"):
        RegionBowLocalizer().fit(x, regions, True, paths=paths[:10])
    with pytest.raises(InputError, match="paths must be integer"):
        RegionBowLocalizer().fit(x, regions, True, paths=paths.astype(float))


@pytest.mark.parametrize("binary", [True, False])
def test_grouped_nearest_matches_brute_force(binary, monkeypatch):
    rng = np.random.default_rng(17)
    x = rng.integers(0, 256, (500, 32), dtype=np.uint8) if binary else rng.normal(size=(500, 8))
    x = x.astype(np.uint8 if binary else np.float32)
    groups = np.array_split(rng.permutation(500), [3, 100, 101, 350])
    ks = np.array([1, 5, 1, 12, 3])
    centres = x[rng.choice(500, ks.sum(), replace=False)]
    centres[1] = centres[2]  # a tie inside group 1: the lowest index wins
    monkeypatch.setattr(KM, "GROUP_BATCH", 256)  # several batches, groups cut into pieces
    got = KM.grouped_nearest(NN.prep_queries(x, binary), groups, centres, ks, binary)
    starts = np.r_[0, np.cumsum(ks)]
    for g, rows in enumerate(groups):
        ref = brute_force(x[rows], centres[starts[g] : starts[g + 1]], binary)
        if binary:
            np.testing.assert_array_equal(got[g], ref.argmin(axis=1))
        else:
            np.testing.assert_allclose(
                ref[np.arange(len(rows)), got[g]], ref.min(axis=1), rtol=1e-5, atol=1e-4
            )


@pytest.mark.parametrize("binary", [True, False])
def test_grouped_plusplus_draws_distinct_rows_of_each_group(binary):
    rng = np.random.default_rng(18)
    x = rng.integers(0, 256, (3, 10, 32), dtype=np.uint8) if binary else rng.normal(size=(3, 10, 4))
    x = x.astype(np.uint8 if binary else np.float32)
    x[2, :6] = x[2, 0]  # duplicates: once they are all chosen, any unchosen row is drawn
    valid = np.ones((3, 10), bool)
    valid[0, 4:] = False  # a group of 4 rows (the rest is padding)
    ks = np.array([4, 3, 9])
    prepared = NN.prep_queries(x.reshape(30, -1), binary).reshape(3, 10, -1)
    seeds = KM.grouped_plusplus(prepared, valid, ks, binary, np.random.default_rng(0))
    assert seeds.shape == (3, 9)
    for g in range(3):
        s = seeds[g, : ks[g]]
        assert len(set(s.tolist())) == ks[g] and valid[g, s].all()
        assert (seeds[g, ks[g] :] == -1).all()
    assert sorted(seeds[0, :4].tolist()) == [0, 1, 2, 3]


@pytest.mark.parametrize("binary", [True, False])
def test_grouped_kmeans_words_do_not_depend_on_the_batches_of_lloyd_steps(binary, monkeypatch):
    rng = np.random.default_rng(21)
    x = rng.integers(0, 256, (600, 32)) if binary else rng.normal(size=(600, 6))
    x = x.astype(np.uint8 if binary else np.float32)
    groups = np.array_split(rng.permutation(600), [5, 130, 131, 400])
    ks = np.array([2, 40, 1, 80, 60])
    monkeypatch.setattr(KM, "SEED_BATCH", 300)  # groups seeded in several batches

    def fit() -> np.ndarray:
        return KM.grouped_kmeans(x, groups, ks, binary, np.random.default_rng(0), 3, plusplus=True)

    ref = fit()
    monkeypatch.setattr(KM, "GROUP_BATCH", 1)  # every group alone in its Lloyd batch
    np.testing.assert_array_equal(fit(), ref)
    assert ref.shape == (ks.sum(), x.shape[1])
    lone = int(np.r_[0, np.cumsum(ks)][2])  # the one-row group keeps its row as its word
    np.testing.assert_array_equal(ref[lone], x[groups[2][0]])


def test_grouped_kmeans_finds_the_majorities_of_separate_clusters():
    # two groups, each made of tight, far-apart clusters: one word per cluster
    g1 = [np.stack([with_bits(0), with_bits(2), with_bits(4)]), ~np.stack([with_bits(6)] * 2)]
    g2 = [np.stack([with_bits(100), with_bits(104)]), np.stack([with_bits(200)] * 3)]
    x = np.vstack(g1 + g2)
    groups = [np.arange(5), np.arange(5, 10)]
    words = KM.grouped_kmeans(
        x, groups, np.array([2, 2]), True, np.random.default_rng(3), 10, plusplus=True
    )
    majority = [np.packbits(np.unpackbits(c, axis=1).sum(0) * 2 >= len(c)) for c in g1 + g2]
    assert {w.tobytes() for w in words[:2]} == {m.tobytes() for m in majority[:2]}
    assert {w.tobytes() for w in words[2:]} == {m.tobytes() for m in majority[2:]}


@pytest.mark.parametrize("binary", [True, False])
def test_sorted_kmeans_ends_at_a_lloyd_fixed_point_whatever_the_threads(binary):
    # three groups of 3 tight clusters each; 5 centres per group, 50 steps: converged
    rng = np.random.default_rng(22)
    x, cluster, _ = clustered(rng, 9, 40, binary, 8 if binary else 4)
    group = (cluster - 1) // 30  # region ids 1, 11, 21, ...: groups 0, 0, 0, 1, ...
    q = NN.prep_queries(x, binary)
    fits = [
        KM.sorted_kmeans(q, group, 3, 5, binary, np.random.default_rng(0), 50, workers=w)
        for w in (1, 3)
    ]
    centres, labels = fits[0]
    np.testing.assert_array_equal(fits[1][0], centres)
    np.testing.assert_array_equal(fits[1][1], labels)
    assert centres.shape == (5, 3, q.shape[1]) and labels.dtype == np.intp
    for g in range(3):
        rows = np.flatnonzero(group == g)
        c = centres[:, g]
        words = c.view(np.uint8)[:, :8] if binary else c
        d = brute_force(x[rows], words, binary)
        if binary:  # every row at its nearest centre, ties to the lowest slot
            np.testing.assert_array_equal(labels[rows], d.argmin(axis=1))
        else:
            np.testing.assert_allclose(d[np.arange(len(rows)), labels[rows]], d.min(axis=1))
        for j in np.unique(labels[rows]):  # every centre the mean / majority of its members
            members = x[rows[labels[rows] == j]]
            if binary:
                major = np.packbits(np.unpackbits(members, axis=1).sum(0) * 2 >= len(members))
                np.testing.assert_array_equal(words[j], major)
            else:
                np.testing.assert_allclose(words[j], members.mean(axis=0), rtol=1e-5)


def test_lloyd_stops_each_group_on_its_own():
    # one-dimensional 2-means: group 0 converges at once, group 1 needs a few steps
    x = np.array([0.0, 1.0, 9.0, 10.0, 0.0, 1.0, 2.0, 3.0, 20.0])
    group = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1])
    centres = np.array([[0.5, 9.5], [0.0, 1.0]])
    visits = []

    def assign(rows):
        visits.append(sorted(set(group[rows].tolist())))
        return np.abs(x[rows, None] - centres[group[rows]]).argmin(axis=1)

    def update(rows, labels):
        for g, j in set(zip(group[rows].tolist(), labels.tolist(), strict=True)):
            centres[g, j] = x[rows][(group[rows] == g) & (labels == j)].mean()

    labels = KM.lloyd(assign, update, group, 10)
    assert labels.tolist() == [0, 0, 1, 1, 0, 0, 0, 0, 1]
    np.testing.assert_allclose(centres, [[0.5, 9.5], [1.5, 20.0]])
    assert visits[:2] == [[0, 1], [0, 1]] and all(v == [1] for v in visits[2:])
    visits.clear()
    KM.lloyd(assign, update, group, 1, final_labels=False)  # one update, no search after it
    assert len(visits) == 1


def test_k_majority_centres_are_bitwise_majorities():
    # two tight groups of 3 far apart; alpha = 1/3 gives one word per group
    g1 = np.stack([with_bits(0), with_bits(2), with_bits(4)])  # majority: bits 0-1 set
    g1[2, 5] = 0xFF  # lone outlier bits in one member: outvoted
    g2 = ~np.stack([with_bits(0), with_bits(6), with_bits(6)])  # majority: ~with_bits(6)
    x = np.vstack([g1, g2])
    bow = RegionBowLocalizer(alpha=1 / 3).fit(x, np.zeros(6, int), binary=True)
    got = {w.tobytes() for w in bow.words_}
    majority = [np.packbits(np.unpackbits(g, axis=1).sum(0) * 2 >= len(g)) for g in (g1, g2)]
    assert got == {m.tobytes() for m in majority}
    assert got == {with_bits(2).tobytes(), (~with_bits(6)).tobytes()}


def test_k_majority_ties_set_the_bit():
    x = np.stack([with_bits(4), with_bits(2)])  # bits 2-3: one of two members
    bow = RegionBowLocalizer(alpha=0.5).fit(x, np.zeros(2, int), binary=True)
    assert bow.words_.tolist() == [with_bits(4).tolist()]


def test_float_kmeans_centres_are_means():
    x = np.array([[0, 0], [0, 2], [2, 0], [100, 100], [102, 100], [101, 103]], np.float32)
    bow = RegionBowLocalizer(alpha=1 / 3).fit(x, np.zeros(6, int), binary=False)
    got = bow.words_[np.argsort(bow.words_[:, 0])]
    np.testing.assert_allclose(got, [[2 / 3, 2 / 3], [101.0, 101.0]], rtol=1e-6)
    assert bow.words_.dtype == np.float32


@pytest.mark.parametrize("binary", [True, False])
def test_bow_localizes_clustered_regions(binary):
    rng = np.random.default_rng(6)
    x, regions, _ = clustered(rng, 4, 300, binary, 32 if binary else 16)
    bow = RegionBowLocalizer(seed=1).fit(x, regions, binary)
    assert len(bow.words_) == 4 * 90
    ids = np.unique(regions)
    frames = [x[regions == r][:25] for r in ids]
    out = bow.localize_many(feature_set(frames, binary))
    assert [r.region for r in out] == ids.tolist()
    assert all(r.confidence > 0.9 and not r.unknown for r in out)


def test_bow_on_a_region_larger_than_two_cells_is_sensible():
    rng = np.random.default_rng(7)
    x, regions, _ = clustered(rng, 2, 1500, True, 32)
    bow = RegionBowLocalizer().fit(x, regions, True)
    assert np.bincount(bow.word_regions_).tolist()[1::10] == [450, 450]
    # every descriptor's nearest word is one of its own region's words
    out = bow.localize(x[regions == 11][:200])
    assert (out.region, out.confidence) == (11, 1.0)


# ----------------------------------------------------------------------------- round trip, seeds


@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("search", ["exact", "approx"])
def test_to_arrays_round_trip(binary, search):
    rng = np.random.default_rng(8)
    x, regions, _ = clustered(rng, 3, 120, binary, 32 if binary else 8)
    bow = RegionBowLocalizer(seed=3, search=search).fit(x, regions, binary)
    meta, arrays = bow.to_arrays()
    # JSON parameters and plain arrays: they survive JSON and npz without pickle
    meta = json.loads(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    again = RegionBowLocalizer.from_arrays(meta, loaded, seed=3, search=search)
    np.testing.assert_array_equal(again.words_, bow.words_)
    np.testing.assert_array_equal(again.word_regions_, bow.word_regions_)
    q = x[rng.choice(len(x), 90, replace=False)]
    fs = feature_set(list(q.reshape(9, 10, -1)), binary)
    assert again.localize_many(fs) == bow.localize_many(fs)


def test_region_vocabularies_state_exact_case_and_round_trip():
    rv = RV.RegionVocabularies(
        words=np.array([[0b1010], [0b0110], [0b1111]], np.uint8),
        word_regions=np.array([2, 2, 5]),
        region_ids=np.array([2, 5]),
        region_sizes=np.array([7, 1]),
        binary=True,
    )
    meta, arrays = rv.to_arrays()
    assert meta == {"binary": True}
    assert {k: (v.dtype.str, v.shape) for k, v in arrays.items()} == {
        "words": ("|u1", (3, 1)),
        "word_regions": ("<i8", (3,)),
        "region_ids": ("<i8", (2,)),
        "region_sizes": ("<i8", (2,)),
    }
    assert arrays["words"].ravel().tolist() == [10, 6, 15]
    assert arrays["words"] is not rv.words  # the state is a copy
    back = RV.RegionVocabularies.from_arrays(json.loads(json.dumps(meta)), arrays)
    for name in ("words", "word_regions", "region_ids", "region_sizes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rv, name))
        assert getattr(back, name).dtype == getattr(rv, name).dtype
    assert back.binary is True
    meta2, arrays2 = back.to_arrays()
    assert meta2 == meta and all(np.array_equal(arrays2[k], arrays[k]) for k in arrays)
    # the words answer as before: the query 0b1110 is nearest to word 1 (region 2)
    loc = RegionBowLocalizer.from_arrays(meta, arrays, search="exact")
    assert loc.localize(np.array([[0b1110]], np.uint8)).region == 2


def test_from_arrays_errors():
    x, regions = two_region_binary_map()
    meta, arrays = RegionBowLocalizer().fit(x, regions, True).to_arrays()
    with pytest.raises(InputError, match="no per-region vocabularies"):
        RegionBowLocalizer.from_arrays(meta, {})
    with pytest.raises(InputError, match="missing words"):
        RegionBowLocalizer.from_arrays(meta, {k: v for k, v in arrays.items() if k != "words"})
    bad = dict(arrays, word_regions=arrays["word_regions"][::-1].copy())
    with pytest.raises(InputError, match="sorted"):
        RegionBowLocalizer.from_arrays(meta, bad)
    bad = dict(arrays, words=arrays["words"].astype(np.float32))
    with pytest.raises(InputError, match="dtype"):
        RegionBowLocalizer.from_arrays(meta, bad)
    with pytest.raises(InputError, match="does not match binary=False"):
        RegionBowLocalizer.from_arrays({"binary": False}, arrays)
    for bad_meta in ({}, {"binary": 1}, {"binary": True, "extra": 0}):
        with pytest.raises(InputError, match=r"bad per-region vocabularies: (parameters|binary)"):
            RegionBowLocalizer.from_arrays(bad_meta, arrays)
    with pytest.raises(InputError, match="alpha"):
        RegionBowLocalizer.from_arrays(meta, arrays, alpha=0)


@pytest.mark.parametrize("binary", [True, False])
def test_seeded_determinism(binary):
    rng = np.random.default_rng(9)
    x, regions, _ = clustered(rng, 3, 1200, binary, 32 if binary else 8)
    a = RegionBowLocalizer(seed=5, workers=1).fit(x, regions, binary)
    b = RegionBowLocalizer(seed=5, workers=3).fit(x, regions, binary)  # regions in threads
    c = RegionBowLocalizer(seed=6).fit(x, regions, binary)
    np.testing.assert_array_equal(a.words_, b.words_)
    assert not np.array_equal(a.words_, c.words_)
    # the descriptors of other regions do not change a region's words
    d = RegionBowLocalizer(seed=5).fit(x[regions != 21], regions[regions != 21], binary)
    for r in (1, 11):
        np.testing.assert_array_equal(
            d.words_[d.word_regions_ == r], a.words_[a.word_regions_ == r]
        )
    q = x[::7]
    fa = FeatureVotingLocalizer(search="approx", seed=5).fit(x, regions, binary)
    fb = FeatureVotingLocalizer(search="approx", seed=5).fit(x, regions, binary)
    assert fa.localize(q) == fb.localize(q)


# ----------------------------------------------------------------------------- batching, purity


@pytest.mark.parametrize("make", LOCALIZERS)
def test_localize_many_equals_frame_by_frame(make, monkeypatch):
    monkeypatch.setattr(voting, "QUERY_BATCH", 50)  # several batches, frames cut at their ends
    rng = np.random.default_rng(10)
    x, regions, _ = clustered(rng, 4, 100, True, 32)
    q = x[rng.permutation(len(x))[:240]] ^ 3
    frames = np.split(q, np.cumsum(rng.integers(0, 30, 20))[:-1].clip(max=240))
    loc = make(seed=2).fit(x, regions, True)
    fs = feature_set(frames, True)
    assert loc.localize_many(fs) == [loc.localize(f) for f in frames]


@pytest.mark.parametrize("make", LOCALIZERS)
@pytest.mark.parametrize("binary", [True, False])
def test_inputs_unchanged(make, binary):
    rng = np.random.default_rng(11)
    x, regions, _ = clustered(rng, 3, 60, binary, 32 if binary else 8)
    q = x[::5].copy()
    fs = feature_set([q[:6], q[6:]], binary)
    copies = [a.copy() for a in (x, regions, q, fs.descriptors, fs.offsets)]
    for a in (x, regions, q, fs.descriptors, fs.offsets):
        a.setflags(write=False)  # any attempt to write raises
    loc = make().fit(x, regions, binary)
    loc.localize(q)
    loc.localize_many(fs)
    for a, c in zip((x, regions, q, fs.descriptors, fs.offsets), copies, strict=True):
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("make", LOCALIZERS)
def test_result_properties(make):
    rng = np.random.default_rng(12)
    x = rng.integers(0, 256, (400, 32), dtype=np.uint8)
    regions = rng.choice([2, 5, 11, 40], 400)
    loc = make(min_confidence=0.3).fit(x, regions, True)
    frames = [rng.integers(0, 256, (int(n), 32), dtype=np.uint8) for n in rng.integers(0, 40, 25)]
    for f, r in zip(frames, loc.localize_many(feature_set(frames, True)), strict=True):
        assert isinstance(r.region, int) and isinstance(r.confidence, float)
        assert r.n_votes == len(f)
        assert 0.0 <= r.runner_up_confidence <= r.confidence <= 1.0
        assert r.confidence + r.runner_up_confidence <= 1.0 + 1e-12
        assert r.unknown == (r.n_votes == 0 or r.confidence < 0.3)
        assert r.region in ([-1] if r.unknown else [2, 5, 11, 40])
        assert r.runner_up in (-1, 2, 5, 11, 40)
        if not r.unknown:
            assert r.runner_up != r.region


# ----------------------------------------------------------------------------- validation


def test_validation_errors():
    x, regions = two_region_binary_map()
    loc = FeatureVotingLocalizer().fit(x, regions, True)
    with pytest.raises(InputError, match="36 wide, the map's are 32"):
        loc.localize(np.zeros((3, 36), np.uint8))
    with pytest.raises(InputError, match="binary"):
        loc.localize(np.zeros((3, 32), np.float32))
    with pytest.raises(InputError, match="queries are float"):
        loc.localize_many(feature_set([np.zeros((2, 32))], binary=False))
    floats = FeatureVotingLocalizer().fit(x.astype(np.float32), regions, False)
    with pytest.raises(InputError, match="float"):
        floats.localize(x[:2])  # uint8 ORB query against a float map
    with pytest.raises(InputError, match="not fitted"):
        FeatureVotingLocalizer().localize(x)
    with pytest.raises(InputError, match="region ids for"):
        FeatureVotingLocalizer().fit(x, regions[:3], True)
    with pytest.raises(InputError, match=">= 0"):
        FeatureVotingLocalizer().fit(x, regions - 5, True)
    with pytest.raises(InputError, match="no descriptors"):
        FeatureVotingLocalizer().fit(x[:0], regions[:0], True)
    with pytest.raises(InputError, match="packed uint8"):
        FeatureVotingLocalizer().fit(x.astype(np.float32), regions, True)
    with pytest.raises(InputError, match="NaN"):
        FeatureVotingLocalizer().fit(np.full((8, 4), np.nan, np.float32), regions, False)
    with pytest.raises(InputError, match="unknown search"):
        FeatureVotingLocalizer(search="flann").fit(x, regions, True)
    with pytest.raises(InputError, match="ratio"):
        FeatureVotingLocalizer(ratio=1.5).fit(x, regions, True)
    with pytest.raises(InputError, match="ratio_scope"):
        FeatureVotingLocalizer(ratio=0.8, ratio_scope="frame").fit(x, regions, True)


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.01])
def test_bad_alpha(alpha):
    x, regions = two_region_binary_map()
    with pytest.raises(InputError, match="alpha"):
        RegionBowLocalizer(alpha=alpha).fit(x, regions, True)


def test_default_searches_and_lazy_index():
    from topomap.cli import build_parser

    assert FeatureVotingLocalizer().search == "exact"  # the reference method
    assert RegionBowLocalizer().search == "approx"  # measured >= 5x faster than feature exact
    args = build_parser().parse_args(["localize", "m", "q", "-o", "out.csv"])
    assert args.search is None  # MapLocalizer: each method's own default
    assert args.method == "bow"  # the command line's default: the fast method
    x, regions = two_region_binary_map()
    bow = RegionBowLocalizer().fit(x, regions, True)
    assert not bow.index_built  # a map build stores vocabularies and never pays for an index
    assert bow.build_index() is bow and isinstance(bow.index, IX.IVFIndex)
    assert isinstance(
        FeatureVotingLocalizer().fit(x, regions, True).build_index().index, IX.ExactIndex
    )


@pytest.mark.parametrize("method", ["bow", "feature"])
def test_streamed_frames_localize_as_the_sequence(small_world, small_map, method):
    from topomap.io.sequences import read_sequence
    from topomap.localize import MapLocalizer

    loc = MapLocalizer(small_map, method=method)
    queries = read_sequence(small_world).subset(np.arange(5, 600, 50))
    batch = loc.localize_sequence(queries, cache_dir=None, quiet=True)
    streamed = [loc.localize_image(queries.image(i)) for i in range(len(queries))]
    assert streamed == batch
    assert streamed == [loc.localize_image(queries.image(i)) for i in range(len(queries))]


def test_params_stored_unchanged():
    loc = RegionBowLocalizer(
        alpha=0.2, min_confidence=0.1, seed=4, n_iter=3, search="exact", workers=2
    )
    assert (loc.alpha, loc.min_confidence, loc.seed, loc.n_iter, loc.search, loc.workers) == (
        0.2,
        0.1,
        4,
        3,
        "exact",
        2,
    )
    x, regions = two_region_binary_map()
    assert loc.fit(x, regions, True) is loc


# ----------------------------------------------------------------------------- evaluation


def test_regions_to_places():
    places = regions_to_places(
        np.array([4, 4, 4, 1, 1, -1, 9, 9]), ["b", "a", "b", "z", "y", "q", "k", "k"]
    )
    assert places == {1: "y", 4: "b", 9: "k"}  # 1: tie y/z -> alphabetical; -1 ignored
    with pytest.raises(InputError):
        regions_to_places([1, 2], ["a"])


def test_localization_accuracy():
    places = {0: "hall", 1: "hall", 2: "lab"}
    pred = [0, 1, 2, 2, -1, 7, 0]
    truth = ["hall", "hall", "lab", "hall", "lab", "lab", "kitchen"]
    s = localization_accuracy(pred, truth, places)
    assert s.labels == ("hall", "kitchen", "lab")
    assert s.per_place == pytest.approx({"hall": 200 / 3, "kitchen": 0.0, "lab": 100 / 3})
    assert s.overall == pytest.approx(300 / 7)
    assert s.confusion.tolist() == [[2, 0, 1, 0], [1, 0, 0, 0], [0, 0, 1, 2]]
    assert s.n_frames == 7
    assert json.loads(json.dumps(s.to_dict()))["columns"][-1] == "unknown"
    with pytest.raises(InputError):
        localization_accuracy([0], ["a", "b"], places)


@pytest.mark.parametrize("seeder", ["sorted", "grouped", "single"])
@pytest.mark.parametrize("power", [1, 2])
def test_binary_seeding_draws_with_probability_d_to_the_power(seeder, power):
    # every group holds A (no bit), B (1 bit) and C (3 bits); after a first seed A the second
    # is C with probability 3^p / (1 + 3^p): 0.75 with D, 0.9 with D^2
    n_groups = 3000
    rows = np.stack([with_bits(0), with_bits(1), with_bits(3)])
    q = NN.prep_queries(rows, True)
    rng = np.random.default_rng(5)
    if seeder == "sorted":
        x = np.tile(q, (n_groups, 1))
        group = np.repeat(np.arange(n_groups), 3)
        chosen, _ = KM.sorted_plusplus(x, group, n_groups, 2, True, rng, power=power)
        first, second = chosen % 3
    elif seeder == "grouped":
        x = np.broadcast_to(q, (n_groups, *q.shape)).copy()
        valid = np.ones((n_groups, 3), bool)
        ks = np.full(n_groups, 2)
        first, second = KM.grouped_plusplus(x, valid, ks, True, rng, power=power).T
    else:
        pairs = [KM.plusplus_seeds(rows, 2, True, rng, power=power) for _ in range(n_groups)]
        first, second = np.array(pairs).T
    after_a = second[first == 0]
    assert len(after_a) > 800
    expected = 3**power / (1 + 3**power)
    assert abs(np.mean(after_a == 2) - expected) < 0.04


def test_the_tree_seeds_with_d_and_the_other_seeders_with_d_squared_by_default():
    rng = np.random.default_rng(7)
    x = NN.prep_queries(rng.integers(0, 256, (300, 32), dtype=np.uint8), True)
    group = np.repeat(np.arange(3), 100)

    def seeds(**kw: int) -> np.ndarray:
        return KM.sorted_plusplus(x, group, 3, 8, True, np.random.default_rng(0), **kw)[0]

    assert KM.TREE_SEED_POWER == 1 and KM.BINARY_SEED_POWER == 2
    np.testing.assert_array_equal(seeds(), seeds(power=1))
    assert not np.array_equal(seeds(), seeds(power=2))
