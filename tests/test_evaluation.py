"""Clustering metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from topomap.errors import InputError
from topomap.evaluation import clustering_report


def test_hand_computed():
    regions = np.array([0, 0, 0, 1, 1, 1, 1, 2])
    labels = ["CR", "CR", "KT", "KT", "KT", "KT", "PA", "PA"]
    r = clustering_report(regions, labels)
    by = {p.place: p for p in r.places}
    assert by["CR"].majority_region == 0 and by["CR"].misclustered_pct == 0.0
    assert by["KT"].majority_region == 1 and np.isclose(by["KT"].misclustered_pct, 25.0)
    assert np.isclose(by["PA"].misclustered_pct, 50.0)  # tie 1 vs 2 -> lowest id 1, half wrong
    assert np.isclose(r.mean_misclustered_pct, 25.0) and r.max_misclustered_pct == 50.0
    assert r.n_regions == 3 and r.n_places == 3


def test_perfect_and_table():
    r = clustering_report(np.array([5, 5, 7]), ["a", "a", "b"])
    assert r.ari == 1.0 and r.nmi == 1.0 and r.mean_misclustered_pct == 0.0
    assert "ARI 1.000" in r.table()


def test_length_mismatch():
    with pytest.raises(InputError, match="2 region labels for 3"):
        clustering_report(np.array([0, 1]), ["a", "b", "c"])
