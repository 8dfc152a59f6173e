"""Options shared by the merge benchmarks (imported by the scripts in this folder)."""

from __future__ import annotations

import argparse

from topomap.merge import ROBUST_CONTACT, ROBUST_DEFAULTS, ROBUST_SHARE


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


def add_robust_options(ap: argparse.ArgumentParser, note: str = "") -> None:
    """``--share`` and ``--contact`` (the robust merge's defaults) and ``--param``."""
    ap.add_argument("--share", type=float, default=ROBUST_SHARE, help=f"back-merge share{note}")
    ap.add_argument("--contact", type=float, default=ROBUST_CONTACT, help=f"region split (m){note}")
    add_param_option(ap)


def robust_params(items: list[str]) -> dict[str, float]:
    """The robust merge's parameters: the defaults with the ``--param`` items applied."""
    return {**ROBUST_DEFAULTS, **robust_overrides(items)}
