"""The build engines: a Dask build writes the same map file, byte for byte, as a one-process one.

The file comparison runs ``topomap build --workers 2`` in a child process: a real
``LocalCluster`` of two single-threaded worker processes (``processes=True``), so every item,
result and error crosses a process boundary as it does on a cluster. The child has a timeout,
so a stuck cluster fails the test instead of hanging the run. The stage-level checks share one
two-worker cluster of threads (``processes=False``: it starts in about a second); items are
still sent through the scheduler and gathered in order there.
"""

from __future__ import annotations

import pickle
import socket
import subprocess
import sys

import numpy as np
import pytest
from childproc import child_env

from topomap.cli import main
from topomap.engine import LocalEngine, dask_engine, require_dask
from topomap.errors import InputError, MapFileError, TopomapError

distributed = pytest.importorskip("distributed")

# seconds a child build may take before the test fails (it takes well under a minute)
CHILD_TIMEOUT = 600


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """200 frames of the synthetic world, 160 x 120 (two feature chunks of 128 frames)."""
    from topomap.sim import simulate

    folder = tmp_path_factory.mktemp("engine") / "w"
    return simulate(folder, frames=200, width=160, height=120, quiet=True)


@pytest.fixture(scope="module")
def engine():
    """A DaskEngine on two worker threads, closed after the module's tests."""
    with dask_engine(workers=2, processes=False, timeout=120) as e:
        yield e


@pytest.mark.slow
def test_workers_2_writes_the_same_map_file_as_one_process(seq, tmp_path):
    one = tmp_path / "one.topomap"
    assert main(["build", str(seq), "-o", str(one), "--no-cache", "-q"]) == 0
    two = tmp_path / "two.topomap"
    argv = ["build", str(seq), "-o", str(two), "--no-cache", "-q", "--workers", "2"]
    done = subprocess.run(
        [sys.executable, "-m", "topomap.cli", *argv],
        env=child_env(),
        capture_output=True,
        timeout=CHILD_TIMEOUT,
    )
    assert done.returncode == 0, done.stderr.decode(errors="replace")
    assert two.read_bytes() == one.read_bytes()


def test_features_words_and_region_vocabularies_on_workers(seq, engine, tmp_path):
    from topomap.features import FeatureConfig, extract_features
    from topomap.io.sequences import read_sequence
    from topomap.region_vocabularies import fit_region_vocabularies
    from topomap.vocabulary import VocabularyTree

    s = read_sequence(seq)
    config = FeatureConfig(n_features=100)
    here = extract_features(s, config, quiet=True)
    cache = tmp_path / "cache"
    there = extract_features(s, config, cache_dir=cache, quiet=True, engine=engine)
    again = extract_features(s, config, cache_dir=cache, quiet=True, engine=engine)  # cached
    for fs in (there, again):
        for name in ("keypoints", "responses", "descriptors", "offsets", "sizes", "histograms"):
            assert np.array_equal(getattr(fs, name), getattr(here, name)), name
        assert np.array_equal(fs.image_sizes, here.image_sizes)

    def tree():
        return VocabularyTree(4, 3, seed=3, max_descriptors=5000)

    local_bow, local_words = tree().fit_transform(here.descriptors, here.offsets, return_words=True)
    fitted = tree()
    bow, words = fitted.fit_transform(
        here.descriptors, here.offsets, return_words=True, engine=engine
    )
    assert np.array_equal(words, local_words) and (bow != local_bow).nnz == 0
    again_bow, again_words = fitted.transform_words(here.descriptors, here.offsets, engine=engine)
    assert np.array_equal(again_words, words) and (again_bow != bow).nnz == 0

    regions = here.frame_of_row() * 5 // len(here)  # five regions of consecutive frames
    paths = fitted.ancestors(words)
    floats = here.descriptors[:, :8].astype(np.float32)  # the k-means (L2) path too
    for desc, binary, p in ((here.descriptors, True, paths), (floats, False, None)):
        a = fit_region_vocabularies(desc, regions, binary, seed=7, paths=p)
        b = fit_region_vocabularies(desc, regions, binary, seed=7, paths=p, engine=engine)
        (meta_a, arrays_a), (meta_b, arrays_b) = a.to_arrays(), b.to_arrays()
        assert meta_a == meta_b and arrays_a.keys() == arrays_b.keys()
        for k, v in arrays_a.items():
            assert np.array_equal(v, arrays_b[k]), k


def test_frame_local_signatures_on_chunks_of_frames(seq, engine):
    from topomap.io.sequences import read_sequence
    from topomap.signatures import FrameData, create_signature, transform_frames

    data = FrameData(read_sequence(seq))
    for name in ("thumbnail", "hog", "colour-thumbnail"):
        sig = create_signature(name)
        assert sig.frame_local
        here = transform_frames(sig, data)
        there = transform_frames(sig, data, engine, chunk=64)  # four chunks
        assert there.dtype == here.dtype and np.array_equal(there, here), name


def _inverse(x: float) -> float:
    return 1 / x


def test_map_keeps_item_order_and_raises_a_task_error(engine):
    assert engine.distributed and engine.workers == 2
    assert engine.map(pow, list(range(20)), shared={"exp": 2}) == [i * i for i in range(20)]
    assert engine.map(abs, []) == []
    with pytest.raises(ZeroDivisionError):
        engine.map(_inverse, [1, 0, 2])
    assert LocalEngine(3).map(int, ["ff", "10"], shared={"base": 16}) == [255, 16]


def test_errors_survive_the_trip_from_a_worker():
    for exc in (InputError("a/b.png", "cannot decode"), MapFileError(None, "truncated")):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc)
        assert back.path == exc.path and back.problem == exc.problem


def test_unreachable_scheduler_is_one_line_naming_it():
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(InputError) as caught, dask_engine(scheduler=address, timeout=1):
        pass
    message = str(caught.value)
    assert address in message and "\n" not in message


def test_cli_usage_and_connection_errors(seq, tmp_path, capsys):
    out = str(tmp_path / "m.topomap")
    with pytest.raises(SystemExit) as exit_:
        main(["build", str(seq), "-o", out, "--workers", "0"])
    assert exit_.value.code == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["build", str(seq), "-o", out, "--workers", "2", "--scheduler", "x:1"]) == 2
    capsys.readouterr()
    assert main(["build", str(seq), "-o", out, "-q", "--scheduler", "nowhere"]) == 1
    err = capsys.readouterr().err.strip()
    assert "nowhere" in err and "scheduler" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.topomap").exists()


def test_without_dask_the_error_says_how_to_install_it(seq, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(TopomapError, match="pip install"):
        require_dask()
    out = str(tmp_path / "m.topomap")
    assert main(["build", str(seq), "-o", out, "-q", "--workers", "2"]) == 1
    err = capsys.readouterr().err.strip()
    assert "pip install" in err and "dask" in err and len(err.splitlines()) == 1


def test_a_bad_image_read_by_a_worker_is_the_usual_error(seq, engine, tmp_path):
    from topomap.features import extract_features
    from topomap.io.sequences import read_sequence
    from topomap.types import Sequence

    good = read_sequence(seq).image_paths[:2]
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png")
    s = Sequence(("a", "b", "c"), (*good, bad), np.arange(3.0))
    with pytest.raises(InputError, match="not a readable image") as caught:
        extract_features(s, quiet=True, engine=engine)
    assert caught.value.path == bad
