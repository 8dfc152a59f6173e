"""Reading text tables: the helpers behind every CSV, text and JSON file topomap reads.

:func:`read_csv_rows` gives the non-blank rows of a CSV file with the line each starts on,
:func:`read_text_lines` the same for plain text lines (``#`` comments skipped), so that every
reader can name the file and the line of a bad cell; both turn a missing, unreadable or
malformed file into one :class:`~topomap.errors.InputError`, as :func:`read_json_object` does
for a JSON object file. :func:`first_text_line` sniffs a file's first data line.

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
import json
from pathlib import Path
from typing import Any

from topomap.errors import InputError

__all__ = ["first_text_line", "read_csv_rows", "read_json_object", "read_text_lines"]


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


def read_text_lines(path: str | Path, *, what: str) -> list[tuple[str, int]]:
    """The non-blank lines of a text file that do not start with ``#``, stripped, each with
    its line number.

    Parameters
    ----------
    path : path
    what : str
        What the file is, for messages ("file", "label file").

    Raises
    ------
    InputError
        The file is missing, unreadable or not UTF-8 text.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = p.write_text("# a comment\\n\\n a b \\n1 2\\n")
    >>> read_text_lines(p, what="table")
    [('a b', 3), ('1 2', 4)]
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read {what} ({exc})") from None
    out = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append((line, lineno))
    return out


def first_text_line(path: str | Path) -> str | None:
    """The first line of :func:`read_text_lines`, reading no further; None when there is
    none or the file cannot be read (a cheap sniff of a file's format).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = p.write_text("# times\\n 1.5 2\\n3 4\\n")
    >>> first_text_line(p), first_text_line(p.with_name("missing.txt"))
    ('1.5 2', None)
    """
    try:
        with Path(path).open(encoding="utf-8-sig") as fh:
            for raw in fh:
                line = raw.strip()
                if line and not line.startswith("#"):
                    return line
    except (OSError, UnicodeDecodeError):
        return None
    return None


def read_json_object(path: str | Path, *, expected: str = "a JSON object") -> dict[str, Any]:
    """The JSON object a file holds.

    Parameters
    ----------
    path : path
    expected : str
        What the object should look like, for the message when the file holds another value.

    Raises
    ------
    InputError
        The file is unreadable, not JSON, or holds no JSON object.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "m.json"
    >>> _ = p.write_text('{"version": 1}')
    >>> read_json_object(p)
    {'version': 1}
    >>> _ = p.write_text("[1]")
    >>> try:
    ...     read_json_object(p)
    ... except InputError as e:
    ...     print(e.problem)
    must be a JSON object
    """
    path = Path(path)
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise InputError(path, f"must be {expected}")
    return value
