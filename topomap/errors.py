"""Exceptions that the CLI turns into a one-line message (exit code 1; a usage error 2), and its
warning."""

from __future__ import annotations

from pathlib import Path


class TopomapError(Exception):
    """Base class of every error topomap raises on purpose."""


class InputError(TopomapError, ValueError):
    """Bad user input: names the offending file (when there is one) and the problem.

    Examples
    --------
    >>> str(InputError("poses.csv", "row 3: heading is NaN"))
    'poses.csv: row 3: heading is NaN'
    """

    def __init__(self, path: str | Path | None, problem: str) -> None:
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(problem if path is None else f"{path}: {problem}")

    def __reduce__(self) -> tuple:
        # rebuilt from (path, problem), so the error crosses process boundaries intact (a
        # worker process of a distributed build raises it, the client re-raises it)
        return (type(self), (self.path, self.problem))


class UsageError(TopomapError, ValueError):
    """Options of a command that do not go together (the CLI exits with status 2, as argparse).

    Examples
    --------
    >>> str(UsageError("give -o/--output, or --print-config"))
    'give -o/--output, or --print-config'
    """


class MapFileError(InputError):
    """A map, vocabulary or bundle file that is truncated, tampered with or of another version."""


class TopomapWarning(UserWarning):
    """Something the user should know that does not stop the run (the CLI prints one line).

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     warnings.warn("queries are 160 x 120, the map's frames 320 x 240", TopomapWarning)
    >>> str(caught[0].message)
    "queries are 160 x 120, the map's frames 320 x 240"
    """
