"""An inverted index of bag-of-words rows: score a query against only the images sharing its words.

:class:`InvertedIndex` keeps a database of L2-normalised BoW rows (an ``(N, n_words)`` CSR
matrix, :meth:`topomap.vocabulary.VocabularyTree.transform`) by word, as CSR arrays of its
transpose: for each word the images holding it and their weights. A query's score against
every image is the dot product (cosine) of their rows, summed over the words they share:
each query word adds its posting list, so the cost is the postings of the query's words (on
bow_bench ~6,500 for a 200-word image against 3000 images), not the database size.

The scores are those of SciPy's ``(query @ database.T).toarray()`` bit for bit: float32
products added in float32 in the query's word order (SciPy's sparse product adds a row's
terms in that order too), through the compiled loop
:func:`~topomap.kernels.tree.add_postings`. bow_bench, one 200-word query against 3000
images, scores and top 10, CPU time on one core (``benchmarks/bench_vocabulary.py``): 0.098
ms against 0.219 ms with SciPy's product and a prebuilt transpose.

Examples
--------
>>> import numpy as np
>>> import scipy.sparse as sp
>>> db = sp.csr_matrix(np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], np.float32))
>>> index = InvertedIndex(db)
>>> q = sp.csr_matrix(np.array([[0.8, 0.6, 0.0]], np.float32))
>>> index.scores(q).round(2).tolist()
[[0.96, 0.0, 0.8]]
>>> index.top(q, 2).tolist()
[[0, 2]]
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from topomap.errors import InputError

__all__ = ["InvertedIndex"]


class InvertedIndex:
    """The rows of a sparse BoW matrix by word, for scoring queries against all of them.

    Parameters
    ----------
    vectors : (N, n_words) sparse matrix
        The database rows (any sparse format; float32 stays float32). Copied: later changes
        to ``vectors`` do not reach the index.

    Attributes
    ----------
    n_images : int
        N.
    n_words : int
        Columns of the database (a query must have as many).
    indptr : (n_words + 1,) int64
        Word ``w``'s postings are ``images[indptr[w]:indptr[w + 1]]``.
    images : (nnz,) int64
        Image of every posting, ascending within a word.
    weights : (nnz,) float
        The database entry of every posting (the dtype of ``vectors``).
    """

    def __init__(self, vectors: sp.spmatrix | sp.sparray) -> None:
        if not sp.issparse(vectors) or vectors.ndim != 2:
            raise InputError(None, "an inverted index needs a 2-D sparse matrix of BoW rows")
        by_word = sp.csc_matrix(vectors, copy=True)
        by_word.sum_duplicates()  # canonical: sorted images, one entry per (image, word)
        self.n_images, self.n_words = (int(n) for n in by_word.shape)
        self.indptr = by_word.indptr.astype(np.int64)
        self.images = by_word.indices.astype(np.int64)
        self.weights = by_word.data

    def scores(self, queries: sp.spmatrix | sp.sparray) -> np.ndarray:
        """Every query's dot product with every database row.

        Parameters
        ----------
        queries : (B, n_words) sparse matrix
            Query rows (CSR is used as is; other formats are converted).

        Returns
        -------
        (B, N) ndarray
            ``(queries @ vectors.T).toarray()`` bit for bit (the result dtype of that
            product: float32 for float32 rows); 0 where a query and an image share no word.
        """
        q = queries if sp.isspmatrix_csr(queries) else sp.csr_matrix(queries)
        if q.ndim != 2 or q.shape[1] != self.n_words:
            raise InputError(None, f"queries have {q.shape[-1]} words, the index {self.n_words}")
        from topomap.kernels.tree import add_postings  # numba, imported on first use

        dtype = np.result_type(q.dtype, self.weights.dtype)
        out = np.zeros((q.shape[0], self.n_images), dtype)
        weights = self.weights if self.weights.dtype == dtype else self.weights.astype(dtype)
        add_postings(
            q.indptr,
            q.indices,
            q.data.astype(dtype, copy=False),
            self.indptr,
            self.images,
            weights,
            out,
        )
        return out

    def top(self, queries: sp.spmatrix | sp.sparray, k: int) -> np.ndarray:
        """The ``k`` best-scoring images of every query, best first, ties to the lower index.

        Returns
        -------
        (B, min(k, N)) int64
        """
        s = self.scores(queries)
        k = min(int(k), self.n_images)
        if k <= 0:
            return np.empty((len(s), 0), np.int64)
        out = np.empty((len(s), k), np.int64)
        for i, row in enumerate(s):
            kth = -np.partition(-row, k - 1)[k - 1] if k < len(row) else row.min()
            cand = np.flatnonzero(row >= kth)
            out[i] = cand[np.lexsort((cand, -row[cand]))][:k]
        return out
