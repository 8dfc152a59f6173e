"""Localization results as CSV: one row per query frame.

Columns: ``name,region,confidence,runner_up,runner_up_confidence,n_votes,unknown,place``;
``place`` is the map region's place label (majority of its frames) when the map carries
labels, else empty. :func:`topomap.viz.tracks.read_localization_csv` reads the same file.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.outputs import write_output
from topomap.io.tables import read_csv_rows

COLUMNS = (
    "name",
    "region",
    "confidence",
    "runner_up",
    "runner_up_confidence",
    "n_votes",
    "unknown",
    "place",
)


@dataclass(frozen=True)
class LocalizationTable:
    """Localization results read back from CSV (arrays of length Q)."""

    names: tuple[str, ...]
    region: np.ndarray  # (Q,) int64, -1 = unknown
    confidence: np.ndarray  # (Q,) float64
    runner_up: np.ndarray  # (Q,) int64
    unknown: np.ndarray  # (Q,) bool
    place: tuple[str, ...]  # "" where the map had no labels or the frame is unknown


def write_localization_csv(
    path: str | Path,
    names: Sequence[str],
    results: Sequence,
    region_places: dict[int, str] | None = None,
) -> Path:
    """Write ``results`` (:class:`topomap.localize.Localization`) by
    :func:`topomap.io.outputs.write_output` (atomically; ``-`` is standard output)."""
    if len(names) != len(results):
        raise InputError(path, f"{len(results)} results for {len(names)} frame names")
    places = region_places or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for name, r in zip(names, results, strict=True):
        w.writerow(
            [
                name,
                r.region,
                f"{r.confidence:.6f}",
                r.runner_up,
                f"{r.runner_up_confidence:.6f}",
                r.n_votes,
                int(r.unknown),
                places.get(int(r.region), ""),
            ]
        )
    write_output(path, buf.getvalue())
    return Path(path)


def read_localization_csv(path: str | Path) -> LocalizationTable:
    """Read a file written by :func:`write_localization_csv`, checking every row."""
    path = Path(path)
    # names from non-UTF-8 file names were written as their bytes: read them back so
    rows = read_csv_rows(path, what="results file", surrogates=True)
    if not rows or tuple(rows[0][0][: len(COLUMNS)]) != COLUMNS:
        raise InputError(path, f"not a localization results file (header must be {COLUMNS})")
    names, region, conf, runner, unknown, place = [], [], [], [], [], []
    for row, k in rows[1:]:
        if len(row) < len(COLUMNS):
            raise InputError(path, f"line {k}: {len(row)} columns, expected {len(COLUMNS)}")
        try:
            names.append(row[0])
            region.append(int(row[1]))
            conf.append(float(row[2]))
            runner.append(int(row[3]))
            unknown.append(bool(int(row[6])))
            place.append(row[7])
        except (ValueError, OverflowError) as exc:
            raise InputError(path, f"line {k}: {exc}") from None
    if not names:
        raise InputError(path, "no result rows")
    return LocalizationTable(
        names=tuple(names),
        region=np.array(region, dtype=np.int64),
        confidence=np.array(conf, dtype=np.float64),
        runner_up=np.array(runner, dtype=np.int64),
        unknown=np.array(unknown, dtype=bool),
        place=tuple(place),
    )
