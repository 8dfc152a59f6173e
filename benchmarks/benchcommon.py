"""Options shared by the merge benchmarks (imported by the scripts in this folder)."""

from __future__ import annotations

import argparse

from topomap.merge import ROBUST_DEFAULTS


def add_param_option(ap: argparse.ArgumentParser) -> None:
    """``--param NAME=VALUE`` (repeatable): override a parameter of the robust merge."""
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a robust parameter ({', '.join(ROBUST_DEFAULTS)}); repeatable",
    )


def robust_overrides(items: list[str]) -> dict[str, float]:
    """The ``--param`` items as ``{name: value}``; exits naming an unknown parameter."""
    params = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in ROBUST_DEFAULTS:
            raise SystemExit(f"--param {item}: unknown; known: {', '.join(ROBUST_DEFAULTS)}")
        params[key] = float(value)
    return params
