"""Localization results as the viewer shows them: one row per query frame."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from topomap.errors import InputError
from topomap.io.tables import read_csv_rows

# Accepted header names per column, so the viewer reads what the localizer writes today and
# what a user types by hand (first match wins).
_COLUMNS = {
    "name": ("name", "frame", "query", "image"),
    "predicted": ("predicted", "predicted_region", "region", "pred"),
    "confidence": ("confidence", "score", "conf"),
    "true": ("true", "true_region", "truth", "gt", "gt_region"),
    "timestamp": ("timestamp", "time", "t"),
}


class _FrameResult(Protocol):
    """What a track reads of a per-frame result (:class:`topomap.localize.Localization`)."""

    @property
    def region(self) -> int: ...
    @property
    def confidence(self) -> float: ...


@dataclass(frozen=True)
class LocalizationTrack:
    """Per-query-frame localization results.

    Attributes
    ----------
    names : tuple of str, length Q
        Query frame names, in the order they were localized.
    predicted : (Q,) int64
        Predicted region id (-1: no answer).
    confidence : (Q,) float64
        Confidence of the prediction (any scale; plotted as it is).
    true : (Q,) int64 or None
        Ground-truth region (-1: unknown), when known.
    timestamps : (Q,) float64 or None
        Seconds; the viewer uses them as a second timeline.

    Examples
    --------
    >>> t = LocalizationTrack(("q0", "q1"), np.array([0, 2]), np.array([0.9, 0.4]))
    >>> len(t), t.accuracy()
    (2, None)
    """

    names: tuple[str, ...]
    predicted: np.ndarray
    confidence: np.ndarray
    true: np.ndarray | None = None
    timestamps: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.names)
        object.__setattr__(self, "predicted", np.asarray(self.predicted, dtype=np.int64))
        object.__setattr__(self, "confidence", np.asarray(self.confidence, dtype=np.float64))
        if self.true is not None:
            object.__setattr__(self, "true", np.asarray(self.true, dtype=np.int64))
        if self.timestamps is not None:
            object.__setattr__(self, "timestamps", np.asarray(self.timestamps, dtype=np.float64))
        for what in ("predicted", "confidence", "true", "timestamps"):
            value = getattr(self, what)
            if value is not None and value.shape != (n,):
                raise InputError(None, f"localization {what} has shape {value.shape}, want ({n},)")

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_localizations(
        cls,
        names: Iterable[str],
        results: Iterable[_FrameResult],
        true: np.ndarray | None = None,
        timestamps: np.ndarray | None = None,
    ) -> LocalizationTrack:
        """From per-frame results with ``region`` and ``confidence`` attributes
        (:class:`topomap.localize.Localization`; region -1 = unknown).

        Examples
        --------
        >>> from types import SimpleNamespace as R
        >>> t = LocalizationTrack.from_localizations(["a"], [R(region=3, confidence=0.5)])
        >>> t.predicted.tolist(), t.confidence.tolist()
        ([3], [0.5])
        """
        results = list(results)
        return cls(
            names=tuple(names),
            predicted=np.array([r.region for r in results], dtype=np.int64),
            confidence=np.array([r.confidence for r in results], dtype=np.float64),
            true=true,
            timestamps=timestamps,
        )

    def accuracy(self) -> float | None:
        """Fraction of frames with a known true region that were predicted right."""
        if self.true is None or not np.any(self.true >= 0):
            return None
        known = self.true >= 0
        return float(np.mean(self.predicted[known] == self.true[known]))


def read_localization_csv(path: str | Path) -> LocalizationTrack:
    """Read a results table: a header row, then one row per query frame.

    Columns (by header name, any order, extra columns ignored): ``name`` (or ``frame``),
    ``predicted`` (or ``region``), ``confidence`` (or ``score``), optional ``true`` (or
    ``true_region``) and ``timestamp``. Empty or negative region cells mean "none".

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "loc.csv"
    >>> _ = p.write_text("name,predicted,confidence,true\\nq0,1,0.8,1\\nq1,2,0.3,\\n")
    >>> t = read_localization_csv(p)
    >>> t.predicted.tolist(), t.true.tolist(), t.accuracy()
    ([1, 2], [1, -1], 1.0)
    """
    path = Path(path)
    # names from non-UTF-8 file names are stored as their bytes: read them back so
    numbered = read_csv_rows(path, what="localization table", surrogates=True)
    if not numbered:
        raise InputError(path, "empty localization table")
    rows = [r for r, _ in numbered]
    lines = [k for _, k in numbered]
    header = [h.strip().lower() for h in rows[0]]
    where = {}
    for key, aliases in _COLUMNS.items():
        hit = next((header.index(a) for a in aliases if a in header), None)
        if hit is not None:
            where[key] = hit
    for key in ("name", "predicted", "confidence"):
        if key not in where:
            raise InputError(
                path,
                f"no '{key}' column (header: {', '.join(header)}; accepted: "
                f"{', '.join(_COLUMNS[key])})",
            )
    body = rows[1:]

    def column(key: str, kind: type) -> list:
        out: list[str | int | float] = []
        for k, row in enumerate(body):
            cell = row[where[key]].strip() if where[key] < len(row) else ""
            if kind is str:
                out.append(cell)
                continue
            if cell == "":
                out.append(-1 if kind is int else np.nan)
                continue
            try:
                out.append(kind(float(cell)) if kind is int else float(cell))
            except (ValueError, OverflowError):
                raise InputError(
                    path, f"line {lines[k + 1]}: {key} {cell!r} is not a number"
                ) from None
        return out

    return LocalizationTrack(
        names=tuple(column("name", str)),
        predicted=np.array(column("predicted", int), dtype=np.int64),
        confidence=np.array(column("confidence", float), dtype=np.float64),
        true=np.array(column("true", int), dtype=np.int64) if "true" in where else None,
        timestamps=(
            np.array(column("timestamp", float), dtype=np.float64) if "timestamp" in where else None
        ),
    )
