"""Vocabulary-tree kernels (compiled descent and TF-IDF, inverted index) against references."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topomap import vocabulary
from topomap.errors import InputError
from topomap.kernels.inverted import InvertedIndex
from topomap.kernels.nn import to_words
from topomap.kernels.tree import descend_binary, tfidf_rows


def _reference_descent(x: np.ndarray, centres: np.ndarray, children: np.ndarray, levels: int):
    """One descriptor at a time, Python integers: nearest child by Hamming distance, ties to the
    lowest id, ``levels`` times from the root (node 0)."""
    out = []
    for row in x.tolist():
        node = 0
        for _ in range(levels):
            cand = [int(c) for c in children[node]]
            rows = [centres[c].tolist() for c in cand]
            dist = [sum(bin(a ^ b).count("1") for a, b in zip(row, r, strict=True)) for r in rows]
            node = min(zip(dist, cand, strict=True))[1]
        out.append(node)
    return np.array(out, np.int64)


def _random_tree(rng: np.random.Generator, k: int, levels: int, w: int, p_bit: float):
    """A random global-numbered tree: children of a parent are a shuffled, padded run of ids (so
    the lowest id is not always the first slot), centres with few set bits (many ties)."""
    ids_by_level, start = [[0]], 1
    children = []
    for _ in range(levels):
        level = []
        for _parent in ids_by_level[-1]:
            n = int(rng.integers(1, k + 1))
            mine = np.arange(start, start + n)
            start += n
            level.extend(mine.tolist())
            slots = rng.permutation(np.r_[mine, rng.choice(mine, k - n)])
            children.append(slots)
        ids_by_level.append(level)
    bits = rng.random((start, 64 * w)) < p_bit
    centres = np.packbits(bits, axis=1).view(np.uint64)
    return centres, np.array(children, np.int32), ids_by_level[-1][0]


@pytest.mark.parametrize("w", [1, 3, 4, 8])
@pytest.mark.parametrize("p_bit", [0.02, 0.5])
def test_descent_matches_reference(w, p_bit):
    rng = np.random.default_rng(w * 100 + int(p_bit * 100))
    centres, children, first_word = _random_tree(rng, k=5, levels=4, w=w, p_bit=p_bit)
    n_parents = len(children)
    x = np.packbits(rng.random((400, 64 * w)) < p_bit, axis=1).view(np.uint64)
    out = np.full(len(x), -7, np.int64)
    descend_binary(x, centres[children], children, 4, first_word, out)
    ref = _reference_descent(x, centres, children, 4)
    np.testing.assert_array_equal(out, ref - first_word)
    assert n_parents == first_word  # the parents are exactly the nodes above the last level


def test_descent_ties_go_to_the_lowest_id_not_the_first_slot():
    # root -> nodes 2, 1 (in that slot order), both at distance 1 from the query
    centres = to_words(np.array([[0], [0b01], [0b10]], np.uint8))
    children = np.array([[2, 1]], np.int32)
    out = np.empty(1, np.int64)
    descend_binary(to_words(np.array([[0]], np.uint8)), centres[children], children, 1, 1, out)
    assert out.tolist() == [0]  # node 1 = word 0


def test_descent_of_no_rows_writes_nothing():
    centres = to_words(np.zeros((3, 8), np.uint8))
    children = np.array([[1, 2]], np.int32)
    out = np.empty(0, np.int64)
    descend_binary(np.empty((0, 1), np.uint64), centres[children], children, 1, 1, out)
    assert out.shape == (0,)


def _reference_tfidf(words: np.ndarray, off: np.ndarray, idf: np.ndarray):
    """The NumPy TF-IDF of the vocabulary tree before the compiled kernel: counts of every
    (image, word) by one sort, float64 weights, norms by bincount, float32 at the end."""
    n_words = len(idf)
    sizes = off[1:] - off[:-1]
    key = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes) * n_words + words
    key.sort()
    first = np.ones(len(key), bool)
    np.not_equal(key[1:], key[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    uniq = key[starts]
    rows = uniq // n_words
    cols = uniq - rows * n_words
    counts = np.diff(starts, append=len(key))
    u = (counts / sizes[rows]) * idf[cols]
    keep = u > 0
    rows, cols, u = rows[keep], cols[keep], u[keep]
    norm = np.sqrt(np.bincount(rows, weights=u * u, minlength=len(sizes)))
    u /= norm[rows]
    indptr = np.zeros(len(sizes) + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=len(sizes)), out=indptr[1:])
    return indptr, cols, u.astype(np.float32)


def _assert_same(got, ref):
    for g, r in zip(got, ref, strict=True):
        assert g.dtype == r.dtype
        np.testing.assert_array_equal(g, r)


def test_tfidf_by_hand():
    # image 0: words 3, 3, 1 (tf 1/3, 2/3), image 1 empty, image 2: word 0 of weight 0 only
    idf = np.array([0.0, 1.0, 2.0, 0.5], np.float32)
    indptr, indices, data = tfidf_rows(np.array([3, 1, 3, 0]), np.array([0, 3, 3, 4]), idf)
    u = np.array([1 / 3 * 1.0, 2 / 3 * 0.5])
    assert indptr.tolist() == [0, 2, 2, 2] and indices.tolist() == [1, 3]
    np.testing.assert_array_equal(data, (u / np.sqrt((u * u).sum())).astype(np.float32))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sizes=st.lists(st.integers(0, 40), min_size=1, max_size=12),
    n_words=st.integers(1, 30),
    zero_share=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_tfidf_is_the_numpy_form_bit_for_bit(sizes, n_words, zero_share, seed):
    rng = np.random.default_rng(seed)
    off = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    words = rng.integers(0, n_words, off[-1]).astype(np.int64)
    idf = rng.random(n_words).astype(np.float32) * 5
    idf[rng.random(n_words) < zero_share] = 0  # words of weight 0 leave no entry
    _assert_same(tfidf_rows(words, off, idf), _reference_tfidf(words, off, idf))


def test_tfidf_on_real_sized_rows():
    rng = np.random.default_rng(3)
    off = np.r_[0, np.cumsum(rng.integers(0, 400, 500))].astype(np.int64)
    words = rng.zipf(1.3, off[-1]).astype(np.int64) % 70_000
    idf = np.log(3000 / rng.integers(1, 3000, 70_000)).astype(np.float32)
    _assert_same(tfidf_rows(words, off, idf), _reference_tfidf(words, off, idf))


# -- inverted index ------------------------------------------------------------------------------


def _bow_rows(rng: np.random.Generator, n: int, n_words: int, density: float) -> sp.csr_matrix:
    m = sp.random(n, n_words, density=density, format="csr", random_state=rng, dtype=np.float32)
    norms = np.sqrt(np.asarray(m.multiply(m).sum(axis=1)).ravel())
    return sp.csr_matrix(sp.diags(1 / np.maximum(norms, 1e-30)).astype(np.float32) @ m)


@pytest.mark.parametrize("density", [0.002, 0.05, 0.5])
def test_inverted_index_scores_are_scipys_product_bit_for_bit(density):
    rng = np.random.default_rng(int(density * 1000))
    db = _bow_rows(rng, 300, 2000, density)
    q = _bow_rows(rng, 40, 2000, density)
    index = InvertedIndex(db)
    ref = (q @ db.T).toarray()
    got = index.scores(q)
    assert got.dtype == ref.dtype == np.float32
    np.testing.assert_array_equal(got, ref)
    for i in range(0, 40, 7):  # one row at a time, and as another sparse format
        np.testing.assert_array_equal(index.scores(q[i]), ref[i : i + 1])
        coo = sp.coo_matrix(q[i])
        np.testing.assert_array_equal(index.scores(coo), (coo @ db.T).toarray())


def test_inverted_index_top_is_a_stable_sort_of_the_scores():
    rng = np.random.default_rng(4)
    db = _bow_rows(rng, 200, 50, 0.1)
    db = sp.vstack([db, db[:20]]).tocsr()  # exact ties: duplicated rows
    q = db[::9]
    index = InvertedIndex(db)
    s = index.scores(q)
    for k in (1, 5, 220, 500):
        ref = np.argsort(-s, axis=1, kind="stable")[:, : min(k, 220)]
        np.testing.assert_array_equal(index.top(q, k), ref)


def test_inverted_index_rejects_a_query_of_another_width():
    index = InvertedIndex(sp.csr_matrix(np.eye(3, dtype=np.float32)))
    with pytest.raises(InputError, match="4 words, the index 3"):
        index.scores(sp.csr_matrix(np.ones((1, 4), np.float32)))
    with pytest.raises(InputError, match="2-D sparse"):
        InvertedIndex(np.eye(3))  # type: ignore[arg-type]


# -- the vocabulary tree's use of them ------------------------------------------------------------


def test_one_row_csr_is_what_the_constructor_builds():
    rng = np.random.default_rng(5)
    data = rng.random(7).astype(np.float32)
    indices = np.sort(rng.choice(100, 7, replace=False)).astype(np.int32)
    indptr = np.array([0, 7], np.int32)
    ref = sp.csr_matrix((data, indices, indptr), shape=(1, 100))
    got = vocabulary._csr(data, indices, indptr, 100)
    assert vocabulary._csr_direct()  # this SciPy takes the direct form
    assert type(got) is type(ref) and vars(got).keys() == vars(ref).keys()
    assert got.shape == ref.shape and got.dtype == ref.dtype and got.indices.dtype == np.int32
    got.check_format(full_check=True)
    assert (got != ref).nnz == 0 and np.array_equal(
        (got @ ref.T).toarray(), (ref @ ref.T).toarray()
    )


def test_one_parent_check_agrees_with_sorting_every_row():
    def by_sorting(children: np.ndarray, n_nodes: int) -> bool:
        s = np.sort(children, axis=1)
        distinct = np.ones(s.shape, bool)
        distinct[:, 1:] = s[:, 1:] != s[:, :-1]
        parents = np.bincount(s[distinct], minlength=n_nodes)
        return len(parents) == n_nodes and bool((parents == 1).all())

    rng = np.random.default_rng(6)
    seen = set()
    for _ in range(2000):
        p, k, n = int(rng.integers(1, 5)), int(rng.integers(1, 4)), int(rng.integers(1, 10))
        if rng.random() < 0.5:  # a real tree's table: a shuffled, padded run of ids per row
            if n < p or n > p * k:
                continue
            sizes = np.ones(p, int) + np.bincount(rng.integers(0, p, n - p), minlength=p)
            if sizes.max() > k:
                continue
            ids = np.split(rng.permutation(n), np.cumsum(sizes)[:-1])
            ch = np.stack([rng.permutation(np.r_[r, rng.choice(r, k - len(r))]) for r in ids])
        else:
            ch = rng.integers(0, n, (p, k))
        ch = ch.astype(np.int32)
        expected = by_sorting(ch, n)
        seen.add(expected)
        assert vocabulary._one_parent_each(ch, n) == expected, (ch, n)
    assert seen == {True, False}
