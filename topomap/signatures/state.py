"""Storing any signature as plain arrays, and encoding database frames.

Two conventions on top of the :class:`~topomap.signatures.base.Signature` protocol:

* :func:`signature_to_arrays` / :func:`signature_from_arrays` store a fitted signature with
  its registered name, so a map (or a combinator) can restore it without knowing its class.
* Some signatures treat database frames differently from queries (semantic pruning drops
  database features only, METHODS.md §10b). They define ``transform_database(data)``;
  :func:`transform_database` calls it when present and ``transform`` otherwise. Retrieval and
  map building encode their database (map) frames through it.
* A signature whose row for a frame depends only on that frame (its image, mask, depth or
  features) and on the fitted state says so with the class attribute ``frame_local = True``;
  :func:`transform_frames` may then encode chunks of frames on the workers of a distributed
  engine (the workers read the images themselves) and stack the rows in frame order.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import scipy.sparse as sp

from topomap.engine import Engine
from topomap.errors import InputError
from topomap.signatures.base import SIGNATURES, FrameData, Matrix, Signature

#: Frames per task of :func:`transform_frames`.
FRAME_CHUNK = 128


def transform_database(signature: Signature, data: FrameData) -> Matrix:
    """Encode database frames (``transform_database`` when the signature has one).

    Examples
    --------
    Semantic pruning drops database features only, so the two encodings differ:

    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> from topomap.signatures import create_signature
    >>> sig = create_signature("semantic-pruned-bow", n_features=100, levels=2).fit(data)
    >>> (transform_database(sig, data) != sig.transform(data)).nnz > 0
    True
    """
    fn = getattr(signature, "transform_database", None)
    return fn(data) if callable(fn) else signature.transform(data)


def transform_frames(
    signature: Signature,
    data: FrameData,
    engine: Engine | None = None,
    *,
    chunk: int = FRAME_CHUNK,
    database: bool = True,
) -> Matrix:
    """:func:`transform_database`, on chunks of ``chunk`` frames on a distributed ``engine``.

    Only for signatures with ``frame_local = True`` (module docstring) and sequences of image
    files; anything else, and any ``engine`` that is None or local, encodes the frames here
    in one call. A chunk carries its frames' paths (and features, when the signature needs
    them), never decoded images. The rows are the same either way. ``database=False``
    encodes query frames (``signature.transform``) instead of database frames.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> from topomap.signatures import create_signature
    >>> from topomap.engine import LocalEngine
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = create_signature("thumbnail", width=16, height=8)
    >>> transform_frames(sig, data, LocalEngine()).shape
    (6, 128)
    """
    seq = data.sequence
    if (
        engine is None
        or not engine.distributed
        or not getattr(signature, "frame_local", False)
        or seq.video_path is not None
        or len(data) <= chunk
    ):
        return transform_database(signature, data) if database else signature.transform(data)
    worker_copy = copy.copy(signature)
    if hasattr(worker_copy, "quiet"):
        worker_copy.quiet = True  # no progress bars on the workers
    with_features = "features" in signature.needs and data.features is not None
    seq = seq.absolute()  # workers may run in another folder
    parts = []
    for s in range(0, len(data), chunk):
        index = np.arange(s, min(s + chunk, len(data)))
        features = data.features.subset(index) if with_features and data.features else None
        parts.append(FrameData(seq.subset(index), features))
    rows = engine.map(
        _transform_task, parts, shared={"signature": worker_copy, "database": database}
    )
    if all(sp.issparse(r) for r in rows):
        return sp.csr_matrix(sp.vstack(rows, format="csr"))
    return np.concatenate([np.asarray(r) for r in rows])


def _transform_task(data: FrameData, signature: Signature, database: bool = True) -> Matrix:
    """One chunk of :func:`transform_frames` (a task of a distributed build)."""
    return transform_database(signature, data) if database else signature.transform(data)


def signature_to_arrays(signature: Signature) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """``(meta, arrays)`` of ``signature`` with its registered name in ``meta["signature"]``.

    Examples
    --------
    >>> from topomap.signatures import create_signature
    >>> meta, arrays = signature_to_arrays(create_signature("thumbnail", width=32))
    >>> meta["signature"], meta["width"]
    ('thumbnail', 32)
    """
    meta, arrays = signature.to_arrays()
    return {**meta, "signature": signature.name}, dict(arrays)


def signature_from_arrays(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Signature:
    """Rebuild a signature stored by :func:`signature_to_arrays`.

    Examples
    --------
    >>> from topomap.signatures import create_signature
    >>> sig = signature_from_arrays(*signature_to_arrays(create_signature("thumbnail")))
    >>> sig.name, sig.width
    ('thumbnail', 64)
    """
    import topomap.signatures  # noqa: F401  (registers the built-in signatures)

    name = meta.get("signature")
    if not isinstance(name, str):
        raise InputError(None, "stored signature state has no 'signature' name")
    factory = SIGNATURES.get(name)
    loader = getattr(factory, "from_arrays", None)
    if not callable(loader):
        raise InputError(None, f"signature {name!r} cannot be restored (no from_arrays)")
    rest = {k: v for k, v in meta.items() if k != "signature"}
    return loader(rest, arrays)


def nest(prefix: str, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """Prefix a component's arrays (``prefix/name``) so two components never collide.

    Examples
    --------
    >>> meta, arrays = nest("a", {"k": 3}, {"words": np.zeros(2)})
    >>> meta, sorted(arrays)
    ({'k': 3}, ['a/words'])
    """
    return meta, {f"{prefix}/{k}": v for k, v in arrays.items()}


def unnest(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays of component ``prefix`` with the prefix removed.

    Examples
    --------
    >>> sorted(unnest("a", {"a/words": np.zeros(2), "b/words": np.ones(2)}))
    ['words']
    """
    head = f"{prefix}/"
    return {k[len(head) :]: v for k, v in arrays.items() if k.startswith(head)}
