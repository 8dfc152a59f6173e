"""pytest setup for the whole checkout: the doctests of the package (``--doctest-modules``).

pytest imports every module of ``topomap`` to collect its docstring examples. A module whose
optional dependency is not installed cannot be imported; it is left out here, and only then.
"""

from __future__ import annotations

import importlib.util
import tempfile

import pytest
from _pytest.doctest import DoctestItem

collect_ignore: list[str] = []
if importlib.util.find_spec("rerun") is None:
    # rerun-sdk is a dependency on Python >= 3.11 only; this is the one module importing it
    collect_ignore.append("topomap/viz/rerun.py")


@pytest.fixture(autouse=True)
def _doctest_tempdir(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Examples write into ``tempfile.mkdtemp()``: for a doctest that is its own ``tmp_path``,
    which pytest clears after a few runs, instead of a new folder in the system's temp dir."""
    if isinstance(request.node, DoctestItem):
        monkeypatch.setattr(tempfile, "tempdir", str(request.getfixturevalue("tmp_path")))
