"""Every built-in plugin, registered in one place.

:func:`register_builtins` runs once, on the first lookup of any registry
(:class:`topomap.registry.Registry`). A new built-in is one new module plus one line here:

- a sequence reader: a module under ``topomap/io/formats/`` defining a
  :class:`~topomap.io.formats.common.SequenceReader`, an entry of
  :data:`topomap.io.sequences.READERS`;
- a feature detector: a factory ``(n_features=...) -> Detector`` in :data:`DETECTORS`;
- a signature: a class following :class:`topomap.signatures.Signature` in :data:`SIGNATURES`;
- a community backend: a function ``(graph, *, resolution, seed) -> levels`` in
  :data:`BACKENDS`.

Third-party packages register the same entries through entry points (``topomap.readers``,
``topomap.detectors``, ``topomap.signatures``, ``topomap.community_backends``).

Examples
--------
>>> from topomap.features import DETECTORS
>>> {"orb", "sift", "dense-sift"} <= set(DETECTORS.names())
True
"""

from __future__ import annotations

import cv2

__all__ = ["register_builtins"]


def register_builtins() -> None:
    """Register the built-in readers, detectors, signatures and community backends."""
    from topomap import communities, features
    from topomap.io.formats import (
        cold,
        csv_poses,
        euroc,
        folder,
        kitti,
        rosbag,
        topomap_folder,
        tum,
        video,
    )
    from topomap.io.sequences import READERS
    from topomap.signatures import (
        bow,
        colour,
        combinators,
        dense,
        holistic,
        semantic,
        thumbnail,
        vsa,
    )
    from topomap.signatures.base import SIGNATURES

    READERS.add("topomap", topomap_folder.READER)
    READERS.add("folder", folder.READER)
    READERS.add("cold", cold.READER)
    READERS.add("cold-list", cold.LIST_READER)
    READERS.add("tum", tum.READER)
    READERS.add("kitti", kitti.READER)
    READERS.add("csv", csv_poses.READER)
    READERS.add("video", video.READER)
    READERS.add("rosbag", rosbag.READER)
    READERS.add("euroc", euroc.READER)

    detectors = features.DETECTORS
    detectors.add("orb", features.orb)
    detectors.add("sift", features.sift)
    if hasattr(cv2, "AKAZE_create"):  # in every OpenCV build this project supports
        detectors.add("akaze", features.akaze)
    detectors.add("dense-sift", dense.dense_sift)

    SIGNATURES.add("tfidf-bow", bow.TfidfBowSignature)
    SIGNATURES.add("semantic-pruned-bow", bow.SemanticPrunedBowSignature)
    SIGNATURES.add("bosw", semantic.BoswSignature)
    SIGNATURES.add("bosvw", semantic.BosvwSignature)
    SIGNATURES.add("bosvw-star", semantic.BosvwStarSignature)
    SIGNATURES.add("vsa-scene", vsa.VsaSceneSignature)
    SIGNATURES.add("thumbnail", thumbnail.ThumbnailSignature)
    SIGNATURES.add("colour-thumbnail", holistic.ColourThumbnailSignature)
    SIGNATURES.add("hog", holistic.HogSignature)
    SIGNATURES.add("colour-histogram", colour.ColourHistogramSignature)
    SIGNATURES.add("fusion", combinators.FusionSignature)
    SIGNATURES.add("holistic", combinators.HolisticSignature)
    SIGNATURES.add("rerank", combinators.RerankSignature)

    backends = communities.BACKENDS
    backends.add("leiden", communities.igraph_leiden)
    backends.add("igraph", communities.igraph_multilevel)
    backends.add("dense", communities.dense_louvain)
    backends.add("python-louvain", communities.python_louvain)
    backends.add("networkx", communities.networkx_louvain)
