"""The whole mapping pipeline: properties, determinism, edge cases, end to end."""

from __future__ import annotations

import warnings

import networkx as nx
import numpy as np
import pytest

from topomap.errors import InputError, TopomapWarning
from topomap.evaluation import clustering_report
from topomap.io.mapfile import save_map
from topomap.io.sequences import read_sequence
from topomap.mapping import PRESETS, MapConfig, build_map, region_transitions
from topomap.temporal import delay_switches


def _join(communities, pieces, piece_groups):
    """Independent reference: components of 'same group' OR 'same community' over frames."""
    g = nx.Graph()
    n = len(communities)
    g.add_nodes_from(range(n))
    groups = piece_groups[pieces]
    for key in (communities, groups):
        for v in np.unique(key):
            members = np.flatnonzero(key == v)
            nx.add_path(g, members.tolist())
    comp = np.empty(n, dtype=np.int64)
    for c, nodes in enumerate(nx.connected_components(g)):
        comp[list(nodes)] = c
    return comp


def test_stage_properties(small_map):
    m = small_map
    n = len(m)
    for stage in (m.communities, m.pieces, m.regions):
        assert stage.shape == (n,) and stage.dtype == np.int64
    # every temporal piece is contiguous in time and inside one community
    for p in np.unique(m.pieces):
        frames = np.flatnonzero(m.pieces == p)
        assert np.all(np.diff(frames) == 1)
        assert len(np.unique(m.communities[frames])) == 1
    # regions partition the frames, numbered 0.. in order of first frame
    assert set(np.unique(m.regions)) == set(range(m.n_regions))
    firsts = [np.flatnonzero(m.regions == r)[0] for r in range(m.n_regions)]
    assert firsts == sorted(firsts)
    # every agglomerative group lies in one region, and every region in one component of
    # the paper's join of "same group" and "same (refined) Louvain community": the default
    # back-merge keeps a subset of that join's links and the region split only cuts
    groups = m.piece_groups[m.pieces]
    for gid in np.unique(groups):
        assert len(np.unique(m.regions[groups == gid])) == 1
    ref = _join(m.communities, m.pieces, m.piece_groups)
    for r in range(m.n_regions):
        assert len(np.unique(ref[m.regions == r])) == 1
    # keyframes belong to their region; transitions match the sequence
    assert np.array_equal(m.regions[m.keyframes], np.arange(m.n_regions))
    assert np.array_equal(m.transitions, region_transitions(m.regions))
    g = m.region_graph()
    assert g.number_of_nodes() == m.n_regions
    assert sum(d["n_frames"] for _, d in g.nodes(data=True)) == n


def test_same_seed_same_map_file(small_world, small_map, tmp_path):
    seq = read_sequence(small_world)
    again = build_map(seq, MapConfig(levels=3), quiet=True)
    a = save_map(small_map, tmp_path / "a.topomap").read_bytes()
    b = save_map(again, tmp_path / "b.topomap").read_bytes()
    assert a == b


def test_frames_without_poses_need_merge_none(small_world):
    seq = read_sequence(small_world)
    from dataclasses import replace

    no_pose = replace(seq, positions=None, headings=None)
    with pytest.raises(InputError, match="odometry merge needs poses"):
        build_map(no_pose, MapConfig(levels=2), quiet=True)
    with pytest.warns(TopomapWarning, match="need the odometry merge"):
        m = build_map(no_pose, MapConfig(levels=2, merge="none"), quiet=True)
    # without merging, regions are the back-merged pieces = the communities
    assert m.n_regions == int(m.communities.max()) + 1
    # bag-of-words communities are the advised ones without odometry: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", TopomapWarning)
        bow = build_map(no_pose, replace(PRESETS["bow"], levels=2, merge="none"), quiet=True)
    assert bow.n_regions == int(bow.communities.max()) + 1


def test_zero_keypoint_frames_do_not_crash(small_world):
    """Frames with no keypoints get empty signatures and still get a region."""
    from topomap.features import extract_features
    from topomap.types import FeatureSet

    seq = read_sequence(small_world).subset(slice(0, 60))
    f = extract_features(seq, quiet=True)
    keep = np.ones(len(f.descriptors), bool)
    for i in (0, 10, 11, 59):
        keep[f.offsets[i] : f.offsets[i + 1]] = False
    counts = f.counts().copy()
    counts[[0, 10, 11, 59]] = 0
    empty = FeatureSet(
        keypoints=f.keypoints[keep],
        responses=f.responses[keep],
        descriptors=f.descriptors[keep],
        offsets=np.concatenate([[0], np.cumsum(counts)]),
        binary=True,
        sizes=f.sizes[keep],
    )
    m = build_map(seq, MapConfig(levels=2), features=empty, quiet=True)
    assert m.signatures[[0, 10, 11, 59]].nnz == 0
    assert len(m.regions) == 60


def test_knn_mode_and_backends(small_world):
    """Other graph modes and backends give valid, non-degenerate maps of the same frames."""
    seq = read_sequence(small_world)
    bow = {"community_signature": "", "resolution": 1.0}
    for config in (
        MapConfig(levels=3, graph="knn", knn=10, **bow),
        MapConfig(levels=3, backend="python-louvain", merge="paper", back_merge_share=0.0, **bow),
        MapConfig(levels=3, back_merge_share=0.0, region_contact=0.0),
        MapConfig(levels=3, backend="leiden", merge="distance", merge_distance=1.5),
        MapConfig(levels=3, consensus=1, backend="networkx"),
    ):
        m = build_map(seq, config, quiet=True)
        if config.back_merge_share == 0 and (config.merge != "robust" or not config.region_contact):
            # the paper's back-merge: regions are exactly the join of "same agglomerative
            # group" and "same Louvain community" (a bijection between the two labellings)
            ref = _join(m.communities, m.pieces, m.piece_groups)
            pairs = {(a, b) for a, b in zip(ref.tolist(), m.regions.tolist(), strict=True)}
            assert len(pairs) == m.n_regions == len(np.unique(ref))
        assert m.regions.shape == (len(seq),)
        assert set(np.unique(m.regions)) == set(range(m.n_regions))
        assert int(m.communities.max()) + 1 >= 2, config  # Louvain found structure
        assert m.modularity > 0, config


@pytest.mark.slow
def test_default_world_end_to_end(tmp_path):
    """The default world (>= 1500 frames, >= 5 places, cloudy) with the default config.

    Targets: ARI >= 0.8, mean mis-clustered <= 10 %, no place above 25 %. Measured on this
    world (colour-histogram communities on a 50-nearest-neighbour graph, consensus of 8
    Leiden runs, camera lead and boundary refinement, robust merge, back-merge share 0.25,
    region split): ARI 0.927, mean mis-clustered 0.8 %, worst place 3.0 %, 6 regions for 7
    places (without the camera lead 0.923). The ARI guard leaves a
    margin for float differences between machines.
    """
    from topomap.sim import simulate

    seq = read_sequence(simulate(tmp_path / "w", frames=1600, seed=0, quiet=True))
    assert len(seq) >= 1500 and len(set(seq.labels)) >= 5
    m = build_map(seq, MapConfig(), quiet=True)
    r = clustering_report(m.regions, seq.labels)
    print(r.table())
    assert r.ari >= 0.85
    assert r.mean_misclustered_pct <= 10.0
    assert r.max_misclustered_pct <= 25.0
    assert r.n_regions >= 5


@pytest.mark.parametrize("bad", [-1, 3, 2.5, True])
def test_vocabulary_node_sample_is_validated(bad):
    with pytest.raises(InputError, match="vocabulary_node_sample"):
        MapConfig(vocabulary_node_sample=bad)


def test_vocabulary_node_sample_reaches_the_tree(small_world):
    """0 fits every node on all its rows (DBoW2, the paper preset); N samples big nodes."""
    seq = read_sequence(small_world)
    full = build_map(seq, MapConfig(levels=3, vocabulary_node_sample=0), quiet=True)
    sampled = build_map(seq, MapConfig(levels=3, vocabulary_node_sample=50), quiet=True)
    assert full.vocabulary.node_sample is None and sampled.vocabulary.node_sample == 50
    # the small world's root holds far more than 50 training rows: its centres differ
    assert not np.array_equal(
        full.vocabulary.level_centres_[0], sampled.vocabulary.level_centres_[0]
    )
    assert MapConfig.from_dict(full.config).vocabulary_node_sample == 0


def test_node_descriptor_parameters_in_config_or_signature_params_are_one_path(
    small_world, small_map
):
    """``levels=3`` in the config and ``signature_params`` levels=3 give the same map."""
    seq = read_sequence(small_world)
    via_params = build_map(seq, MapConfig(signature_params=(("levels", 3),)), quiet=True)
    np.testing.assert_array_equal(via_params.regions, small_map.regions)
    assert via_params.vocabulary is not None and via_params.vocabulary.levels == 3
    assert (via_params.signatures != small_map.signatures).nnz == 0
    with pytest.raises(InputError, match="signature 'tfidf-bow'"):
        build_map(seq, MapConfig(signature_params=(("nope", 1),)), quiet=True)


@pytest.mark.parametrize("field", ["context", "vocabulary_node_sample"])
@pytest.mark.parametrize("bad", ["abc", None, float("nan")])
def test_whole_number_config_fields_reject_non_numbers(field, bad):
    # a tampered map config must give a clear error, not a TypeError from int()
    with pytest.raises(InputError, match=field):
        MapConfig(**{field: bad})


def test_integral_floats_from_json_become_ints():
    c = MapConfig(context=2.0, vocabulary_node_sample=10.0)
    assert type(c.context) is int and type(c.vocabulary_node_sample) is int
    assert c == MapConfig(context=2, vocabulary_node_sample=10)


def test_camera_lead_and_back_merge_ties_are_config_fields():
    # a map written before these fields existed ran neither: no lead, ties "any"
    old = MapConfig().to_dict()
    del old["lead"], old["back_merge_ties"]
    restored = MapConfig.from_dict(old)
    assert restored.lead == 0.0 and restored.back_merge_ties == "any"
    assert MapConfig.from_dict(MapConfig().to_dict()) == MapConfig()
    assert MapConfig().lead == 0.7 and PRESETS["paper"].lead == 0.0
    assert MapConfig().back_merge_ties == "overlap"
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="lead"):
            MapConfig(lead=bad)
    with pytest.raises(InputError, match="back_merge_ties"):
        MapConfig(back_merge_ties="most")


def test_camera_lead_moves_the_community_switches(small_world):
    """With a lead the refined communities switch later along the path, never earlier."""
    seq = read_sequence(small_world)
    none = build_map(seq, MapConfig(levels=3, lead=0.0, boundary=0.0), quiet=True)
    lead = build_map(seq, MapConfig(levels=3, lead=1.0, boundary=0.0), quiet=True)
    expected = delay_switches(none.communities, np.asarray(seq.positions), lead=1.0)
    np.testing.assert_array_equal(lead.communities, expected)
