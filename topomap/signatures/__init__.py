"""Place-recognition signatures: one protocol, one registry (:data:`SIGNATURES`).

Built-in signatures (METHODS.md §10): ``tfidf-bow``, ``semantic-pruned-bow``, ``bosw``,
``bosvw``, ``bosvw-star``, ``vsa-scene``, ``thumbnail``, ``colour-thumbnail``, ``hog``,
``colour-histogram`` (the default for the map's communities), and the
combinators ``fusion``, ``rerank`` and the ``holistic`` preset. Importing the package also
registers the ``dense-sift`` feature detector (:mod:`topomap.signatures.dense`).
"""

from topomap.signatures import bow as _bow  # noqa: F401  (registers)
from topomap.signatures import colour as _colour  # noqa: F401  (registers)
from topomap.signatures import combinators as _combinators  # noqa: F401  (registers)
from topomap.signatures import dense as _dense  # noqa: F401  (registers the dense-sift detector)
from topomap.signatures import holistic as _holistic  # noqa: F401  (registers)
from topomap.signatures import semantic as _semantic  # noqa: F401  (registers)
from topomap.signatures import thumbnail as _thumbnail  # noqa: F401  (registers)
from topomap.signatures import vsa as _vsa  # noqa: F401  (registers)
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
]
