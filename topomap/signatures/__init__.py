"""Place-recognition signatures: one protocol, one registry (:data:`SIGNATURES`)."""

from topomap.signatures import thumbnail as _thumbnail  # noqa: F401  (registers)
from topomap.signatures.base import (
    SIGNATURES,
    FrameData,
    Signature,
    cosine_similarity,
    create_signature,
    l2_normalise_rows,
)

__all__ = [
    "SIGNATURES",
    "FrameData",
    "Signature",
    "cosine_similarity",
    "create_signature",
    "l2_normalise_rows",
]
