"""Running topomap in a child Python process from the tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import topomap


def child_env() -> dict[str, str]:
    """The environment of a child Python that imports this very topomap (headless plots)."""
    root = str(Path(topomap.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return {
        **os.environ,
        "MPLBACKEND": "Agg",
        "PYTHONPATH": root + (os.pathsep + path if path else ""),
    }


def cli_process(*argv: str, stdout: int | None = None) -> subprocess.Popen[bytes]:
    """``python -m topomap.cli ARGV`` started in a child process (stderr piped)."""
    return subprocess.Popen(
        [sys.executable, "-m", "topomap.cli", *argv],
        stdout=stdout,
        stderr=subprocess.PIPE,
        env=child_env(),
    )


def rerun_home_without_analytics(home: Path) -> dict[str, str]:
    """XDG folders under ``home`` whose rerun CLI has analytics disabled: the env to add.

    The rerun CLI keeps its analytics switch in ``$XDG_CONFIG_HOME/rerun``.
    """
    import topomap.viz.rerun as viz

    env = {"XDG_CONFIG_HOME": str(home / "config"), "XDG_DATA_HOME": str(home / "data")}
    subprocess.run(
        [viz.rerun_executable(), "analytics", "disable"],
        env={**os.environ, **env},
        capture_output=True,
        timeout=30,
        check=True,
    )
    return env
