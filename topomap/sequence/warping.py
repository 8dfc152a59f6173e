"""Dynamic time warping between a query window and stored sequences, plain and incremental.

The recursion is the classic one (landmark paper Eq. 3, METHODS.md §10g):
``C[i, j] = d[i, j] + min(C[i-1, j], C[i, j-1], C[i-1, j-1])`` with ``C[0, 0] = d[0, 0]``, and
the DTW distance is the last cell. Matrices follow METHODS.md §11: rows = stored (template)
frames, columns = query frames.

* :func:`dtw` sweeps anti-diagonals: every cell of a diagonal depends only on the two previous
  diagonals, so one NumPy step per diagonal (M + N - 1 steps) replaces M·N Python steps, and a
  diagonal of a C-ordered matrix is a strided slice (step N - 1), so nothing is gathered.
* :class:`IncrementalDTW` is the paper's IV-DTW (Algorithms 1-2): the detector matches every
  window of the last ``min_window``..``buffer`` frames against every template, at every frame.
  Recomputing that costs Σ_L L·K cells per frame; keeping the last DP row of every window
  alive costs one new row per window, ``buffer``·K cells, and only the new frame's distances
  to the template frames are computed (one new column of ``d``).

Both evaluate each cell as the same ``d + min(three)`` on the same operands, so their
distances are bitwise identical (:func:`window_dtw` with ``method="full"`` checks it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from topomap.errors import InputError

#: Paper defaults (Algorithm 1): windows of 10..80 frames ending at the current frame.
BUFFER = 80
MIN_WINDOW = 10


def _check_difference(d: np.ndarray) -> np.ndarray:
    d = np.asarray(d, dtype=np.float64)
    if d.ndim < 2 or d.shape[-1] == 0 or d.shape[-2] == 0:
        raise InputError(None, f"DTW needs a non-empty (..., M, N) matrix, not shape {d.shape}")
    if np.isnan(d).any():
        raise InputError(None, "DTW difference matrix contains NaN")
    return d


def dtw(difference: np.ndarray) -> np.ndarray | float:
    """DTW distance of a local difference matrix, by an anti-diagonal sweep.

    Parameters
    ----------
    difference : (M, N) or (..., M, N) array
        ``d[i, j]`` = difference between stored frame i and query frame j (any batch
        dimensions in front are independent problems of the same size).

    Returns
    -------
    float, or (...) float64 array for batched input
        The cumulative cost of the best monotone path from (0, 0) to (M-1, N-1).

    Examples
    --------
    >>> dtw(np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.0]]))
    1.0
    >>> dtw(np.array([[1.0, 2.0]]))  # a single stored frame matches both query frames
    3.0
    """
    d = _check_difference(difference)
    batch = d.shape[:-2]
    m, n = d.shape[-2:]
    if n == 1:
        # the recursion is symmetric in its two axes; transposing keeps the diagonal step >= 1
        d = np.swapaxes(d, -1, -2)
        m, n = n, m
    flat = np.ascontiguousarray(d).reshape(-1, m * n)
    b = flat.shape[0]
    # diagonal buffers indexed by i + 1; slot 0 is the virtual row i = -1
    prev2 = np.full((b, m + 1), np.inf)
    prev2[:, 0] = 0.0  # C[-1, -1] = 0 makes C[0, 0] = d[0, 0] through the same formula
    prev1 = np.full((b, m + 1), np.inf)
    cur = np.empty((b, m + 1))
    for s in range(m + n - 1):
        lo, hi = max(0, s - n + 1), min(m - 1, s)
        # cells (i, s - i), i = lo..hi, sit at flat index s + i (n - 1)
        diag = flat[:, s + lo * (n - 1) : s + hi * (n - 1) + 1 : max(1, n - 1)]
        cur.fill(np.inf)
        best = np.minimum(prev1[:, lo : hi + 1], prev1[:, lo + 1 : hi + 2])  # C[i-1, j], C[i, j-1]
        np.minimum(best, prev2[:, lo : hi + 1], out=best)  # C[i-1, j-1]
        np.add(diag, best, out=cur[:, lo + 1 : hi + 2])
        prev2, prev1, cur = prev1, cur, prev2
    out = prev1[:, m].reshape(batch)
    return float(out) if not batch else out


def _first_row(column: np.ndarray) -> np.ndarray:
    """DP row of a one-frame window: C[j] = d[j] + C[j-1] (same operands as :func:`dtw`)."""
    row = np.empty_like(column)
    row[..., 0] = column[..., 0] + 0.0
    for j in range(1, column.shape[-1]):
        row[..., j] = column[..., j] + row[..., j - 1]
    return row


def _next_row(rows: np.ndarray, column: np.ndarray) -> np.ndarray:
    """Extend windows by one query frame: rows (A, T, K) old DP rows, column (T, K) new d."""
    new = np.empty_like(rows)
    new[..., 0] = column[:, 0] + rows[..., 0]
    for j in range(1, rows.shape[-1]):
        best = np.minimum(rows[..., j], new[..., j - 1])  # C[i-1, j], C[i, j-1]
        np.minimum(best, rows[..., j - 1], out=best)  # C[i-1, j-1]
        np.add(column[:, j], best, out=new[..., j])
    return new


class IncrementalDTW:
    """Online IV-DTW of the windows ending at the newest frame against fixed templates.

    Parameters
    ----------
    template_lengths : sequence of int
        Number of frames K_t of each stored template t.
    buffer : int
        Longest window (frames); the paper's B = 80.
    min_window : int
        Shortest window reported; the paper's 10.

    Notes
    -----
    State: the last DP row of every window that started in the last ``buffer`` frames, for
    every template (templates are padded to the longest: padding sits after a template's last
    frame, and the recursion never looks forward, so it cannot change the cells read).
    :meth:`push` costs ``buffer`` x max(K) cell updates, whatever the number of window lengths.

    Examples
    --------
    >>> inc = IncrementalDTW([2], buffer=3, min_window=1)
    >>> for col in ([0.0, 1.0], [1.0, 0.0], [1.0, 1.0]):
    ...     out = inc.push([np.array(col)])
    >>> out.tolist()  # windows of 1, 2, 3 frames ending now, against the one template
    [[2.0, 2.0, 1.0]]
    >>> dtw(np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0]]))  # the 3-frame window, from scratch
    1.0
    """

    def __init__(
        self,
        template_lengths: Sequence[int] | np.ndarray,
        *,
        buffer: int = BUFFER,
        min_window: int = MIN_WINDOW,
    ) -> None:
        lengths = np.asarray(template_lengths, dtype=np.int64)
        if lengths.ndim != 1 or lengths.size == 0 or np.any(lengths < 1):
            raise InputError(None, f"template lengths must be >= 1, got {list(lengths)}")
        if not 1 <= min_window <= buffer:
            raise InputError(None, f"need 1 <= min_window <= buffer, got {min_window}, {buffer}")
        self.template_lengths = tuple(int(k) for k in lengths)
        self.buffer = int(buffer)
        self.min_window = int(min_window)
        self._k = int(lengths.max())
        self._last = lengths - 1
        # rows[a] = DP row of the window that started a frames ago; empty until frames arrive
        self._rows = np.empty((0, lengths.size, self._k))
        self.n_frames = 0

    @property
    def window_lengths(self) -> np.ndarray:
        """(W,) int64 window lengths, the columns of :meth:`push`'s result."""
        return np.arange(self.min_window, self.buffer + 1)

    def pad(self, columns: Sequence[np.ndarray]) -> np.ndarray:
        """(T, K) the new frame's differences to every template, padded with 0."""
        if len(columns) != len(self.template_lengths):
            n_t = len(self.template_lengths)
            raise InputError(None, f"{len(columns)} difference columns for {n_t} templates")
        out = np.zeros((len(columns), self._k))
        for t, (c, k) in enumerate(zip(columns, self.template_lengths, strict=True)):
            c = np.asarray(c, dtype=np.float64).ravel()
            if c.size != k:
                raise InputError(None, f"template {t}: {c.size} differences for {k} frames")
            if np.isnan(c).any():
                raise InputError(None, f"template {t}: NaN difference")
            out[t, :k] = c
        return out

    def push(self, columns: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
        """Add one query frame given its differences to every template frame.

        Parameters
        ----------
        columns : sequence of (K_t,) arrays, or a padded (T, max K) array

        Returns
        -------
        (T, W) float64
            DTW distance of the window of ``window_lengths[w]`` frames ending at this frame
            against template t; inf while fewer frames than the window have arrived.
        """
        col = np.asarray(columns, dtype=np.float64) if isinstance(columns, np.ndarray) else None
        if col is None or col.shape != (len(self.template_lengths), self._k):
            col = self.pad(list(columns))
        old = self._rows[: self.buffer - 1]
        self._rows = np.concatenate([_first_row(col)[None], _next_row(old, col)])
        self.n_frames += 1
        ends = self._rows[:, np.arange(len(self._last)), self._last]  # (A, T): window a+1 frames
        out = np.full((len(self.template_lengths), self.buffer - self.min_window + 1), np.inf)
        have = ends[self.min_window - 1 :]
        out[:, : len(have)] = have.T
        return out


def window_dtw(
    differences: Sequence[np.ndarray],
    *,
    buffer: int = BUFFER,
    min_window: int = MIN_WINDOW,
    method: str = "incremental",
) -> np.ndarray:
    """DTW distance of every window ending at every frame of a traverse, against templates.

    Parameters
    ----------
    differences : sequence of (K_t, N) arrays
        For each template t, the difference between its K_t frames (rows) and the N frames
        of the traverse (columns).
    buffer, min_window : int
        Window lengths ``min_window``..``buffer`` (paper: 10..80).
    method : {"incremental", "full"}
        ``incremental``: :class:`IncrementalDTW`, one new row per window per frame.
        ``full``: :func:`dtw` from scratch for every window (the reference; slow).

    Returns
    -------
    (N, T, W) float64
        ``out[n, t, w]``: window of ``min_window + w`` frames ending at frame n against
        template t (inf when the window would start before frame 0).

    Examples
    --------
    >>> d = np.random.default_rng(0).random((3, 12))
    >>> a = window_dtw([d], buffer=5, min_window=2)
    >>> b = window_dtw([d], buffer=5, min_window=2, method="full")
    >>> bool(np.array_equal(a, b)), a.shape
    (True, (12, 1, 4))
    """
    mats = [np.asarray(d, dtype=np.float64) for d in differences]
    if not mats or any(d.ndim != 2 for d in mats) or len({d.shape[1] for d in mats}) != 1:
        raise InputError(None, "need one (K_t, N) difference matrix per template, same N")
    n = mats[0].shape[1]
    lengths = [d.shape[0] for d in mats]
    if method == "incremental":
        inc = IncrementalDTW(lengths, buffer=buffer, min_window=min_window)
        k = max(lengths)
        padded = np.zeros((n, len(mats), k))
        for t, d in enumerate(mats):
            padded[:, t, : d.shape[0]] = d.T
        return np.stack([inc.push(padded[i]) for i in range(n)]) if n else np.empty((0,))
    if method == "full":
        out = np.full((n, len(mats), buffer - min_window + 1), np.inf)
        for i in range(n):
            for w, length in enumerate(range(min_window, min(buffer, i + 1) + 1)):
                for t, d in enumerate(mats):
                    out[i, t, w] = dtw(d[:, i - length + 1 : i + 1])
        return out
    raise InputError(None, f"unknown DTW method {method!r} (incremental, full)")
