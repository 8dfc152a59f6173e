"""The field's retrieval metrics on :class:`~topomap.retrieval.Matches` (METHODS.md §11).

:func:`evaluate_retrieval` scores a ranking against ground truth given either as a frame
tolerance (each query's list of true database frames, as Corridor's ``ground_truth.csv``)
or as a radius around the query's position (Flores, TSVLoc):

* **Recall@K**: a query is correct when any of its top-K frames is a true match. Queries
  without any true match are excluded, and counted (``n_excluded``).
* **Precision–recall over the top-1 score** and its area, as VPR-Bench computes them
  (scikit-learn's ``precision_recall_curve`` on (top-1 correct, top-1 score), trapezoidal
  ``auc``; recall is relative to the number of correct top-1 matches), and **recall at
  100% precision**.
* **AR@1 within d metres** (Flores Eq. 2–3: top-1 closer than d, strict, over all queries
  with poses), and the distribution of query → top-1 distances.

:func:`plot_pr_curves` and :func:`plot_distance_distributions` draw PNG figures
(matplotlib, Agg, imported lazily).
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from topomap.errors import InputError
from topomap.retrieval import FLORES_RADIUS, Matches

# ------------------------------------------------------------------------------ ground truth


@dataclass(frozen=True)
class Judgement:
    """Which retrieved frames are true matches.

    Attributes
    ----------
    correct : (Nq, k) bool
    has_match : (Nq,) bool
        The query has at least one true match in the database (else it is excluded).
    """

    correct: np.ndarray
    has_match: np.ndarray


def judge_by_frames(matches: Matches, truth: Seq[Seq[int]] | Mapping[int, Seq[int]]) -> Judgement:
    """True matches from per-query lists of database frames (a frame tolerance).

    ``truth`` maps query index -> true database indices (a list indexed by query, or a dict;
    a query missing from a dict, or with an empty list, has no true match).

    Examples
    --------
    >>> m = Matches(("q0", "q1"), np.array([[3, 1], [0, 2]]), np.zeros((2, 2)),
    ...             np.full((2, 2), "x"), n_db=4)
    >>> j = judge_by_frames(m, {0: [1, 2], 1: []})
    >>> j.correct.tolist(), j.has_match.tolist()
    ([[False, True], [False, False]], [True, False])
    """
    nq = len(matches)
    if isinstance(truth, Mapping):
        sets = [frozenset(int(i) for i in truth.get(q, ())) for q in range(nq)]
    else:
        if len(truth) != nq:
            raise InputError(None, f"ground truth for {len(truth)} queries, matches for {nq}")
        sets = [frozenset(int(i) for i in t) for t in truth]
    for q, s in enumerate(sets):
        bad = [i for i in s if not 0 <= i < matches.n_db]
        if bad:
            raise InputError(
                None,
                f"query {q}: true database frame {bad[0]} is out of range "
                f"(the database has {matches.n_db} frames)",
            )
    correct = np.array(
        [[int(i) in sets[q] for i in matches.indices[q]] for q in range(nq)], dtype=bool
    ).reshape(matches.indices.shape)
    has = np.array([len(s) > 0 for s in sets], dtype=bool)
    return Judgement(correct, has)


def judge_by_distance(matches: Matches, radius: float) -> Judgement:
    """True matches: database frames within ``radius`` metres of the query (inclusive).

    Examples
    --------
    >>> m = Matches(("q0", "q1"), np.array([[0, 1], [1, 0]]), np.zeros((2, 2)),
    ...             np.full((2, 2), "x"), n_db=2, distances=np.array([[3.0, 0.5], [9.0, 8.0]]),
    ...             nearest_distances=np.array([0.5, 8.0]))
    >>> j = judge_by_distance(m, 1.0)
    >>> j.correct.tolist(), j.has_match.tolist()
    ([[False, True], [False, False]], [True, False])
    """
    if not np.isfinite(radius) or radius < 0:
        raise InputError(None, f"radius must be a non-negative number of metres, got {radius}")
    if matches.distances is None or matches.nearest_distances is None:
        raise InputError(
            None,
            "these matches carry no distances: the database or query sequence has no poses "
            "(use a frame ground-truth file instead)",
        )
    return Judgement(matches.distances <= radius, matches.nearest_distances <= radius)


# ----------------------------------------------------------------------------------- metrics


@dataclass(frozen=True)
class RetrievalReport:
    """Retrieval scores of one signature on one query set.

    Attributes
    ----------
    signature : str
    n_queries, n_evaluated, n_excluded : int
        Queries in all, scored, and left out for having no true match.
    recall_at : dict int -> float or None
        Recall@K over the scored queries (None: fewer than K frames were retrieved).
    auc_pr : float
        Area under the precision–recall curve of the top-1 score (VPR-Bench).
    recall_at_100_precision : float
    precision, recall, thresholds : ndarray
        The curve (scikit-learn order: recall decreasing, last point (recall 0, precision 1)).
    ar1_within : dict float -> float
        AR@1 within d metres over all queries with poses (Flores; empty without poses).
    top1_distances : (Nq,) float64 or None
        Query -> top-1 distances (all queries), when poses exist.
    ms_per_query : float or None

    Examples
    --------
    >>> m = Matches(("a", "b", "c"), np.array([[0, 1], [2, 1], [0, 2]]),
    ...             np.array([[0.9, 0.5], [0.8, 0.7], [0.3, 0.2]]), np.full((3, 2), "x"), n_db=3)
    >>> print(evaluate_retrieval(m, truth=[[0], [1], []], ks=(1, 2)).table())
    signature ?: 2 of 3 queries scored (1 without a true match excluded)
    R@1 0.500  R@2 1.000  AUC-PR 1.000  recall@100%precision 1.000
    """

    signature: str
    n_queries: int
    n_evaluated: int
    n_excluded: int
    recall_at: dict[int, float | None]
    auc_pr: float
    recall_at_100_precision: float
    precision: np.ndarray
    recall: np.ndarray
    thresholds: np.ndarray
    ar1_within: dict[float, float]
    top1_distances: np.ndarray | None = None
    ms_per_query: float | None = None

    def distance_summary(self) -> dict[str, float] | None:
        """Median, quartiles, mean and max of the query -> top-1 distances (metres)."""
        d = self.top1_distances
        if d is None or len(d) == 0:
            return None
        q1, med, q3 = np.percentile(d, [25, 50, 75])
        return {
            "median": float(med),
            "q1": float(q1),
            "q3": float(q3),
            "mean": float(d.mean()),
            "max": float(d.max()),
        }

    def to_dict(self, curves: bool = True) -> dict[str, Any]:
        """JSON-ready dict (``curves=False`` drops the PR curve arrays and distances)."""
        out: dict[str, Any] = {
            "signature": self.signature,
            "n_queries": self.n_queries,
            "n_evaluated": self.n_evaluated,
            "n_excluded": self.n_excluded,
            "recall_at": {str(k): v for k, v in self.recall_at.items()},
            "auc_pr": self.auc_pr,
            "recall_at_100_precision": self.recall_at_100_precision,
            "ar1_within": {f"{d:g}": v for d, v in self.ar1_within.items()},
            "distances": self.distance_summary(),
            "ms_per_query": self.ms_per_query,
        }
        if curves:
            out["pr_curve"] = {
                "precision": self.precision.tolist(),
                "recall": self.recall.tolist(),
                "thresholds": self.thresholds.tolist(),
            }
            if self.top1_distances is not None:
                out["top1_distances"] = self.top1_distances.tolist()
        return out

    def table(self) -> str:
        """A few plain-text lines for a terminal."""

        def pct(v: float | None) -> str:
            return "  n/a" if v is None else f"{v:.3f}"

        recalls = "  ".join(f"R@{k} {pct(v)}" for k, v in self.recall_at.items())
        lines = [
            f"signature {self.signature or '?'}: {self.n_evaluated} of {self.n_queries} queries "
            f"scored ({self.n_excluded} without a true match excluded)",
            f"{recalls}  AUC-PR {self.auc_pr:.3f}  "
            f"recall@100%precision {self.recall_at_100_precision:.3f}",
        ]
        if self.ar1_within:
            lines.append(
                "  ".join(f"AR@1 <{d:g} m {v:.3f}" for d, v in sorted(self.ar1_within.items()))
            )
        s = self.distance_summary()
        if s is not None:
            lines.append(
                f"top-1 distance: median {s['median']:.2f} m, quartiles {s['q1']:.2f}-"
                f"{s['q3']:.2f} m, mean {s['mean']:.2f} m, max {s['max']:.2f} m"
            )
        if self.ms_per_query is not None:
            lines.append(f"{self.ms_per_query:.2f} ms/query (encoding + matching)")
        return "\n".join(lines)


def precision_recall(
    correct: np.ndarray, scores: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """VPR-Bench's precision–recall of top-1 matches: (precision, recall, thresholds, auc).

    ``correct`` (n,) bool says whether each query's top-1 is a true match, ``scores`` (n,)
    its score. With no correct match at all the area is 0.

    Examples
    --------
    >>> p, r, t, a = precision_recall(np.array([1, 0, 1, 1], bool), np.array([4, 3, 2, 1.0]))
    >>> p.round(3).tolist(), r.round(3).tolist(), round(float(a), 4)
    ([0.75, 0.667, 0.5, 1.0, 1.0], [1.0, 0.667, 0.333, 0.333, 0.0], 0.7639)
    """
    from sklearn.metrics import auc, precision_recall_curve

    y = np.asarray(correct, dtype=bool)
    s = np.asarray(scores, dtype=np.float64)
    if y.sum() == 0:
        return np.array([1.0]), np.array([0.0]), np.zeros(0), 0.0
    precision, recall, thresholds = precision_recall_curve(y.astype(int), s)
    return precision, recall, thresholds, float(auc(recall, precision))


def recall_at_full_precision(precision: np.ndarray, recall: np.ndarray) -> float:
    """Largest recall whose precision is 1 (0 when the best-scored match is wrong).

    Examples
    --------
    >>> recall_at_full_precision(np.array([0.75, 0.667, 0.5, 1.0, 1.0]),
    ...                          np.array([1.0, 0.667, 0.333, 0.333, 0.0]))
    0.333
    """
    p, r = np.asarray(precision)[:-1], np.asarray(recall)[:-1]  # drop the (0, 1) end point
    full = p >= 1.0
    return float(r[full].max()) if full.any() else 0.0


def evaluate_retrieval(
    matches: Matches,
    *,
    truth: Seq[Seq[int]] | Mapping[int, Seq[int]] | None = None,
    radius: float | None = None,
    ks: Seq[int] = (1, 5, 10),
    within: Seq[float] | None = None,
) -> RetrievalReport:
    """Score ``matches`` against frame ground truth (``truth``) or a pose radius (``radius``).

    Parameters
    ----------
    matches : Matches
    truth : per-query true database indices, or None
    radius : float or None
        Metres: database frames this close to the query are true matches.
    ks : ints
        The K of Recall@K.
    within : floats or None
        Distances of AR@1 (default: Flores' 20 m, and ``radius``); needs poses.

    Examples
    --------
    >>> m = Matches(("a", "b", "c"), np.array([[0, 1], [2, 1], [0, 2]]),
    ...             np.array([[0.9, 0.5], [0.8, 0.7], [0.3, 0.2]]), np.full((3, 2), "x"), n_db=3)
    >>> r = evaluate_retrieval(m, truth=[[0], [1], []], ks=(1, 2))
    >>> r.recall_at, r.n_excluded, round(r.auc_pr, 3)
    ({1: 0.5, 2: 1.0}, 1, 1.0)
    """
    if (truth is None) == (radius is None):
        raise InputError(None, "give exactly one ground truth: frame lists or a radius in metres")
    judged = judge_by_distance(matches, radius) if radius is not None else None
    if judged is None:
        assert truth is not None
        judged = judge_by_frames(matches, truth)
    keep = judged.has_match
    n_eval = int(keep.sum())
    if n_eval == 0:
        raise InputError(None, "no query has a true match in the database: nothing to score")
    correct = judged.correct[keep]
    recall_at: dict[int, float | None] = {}
    for k in ks:
        if k < 1:
            raise InputError(None, f"Recall@K needs K >= 1, got {k}")
        recall_at[int(k)] = None if k > matches.k else float(correct[:, :k].any(axis=1).mean())
    precision, recall, thresholds, area = precision_recall(correct[:, 0], matches.scores[keep, 0])

    ar1: dict[float, float] = {}
    top1 = None
    if matches.distances is not None:
        top1 = np.asarray(matches.distances[:, 0], dtype=np.float64)
        dists = (
            sorted({FLORES_RADIUS, *([radius] if radius is not None else [])})
            if within is None
            else sorted({float(d) for d in within})
        )
        ar1 = {float(d): float((top1 < d).mean()) for d in dists}
    elif within:
        raise InputError(None, "AR@1 within a distance needs poses (these matches have none)")
    return RetrievalReport(
        signature=matches.signature,
        n_queries=len(matches),
        n_evaluated=n_eval,
        n_excluded=len(matches) - n_eval,
        recall_at=recall_at,
        auc_pr=area,
        recall_at_100_precision=recall_at_full_precision(precision, recall),
        precision=precision,
        recall=recall,
        thresholds=thresholds,
        ar1_within=ar1,
        top1_distances=top1,
        ms_per_query=matches.ms_per_query,
    )


# ------------------------------------------------------------------------------------- plots


def plot_pr_curves(
    reports: Mapping[str, RetrievalReport], path: str | Path, *, title: str = ""
) -> Path:
    """PNG of the precision–recall curves of several signatures (legend: AUC-PR).

    Examples
    --------
    >>> import tempfile, cv2
    >>> m = Matches(("a", "b", "c"), np.array([[0, 1], [2, 1], [0, 2]]),
    ...             np.array([[0.9, 0.5], [0.8, 0.7], [0.3, 0.2]]), np.full((3, 2), "x"), n_db=3)
    >>> report = evaluate_retrieval(m, truth=[[0], [1], []], ks=(1, 2))
    >>> p = plot_pr_curves({"demo": report}, Path(tempfile.mkdtemp()) / "pr.png")
    >>> p.name, cv2.imread(str(p)).shape  # 5.5 x 4.5 inches at 120 dpi
    ('pr.png', (540, 660, 3))
    """
    # a bare Figure: no pyplot state, no backend switch (notebooks keep their inline backend)
    from matplotlib.figure import Figure

    if not reports:
        raise InputError(None, "no reports to plot")
    fig = Figure(figsize=(5.5, 4.5), dpi=120)
    ax = fig.subplots()
    for name, rep in reports.items():
        ax.plot(rep.recall, rep.precision, label=f"{name} (AUC {rep.auc_pr:.3f})")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.02))
    ax.set_title(title or "precision-recall of the top-1 match")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize="small")
    fig.tight_layout()
    from topomap.io.outputs import save_figure

    return save_figure(fig, path)


def plot_distance_distributions(
    distances: Mapping[str, np.ndarray | RetrievalReport],
    path: str | Path,
    *,
    kind: str = "violin",
    title: str = "",
) -> Path:
    """PNG of the query -> top-1 distance distribution per signature (violin + box, or box).

    Flores Fig. 10 shows the same as rain-cloud plots: density and quartiles per signature.

    Examples
    --------
    >>> import tempfile, cv2
    >>> d = {"a": np.array([0.5, 1.0, 3.0]), "b": np.array([2.0, 4.0, 9.0])}
    >>> p = plot_distance_distributions(d, Path(tempfile.mkdtemp()) / "distances.png")
    >>> p.name, cv2.imread(str(p)).shape  # 1.2 inches per signature + 2, at 120 dpi
    ('distances.png', (540, 528, 3))
    """
    from matplotlib.figure import Figure

    if kind not in ("violin", "box"):
        raise InputError(None, f"kind must be 'violin' or 'box', got {kind!r}")
    names, data = [], []
    for name, d in distances.items():
        values = d.top1_distances if isinstance(d, RetrievalReport) else d
        if values is None or len(values) == 0:
            raise InputError(None, f"{name}: no query -> retrieved distances (no poses)")
        names.append(name)
        data.append(np.asarray(values, np.float64))
    if not data:
        raise InputError(None, "no distances to plot")
    fig = Figure(figsize=(max(4.0, 1.2 * len(data) + 2), 4.5), dpi=120)
    ax = fig.subplots()
    pos = np.arange(1, len(data) + 1)
    if kind == "violin":
        ax.violinplot(data, positions=pos, showextrema=False)
    ax.boxplot(data, positions=pos, widths=0.15 if kind == "violin" else 0.5, showfliers=False)
    ax.set_xticks(pos, names, rotation=20, ha="right")
    ax.set_ylabel("query to top-1 distance (m)")
    ax.set_title(title or "distance to the retrieved frame")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    from topomap.io.outputs import save_figure

    return save_figure(fig, path)
