"""Retrieval files: the matches CSV and frame ground-truth files.

Matches CSV (written by ``topomap retrieve``), one row per query and rank::

    # topomap matches v1
    # signature: holistic
    # n_db: 111
    # ms_per_query: 1.52
    query_index,query_name,rank,db_index,db_name,score,distance,nearest_distance
    0,0000000,1,2,0000002,-0.4127,,

``distance`` (query to this database frame) and ``nearest_distance`` (query to its nearest
database frame) are metres, empty when a sequence has no poses. With them the file alone
answers "is a true match within r metres?" for any radius r, so ``evaluate-retrieval --poses``
needs no sequence.

Frame ground truth (VPR-Bench / Corridor ``ground_truth.csv``)::

    query_index,matching_ref_indices
    0,0 1 2

Space-separated database indices; an empty list means the query has no true match.
Every error names the file and the line.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.outputs import write_output
from topomap.retrieval import Matches

MATCHES_HEADER = (
    "query_index",
    "query_name",
    "rank",
    "db_index",
    "db_name",
    "score",
    "distance",
    "nearest_distance",
)
_MAGIC = "# topomap matches v1"


def _num(v: float | None) -> str:
    return "" if v is None or not math.isfinite(v) else repr(float(v))


def write_matches(path: str | Path, matches: Matches) -> Path:
    """Write ``matches`` as the matches CSV (see the module docstring); returns the path.

    Written whole by :func:`topomap.io.outputs.write_output`: atomically (an interrupted run
    leaves no half table), through a symbolic link, directly to a FIFO; ``-`` is standard
    output.

    Examples
    --------
    >>> import tempfile
    >>> m = Matches(("q",), np.array([[1, 0]]), np.array([[0.9, 0.1]], np.float32),
    ...             np.array([["b", "a"]]), n_db=2, signature="hog")
    >>> p = write_matches(Path(tempfile.mkdtemp()) / "m.csv", m)
    >>> read_matches(p).indices.tolist()
    [[1, 0]]
    """
    f = io.StringIO()
    f.write(f"{_MAGIC}\n# signature: {matches.signature}\n# n_db: {matches.n_db}\n")
    if matches.ms_per_query is not None:
        f.write(f"# ms_per_query: {matches.ms_per_query:.4f}\n")
    w = csv.writer(f, lineterminator="\n")
    w.writerow(MATCHES_HEADER)
    for q in range(len(matches)):
        near = None if matches.nearest_distances is None else matches.nearest_distances[q]
        for r in range(matches.k):
            dist = None if matches.distances is None else matches.distances[q, r]
            w.writerow(
                [
                    q,
                    matches.query_names[q],
                    r + 1,
                    int(matches.indices[q, r]),
                    matches.db_names[q, r],
                    repr(float(matches.scores[q, r])),
                    _num(dist),
                    _num(near),
                ]
            )
    return write_output(path, f.getvalue())


def read_matches(path: str | Path) -> Matches:
    """Read a matches CSV written by :func:`write_matches`, checking every line.

    Raises
    ------
    InputError
        Naming the file and line: missing header, bad numbers, ranks not 1..k in order,
        queries out of order, a different k for some query, distances on some rows only.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "matches file is missing")
    meta: dict[str, str] = {}
    rows: list[tuple[int, list[str]]] = []
    header_seen = False
    try:
        with path.open(newline="", encoding="utf-8", errors="surrogateescape") as f:
            lines = list(f)
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    for lineno, line in enumerate(lines, start=1):
        text = line.rstrip("\r\n")
        if not text.strip():
            continue
        if text.startswith("#"):
            key, sep, value = text[1:].partition(":")
            if sep:
                meta[key.strip()] = value.strip()
            continue
        try:
            cells = next(csv.reader([text]))
        except csv.Error as exc:
            raise InputError(path, f"line {lineno}: {exc}") from None
        if not header_seen:
            if tuple(c.strip() for c in cells) != MATCHES_HEADER:
                raise InputError(
                    path, f"line {lineno}: expected the header {','.join(MATCHES_HEADER)}"
                )
            header_seen = True
            continue
        if len(cells) != len(MATCHES_HEADER):
            raise InputError(
                path, f"line {lineno}: {len(cells)} fields, expected {len(MATCHES_HEADER)}"
            )
        rows.append((lineno, cells))
    if not header_seen:
        raise InputError(path, "not a matches file (no header line)")

    def integer(lineno: int, what: str, v: str, low: int = 0) -> int:
        try:
            x = int(v)
        except ValueError:
            raise InputError(path, f"line {lineno}: {what} {v!r} is not an integer") from None
        if x < low:
            raise InputError(path, f"line {lineno}: {what} must be >= {low}, got {x}")
        return x

    def real(lineno: int, what: str, v: str, *, optional: bool) -> float:
        if v.strip() == "" and optional:
            return math.nan
        try:
            x = float(v)
        except ValueError:
            raise InputError(path, f"line {lineno}: {what} {v!r} is not a number") from None
        if not math.isfinite(x):
            raise InputError(path, f"line {lineno}: {what} is not finite")
        return x

    n_db = None
    if "n_db" in meta:
        try:
            n_db = int(meta["n_db"])
        except ValueError:
            n_db = 0
        if n_db < 1:
            raise InputError(
                path, f"the n_db header must be a positive integer, got {meta['n_db']!r}"
            )
    queries: list[str] = []
    idx: list[list[int]] = []
    scores: list[list[float]] = []
    names: list[list[str]] = []
    dists: list[list[float]] = []
    nearest: list[float] = []
    for lineno, c in rows:
        q = integer(lineno, "query_index", c[0])
        rank = integer(lineno, "rank", c[2], 1)
        if rank == 1:
            if q != len(queries):
                raise InputError(
                    path, f"line {lineno}: query_index {q} out of order (expected {len(queries)})"
                )
            if idx and len(idx[-1]) != len(idx[0]):
                raise InputError(path, f"line {lineno}: query {q - 1} has a different k")
            queries.append(c[1])
            idx.append([])
            scores.append([])
            names.append([])
            dists.append([])
            nearest.append(real(lineno, "nearest_distance", c[7], optional=True))
        elif not queries or q != len(queries) - 1 or rank != len(idx[-1]) + 1:
            raise InputError(path, f"line {lineno}: rank {rank} of query {q} is out of order")
        d = integer(lineno, "db_index", c[3])
        if n_db is not None and d >= n_db:
            raise InputError(path, f"line {lineno}: db_index {d} >= n_db {n_db}")
        idx[-1].append(d)
        names[-1].append(c[4])
        scores[-1].append(real(lineno, "score", c[5], optional=False))
        dists[-1].append(real(lineno, "distance", c[6], optional=True))
    if idx and len(idx[-1]) != len(idx[0]):
        raise InputError(path, f"query {len(idx) - 1} has a different k from query 0")
    k = len(idx[0]) if idx else 0
    dist = np.array(dists, dtype=np.float64).reshape(len(queries), k)
    near = np.array(nearest, dtype=np.float64)
    has = np.isfinite(dist)
    if has.any() and not (has.all() and np.isfinite(near).all()):
        raise InputError(path, "distances are given for some rows only")
    indices = np.array(idx, dtype=np.int64).reshape(len(queries), k)
    timings = {}
    if "ms_per_query" in meta:
        try:
            # stored as one number; kept as query-encoding time so ms_per_query reads back
            timings["encode_queries"] = float(meta["ms_per_query"]) * len(queries) / 1000.0
        except ValueError:
            raise InputError(path, "the ms_per_query header is not a number") from None
    return Matches(
        query_names=tuple(queries),
        indices=indices,
        scores=np.array(scores, dtype=np.float32).reshape(len(queries), k),
        db_names=np.array(names, dtype=str).reshape(len(queries), k),
        n_db=n_db if n_db is not None else (int(indices.max()) + 1 if indices.size else 0),
        distances=dist if has.any() else None,
        nearest_distances=near if has.any() else None,
        signature=meta.get("signature", ""),
        timings=timings,
    )


def read_frame_ground_truth(
    path: str | Path, *, n_queries: int | None = None, n_db: int | None = None
) -> dict[int, list[int]]:
    """Read a ``query_index,matching_ref_indices`` file: query -> true database indices.

    Parameters
    ----------
    path : path
    n_queries, n_db : int or None
        When given, indices must be below them.

    Raises
    ------
    InputError
        Naming the file and line: missing or wrong header, a line without exactly two
        fields, non-integer or negative indices, a query listed twice, an index out of range.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "gt.csv"
    >>> _ = p.write_text("query_index,matching_ref_indices\\n0,0 1\\n1,\\n")
    >>> read_frame_ground_truth(p)
    {0: [0, 1], 1: []}
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "ground-truth file is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(
            path, "not a text file (expected query_index,matching_ref_indices)"
        ) from None
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise InputError(path, "empty ground-truth file")
    head = [c.strip().lower() for c in lines[first].split(",")]
    if head != ["query_index", "matching_ref_indices"]:
        raise InputError(
            path, f"line {first + 1}: expected the header query_index,matching_ref_indices"
        )
    out: dict[int, list[int]] = {}
    for lineno, line in enumerate(lines[first + 1 :], start=first + 2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != 2:
            raise InputError(path, f"line {lineno}: expected 2 fields, found {len(cells)}")
        try:
            q = int(cells[0])
            refs = [int(t) for t in cells[1].split()]
        except ValueError:
            raise InputError(path, f"line {lineno}: indices must be integers") from None
        if q < 0 or any(r < 0 for r in refs):
            raise InputError(path, f"line {lineno}: indices must be >= 0")
        if q in out:
            raise InputError(path, f"line {lineno}: query {q} is listed twice")
        if n_queries is not None and q >= n_queries:
            raise InputError(path, f"line {lineno}: query {q} out of range ({n_queries} queries)")
        if n_db is not None and any(r >= n_db for r in refs):
            bad = next(r for r in refs if r >= n_db)
            raise InputError(
                path, f"line {lineno}: database index {bad} out of range ({n_db} frames)"
            )
        out[q] = sorted(set(refs))
    return out
