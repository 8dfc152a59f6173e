"""``retrieve``, ``extend``, ``vocabulary train`` and ``localize`` on a Dask cluster write the
bytes of a one-process run.

One ``LocalCluster`` of two single-threaded worker processes serves the whole module (it
starts once, in a few seconds); each command runs in this process with ``--scheduler`` set
to its address, so every item, result and error crosses a process boundary as on a cluster.
The one-process outputs are written first, from the same inputs, with ``--no-cache`` on both
sides (the workers extract every feature themselves).
"""

from __future__ import annotations

import numpy as np
import pytest

from topomap.cli import main

distributed = pytest.importorskip("distributed")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    """The address of a local cluster of two single-threaded worker processes."""
    import logging

    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.CRITICAL,
    ) as c:
        yield c.scheduler_address


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two runs of the synthetic world (160 x 120, 160 frames each) and the map of the first."""
    from topomap.sim import simulate

    root = tmp_path_factory.mktemp("commands")
    first = simulate(root / "a", frames=160, width=160, height=120, quiet=True)
    later = simulate(root / "b", frames=160, width=160, height=120, traverse=1, quiet=True)
    topo = root / "a.topomap"
    assert main(["build", str(first), "-o", str(topo), "--no-cache", "-q"]) == 0
    return first, later, topo


def _twice(argv: list[str], output, address: str) -> tuple[bytes, bytes]:
    """The output bytes of ``argv`` in one process, then on the cluster at ``address``."""
    one = output.with_name("one-" + output.name)
    many = output.with_name("cluster-" + output.name)
    assert main([*argv, "-o", str(one), "-q"]) == 0
    assert main([*argv, "-o", str(many), "-q", "--scheduler", address]) == 0
    return one.read_bytes(), many.read_bytes()


def _without_timing(text: bytes) -> bytes:
    """A matches file without its ``# ms_per_query`` header line (a measured time)."""
    return b"".join(
        line for line in text.splitlines(keepends=True) if not line.startswith(b"# ms_per_query")
    )


def test_retrieve_on_a_cluster(runs, cluster, tmp_path):
    """The bag of words: the workers extract the features (the thumbnail's rows and the
    similarity blocks: the next test)."""
    first, later, _ = runs
    argv = ["retrieve", str(first), str(later), "--signature", "tfidf-bow", "-k", "5"]
    argv += [
        "--db-poses",
        str(first / "gt_poses.csv"),
        "--query-poses",
        str(later / "gt_poses.csv"),
    ]
    one, many = _twice(argv, tmp_path / "m.csv", cluster)
    assert b"# ms_per_query" in one  # the only line that may differ
    assert _without_timing(many) == _without_timing(one)


def test_retrieve_blocks_on_the_workers(runs, cluster):
    """The similarity blocks and the query rows go to the workers (several blocks)."""
    from topomap.engine import DaskEngine
    from topomap.io.sequences import read_sequence
    from topomap.retrieval import retrieve

    first, later, _ = runs
    db, q = read_sequence(first), read_sequence(later)
    here = retrieve(db, q, "thumbnail", k=7, block=40)
    with distributed.Client(cluster, set_as_default=False) as client:
        there = retrieve(db, q, "thumbnail", k=7, block=40, engine=DaskEngine(client))
    assert np.array_equal(there.indices, here.indices)
    assert there.scores.dtype == here.scores.dtype
    assert np.array_equal(there.scores, here.scores)
    assert here.indices[:, 0].tolist() != [here.indices[0, 0]] * len(q)  # not degenerate


def test_extend_on_a_cluster(runs, cluster, tmp_path):
    from topomap.io.mapfile import load_map

    _, later, topo = runs
    one, many = _twice(
        ["extend", str(topo), str(later), "--no-cache"], tmp_path / "e.topomap", cluster
    )
    assert many == one
    assert len(load_map(tmp_path / "one-e.topomap")) == 2 * len(load_map(topo))


def test_localize_on_a_cluster(runs, cluster, tmp_path):
    _, later, topo = runs
    argv = ["localize", str(topo), str(later), "--no-cache"]
    one, many = _twice(argv, tmp_path / "loc.csv", cluster)
    assert many == one and one.count(b"\n") > 160


def test_vocabulary_train_on_a_cluster(runs, cluster, tmp_path):
    first, later, _ = runs
    argv = ["vocabulary", "train", str(first), str(later), "--levels", "3", "--no-cache"]
    one, many = _twice(argv, tmp_path / "v.voc", cluster)
    assert many == one and len(one) > 1000


@pytest.mark.parametrize(
    "argv",
    [
        ["retrieve", "DB", "Q", "--signature", "thumbnail"],
        ["extend", "MAP", "Q"],
        ["localize", "MAP", "Q"],
        ["vocabulary", "train", "DB"],
    ],
)
def test_engine_options_of_each_command(argv, tmp_path, capsys):
    out = str(tmp_path / "out")
    for bad in (["--workers", "0"], ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]):
        with pytest.raises(SystemExit) as exit_:  # argparse: before any input is read
            main([*argv, "-o", out, *bad])
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and "--workers" in err, bad
