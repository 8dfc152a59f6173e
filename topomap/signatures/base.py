"""The signature protocol: pluggable image descriptors for mapping and place recognition.

A signature is fitted on database frames (e.g. a vocabulary), turns frames into vectors,
and scores pairs of vectors (higher = more similar). The mapping pipeline uses any
signature as its node descriptor; retrieval ranks database frames by it.

Third-party signatures register through the entry-point group ``topomap.signatures``
(``name = "package.module:factory"``), the factory taking keyword parameters.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, TypeAlias, runtime_checkable

import numpy as np
import scipy.sparse as sp

from topomap.errors import InputError
from topomap.registry import Registry
from topomap.types import FeatureSet, Sequence

Matrix: TypeAlias = np.ndarray | sp.csr_matrix


@dataclass(frozen=True)
class FrameData:
    """What a signature may read about N frames.

    Attributes
    ----------
    sequence : Sequence
        Images, masks, depth on demand.
    features : FeatureSet or None
        Local features of the frames, when the caller has them (else signatures that need
        them extract them with their own detector settings).
    cache : dict
        Per-call scratch space shared by signatures on the same frames (e.g. masks read
        once for two semantic signatures). Not part of the result.

    Examples
    --------
    >>> from pathlib import Path
    >>> data = FrameData(Sequence(("f0",), (Path("f0.png"),), np.zeros(1)))
    >>> len(data)
    1
    >>> data.require("masks", who="bosw")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: signature 'bosw' needs semantic masks (a masks/ folder ...)
    """

    sequence: Sequence
    features: FeatureSet | None = None
    cache: dict[Hashable, Any] = field(default_factory=dict, compare=False, repr=False)

    def __len__(self) -> int:
        return len(self.sequence)

    def require(self, *needs: str, who: str) -> None:
        """Raise a clear error when the sequence lacks ``masks`` or ``depth``."""
        seq = self.sequence
        if "masks" in needs and seq.mask_paths is None:
            raise InputError(
                seq.source or None,
                f"signature {who!r} needs semantic masks (a masks/ folder beside the images)",
            )
        if "depth" in needs and seq.depth_paths is None:
            raise InputError(
                seq.source or None,
                f"signature {who!r} needs depth maps (a depth/ folder beside the images)",
            )


@runtime_checkable
class Signature(Protocol):
    """A place-recognition signature (node descriptor).

    ``fit`` learns from database frames and returns self; ``transform`` gives an (N, W)
    dense or CSR matrix; ``similarity(a, b)`` gives the (Na, Nb) float matrix of scores,
    higher = more similar (rows = ``a``). ``to_arrays``/``from_arrays`` store the fitted
    state as plain arrays (no pickle) so maps can carry it.

    Examples
    --------
    >>> isinstance(create_signature("hog"), Signature)
    True
    >>> sorted(create_signature("bosw").needs)
    ['features', 'masks']
    """

    name: ClassVar[str]
    needs: ClassVar[frozenset[str]]  # subset of {"features", "masks", "depth"}

    def fit(self, data: FrameData) -> Signature: ...

    def transform(self, data: FrameData) -> Matrix: ...

    def similarity(self, a: Matrix, b: Matrix) -> np.ndarray: ...

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]: ...


# name -> Signature class (or factory taking its parameters); built-ins: topomap.plugins
SIGNATURES: Registry[Callable[..., Signature]] = Registry("signatures")


def l2_normalise_rows(m: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm; zero rows stay zero (no NaN).

    Examples
    --------
    >>> l2_normalise_rows(np.array([[3.0, 4.0], [0.0, 0.0]]))
    array([[0.6, 0.8],
           [0. , 0. ]], dtype=float32)
    """
    m = np.asarray(m, dtype=np.float32)
    n = np.linalg.norm(m, axis=1, keepdims=True)
    return np.divide(m, n, out=np.zeros_like(m), where=n > 0)


def cosine_similarity(a: Matrix, b: Matrix) -> np.ndarray:
    """(Na, Nb) cosine similarity of rows (rows need not be normalised; zero rows give 0).

    Examples
    --------
    >>> a = np.array([[1.0, 0.0], [1.0, 1.0]])
    >>> cosine_similarity(a, 3 * a).round(3)
    array([[1.   , 0.707],
           [0.707, 1.   ]], dtype=float32)
    >>> cosine_similarity(sp.csr_matrix(a), np.zeros((1, 2))).tolist()  # sparse rows work too
    [[0.0], [0.0]]
    """

    def norm(m: Matrix) -> Matrix:
        if not isinstance(m, np.ndarray) and sp.issparse(m):
            n = np.sqrt(np.asarray(m.multiply(m).sum(axis=1)).ravel())
            inv = np.divide(1.0, n, out=np.zeros_like(n), where=n > 0)
            return sp.diags(inv) @ m
        return l2_normalise_rows(m)

    out = norm(a) @ norm(b).T
    if sp.issparse(out):
        out = out.toarray()
    return np.asarray(out, dtype=np.float32)


def create_signature(name: str, **params: Any) -> Signature:
    """Instantiate the registered signature ``name`` with ``params``.

    Examples
    --------
    >>> sig = create_signature("thumbnail", width=32, height=16)
    >>> sig.name, sig.width, sig.height
    ('thumbnail', 32, 16)
    """
    return SIGNATURES.get(name)(**params)
