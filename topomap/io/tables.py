"""Reading CSV tables: the one helper behind every CSV file topomap reads.

:func:`read_csv_rows` gives the non-blank rows of a file with the line each starts on, so that
every reader can name the file and the line of a bad cell, and turns a missing, unreadable or
malformed file into one :class:`~topomap.errors.InputError`.

Examples
--------
>>> import tempfile
>>> p = Path(tempfile.mkdtemp()) / "t.csv"
>>> _ = p.write_text("name,x\\n\\n# a comment\\na,1\\n")
>>> read_csv_rows(p, what="table", comments=True)
[(['name', 'x'], 1), (['a', '1'], 4)]
"""

from __future__ import annotations

import csv
from pathlib import Path

from topomap.errors import InputError

__all__ = ["read_csv_rows"]


def read_csv_rows(
    path: str | Path, *, what: str, comments: bool = False, surrogates: bool = False
) -> list[tuple[list[str], int]]:
    """Non-blank CSV rows of ``path`` and the line number each starts on.

    Parameters
    ----------
    path : path
    what : str
        What the file is, for messages ("pose file", "results file").
    comments : bool
        Skip rows whose first cell starts with ``#``.
    surrogates : bool
        Keep bytes that are not UTF-8 as surrogates (names of non-UTF-8 file names are
        written as their bytes), instead of refusing the file.

    Raises
    ------
    InputError
        The file is missing, unreadable, not text or not CSV.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} does not exist")
    errors = "surrogateescape" if surrogates else "strict"
    out: list[tuple[list[str], int]] = []
    try:
        with path.open(newline="", encoding="utf-8-sig", errors=errors) as fh:
            reader = csv.reader(fh)
            start = 1
            for row in reader:
                blank = not any(c.strip() for c in row)
                if not blank and not (comments and row[0].lstrip().startswith("#")):
                    out.append((row, start))
                start = reader.line_num + 1
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(path, f"cannot read the {what} as CSV ({exc})") from None
    return out
