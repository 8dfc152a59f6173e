"""Vocabulary tree + TF-IDF (METHODS.md §2): exact toy cases, properties, files, real data."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topomap.errors import InputError, MapFileError
from topomap.io.bundle import save_bundle
from topomap.kernels.kmeans import cluster_centres
from topomap.vocabulary import VocabularyTree, flat_words


def _brute_path(voc: VocabularyTree, x: np.ndarray) -> np.ndarray:
    """Reference descent, one descriptor at a time: every level's node, nearest real child, ties
    to the lowest id."""
    out = []
    for row in x:
        node, path = 0, []
        for centres, children in zip(voc.level_centres_, voc.level_children_, strict=True):
            cand = np.unique(children[node])  # padding slots repeat the first (lowest) child
            if voc.binary_:
                d = np.unpackbits(centres[cand] ^ row, axis=1).sum(axis=1)
            else:
                d = ((centres[cand].astype(np.float64) - row) ** 2).sum(axis=1)
            node = int(cand[np.argmin(d)])
            path.append(node)
        out.append(path)
    return np.array(out, np.int64)


def _brute_descend(voc: VocabularyTree, x: np.ndarray) -> np.ndarray:
    """The word reached by the reference descent."""
    return _brute_path(voc, x)[:, -1]


def _row_norms(m: sp.csr_matrix) -> np.ndarray:
    return np.sqrt(np.asarray(m.multiply(m).sum(axis=1)).ravel())


def _binary(rng: np.random.Generator, n: int, p: float = 0.5) -> np.ndarray:
    """n packed 256-bit descriptors whose bits are 1 with probability p."""
    return np.packbits(rng.random((n, 256)) < p, axis=1)


# -- tiny exact cases ---------------------------------------------------------------------------


def test_two_float_clusters_give_known_words_and_mean_centres():
    a = np.array([[0.0, 0.0], [0.2, 0.0], [0.0, 0.4]], np.float32)
    b = np.array([[10.0, 10.0], [10.0, 10.6], [10.3, 10.0]], np.float32)
    x = np.concatenate([a, b])
    voc = VocabularyTree(branching=2, levels=1, seed=3).fit(x, [0, 3, 6])
    assert voc.n_words_ == 2 and not voc.binary_
    # the cluster holding the first training descriptor is word 0, whatever seed is drawn
    assert voc.words(x).tolist() == [0, 0, 0, 1, 1, 1]
    np.testing.assert_allclose(voc.level_centres_[0], [a.mean(0), b.mean(0)], rtol=1e-6)
    q = np.array([[9.0, 9.5], [1.0, -1.0]], np.float32)
    assert voc.words(q).tolist() == [1, 0]


def test_binary_centre_is_the_bitwise_majority():
    zero = np.zeros(32, np.uint8)
    m1, m2, m3 = zero.copy(), zero.copy(), zero.copy()
    m1[0] = 0b1000_0001  # bit 7 of byte 0 in 2 of 3 members -> set; bit 0 in 1 of 3 -> clear
    m2[0] = 0b1000_0000
    m3[5] = 0b0000_0110  # 1 of 3 -> clear
    ones = np.full((3, 32), 0xFF, np.uint8)
    ones[0, 31] = 0x0F  # 1 of 3 members lack the high nibble of byte 31 -> majority keeps it
    x = np.concatenate([np.stack([m1, m2, m3]), ones])
    voc = VocabularyTree(branching=2, levels=1).fit(x, [0, 6])
    expected0 = zero.copy()
    expected0[0] = 0b1000_0000
    np.testing.assert_array_equal(voc.level_centres_[0][0], expected0)
    np.testing.assert_array_equal(voc.level_centres_[0][1], np.full(32, 0xFF, np.uint8))
    assert voc.words(x).tolist() == [0, 0, 0, 1, 1, 1]


def test_binary_majority_tie_sets_the_bit():
    # DBoW2's rule (>= ceil(n/2)): 2 of 4 members with a bit -> the centre has it
    a = np.zeros((4, 32), np.uint8)
    a[:2, 3] = 0b0001_0000
    x = np.concatenate([a, np.full((4, 32), 0xFF, np.uint8)])
    voc = VocabularyTree(branching=2, levels=1).fit(x, [0, 8])
    assert voc.level_centres_[0][0, 3] == 0b0001_0000


def test_binary_majority_of_large_clusters(rng):
    # > 255 members per cluster: the bit counters are summed in blocks (byte lanes overflow)
    protos = _binary(rng, 2)
    noise = _binary(rng, 1000, p=0.2)
    x = protos[np.repeat([0, 1], 500)] ^ noise
    voc = VocabularyTree(branching=2, levels=1, n_iter=50).fit(x, [0, 1000])
    w = voc.words(x)
    assert w.tolist() == [0] * 500 + [1] * 500
    for i in range(2):
        votes = np.unpackbits(x[w == i], axis=1).sum(axis=0)
        expected = np.packbits(2 * votes >= (w == i).sum())
        np.testing.assert_array_equal(voc.level_centres_[0][i], expected)
        np.testing.assert_array_equal(expected, protos[i])


@pytest.mark.parametrize("n_keys", [3, 40, 2000])
def test_cluster_update_matches_numpy(rng, n_keys):
    # the SWAR majority (clusters <= 255 members) and the blocked one (larger) against NumPy
    x = _binary(rng, 3000, p=0.3)
    rows = rng.choice(3000, 2500, replace=False)
    key = rng.integers(0, n_keys, len(rows)) * 7  # sparse key values, some absent
    present, centres = cluster_centres(x.view(np.uint64), rows, key, True)
    assert present.tolist() == np.unique(key).tolist()
    for k, c in zip(present, centres, strict=True):
        members = x[rows[key == k]]
        votes = np.unpackbits(members, axis=1).sum(axis=0)
        expected = np.packbits(2 * votes >= len(members))
        np.testing.assert_array_equal(c.view(np.uint8), expected)
    xf = rng.random((3000, 3), dtype=np.float32)
    present, means = cluster_centres(xf, rows, key, False)
    for k, c in zip(present, means, strict=True):
        np.testing.assert_allclose(c, xf[rows[key == k]].mean(axis=0), rtol=1e-5)


def _toy():
    """Three 1-D clusters A ~ 0, B ~ 10, C ~ 20 and three images [A A B C], [A B], [A]."""
    a, b, c = [0.0], [10.0], [20.0]
    x = np.array([a, [0.1], b, c, [0.05], [10.1], [0.02]], np.float32)
    return x, np.array([0, 4, 6, 7])


def test_tfidf_by_hand_on_three_images():
    x, off = _toy()
    voc = VocabularyTree(branching=3, levels=1).fit(x, off)
    assert voc.words(x).tolist() == [0, 0, 1, 2, 0, 1, 0]
    # N = 3 images; A is in 3, B in 2, C in 1
    np.testing.assert_allclose(voc.idf_, [0.0, np.log(3 / 2), np.log(3)], rtol=1e-6)
    bow = voc.transform(x, off)
    assert isinstance(bow, sp.csr_matrix) and bow.dtype == np.float32 and bow.shape == (3, 3)
    u0 = np.array([2 / 4 * 0, 1 / 4 * np.log(1.5), 1 / 4 * np.log(3)])
    np.testing.assert_allclose(bow.toarray()[0], u0 / np.linalg.norm(u0), rtol=1e-6)
    np.testing.assert_allclose(bow.toarray()[1], [0, 1, 0], rtol=1e-6)
    # image 2 holds only word A, whose weight is 0: an all-zero row, no NaN
    assert bow[2].nnz == 0
    assert bow.has_sorted_indices and not np.any(bow.data == 0)


def test_image_without_descriptors_gets_a_zero_row(rng):
    x = rng.random((40, 8), dtype=np.float32)
    voc = VocabularyTree(branching=3, levels=2).fit(x, [0, 10, 20, 30, 40])
    bow = voc.transform(x[:20], [0, 0, 10, 10, 20, 20])
    assert bow.shape == (5, voc.n_words_)
    np.testing.assert_allclose(_row_norms(bow), [0, 1, 0, 1, 0], atol=1e-6)
    empty = voc.transform(np.empty((0, 8), np.float32), [0, 0, 0])
    assert empty.shape == (2, voc.n_words_) and empty.nnz == 0
    assert voc.words(np.empty((0, 8), np.float32)).shape == (0,)


def test_one_training_image_falls_back_to_normalised_tf():
    x, _ = _toy()
    voc = VocabularyTree(branching=3, levels=1).fit(x, [0, len(x)])  # every log(1/1) = 0
    np.testing.assert_array_equal(voc.idf_, np.ones(3, np.float32))
    bow = voc.transform(x, [0, 4, 6, 7]).toarray()
    assert np.isfinite(bow).all()
    tf0 = np.array([2, 1, 1]) / 4
    np.testing.assert_allclose(bow[0], tf0 / np.linalg.norm(tf0), rtol=1e-6)
    np.testing.assert_allclose(bow[2], [1, 0, 0], rtol=1e-6)


def test_rows_are_unit_norm_and_words_in_range(rng):
    x = _binary(rng, 3000)
    off = np.sort(np.r_[0, rng.integers(0, 3000, 29), 3000])  # 30 images, some empty
    voc = VocabularyTree(branching=5, levels=3, seed=1).fit(x, off)
    w = voc.words(x)
    assert w.dtype == np.int64 and w.min() >= 0 and w.max() < voc.n_words_
    norms = _row_norms(voc.transform(x, off))
    counts = np.diff(off)
    np.testing.assert_allclose(norms[counts > 0], 1, atol=1e-5)
    assert np.all(norms[counts == 0] == 0)


# -- tree structure ------------------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False])
def test_words_agree_with_brute_force_descent(rng, binary):
    # sparse bits make Hamming ties common, so the tie rule is exercised too; > 1 chunk of rows
    x = _binary(rng, 5000, p=0.04) if binary else rng.standard_normal((5000, 16)).astype(np.float32)
    voc = VocabularyTree(branching=4, levels=4, seed=7, max_descriptors=3000).fit(x, [0, 5000])
    sample = rng.choice(5000, 250, replace=False)
    np.testing.assert_array_equal(voc.words(x)[sample], _brute_descend(voc, x[sample]))
    q = _binary(rng, 100, p=0.04) if binary else rng.standard_normal((100, 16)).astype(np.float32)
    np.testing.assert_array_equal(voc.words(q), _brute_descend(voc, q))


@pytest.mark.parametrize("binary", [True, False])
def test_words_do_not_depend_on_chunking(rng, binary):
    # several descent blocks (binary: 2048 rows; float: ~2 MB of (K, n, D) floats)
    x = _binary(rng, 6000) if binary else rng.random((3000, 300), dtype=np.float32)
    voc = VocabularyTree(branching=4, levels=3).fit(x, [0, len(x)])
    w = voc.words(x)
    np.testing.assert_array_equal(voc.words(x[::-1])[::-1], w)
    np.testing.assert_array_equal(
        np.concatenate([voc.words(x[i : i + 7]) for i in range(0, 700, 7)]), w[:700]
    )


@pytest.mark.parametrize("binary", [True, False])
def test_one_level_tree_equals_flat_quantiser(rng, binary):
    x = _binary(rng, 800, p=0.1) if binary else rng.random((800, 6), dtype=np.float32)
    voc = VocabularyTree(branching=12, levels=1).fit(x, [0, 800])
    np.testing.assert_array_equal(voc.words(x), flat_words(x, voc.level_centres_[0], binary))


def test_flat_words_against_numpy():
    rng = np.random.default_rng(5)
    x, c = _binary(rng, 50), _binary(rng, 300)
    ham = np.unpackbits(x[:, None, :] ^ c[None, :, :], axis=2).sum(axis=2)
    np.testing.assert_array_equal(flat_words(x, c, True), ham.argmin(axis=1))
    xf, cf = rng.random((50, 4), dtype=np.float32), rng.random((300, 4), dtype=np.float32)
    d = ((xf[:, None, :].astype(np.float64) - cf[None]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(flat_words(xf, cf, False), d.argmin(axis=1))
    with pytest.raises(InputError, match="do not match"):
        flat_words(x, cf, True)


def test_fewer_descriptors_than_branches_stop_early():
    x = np.array([[0.0], [1.0], [5.0]], np.float32)
    voc = VocabularyTree(branching=4, levels=3).fit(x, [0, 3])
    assert voc.n_words_ == 1 and len(voc.level_centres_) == 3  # the root is the only word
    assert voc.words(x).tolist() == [0, 0, 0]
    np.testing.assert_allclose(voc.level_centres_[-1], [[2.0]])
    np.testing.assert_allclose(voc.transform(x, [0, 1, 3]).toarray(), [[1.0], [1.0]])


def test_duplicate_descriptors(rng):
    a, b = _binary(rng, 2)
    x = np.concatenate([np.repeat(a[None], 60, 0), np.repeat(b[None], 40, 0)])
    voc = VocabularyTree(branching=10, levels=3).fit(x, [0, 50, 100])
    # two distinct rows: the root splits in two, identical rows never split further
    assert voc.n_words_ == 2
    assert voc.words(x).tolist() == [0] * 60 + [1] * 40
    np.testing.assert_array_equal(voc.level_centres_[-1], np.stack([a, b]))


def test_subsample_trains_tree_but_idf_counts_every_descriptor(rng):
    x = rng.random((600, 5), dtype=np.float32)
    off = np.arange(0, 601, 10)  # 60 images of 10 descriptors
    voc = VocabularyTree(branching=4, levels=2, max_descriptors=90).fit(x, off)
    words = voc.words(x)
    n_i = np.array([len(np.unique(np.flatnonzero(words == i) // 10)) for i in range(voc.n_words_)])
    assert n_i.min() < 60
    np.testing.assert_allclose(voc.idf_, np.log(60 / n_i), rtol=1e-6)


@pytest.mark.parametrize("binary", [True, False])
def test_fit_transform_equals_fit_then_transform(rng, binary):
    x = _binary(rng, 3000) if binary else rng.random((3000, 6), dtype=np.float32)
    off = np.r_[0, np.sort(rng.integers(0, 3001, 29)), 3000]  # 30 images, some empty
    kw = dict(branching=5, levels=3, seed=2, max_descriptors=2000, node_sample=400)
    a = VocabularyTree(**kw)
    bow = a.fit_transform(x, off)
    b = VocabularyTree(**kw).fit(x, off)
    expect = b.transform(x, off)
    assert bow.dtype == expect.dtype and bow.shape == expect.shape
    np.testing.assert_array_equal(bow.indptr, expect.indptr)
    np.testing.assert_array_equal(bow.indices, expect.indices)
    np.testing.assert_array_equal(bow.data, expect.data)
    np.testing.assert_array_equal(a.idf_, b.idf_)
    words_too = VocabularyTree(**kw).fit_transform(x, off, return_words=True)
    assert (words_too[0] != bow).nnz == 0
    np.testing.assert_array_equal(words_too[1], b.words(x))


@pytest.mark.parametrize("binary", [True, False])
def test_ancestors_are_the_nodes_of_the_descent(rng, binary):
    x = _binary(rng, 2000) if binary else rng.standard_normal((2000, 8)).astype(np.float32)
    if not binary:  # two far rows: a node below K rows ends early, then passes through
        x[:2] += 50.0
    voc = VocabularyTree(branching=4, levels=4, seed=3).fit(x, [0, 2000])
    if not binary:
        assert any((ch == ch[:, :1]).all(axis=1).any() for ch in voc.level_children_[1:])
    paths = voc.ancestors(voc.words(x))
    assert paths.shape == (2000, 4) and paths.dtype == np.int64
    np.testing.assert_array_equal(paths[:, -1], voc.words(x))
    sample = rng.choice(2000, 200, replace=False)
    np.testing.assert_array_equal(paths[sample], _brute_path(voc, x[sample]))
    # a hierarchy: rows sharing a node share every node above it
    for level in range(1, 4):
        pairs = np.unique(paths[:, level - 1 : level + 1], axis=0)
        assert len(np.unique(pairs[:, 1])) == len(pairs)
    assert voc.ancestors(np.array([], np.int64)).shape == (0, 4)
    with pytest.raises(InputError, match="word ids must be in"):
        voc.ancestors(np.array([voc.n_words_]))
    with pytest.raises(InputError, match="1-D integer"):
        voc.ancestors(np.array([0.0]))


@pytest.mark.parametrize("binary", [True, False])
def test_node_sample_fits_big_nodes_on_a_sample_only(rng, binary):
    x = _binary(rng, 3000) if binary else rng.random((3000, 6), dtype=np.float32)
    off = np.arange(0, 3001, 100)
    kw = dict(branching=4, levels=3, seed=1, max_descriptors=None)
    full = VocabularyTree(**kw, node_sample=None).fit(x, off)
    # every node is smaller than the sample: no sampling, the same tree bit for bit
    same = VocabularyTree(**kw, node_sample=3000).fit(x, off)
    for ca, cb in zip(full.level_centres_, same.level_centres_, strict=True):
        np.testing.assert_array_equal(ca, cb)
    # the root (3000 rows) and its children (~750) exceed 200: fitted on samples, a new tree
    # that is still a proper tree (descent = brute force) and deterministic
    a = VocabularyTree(**kw, node_sample=200).fit(x, off)
    b = VocabularyTree(**kw, node_sample=200).fit(x, off)
    assert not np.array_equal(a.level_centres_[0], full.level_centres_[0])
    for ca, cb in zip(a.level_centres_, b.level_centres_, strict=True):
        np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(a.words(x[:300]), _brute_descend(a, x[:300]))
    # on clustered data the sampled tree quantises as well as the full one (within 5 %)
    proto = _binary(rng, 8) if binary else rng.random((8, 6), dtype=np.float32) * 10
    which = rng.integers(0, 8, 3000)
    if binary:
        noise = _binary(rng, 3000, p=0.1)
        y = proto[which] ^ noise
    else:
        y = (proto[which] + rng.normal(0, 1, (3000, 6))).astype(np.float32)

    def error(voc: VocabularyTree) -> float:
        c = voc.level_centres_[-1][voc.words(y)]
        if binary:
            return float(np.unpackbits(c ^ y, axis=1).sum(axis=1).mean())
        return float(np.sqrt(((c - y) ** 2).sum(axis=1)).mean())

    full_err = error(VocabularyTree(**kw, node_sample=None).fit(y, off))
    sampled_err = error(VocabularyTree(**kw, node_sample=200).fit(y, off))
    assert sampled_err <= 1.05 * full_err


def test_node_sample_is_validated_and_stored(rng, tmp_path):
    with pytest.raises(InputError, match="node_sample"):
        VocabularyTree(branching=4, node_sample=3).fit(_binary(rng, 50), [0, 50])
    voc = VocabularyTree(branching=4, levels=2, node_sample=100).fit(_binary(rng, 500), [0, 500])
    voc.save(tmp_path / "v.voc")
    assert VocabularyTree.load(tmp_path / "v.voc").node_sample == 100


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    m=st.integers(1, 120),
    k=st.integers(2, 5),
    levels=st.integers(1, 4),
    binary=st.booleans(),
    distinct=st.integers(1, 30),
    seed=st.integers(0, 10),
)
def test_property_any_small_input(m, k, levels, binary, distinct, seed):
    rng = np.random.default_rng(seed)
    pool = _binary(rng, distinct) if binary else rng.random((distinct, 3), dtype=np.float32)
    x = pool[rng.integers(0, distinct, m)]  # duplicates galore
    off = np.sort(np.r_[0, rng.integers(0, m + 1, 3), m])
    voc = VocabularyTree(branching=k, levels=levels, seed=seed).fit(x, off)
    assert 1 <= voc.n_words_ <= min(k**levels, distinct)
    assert np.isfinite(voc.idf_).all() and (voc.idf_ >= 0).all()
    bow = voc.transform(x, off)
    assert np.isfinite(bow.data).all()
    norms = _row_norms(bow)
    assert np.all((np.abs(norms - 1) < 1e-5) | (norms == 0))
    np.testing.assert_array_equal(voc.words(x), _brute_descend(voc, x))


# -- estimator contract ------------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False])
def test_fit_does_not_modify_inputs(rng, binary):
    x = _binary(rng, 2000) if binary else rng.random((2000, 8), dtype=np.float32)
    off = np.arange(0, 2001, 100)
    x0, off0 = x.copy(), off.copy()
    VocabularyTree(branching=4, levels=3, max_descriptors=1500).fit(x, off)
    VocabularyTree(branching=4, levels=3, max_descriptors=None).fit(x, off)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(off, off0)


def test_hyper_parameters_stored_unchanged_and_fit_returns_self():
    voc = VocabularyTree(branching=7, levels=2, seed=11, max_descriptors=None, n_iter=3)
    assert (voc.branching, voc.levels, voc.seed, voc.max_descriptors, voc.n_iter) == (
        7,
        2,
        11,
        None,
        3,
    )
    x = np.random.default_rng(0).random((100, 4), dtype=np.float32)
    assert voc.fit(x, [0, 100]) is voc


def test_same_seed_same_tree_and_same_file(rng, tmp_path):
    x = _binary(rng, 4000)
    off = np.arange(0, 4001, 200)
    a = VocabularyTree(branching=6, levels=3, seed=4, max_descriptors=3000).fit(x, off)
    b = VocabularyTree(branching=6, levels=3, seed=4, max_descriptors=3000).fit(x, off)
    for ca, cb in zip(a.level_centres_, b.level_centres_, strict=True):
        np.testing.assert_array_equal(ca, cb)
    for ca, cb in zip(a.level_children_, b.level_children_, strict=True):
        np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(a.idf_, b.idf_)
    a.save(tmp_path / "a.voc")
    b.save(tmp_path / "b.voc")
    assert (tmp_path / "a.voc").read_bytes() == (tmp_path / "b.voc").read_bytes()
    c = VocabularyTree(branching=6, levels=3, seed=5, max_descriptors=3000).fit(x, off)
    assert not np.array_equal(a.level_centres_[-1], c.level_centres_[-1])


@pytest.mark.parametrize("binary", [True, False])
def test_same_tree_and_words_whatever_the_threads(rng, binary):
    # groups refined in threads, big nodes (node_sample) assigned and rows descended in parts
    x = _binary(rng, 12000) if binary else rng.random((12000, 5), dtype=np.float32)
    off = np.arange(0, 12001, 400)

    def fit(workers: int) -> tuple[VocabularyTree, sp.csr_matrix, np.ndarray]:
        voc = VocabularyTree(branching=5, levels=3, node_sample=800, workers=workers)
        vec, words = voc.fit_transform(x, off, return_words=True)
        return voc, vec, words

    a, vec_a, words_a = fit(1)
    for workers in (2, 3):
        b, vec_b, words_b = fit(workers)
        for ca, cb in zip(a.level_centres_, b.level_centres_, strict=True):
            np.testing.assert_array_equal(ca, cb)
        for ca, cb in zip(a.level_children_, b.level_children_, strict=True):
            np.testing.assert_array_equal(ca, cb)
        np.testing.assert_array_equal(words_a, words_b)
        assert (vec_a != vec_b).nnz == 0
        b.descent_chunk = 97  # small descent chunks: the rows go down in several threads
        np.testing.assert_array_equal(b.words(x), words_a)
    assert len(a.level_centres_[1]) > 5  # several groups at level 2 were split in parts


@pytest.mark.parametrize("binary", [True, False])
def test_save_load_round_trip(rng, tmp_path, binary):
    x = _binary(rng, 3000) if binary else rng.random((3000, 12), dtype=np.float32)
    off = np.arange(0, 3001, 150)
    voc = VocabularyTree(branching=5, levels=3, seed=2).fit(x, off)
    voc.save(tmp_path / "v.voc")
    back = VocabularyTree.load(tmp_path / "v.voc")
    assert (back.branching, back.levels, back.seed, back.binary_, back.n_words_) == (
        5,
        3,
        2,
        binary,
        voc.n_words_,
    )
    a, b = voc.transform(x, off), back.transform(x, off)
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.data, b.data)


def test_tampered_or_inconsistent_file_raises_map_file_error(rng, tmp_path):
    x = _binary(rng, 1500)
    voc = VocabularyTree(branching=4, levels=3).fit(x, [0, 500, 1000, 1500])
    p = tmp_path / "v.voc"
    voc.save(p)
    # an array rewritten behind the manifest's back
    with zipfile.ZipFile(p) as zf:
        items = {n: zf.read(n) for n in zf.namelist()}
    blob = bytearray(items["centres_2.npy"])
    blob[-1] ^= 0x01
    items["centres_2.npy"] = bytes(blob)
    q = tmp_path / "t.voc"
    with zipfile.ZipFile(q, "w") as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    with pytest.raises(MapFileError, match="checksum"):
        VocabularyTree.load(q)
    # any flipped byte: either rejected or (zip header fields only) the very same vocabulary
    raw = p.read_bytes()
    ref = voc.words(x)
    for pos in range(0, len(raw), 11):
        bad = bytearray(raw)
        bad[pos] ^= 0x5A
        q.write_bytes(bytes(bad))
        try:
            back = VocabularyTree.load(q)
        except MapFileError:
            continue
        np.testing.assert_array_equal(back.words(x), ref)
    # well-formed bundle, inconsistent tree
    arrays = {f"centres_{i + 1}": c for i, c in enumerate(voc.level_centres_)}
    arrays |= {f"children_{i + 1}": c for i, c in enumerate(voc.level_children_)}
    arrays["children_2"] = arrays["children_2"] + 10_000
    arrays["idf"] = voc.idf_
    meta = {
        "branching": 4,
        "levels": 3,
        "seed": 0,
        "max_descriptors": None,
        "n_iter": 10,
        "binary": True,
        "n_features_in": 32,
        "n_words": voc.n_words_,
        "n_training_images": 3,
    }
    save_bundle(q, kind="vocabulary", version=1, meta=meta, arrays=arrays)
    with pytest.raises(MapFileError, match="level 2"):
        VocabularyTree.load(q)
    with pytest.raises(MapFileError, match="no such file"):
        VocabularyTree.load(tmp_path / "missing.voc")


def test_clear_errors(rng):
    xb = _binary(rng, 200)
    voc = VocabularyTree(branching=3, levels=2)
    with pytest.raises(InputError, match="not fitted"):
        voc.transform(xb, [0, 200])
    with pytest.raises(InputError, match="not fitted"):
        voc.words(xb)
    with pytest.raises(InputError, match="not fitted"):
        voc.save("never.voc")
    with pytest.raises(InputError, match=r"uint8 .* or float32"):
        voc.fit(xb.astype(np.int32), [0, 200])
    with pytest.raises(InputError, match="2-D"):
        voc.fit(xb[0], [0, 32])
    with pytest.raises(InputError, match="zero descriptors"):
        voc.fit(np.empty((0, 32), np.uint8), [0])
    with pytest.raises(InputError, match="NaN"):
        voc.fit(np.full((5, 2), np.nan, np.float32), [0, 5])
    with pytest.raises(InputError, match="end at the number of descriptors"):
        voc.fit(xb, [0, 100])
    with pytest.raises(InputError, match="non-decreasing"):
        voc.fit(xb, [0, 150, 100, 200])
    with pytest.raises(InputError, match="integers"):
        voc.fit(xb, np.array([0.0, 200.0]))
    with pytest.raises(InputError, match="branching"):
        VocabularyTree(branching=1).fit(xb, [0, 200])
    with pytest.raises(InputError, match="levels"):
        VocabularyTree(levels=0).fit(xb, [0, 200])
    for workers in (0, -2, 1.5):
        with pytest.raises(InputError, match="workers must be None or an integer >= 1"):
            VocabularyTree(workers=workers).fit(xb, [0, 200])
    voc.fit(xb, [0, 200])
    with pytest.raises(InputError, match="width 16, the vocabulary was trained on width 32"):
        voc.words(xb[:, :16])
    with pytest.raises(InputError, match=r"binary .* but the descriptors are float"):
        voc.transform(xb.astype(np.float32), [0, 200])
    with pytest.raises(InputError, match="end at the number of descriptors"):
        voc.transform(xb, [0, 10])


def test_odd_descriptor_width_is_padded(rng):
    x = rng.integers(0, 256, (400, 61), dtype=np.uint8)  # AKAZE's 61 bytes
    voc = VocabularyTree(branching=4, levels=2).fit(x, [0, 400])
    np.testing.assert_array_equal(voc.words(x[:80]), _brute_descend(voc, x[:80]))
    assert voc.level_centres_[0].shape[1] == 61


# -- real descriptors ----------------------------------------------------------------------------


def test_real_orb_images_retrieve_themselves_and_their_augmented_copies(shared_data):
    data = np.load(shared_data / "bow_bench" / "orb300_3000.npz")
    x, off = data["descriptors"], data["offsets"]
    n_db = 100  # KITTI frames 0-50 and the first corridor frames
    db, db_off = x[: off[n_db]], off[: n_db + 1]
    voc = VocabularyTree(branching=10, levels=4, seed=0).fit(db, db_off)
    bow = voc.transform(db, db_off)
    sim = (bow @ bow.T).toarray()
    np.testing.assert_allclose(np.diag(sim), 1, atol=1e-5)
    assert np.array_equal(sim.argmax(axis=1), np.arange(n_db))

    # synthetic copies of the real descriptors: 60% of the keypoints kept, 8 bits flipped each
    rng = np.random.default_rng(0)
    parts, q_off = [], [0]
    for i in range(n_db):
        d = db[db_off[i] : db_off[i + 1]]
        d = d[rng.random(len(d)) < 0.6]
        bits = np.unpackbits(d, axis=1)
        flip = rng.integers(0, 256, (len(d), 8))
        np.put_along_axis(bits, flip, 1 - np.take_along_axis(bits, flip, 1), 1)
        parts.append(np.packbits(bits, axis=1))
        q_off.append(q_off[-1] + len(d))
    top = (bow @ voc.transform(np.concatenate(parts), np.array(q_off)).T).toarray().argmax(axis=0)
    assert (top == np.arange(n_db)).mean() >= 0.95

    # the data set's own augmented copies (images 273+: crops, flips, brightness): their source,
    # found by brute-force descriptor matching (>= 20 matches within 40 bits), should rank top-3
    dbw = db.view(np.uint64)
    db_image = np.repeat(np.arange(n_db), np.diff(db_off))
    queries, sources = [], []
    for q in range(273, 303):
        xq = x[off[q] : off[q + 1]].view(np.uint64)
        dist = np.zeros((len(xq), len(dbw)), np.uint16)
        for j in range(4):
            dist += np.bitwise_count(xq[:, j, None] ^ dbw[None, :, j])
        votes = np.bincount(db_image[dist.argmin(1)[dist.min(1) <= 40]], minlength=n_db)
        if votes.max() >= 20:
            queries.append(q)
            sources.append(votes.argmax())
    assert len(queries) >= 5
    q_desc = np.concatenate([x[off[q] : off[q + 1]] for q in queries])
    q_off = np.r_[0, np.cumsum([off[q + 1] - off[q] for q in queries])]
    scores = (bow @ voc.transform(q_desc, q_off).T).toarray()
    rank = (scores > scores[sources, np.arange(len(queries))]).sum(axis=0)
    assert np.all(rank < 3), list(zip(queries, sources, rank, strict=True))
