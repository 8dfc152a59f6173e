"""The package type-checks: mypy with the configuration in pyproject.toml reports no error."""

from __future__ import annotations

from pathlib import Path

from mypy import api

ROOT = Path(__file__).resolve().parent.parent


def test_mypy_reports_no_error():
    # mypy's default cache (.mypy_cache at the root): a run after a small change takes seconds
    stdout, stderr, status = api.run(
        [
            "--config-file",
            str(ROOT / "pyproject.toml"),
            "--cache-dir",
            str(ROOT / ".mypy_cache"),
            str(ROOT / "topomap"),
        ]
    )
    assert status == 0, f"mypy exit status {status}\n{stdout}{stderr}"
