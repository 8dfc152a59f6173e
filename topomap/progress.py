"""Progress bars for long stages (tqdm), silenced by ``quiet``."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(
    iterable: Iterable[T], *, desc: str, total: int | None = None, quiet: bool = False
) -> Iterator[T]:
    """Wrap ``iterable`` in a progress bar on stderr unless ``quiet``.

    Examples
    --------
    >>> list(progress(range(3), desc="demo", quiet=True))
    [0, 1, 2]
    """
    if quiet:
        yield from iterable
        return
    yield from tqdm(iterable, desc=desc, total=total, leave=False, dynamic_ncols=True)
