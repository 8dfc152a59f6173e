"""Sequence matching: DTW / IV-DTW, transition (landmark) detection, SeqSLAM search.

One pipeline stage in four small modules (METHODS.md §10g-h):

``distances``    histogram intersection, the paper's exp(-k sim^2) difference, signature -> D
``warping``      DTW by anti-diagonals; incremental IV-DTW over a B = 80 frame buffer
``transitions``  transition templates from labels, online detection, TP/FP/TN/FN,
                 nearest-neighbour place classification with / without pruning (VTM vs VTBL)
``search``       SeqSLAM contrast enhancement and trajectory search over a (db, Q) matrix
``synthetic``    a toy world of bag-of-words histograms (doorways, lighting) for tests

Matrices follow METHODS.md §11: rows = database (stored, template) frames, columns = queries.

Examples
--------
>>> import numpy as np
>>> from topomap.sequence import seqslam
>>> d = np.ones((20, 10), dtype=np.float32)
>>> d[np.arange(5, 15), np.arange(10)] = 0.0  # the queries replay database frames 5..14
>>> seqslam(d, ds=4, enhance_window=None).best_db.tolist()
[5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
"""

from topomap.evaluation.transitions import (
    ConfusionMatrix,
    DetectionTable,
    confusion_matrix,
    detection_table,
)
from topomap.sequence.distances import (
    histogram_intersection,
    intersection_difference,
    signature_difference,
    similarity_to_difference,
)
from topomap.sequence.search import SequenceMatches, enhance_contrast, seqslam, sequence_retrieve
from topomap.sequence.transitions import (
    Detection,
    PruningComparison,
    TransitionCurve,
    TransitionTemplate,
    compare_pruning,
    detect_transitions,
    detected_mask,
    histogram_transitions,
    label_changes,
    nearest_neighbour_labels,
    relative_threshold,
    transition_curve,
    transition_mask,
    transition_templates,
)
from topomap.sequence.warping import IncrementalDTW, dtw, window_dtw

__all__ = [
    "ConfusionMatrix",
    "Detection",
    "DetectionTable",
    "IncrementalDTW",
    "PruningComparison",
    "SequenceMatches",
    "TransitionCurve",
    "TransitionTemplate",
    "compare_pruning",
    "confusion_matrix",
    "detect_transitions",
    "detected_mask",
    "detection_table",
    "dtw",
    "enhance_contrast",
    "histogram_intersection",
    "histogram_transitions",
    "intersection_difference",
    "label_changes",
    "nearest_neighbour_labels",
    "relative_threshold",
    "seqslam",
    "sequence_retrieve",
    "signature_difference",
    "similarity_to_difference",
    "transition_curve",
    "transition_mask",
    "transition_templates",
    "window_dtw",
]
