"""Helpers shared by the benchmarks (imported by the scripts in this folder)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from topomap.merge import (
    BACK_MERGE_TIES,
    ROBUST_CONTACT,
    ROBUST_DEFAULTS,
    ROBUST_SHARE,
    ROBUST_TIES,
)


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
    ap.add_argument(
        "--ties", default=ROBUST_TIES, choices=BACK_MERGE_TIES, help=f"back-merge ties{note}"
    )
    add_param_option(ap)


def robust_params(items: list[str]) -> dict[str, float]:
    """The robust merge's parameters: the defaults with the ``--param`` items applied."""
    return {**ROBUST_DEFAULTS, **robust_overrides(items)}


def join_sequences(parts: list[Any], source: str, *, prefix: bool = False) -> Any:
    """One Sequence of consecutive runs with poses and labels (masks and depth left out);
    ``prefix`` names frame n of run i ``t<i>_<n>`` (runs of one route reuse names)."""
    from topomap.types import Sequence

    for p in parts:
        assert p.positions is not None and p.headings is not None and p.labels is not None
    (projection,) = {p.projection for p in parts}  # runs of one camera
    return Sequence(
        names=tuple(f"t{i}_{n}" if prefix else n for i, p in enumerate(parts) for n in p.names),
        image_paths=tuple(x for p in parts for x in p.image_paths),
        timestamps=np.concatenate([p.timestamps for p in parts]),
        positions=np.concatenate([p.positions for p in parts]),
        headings=np.concatenate([p.headings for p in parts]),
        labels=tuple(x for p in parts for x in p.labels),
        source=source,
        projection=projection,
    )
