"""What a localizer returns for one query frame."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Localization"]


@dataclass(frozen=True)
class Localization:
    """Where one query frame is in the map.

    Attributes
    ----------
    region : int
        Region with most votes (lowest id on ties), or -1 when ``unknown``.
    confidence : float
        Vote share of the best region in [0, 1]; 0 when nothing voted. Kept when the frame is
        unknown, so a threshold can be swept afterwards.
    runner_up : int
        Region with the second most votes (-1 when at most one region got votes).
    runner_up_confidence : float
        Its vote share.
    n_votes : int
        Query descriptors that voted (all of them, or those that passed the ratio test).
    unknown : bool
        True when no descriptor voted or ``confidence < min_confidence``.
    """

    region: int
    confidence: float
    runner_up: int
    runner_up_confidence: float
    n_votes: int
    unknown: bool
