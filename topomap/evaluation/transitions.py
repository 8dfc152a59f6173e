"""Scores of transition detection and place classification (METHODS.md §10g).

Per frame, as the landmark paper's Table II: :func:`detection_table` counts detected frames
against true transition frames; :func:`confusion_matrix` scores a place classifier (Table I).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from topomap.errors import InputError

__all__ = ["ConfusionMatrix", "DetectionTable", "confusion_matrix", "detection_table"]


@dataclass(frozen=True)
class DetectionTable:
    """Per-frame transition detection counts (the paper's Table II).

    Examples
    --------
    >>> t = detection_table(np.array([1, 1, 0, 0], bool), np.array([1, 0, 0, 1], bool))
    >>> (t.tp, t.fp, t.tn, t.fn), round(t.precision, 2)
    ((1, 1, 1, 1), 0.5)
    """

    tp: int
    fp: int
    tn: int
    fn: int

    @property
    def total(self) -> int:
        return self.tp + self.fp + self.tn + self.fn

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    def rates(self) -> dict[str, float]:
        """TP%, FP%, TN%, FN% of all frames, as the paper reports them."""
        n = max(1, self.total)
        return {k: 100.0 * getattr(self, k) / n for k in ("tp", "fp", "tn", "fn")}

    def table(self, name: str = "test") -> str:
        """One header line and one row: TP% FP% TN% FN% and the frame count."""
        r = self.rates()
        w = max(4, len(name))
        return (
            f"{'test':<{w}}  {'TP%':>5}  {'FP%':>5}  {'TN%':>5}  {'FN%':>5}  {'frames':>6}\n"
            f"{name:<{w}}  {r['tp']:>5.1f}  {r['fp']:>5.1f}  {r['tn']:>5.1f}  {r['fn']:>5.1f}"
            f"  {self.total:>6}"
        )


def detection_table(predicted: np.ndarray, truth: np.ndarray) -> DetectionTable:
    """Count frames: predicted transition vs true transition, both (N,) bool.

    Examples
    --------
    >>> t = detection_table(np.array([1, 1, 0, 0, 0], bool), np.array([1, 0, 0, 0, 1], bool))
    >>> print(t.table("demo"))
    test    TP%    FP%    TN%    FN%  frames
    demo   20.0   20.0   40.0   20.0       5
    """
    p = np.asarray(predicted, dtype=bool)
    t = np.asarray(truth, dtype=bool)
    if p.shape != t.shape or p.ndim != 1:
        raise InputError(None, f"{p.size} predictions for {t.size} ground-truth frames")
    tp, fp = int(np.sum(p & t)), int(np.sum(p & ~t))
    return DetectionTable(tp=tp, fp=fp, tn=int(np.sum(~p & ~t)), fn=int(np.sum(~p & t)))


@dataclass(frozen=True)
class ConfusionMatrix:
    """Place classification counts: ``counts[i, j]`` frames of ``labels[i]`` got ``labels[j]``.

    Examples
    --------
    >>> c = confusion_matrix(["a", "a", "b"], ["a", "b", "b"])
    >>> c.counts.tolist(), round(c.accuracy, 3)
    ([[1, 1], [0, 1]], 0.667)
    """

    labels: tuple[str, ...]
    counts: np.ndarray

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    @property
    def accuracy(self) -> float:
        return float(np.trace(self.counts) / self.n) if self.n else 0.0

    def normalised(self) -> np.ndarray:
        """(P, P) float64 rows summing to 1 (the paper's Table I); empty rows stay 0."""
        rows = self.counts.sum(axis=1, keepdims=True).astype(np.float64)
        return np.divide(self.counts, rows, out=np.zeros(self.counts.shape), where=rows > 0)

    def table(self) -> str:
        """Row-normalised matrix, true place per row, then accuracy and frame count."""
        w = max(5, *(len(x) for x in self.labels))
        lines = [" " * w + "".join(f"  {x:>{w}}" for x in self.labels)]
        for name, row in zip(self.labels, self.normalised(), strict=True):
            lines.append(f"{name:<{w}}" + "".join(f"  {v:>{w}.4f}" for v in row))
        lines.append(f"accuracy {self.accuracy:.4f} over {self.n} frames")
        return "\n".join(lines)


def confusion_matrix(
    truth: Sequence[str] | np.ndarray,
    predicted: Sequence[str] | np.ndarray,
    labels: Sequence[str] | None = None,
) -> ConfusionMatrix:
    """Confusion matrix of predicted vs true labels (labels sorted unless given).

    Examples
    --------
    >>> c = confusion_matrix(["a", "a", "b", "c"], ["a", "b", "b", "b"])
    >>> print(c.table())
               a      b      c
    a      0.5000  0.5000  0.0000
    b      0.0000  1.0000  0.0000
    c      0.0000  1.0000  0.0000
    accuracy 0.5000 over 4 frames
    """
    t = np.asarray(truth, dtype=str)
    p = np.asarray(predicted, dtype=str)
    if t.shape != p.shape:
        raise InputError(None, f"{p.size} predictions for {t.size} true labels")
    seen = sorted(set(t.tolist()) | set(p.tolist()))
    names = tuple(labels) if labels is not None else tuple(seen)
    index = {x: i for i, x in enumerate(names)}
    counts = np.zeros((len(names), len(names)), dtype=np.int64)
    if t.size:
        np.add.at(counts, ([index[x] for x in t.tolist()], [index[x] for x in p.tolist()]), 1)
    return ConfusionMatrix(names, counts)
