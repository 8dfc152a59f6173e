"""Similarity matrix (Balaska Eq. 4) and graphs: exact values, range, kNN properties."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import InputError
from topomap.similarity import (
    S_MIN,
    context_similarity_matrix,
    dense_graph,
    knn_graph,
    similarity_matrix,
    temporal_context,
)


def _unit_rows(rng, n, w, density=0.3):
    m = rng.random((n, w)) * (rng.random((n, w)) < density)
    norms = np.linalg.norm(m, axis=1, keepdims=True)
    return np.divide(m, norms, out=np.zeros_like(m), where=norms > 0)


def test_exact_values():
    u = np.array([[1.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5)]])
    s = similarity_matrix(u)
    expected = 1 - 0.5 * np.linalg.norm(u[0] - u[1])
    assert np.isclose(s[0, 1], expected, atol=1e-6)
    assert np.allclose(np.diag(s), 1.0)


def test_range_and_symmetry(rng):
    v = _unit_rows(rng, 30, 50)
    s = similarity_matrix(sp.csr_matrix(v))
    assert s.dtype == np.float32
    assert np.allclose(s, s.T)
    assert s.min() >= S_MIN - 1e-6 and s.max() <= 1 + 1e-6


def test_empty_signature_gets_minimum():
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    s = similarity_matrix(v)
    assert np.isclose(s[0, 1], S_MIN) and np.isclose(s[1, 1], S_MIN)


def test_dense_graph_has_no_self_loops(rng):
    s = similarity_matrix(_unit_rows(rng, 12, 20))
    g = dense_graph(s)
    assert len(g.edges) == 12 * 11 // 2
    assert np.all(g.edges[:, 0] < g.edges[:, 1])


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 40), k=st.integers(1, 8), seed=st.integers(0, 1000))
def test_knn_graph_properties(n, k, seed):
    rng = np.random.default_rng(seed)
    v = _unit_rows(rng, n, 16, 0.5)
    g = knn_graph(v, k=k, block=7)
    assert np.all(g.edges[:, 0] < g.edges[:, 1])  # no self-loops, each edge once
    assert len(np.unique(g.edges, axis=0)) == len(g.edges)
    deg = np.bincount(g.edges.ravel(), minlength=n)
    assert deg.min() >= min(k, n - 1)  # every frame keeps at least its k neighbours
    s = similarity_matrix(v)
    assert np.allclose(g.weights, s[g.edges[:, 0], g.edges[:, 1]], atol=1e-6)


def test_knn_with_all_neighbours_equals_dense(rng):
    v = _unit_rows(rng, 10, 12, 0.6)
    g = knn_graph(v, k=9)
    d = dense_graph(similarity_matrix(v))
    assert np.array_equal(g.edges, d.edges)
    assert np.allclose(g.weights, d.weights, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 60), k=st.integers(1, 12), levels=st.integers(1, 4), seed=st.integers(0, 999)
)
def test_top_k_is_the_stable_sort_cut_at_k(n, k, levels, seed):
    from topomap.kernels.nn import top_k_mask

    rng = np.random.default_rng(seed)
    s = rng.integers(0, levels, (5, n)).astype(np.float32)  # few levels: ties everywhere
    s[0, 0] = -np.inf
    k = min(k, n)
    got = top_k_mask(s, k)
    expect = np.zeros_like(got)
    np.put_along_axis(expect, np.argsort(-s, axis=1, kind="stable")[:, :k], True, axis=1)
    np.testing.assert_array_equal(got, expect)


def test_knn_graph_with_context_is_knn_of_the_windows(rng):
    dense = _unit_rows(rng, 70, 30, 0.3)
    dense[[5, 6]] = 0.0  # empty frames
    v = sp.csr_matrix(dense)
    for frames in (1, 3):
        got = knn_graph(v, k=6, block=16, context=frames)
        expect = knn_graph(temporal_context(v, frames), k=6, block=16)
        np.testing.assert_array_equal(got.edges, expect.edges)
        s = context_similarity_matrix(v, frames)
        np.testing.assert_allclose(got.weights, s[got.edges[:, 0], got.edges[:, 1]], atol=1e-6)
    assert np.array_equal(knn_graph(v, k=6, context=0).edges, knn_graph(v, k=6).edges)
    with pytest.raises(InputError, match="context"):
        knn_graph(v, k=3, context=1, similarity=lambda a, b: a @ b.T)
    with pytest.raises(InputError, match="context"):
        knn_graph(v, k=3, context=-1)


# ------------------------------------------------------------------ temporal context


def test_temporal_context_exact_and_identity(rng):
    v = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    out = temporal_context(v, 1)
    r = 1 / np.sqrt(2)
    np.testing.assert_allclose(out[0], [r, r])  # frames 0, 1
    np.testing.assert_allclose(out[1], [1 / np.sqrt(5), 2 / np.sqrt(5)])  # frames 0, 1, 2
    np.testing.assert_allclose(out[3], [0.0, 1.0])  # frames 2, 3 (3 is empty)
    assert temporal_context(v, 0) is v
    # the window mean keeps histograms histograms
    np.testing.assert_allclose(temporal_context(v, 1, normalise=False)[1], [1 / 3, 2 / 3])
    # an empty signature in an empty neighbourhood stays empty
    z = np.zeros((3, 2))
    np.testing.assert_array_equal(temporal_context(z, 1), z)


def test_temporal_context_sparse_equals_dense_and_unit_rows(rng):
    v = _unit_rows(rng, 40, 25)
    v[7] = 0.0
    dense = temporal_context(v, 3)
    sparse = temporal_context(sp.csr_matrix(v), 3)
    assert sp.issparse(sparse)
    np.testing.assert_allclose(sparse.toarray(), dense, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(dense, axis=1), 1.0)
    # the similarity of windows is the normalised sum of frame-pair inner products
    g = v @ v.T
    w = np.abs(np.subtract.outer(np.arange(40), np.arange(40))) <= 3
    k = w.astype(float)
    gg = k @ g @ k
    expect = gg / np.sqrt(np.outer(np.diag(gg), np.diag(gg)))
    np.testing.assert_allclose(dense @ dense.T, expect, atol=1e-9)


@pytest.mark.parametrize("frames", [-1, 1.5, True])
def test_temporal_context_bad_window(frames):
    with pytest.raises(InputError, match="context"):
        temporal_context(np.eye(3), frames)


def test_context_similarity_matrix_equals_windows_then_similarity(rng):
    from topomap.similarity import context_similarity_matrix

    v = _unit_rows(rng, 50, 30)
    v[[3, 4]] = 0.0  # empty frames
    for frames in (0, 1, 4, 60):  # 60: every window is the whole sequence
        expect = similarity_matrix(temporal_context(sp.csr_matrix(v), frames))
        got = context_similarity_matrix(sp.csr_matrix(v), frames)
        assert got.dtype == np.float32 and got.shape == (50, 50)
        np.testing.assert_allclose(got, expect, atol=2e-6)


@pytest.mark.parametrize("n, frames", [(1, 0), (1, 3), (2, 1), (6, 2), (6, 9)])
def test_window_sums_are_the_clipped_window_totals(rng, n, frames):
    from topomap.similarity import window_sums

    a = rng.random((n, 3))
    expect = np.stack([a[max(0, i - frames) : i + frames + 1].sum(axis=0) for i in range(n)])
    np.testing.assert_allclose(window_sums(a, frames, 0), expect, rtol=1e-12)
    np.testing.assert_allclose(window_sums(a.T.copy(), frames, 1), expect.T, rtol=1e-12)
