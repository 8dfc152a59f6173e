"""Place-recognition signatures: one protocol, one registry (:data:`SIGNATURES`).

Built-in signatures (METHODS.md §10): ``tfidf-bow``, ``semantic-pruned-bow``, ``bosw``,
``bosvw``, ``bosvw-star``, ``vsa-scene``, ``thumbnail``, ``colour-thumbnail``, ``hog``,
``colour-histogram`` (the default for the map's communities), and the
combinators ``fusion``, ``rerank`` and the ``holistic`` preset, registered in
:func:`topomap.plugins.register_builtins` (with the ``dense-sift`` feature detector of
:mod:`topomap.signatures.dense`).
"""

from topomap.signatures.base import (
    SIGNATURES,
    FrameData,
    Signature,
    cosine_similarity,
    create_signature,
    l2_normalise_rows,
)
from topomap.signatures.state import (
    signature_from_arrays,
    signature_to_arrays,
    transform_database,
    transform_frames,
)

__all__ = [
    "SIGNATURES",
    "FrameData",
    "Signature",
    "cosine_similarity",
    "create_signature",
    "l2_normalise_rows",
    "signature_from_arrays",
    "signature_to_arrays",
    "transform_database",
    "transform_frames",
]
