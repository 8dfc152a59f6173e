"""Checks of arrays read from a file: dtype, shape, range, finiteness, order, CSR structure.

The loaders of maps and fitted objects run these on every array before any library
(scipy.sparse, NumPy fancy indexing, igraph, networkx, OpenCV) touches it. Each check raises
:class:`~topomap.errors.InputError` without a file name (``"sig_indices: values must be in
[0, 1000)"``); the loader adds the file. Shape and dtype checks also take
:class:`~topomap.io.bundle.ArrayHeader` objects, so they run before an array is read.
Value checks never copy a whole array: ranges and finiteness come from ``min``/``max``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from topomap.errors import InputError

__all__ = [
    "Shaped",
    "check_csr",
    "check_finite",
    "check_nondecreasing",
    "check_offsets",
    "check_range",
    "check_shape",
    "meta_int",
]

# what an array must hold: a dtype kind class, or one exact dtype
_KINDS = {"int": "iu", "float": "f", "bool": "b"}


class Shaped(Protocol):
    """An array or an array header: what shape and dtype checks read."""

    @property
    def shape(self) -> tuple[int, ...]: ...

    @property
    def dtype(self) -> np.dtype: ...


def check_shape(
    a: Shaped,
    what: str,
    kind: str | type | np.dtype,
    shape: tuple[int | None, ...] | None = None,
) -> None:
    """Refuse ``a`` unless its dtype is of ``kind`` and its shape matches ``shape``.

    Parameters
    ----------
    a : array or ArrayHeader
    what : str
        The array's name, for the message.
    kind : {"int", "float", "bool"} or dtype
        ``int`` is any signed or unsigned integer (never bool), ``float`` any float; a dtype
        must match exactly.
    shape : tuple of int or None, optional
        Expected shape; None entries match any length.

    Examples
    --------
    >>> check_shape(np.zeros((3, 2), np.int64), "pairs", "int", (None, 2))
    >>> check_shape(np.zeros(3), "regions", "int", (3,))
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: regions: dtype float64, integers needed
    """
    dt = np.dtype(a.dtype)
    if isinstance(kind, str):
        if dt.kind not in _KINDS[kind]:
            need = {"int": "integers", "float": "floats", "bool": "booleans"}[kind]
            raise InputError(None, f"{what}: dtype {dt}, {need} needed")
    elif dt != np.dtype(kind):
        raise InputError(None, f"{what}: dtype {dt}, {np.dtype(kind)} needed")
    if shape is None:
        return
    got = tuple(a.shape)
    if len(got) != len(shape) or any(
        e is not None and g != e for g, e in zip(got, shape, strict=False)
    ):
        want = "(" + ", ".join("*" if e is None else str(e) for e in shape) + ")"
        if len(shape) == 1:
            want = want[:-1] + ",)"
        raise InputError(None, f"{what}: shape {got}, {want} needed")


def check_range(a: np.ndarray, what: str, lo: int, hi: int | None = None) -> None:
    """Refuse integer ``a`` unless every value is in ``[lo, hi)`` (``hi`` None: no bound).

    Examples
    --------
    >>> check_range(np.array([0, 4]), "ids", 0, 5)
    >>> check_range(np.array([0, 5]), "ids", 0, 5)
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: ids: values must be in [0, 5), found 0 ... 5
    """
    if a.size == 0:
        return
    mn, mx = int(a.min()), int(a.max())
    if mn < lo or (hi is not None and mx >= hi):
        bound = f"[{lo}, {hi})" if hi is not None else f">= {lo}"
        raise InputError(None, f"{what}: values must be in {bound}, found {mn} ... {mx}")


def check_finite(a: np.ndarray, what: str) -> None:
    """Refuse float ``a`` holding NaN or infinity (a NaN makes ``min``/``max`` NaN: no copy).

    Examples
    --------
    >>> check_finite(np.array([1.0, np.nan]), "timestamps")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: timestamps: NaN or infinite values
    """
    if a.size and not (np.isfinite(a.min()) and np.isfinite(a.max())):
        raise InputError(None, f"{what}: NaN or infinite values")


def check_nondecreasing(a: np.ndarray, what: str) -> None:
    """Refuse 1-D ``a`` unless ``a[i] <= a[i + 1]`` everywhere.

    Examples
    --------
    >>> check_nondecreasing(np.array([0, 2, 1]), "offsets")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: offsets: values must not decrease
    """
    if len(a) > 1 and bool((a[1:] < a[:-1]).any()):
        raise InputError(None, f"{what}: values must not decrease")


def check_offsets(o: np.ndarray, what: str, total: int) -> None:
    """Refuse row offsets unless they start at 0, never decrease and end at ``total``.

    Examples
    --------
    >>> check_offsets(np.array([0, 3, 3, 5]), "offsets", 5)
    >>> check_offsets(np.array([0, 3, 6]), "offsets", 5)
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: offsets: must run from 0 to 5, found 0 ... 6
    """
    if len(o) == 0 or int(o[0]) != 0 or int(o[-1]) != total:
        ends = f"{int(o[0])} ... {int(o[-1])}" if len(o) else "nothing"
        raise InputError(None, f"{what}: must run from 0 to {total}, found {ends}")
    check_nondecreasing(o, what)


def check_csr(indptr: np.ndarray, indices: np.ndarray, n_cols: int, what: str) -> None:
    """Refuse a CSR structure unless it is canonical: what scipy.sparse may trust.

    ``indptr`` runs from 0 to ``len(indices)`` without decreasing, every column index is in
    ``[0, n_cols)`` and strictly increasing within its row (sorted, no duplicates).

    Examples
    --------
    >>> check_csr(np.array([0, 2, 3]), np.array([0, 4, 1]), 5, "sig")
    >>> check_csr(np.array([0, 2, 3]), np.array([4, 0, 1]), 5, "sig")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: sig: column indices must increase within each row
    """
    check_offsets(indptr, f"{what} row pointers", len(indices))
    check_range(indices, f"{what} column indices", 0, n_cols)
    if len(indices) < 2:
        return
    # positions where a row does not increase: allowed only where a new row starts
    bad = np.flatnonzero(indices[1:] <= indices[:-1]) + 1
    if len(bad) and not np.isin(bad, indptr).all():
        raise InputError(None, f"{what}: column indices must increase within each row")


def meta_int(meta: dict[str, Any], key: str, lo: int, hi: int | None = None, *, what: str) -> int:
    """``meta[key]`` if it is an integer (not a bool, not a float) in ``[lo, hi]``.

    Examples
    --------
    >>> meta_int({"levels": 3}, "levels", 1, 64, what="vocabulary")
    3
    >>> meta_int({"levels": 3.5}, "levels", 1, 64, what="vocabulary")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: vocabulary: levels must be an integer in [1, 64], got 3.5
    """
    v = meta.get(key)
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo and (hi is None or v <= hi)):
        bound = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise InputError(None, f"{what}: {key} must be an integer in {bound}, got {v!r}")
    return int(v)
