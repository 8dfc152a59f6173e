"""Every notebook in ``notebooks/`` runs top to bottom without an error.

Executed with nbclient in a fresh ``python3`` kernel, working directory ``notebooks/``, with
matplotlib's Agg backend. The notebooks write only to temporary folders (here under pytest's
``tmp_path``) and are never saved back. Skips cleanly when the ``test`` extra (nbclient,
nbformat, ipykernel) is not installed.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
CELL_TIMEOUT = 300  # seconds per cell
MAX_SIZE = 500_000  # bytes: notebooks are stored without outputs, or with small ones


def _runner():
    import nbclient  # the test extra installs nbclient, nbformat and ipykernel
    import nbformat
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.skip("no 'python3' Jupyter kernel (python -m ipykernel install --user)")
    return nbformat, nbclient


def test_notebooks_exist():
    assert PATHS, f"no notebooks in {NOTEBOOKS}"


@pytest.mark.slow
@pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
def test_notebook_runs(path: Path, monkeypatch, tmp_path):
    nbformat, nbclient = _runner()
    from nbclient.exceptions import CellExecutionError

    assert path.stat().st_size < MAX_SIZE, f"{path.name} is {path.stat().st_size} bytes"
    book = nbformat.read(path, as_version=4)
    # the kernel inherits the environment: headless plots, and the notebooks' temporary
    # folders (tempfile.mkdtemp) under pytest's tmp_path, which pytest cleans up
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setenv("PYDEVD_DISABLE_FILE_VALIDATION", "1")
    monkeypatch.setenv("RERUN_TELEMETRY", "false")
    client = nbclient.NotebookClient(
        book,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
        allow_errors=False,
    )
    start = time.perf_counter()
    try:
        client.execute(cwd=str(NOTEBOOKS))
    except CellExecutionError as exc:  # the message holds the cell and the traceback
        pytest.fail(f"{path.name} failed:\n{exc}", pytrace=False)
    elapsed = time.perf_counter() - start
    errors = [
        out
        for cell in book.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]
    assert not errors, f"{path.name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    print(f"{path.name}: {elapsed:.1f} s")
    if os.environ.get("TOPOMAP_NOTEBOOK_BUDGET"):  # optional per-notebook time limit (s)
        assert elapsed < float(os.environ["TOPOMAP_NOTEBOOK_BUDGET"]), f"{elapsed:.0f} s"
