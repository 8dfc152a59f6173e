"""Binary nearest neighbours through faiss: the same answers as brute force, ties included."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from topomap.errors import InputError
from topomap.kernels import hamming as HM
from topomap.kernels import index as IX
from topomap.kernels import nn as NN


def hamming(q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(n, M) Hamming distances by unpacking every bit."""
    return np.unpackbits(q[:, None, :] ^ x[None, :, :], axis=2).sum(axis=2).astype(np.int64)


def lexicographic(d: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest (distance, column) pairs of every row of ``d``."""
    cols = np.broadcast_to(np.arange(d.shape[1]), d.shape)
    order = np.lexsort((cols, d), axis=1)[:, :k]
    return np.take_along_axis(d, order, axis=1), order


def tied_rows(rng: np.random.Generator, n: int, width: int = 32) -> np.ndarray:
    """Rows with only a few bits free, many duplicated: most queries meet many ties."""
    base = rng.integers(0, 256, width, dtype=np.uint8)
    x = np.tile(base, (n, 1))
    x[:, 0] = rng.integers(0, 4, n, dtype=np.uint8)  # two free bits: 4 distinct rows
    return x


@pytest.mark.parametrize("width", [32, 8, 61])
@pytest.mark.parametrize("k", [1, 2, 5])
def test_flat_knn_is_brute_force_with_ties_to_the_lowest_row(width, k):
    rng = np.random.default_rng(0)
    x = np.vstack([tied_rows(rng, 300, width), rng.integers(0, 256, (100, width), dtype=np.uint8)])
    q = np.vstack([x[:20] ^ 1, rng.integers(0, 256, (20, width), dtype=np.uint8)])
    d, i = HM.FlatHamming(x).knn(q, k)
    ref_d, ref_i = lexicographic(hamming(q, x), k)
    assert (i == ref_i).all()
    assert (d == ref_d).all()


def test_many_ties_take_several_rounds():
    x = np.zeros((500, 32), np.uint8)  # 500 identical rows: every query ties with all
    x[-1, 0] = 255
    q = np.zeros((3, 32), np.uint8)
    d, i = HM.FlatHamming(x).knn(q, 2)
    assert i.tolist() == [[0, 1]] * 3 and d.tolist() == [[0.0, 0.0]] * 3
    _, i = HM.FlatHamming(x[::-1].copy()).knn(q, 1)
    assert i.tolist() == [[1]] * 3  # reversed: the lowest index at distance 0 is row 1


def test_smallest_pairs_does_not_depend_on_the_scan_order():
    rng = np.random.default_rng(1)
    d = rng.integers(0, 3, (6, 40))  # three distances: ties everywhere
    ref_d, ref_i = lexicographic(d, 4)

    def latest_first(queries, kk):  # a correct k-NN that keeps the last rows met among ties
        cols = np.broadcast_to(np.arange(d.shape[1]), d.shape)
        order = np.lexsort((-cols, d), axis=1)[queries, :kk]
        return np.take_along_axis(d[queries], order, axis=1), order

    got_d, got_i = HM.smallest_pairs(latest_first, 6, 4, 40)
    assert (got_i == ref_i).all() and (got_d == ref_d).all()


def test_empty_slots_when_fewer_rows_than_k():
    x = np.array([[1], [3]], np.uint8)
    d, i = HM.FlatHamming(x).knn(np.array([[0]], np.uint8), 4)
    assert i.tolist() == [[0, 1, -1, -1]]
    assert d.tolist() == [[1.0, 2.0, np.inf, np.inf]]
    d, i = HM.FlatHamming(x[:0]).knn(np.array([[0]], np.uint8), 1)
    assert i.tolist() == [[-1]] and d.tolist() == [[np.inf]]


def test_group_minima_is_brute_force():
    rng = np.random.default_rng(2)
    x = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    q = rng.integers(0, 256, (15, 32), dtype=np.uint8)
    bounds = [0, 50, 50, 120, 200]  # group 1 is empty
    got = HM.FlatHamming(x).group_minima(q, bounds)
    d = hamming(q, x)
    assert got[:, 0].tolist() == d[:, :50].min(axis=1).tolist()
    assert np.isinf(got[:, 1]).all()
    assert got[:, 3].tolist() == d[:, 120:].min(axis=1).tolist()


def ivf(rng: np.random.Generator, x: np.ndarray, n_cells: int) -> tuple[HM.IVFHamming, np.ndarray]:
    centres = x[rng.choice(len(x), n_cells, replace=False)]
    cells = hamming(x, centres).argmin(axis=1)
    return HM.IVFHamming(x, centres, cells), cells


def test_ivf_searches_the_probed_cells_exactly():
    rng = np.random.default_rng(3)
    x = np.vstack([tied_rows(rng, 200), rng.integers(0, 256, (300, 32), dtype=np.uint8)])
    index, cells = ivf(rng, x, 12)
    q = np.vstack([x[::25] ^ 3, rng.integers(0, 256, (10, 32), dtype=np.uint8)])
    probes = index.probes(q, 3)
    ref_probes = lexicographic(hamming(q, index._centres), 3)[1]
    assert (np.sort(probes, axis=1) == np.sort(ref_probes, axis=1)).all()
    d, i = index.knn(q, 2, n_probe=3)
    full = hamming(q, x)
    for j in range(len(q)):
        masked = np.where(np.isin(cells, probes[j]), full[j], 10**6)
        ref_d, ref_i = lexicographic(masked[None], 2)
        assert (i[j] == ref_i[0]).all() and (d[j] == ref_d[0]).all()


def test_ivf_with_every_cell_probed_is_flat():
    rng = np.random.default_rng(4)
    x = np.vstack([tied_rows(rng, 100), rng.integers(0, 256, (100, 32), dtype=np.uint8)])
    index, _ = ivf(rng, x, 7)
    q = x[::9] ^ 1
    d, i = index.knn(q, 2, n_probe=50)
    ref_d, ref_i = HM.FlatHamming(x).knn(q, 2)
    assert (i == ref_i).all() and (d == ref_d).all()


def test_ivf_empty_probed_cells_give_no_neighbour():
    x = np.array([[0], [1]], np.uint8)
    index = HM.IVFHamming(x, np.array([[0], [255]], np.uint8), np.array([0, 0]))
    d, i = index.knn(np.array([[254]], np.uint8), 1, n_probe=1)  # only cell 1: empty
    assert i.tolist() == [[-1]] and d.tolist() == [[np.inf]]


@pytest.mark.parametrize("two", [False, True])
def test_index_classes_keep_the_lowest_row_among_ties(two):
    rng = np.random.default_rng(5)
    x = np.vstack([tied_rows(rng, 400), rng.integers(0, 256, (200, 32), dtype=np.uint8)])
    q = np.vstack([x[:30] ^ 4, rng.integers(0, 256, (10, 32), dtype=np.uint8)])
    ref_d, ref_i = lexicographic(hamming(q, x), 2)
    prepared = NN.prep_queries(q, True)
    for index in (IX.ExactIndex(x, True), IX.IVFIndex(x, True, n_probe=10_000, seed=0)):
        best = index.search(prepared, two)
        assert (best.i1 == ref_i[:, 0]).all()
        assert (best.d1 == ref_d[:, 0]).all()
        assert (best.d2 == (ref_d[:, 1] if two else np.inf)).all()
    groups = np.repeat([0, 1, 2], [100, 350, 150])
    minima = IX.ExactIndex(x, True).group_minima(prepared, groups, 3)
    full = hamming(q, x)
    assert minima[:, 1].tolist() == full[:, 100:450].min(axis=1).tolist()


def test_ivf_index_probes_agree_between_search_and_group_minima():
    rng = np.random.default_rng(6)
    x = rng.integers(0, 256, (900, 32), dtype=np.uint8)
    index = IX.IVFIndex(x, True, n_probe=3, seed=0)
    q = NN.prep_queries(x[::30] ^ 7, True)
    best = index.search(q, two=False)
    minima = index.group_minima(q, np.zeros(len(x), np.int64), 1)
    assert (minima[:, 0] == best.d1).all()


def test_missing_faiss_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "faiss", None)  # import faiss -> ImportError
    with pytest.raises(InputError, match="pip install faiss-cpu"):
        HM.FlatHamming(np.zeros((2, 32), np.uint8))
