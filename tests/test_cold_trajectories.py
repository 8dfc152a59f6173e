"""Temporal split + merge + back-merge on the five real COLD trajectories (METHODS.md §7).

Louvain's over-segmentation is simulated from the room labels (each room split by heading, two
sectors from π/2: the set-up of METHODS.md §7's figures), then §5–§7 run as in the pipeline
(``regions_from_communities``: the robust default adds the back-merge share and the region split;
the ``_regions`` helper below is the paper's composition, kept for the merge-only checks).
Skips when ``../shared/data`` is absent; see ``benchmarks/bench_cold_merge.py`` for the full
tables (NMI, mis-clustered %, 24 other over-segmentations, leave-one-out).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from topomap.evaluation.simulated import (
    oversegment_by_heading,
    perturb_communities,
    regions_from_communities,
)
from topomap.io.sequences import read_cold_list
from topomap.merge import (
    back_merge,
    merge_pieces,
)
from topomap.temporal import temporal_split

pytestmark = pytest.mark.slow

# METHODS.md §7: paper procedure (single linkage, r = 0.78) on this set-up.
PAPER_ARI = {
    "freiburg_seq1_cloudy1": 0.26,
    "freiburg_seq2_cloudy1": 0.85,
    "freiburg_seq3_cloudy1": 1.00,
    "saarbruecken_seq1_cloudy1": 1.00,
    "saarbruecken_seq2_cloudy1": 0.57,
}


def _read(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    seq = read_cold_list(path)
    return np.asarray(seq.positions), np.asarray(seq.headings), np.array(seq.labels)


def _regions(communities: np.ndarray, positions: np.ndarray, method: str) -> np.ndarray:
    pieces = temporal_split(communities)
    groups = merge_pieces(pieces, positions, method=method).groups
    return back_merge(communities, pieces, groups)


@pytest.fixture(scope="module", params=sorted(PAPER_ARI))
def trajectory(request: pytest.FixtureRequest, shared_data: Path) -> tuple:
    path = shared_data / "cold_labels" / f"{request.param}.lst"
    if not path.exists():
        pytest.fail(f"{path} is missing from the shared data")  # present folder: never skip
    pos, headings, labels = _read(path)
    return request.param, pos, labels, oversegment_by_heading(labels, headings)


def test_paper_mode_reproduces_methods_figures(trajectory: tuple) -> None:
    name, pos, labels, communities = trajectory
    ari = adjusted_rand_score(labels, _regions(communities, pos, "paper"))
    assert ari == pytest.approx(PAPER_ARI[name], abs=0.01)


def test_robust_recovers_the_rooms(trajectory: tuple) -> None:
    # Measured with the defaults: 0.985 (freiburg 1, one small office split in two), 1.000 on
    # the four others; the merge alone with the paper's union back-merge: 0.987, 1.000 x 4.
    _, pos, labels, communities = trajectory
    stages = adjusted_rand_score(labels, regions_from_communities(communities, pos).regions)
    merge_only = adjusted_rand_score(labels, _regions(communities, pos, "robust"))
    paper = adjusted_rand_score(labels, _regions(communities, pos, "paper"))
    assert stages >= 0.95 and merge_only >= 0.95
    assert stages >= paper - 1e-9


def test_stages_with_short_wrong_runs(trajectory: tuple) -> None:
    # Runs of 5-25 frames (1-5 s) given another community, 5% of frames, 5 draws: with the
    # default stages mean ARI 0.95 / 0.90 / 0.88 / 0.92 / 0.97 (freiburg 1-3, saarbruecken
    # 1-2; the merge with the union back-merge alone: 0.59 / 0.78 / 0.46 / 0.86 / 0.41).
    _, pos, labels, communities = trajectory
    ari = [
        adjusted_rand_score(
            labels,
            regions_from_communities(
                perturb_communities(communities, fraction=0.05, mode="runs", seed=seed), pos
            ).regions,
        )
        for seed in range(5)
    ]
    assert np.mean(ari) >= 0.85


def _heading_drift(xy: np.ndarray, metres_per_70m: float) -> np.ndarray:
    """Odometry with a constant heading bias: each step turned by an angle growing with the
    path, so that a 70 m straight run ends about ``metres_per_70m`` off to the side."""
    step = np.diff(xy, axis=0)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(step, axis=1))][:-1]
    angle = 2 * metres_per_70m / 70.0**2 * s  # lateral error ~ bias * L^2 / 2
    c, n = np.cos(angle), np.sin(angle)
    turned = np.column_stack([c * step[:, 0] - n * step[:, 1], n * step[:, 0] + c * step[:, 1]])
    return np.vstack([xy[:1], xy[:1] + np.cumsum(turned, axis=0)])


def test_stages_hold_at_a_fifth_of_the_frame_rate_and_with_drift(trajectory: tuple) -> None:
    # One frame in five (COLD's 5 Hz -> 1 Hz), and odometry with a heading bias that moves
    # the farthest frame 2 m off: measured 0.985 / 1.000 x 4 for both, as on the clean data.
    _, pos, labels, communities = trajectory
    sub = slice(None, None, 5)
    regions = regions_from_communities(communities[sub], pos[sub]).regions
    assert adjusted_rand_score(labels[sub], regions) >= 0.95
    xy = pos[:, :2]
    unit = np.linalg.norm(_heading_drift(xy, 1.0) - xy, axis=1).max()
    drifted = _heading_drift(xy, 2.0 / unit)  # small angles: the error scales with the bias
    assert np.linalg.norm(drifted - xy, axis=1).max() == pytest.approx(2.0, rel=0.1)
    regions = regions_from_communities(communities, drifted).regions
    assert adjusted_rand_score(labels, regions) >= 0.95


def test_robust_with_randomly_mislabelled_frames(trajectory: tuple) -> None:
    # 5% of frames get a random wrong community. Under the union back-merge each such frame
    # ends in its (wrong) community's region whatever the merge does, so the best reachable
    # ARI is that of labelling every frame with its community's majority room (~0.88-0.91).
    # The paper's merge links the one-frame pieces by centroid and collapses (ARI ~0).
    _, pos, labels, communities = trajectory
    noisy = perturb_communities(communities, fraction=0.05, mode="random", seed=0)
    _, room = np.unique(labels, return_inverse=True)
    majority = {k: np.bincount(room[noisy == k]).argmax() for k in np.unique(noisy)}
    ceiling = adjusted_rand_score(labels, [majority[k] for k in noisy])
    robust = adjusted_rand_score(labels, _regions(noisy, pos, "robust"))
    paper = adjusted_rand_score(labels, _regions(noisy, pos, "paper"))
    assert robust >= 0.95 * ceiling
    assert paper < 0.5 * robust


def test_robust_with_short_wrong_runs_beats_paper(trajectory: tuple) -> None:
    # Runs of 5-25 frames (1-5 s) given another community, 5% of frames: each run sitting on a
    # retraced path bridges two rooms in the back-merge. Robust is hurt too (mean ARI measured
    # 0.41-0.86 over 5 seeds), but stays above the paper's merge (0.03-0.23).
    _, pos, labels, communities = trajectory
    robust, paper = [], []
    for seed in range(3):
        noisy = perturb_communities(communities, fraction=0.05, mode="runs", seed=seed)
        robust.append(adjusted_rand_score(labels, _regions(noisy, pos, "robust")))
        paper.append(adjusted_rand_score(labels, _regions(noisy, pos, "paper")))
    assert np.mean(robust) > np.mean(paper)
