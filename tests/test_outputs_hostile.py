"""Hostile outputs and a hostile environment, command by command.

Outputs that are links, FIFOs, standard output or one of the command's inputs; file names
that are not UTF-8; a feature cache with swapped or damaged entries or that cannot be
written; SIGTERM while a file or a folder is being written; out-of-range data and options.
Each case ends in the right file written, or one clear line and exit status 1.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from childproc import child_env, cli_process

from topomap.cli import main
from topomap.errors import InputError

# small and fast: a map of the tiny world builds in about a second
_FAST = ["-q", "--levels", "2", "--n-features", "60"]


def _run(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "topomap.cli", *argv],
        capture_output=True,
        env=child_env(),
        timeout=300,
        **kw,
    )


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _one_error_line(err: str, *parts: str) -> None:
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "error: " in lines[0], err
    assert "Traceback" not in err
    for part in parts:
        assert part in lines[0], lines[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A tiny synthetic sequence folder (80 frames of 96 x 72)."""
    from topomap.sim import simulate

    return simulate(
        tmp_path_factory.mktemp("tiny") / "w", frames=80, width=96, height=72, quiet=True
    )


@pytest.fixture(scope="module")
def tiny_map(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tinymap") / "w.topomap"
    assert main(["build", str(tiny), "-o", str(out), "--no-cache", *_FAST]) == 0
    return out


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): _sha(p) for p in folder.rglob("*") if p.is_file()}


# --- an output is written, never replaced: links, FIFOs, standard output, the umask ---------


def test_symlink_output_is_written_through(tiny_map, tmp_path, capsys):
    real = tmp_path / "real" / "w.json"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert main(["export", str(tiny_map), "--format", "json", "-o", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert json.loads(real.read_text())["format"] == "topomap-map-export"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["link.json", "real", "w.json"]
    # a dangling link: its target is created
    fig = tmp_path / "real" / "fig.png"
    (tmp_path / "fig.png").symlink_to(fig)
    assert main(["plot", str(tiny_map), "-o", str(tmp_path / "fig.png")]) == 0
    assert (tmp_path / "fig.png").is_symlink() and fig.read_bytes()[:4] == b"\x89PNG"


def test_fifo_output_is_written_directly(tiny_map, tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    assert main(["export", str(tiny_map), "--format", "json", "-o", str(fifo)]) == 0
    reader.join(30)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)  # still a FIFO, not a regular file
    assert json.loads(got[0])["format"] == "topomap-map-export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_dash_is_standard_output(tiny_map, tmp_path):
    out = _run("export", str(tiny_map), "--format", "json", "-o", "-")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["format"] == "topomap-map-export"
    assert b"wrote -" in out.stderr  # the message does not corrupt the output
    assert not (Path.cwd() / "-").exists()


def test_final_mode_honours_the_umask(tiny, tiny_map, tmp_path, capsys):
    old = os.umask(0o022)
    try:
        assert (
            main(["export", str(tiny_map), "--format", "json", "-o", str(tmp_path / "e.json")]) == 0
        )
        assert main(["plot", str(tiny_map), "-o", str(tmp_path / "p.png")]) == 0
        sim = tmp_path / "sim"
        assert (
            main(["simulate", str(sim), "--frames", "3", "--width", "32", "--height", "24", "-q"])
            == 0
        )
        os.umask(0o027)
        assert main(["export", str(tiny_map), "-o", str(tmp_path / "e.graphml")]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "e.json").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "p.png").stat().st_mode) == 0o644
    assert stat.S_IMODE(sim.stat().st_mode) == 0o755
    assert stat.S_IMODE((sim / "poses.csv").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "e.graphml").stat().st_mode) == 0o640


# --- an output that is an input is refused before any work ----------------------------------


def test_output_equal_to_an_input_is_refused(tiny, tiny_map, tmp_path, capsys):
    seq = tmp_path / "seq"
    shutil.copytree(tiny, seq)
    before = _snapshot(seq)
    capsys.readouterr()
    assert main(["build", str(seq), "-o", str(seq / "poses.csv"), "--no-cache", *_FAST]) == 1
    _one_error_line(capsys.readouterr().err, "poses.csv", "input sequence")
    assert main(["build", str(seq), "-o", str(seq / "images" / "x.png"), "--no-cache", *_FAST]) == 1
    _one_error_line(capsys.readouterr().err, "frame folder")
    assert _snapshot(seq) == before

    m = tmp_path / "m.topomap"
    shutil.copy(tiny_map, m)
    digest = _sha(m)
    assert main(["localize", str(m), str(seq), "-o", str(m), "-q", "--no-cache"]) == 1
    _one_error_line(capsys.readouterr().err, "is also an input")
    link = tmp_path / "link.csv"
    link.symlink_to(m)  # the same file through a link
    assert main(["localize", str(m), str(seq), "-o", str(link), "-q", "--no-cache"]) == 1
    _one_error_line(capsys.readouterr().err, "is also an input")
    assert _sha(m) == digest

    # the default output name is the input's with the format's suffix: world.json -> world.json
    world = tmp_path / "world.json"
    shutil.copy(tiny_map, world)
    assert main(["export", str(world), "--format", "json"]) == 1
    _one_error_line(capsys.readouterr().err, "world.json", "is also an input")
    assert _sha(world) == digest


# --- file names that are not UTF-8 ----------------------------------------------------------


def test_non_utf8_file_names_build_with_and_without_cache(tiny, tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, p in enumerate(sorted((tiny / "images").iterdir())[:40]):
        shutil.copy(p, frames / os.fsdecode(b"f\xff%03d.png" % i))
    args = ["build", str(frames), "--merge", "none", "--preset", "bow", *_FAST]
    assert main([*args, "-o", str(tmp_path / "a.map"), "--no-cache"]) == 0
    cache = ["--cache-dir", str(tmp_path / "cache")]
    assert main([*args, "-o", str(tmp_path / "b.map"), *cache]) == 0
    assert main([*args, "-o", str(tmp_path / "c.map"), *cache]) == 0  # from the cache
    assert "warning" not in capsys.readouterr().err
    from topomap.io.mapfile import load_map

    maps = [load_map(tmp_path / f"{n}.map") for n in "abc"]
    assert maps[0].names[0] == os.fsdecode(b"f\xff000")
    for m in maps[1:]:
        assert np.array_equal(m.regions, maps[0].regions)
    assert (
        main(
            [
                "localize",
                str(tmp_path / "a.map"),
                str(frames),
                "-o",
                str(tmp_path / "l.csv"),
                "-q",
                *cache,
            ]
        )
        == 0
    )
    assert os.fsencode(os.fsdecode(b"f\xff000")) in (tmp_path / "l.csv").read_bytes()
    if sys.version_info < (3, 11):
        pytest.skip("rerun-sdk needs Python >= 3.11")
    rrd = tmp_path / "v.rrd"
    assert main(["view", str(tmp_path / "a.map"), str(frames), "--save", str(rrd), "-q"]) == 0
    assert "warning" not in capsys.readouterr().err


# --- the feature cache: keyed by identity, checked on load, never required ------------------


def test_swapped_or_damaged_cache_chunk_is_detected_and_rebuilt(tiny, tmp_path, monkeypatch):
    from topomap import features as F
    from topomap.errors import TopomapWarning
    from topomap.io.sequences import read_sequence

    monkeypatch.setattr(F, "_CHUNK", 16)  # five chunks of the 80 frames
    seq = read_sequence(tiny)
    cfg = F.FeatureConfig(n_features=60)
    truth = F.extract_features(seq, cfg, quiet=True, workers=1)
    cache = tmp_path / "cache"
    F.extract_features(seq, cfg, cache_dir=cache, quiet=True, workers=1)
    chunks = sorted((cache / "features").iterdir(), key=lambda p: p.stat().st_mtime_ns)
    assert len(chunks) == 5
    shutil.copy(chunks[0], chunks[1])  # one chunk's features under another's key
    chunks[2].write_bytes(chunks[2].read_bytes()[:100])  # truncated
    with pytest.warns(TopomapWarning, match="not valid") as caught:
        again = F.extract_features(seq, cfg, cache_dir=cache, quiet=True, workers=1)
    assert len(caught) == 2
    for name in ("descriptors", "offsets", "keypoints", "histograms", "image_sizes"):
        assert np.array_equal(getattr(again, name), getattr(truth, name)), name
    # the entries were rewritten: a third run is clean
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        third = F.extract_features(seq, cfg, cache_dir=cache, quiet=True, workers=1)
    assert np.array_equal(third.descriptors, truth.descriptors)


def test_cache_key_follows_file_identity(tiny, tmp_path, monkeypatch):
    """A frame replaced by another file of the same size and time is not served stale."""
    from topomap import features as F
    from topomap.io.sequences import read_sequence

    seq_dir = tmp_path / "seq"
    shutil.copytree(tiny, seq_dir)
    cfg = F.FeatureConfig(n_features=60)
    cache = tmp_path / "cache"
    F.extract_features(read_sequence(seq_dir), cfg, cache_dir=cache, quiet=True, workers=1)
    import cv2

    a = seq_dir / "images" / "000000.png"
    st = a.stat()
    other = np.full((72, 96, 3), 128, np.uint8)
    cv2.rectangle(other, (20, 10), (60, 50), (0, 0, 0), -1)
    data = cv2.imencode(".png", other)[1].tobytes()
    assert len(data) < st.st_size
    tmp = a.with_name("swap.png")
    tmp.write_bytes(data + b"\0" * (st.st_size - len(data)))  # bytes after IEND are ignored
    os.utime(tmp, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(tmp, a)  # a new inode under the old name, same size and mtime
    assert a.stat().st_size == st.st_size and a.stat().st_mtime_ns == st.st_mtime_ns
    seq = read_sequence(seq_dir)
    got = F.extract_features(seq, cfg, cache_dir=cache, quiet=True, workers=1)
    fresh = F.extract_features(seq, cfg, quiet=True, workers=1)
    assert np.array_equal(got.descriptors, fresh.descriptors)


def test_unusable_cache_dir_warns_and_the_build_succeeds(tiny, tmp_path, capsys):
    not_a_folder = tmp_path / "cache"
    not_a_folder.write_text("a file where the cache folder should be")
    out = tmp_path / "m.map"
    assert main(["build", str(tiny), "-o", str(out), "--cache-dir", str(not_a_folder), *_FAST]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: feature cache") == 1 and "Traceback" not in err
    assert out.is_file()
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            assert main(["build", str(tiny), "-o", str(out), "--cache-dir", str(ro), *_FAST]) == 0
            assert "warning: feature cache" in capsys.readouterr().err
        finally:
            ro.chmod(0o700)


# --- no partial files: SIGTERM while writing, write_matches ---------------------------------

_SLOW_SAVE = r"""
import os, sys, time
from topomap.io.mapfile import load_map, save_map
real_fsync = os.fsync
def slow_fsync(fd):
    print("writing", flush=True)
    time.sleep(60)
os.fsync = slow_fsync
save_map(load_map(sys.argv[1]), sys.argv[2])
"""


def test_sigterm_during_a_map_save_leaves_no_temporary(tiny_map, tmp_path):
    out = tmp_path / "out" / "m.topomap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_SAVE, str(tiny_map), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=child_env(),
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline() == b"writing\n"
        assert any(out.parent.iterdir())  # the temporary exists
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM
    assert list(out.parent.iterdir()) == []


def test_sigterm_during_simulate_leaves_no_partial_folder(tmp_path):
    out = tmp_path / "sim"
    proc = cli_process(
        "simulate", str(out), "--frames", "2000", "--width", "32", "--height", "24", "-q",
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not any((tmp_path).glob(".sim.*.tmp/images/*.png")):
            assert proc.poll() is None and time.monotonic() < deadline, "simulate did not start"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    finally:
        proc.kill()
    assert proc.returncode in (1, 128 + signal.SIGTERM), proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_write_matches_is_atomic(tmp_path, monkeypatch):
    from topomap.io import retrieval_files as R
    from topomap.retrieval import Matches

    m = Matches(("q0", "q1"), np.array([[1, 0], [0, 1]]), np.ones((2, 2), np.float32),
                np.array([["b", "a"], ["a", "b"]]), n_db=2, signature="hog")  # fmt: skip
    out = R.write_matches(tmp_path / "m.csv", m)
    before = out.read_bytes()
    calls = iter(range(100))

    def failing(v):
        if next(calls) == 3:
            raise RuntimeError("disk on fire")
        return ""

    monkeypatch.setattr(R, "_num", failing)
    with pytest.raises(RuntimeError):
        R.write_matches(out, m)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv"]


# --- wrong output with status 0 -------------------------------------------------------------


def test_transitions_out_of_range_are_a_clear_error(tmp_path):
    from topomap.io.mapfile import export_map
    from topomap.viz.demo import demo_map

    topo = demo_map(40)
    bad = dataclasses.replace(topo, transitions=np.array([[0, topo.n_regions + 3, 1]], np.int64))
    with pytest.raises(InputError, match=f"names region {topo.n_regions + 3} of a map with"):
        export_map(bad, tmp_path / "g.graphml")
    assert list(tmp_path.iterdir()) == []


def test_plot_output_without_suffix_is_that_name(tiny_map, tmp_path, capsys):
    assert main(["plot", str(tiny_map), "-o", str(tmp_path / "figure")]) == 0
    assert f"wrote {tmp_path / 'figure'}\n" in capsys.readouterr().out
    assert (tmp_path / "figure").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure"]
    assert main(["plot", str(tiny_map), "-o", str(tmp_path / "f.svg")]) == 0
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:500]
    assert main(["plot", str(tiny_map), "-o", str(tmp_path / "f.xyz")]) == 1
    _one_error_line(capsys.readouterr().err, "f.xyz", "unknown figure format")


def test_query_size_mismatch_warns(tiny_map, tmp_path, capsys):
    from topomap.sim import simulate

    small = simulate(tmp_path / "q", frames=20, width=64, height=48, quiet=True)
    out = tmp_path / "l.csv"
    assert main(["localize", str(tiny_map), str(small), "-o", str(out), "-q", "--no-cache"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "not 96 x 72 like the map's (e.g. 64 x 48)" in err
    assert out.is_file()


def test_view_seq_of_another_run_warns(tiny, tiny_map, tmp_path, capsys):
    if sys.version_info < (3, 11):
        pytest.skip("rerun-sdk needs Python >= 3.11")
    from topomap.sim import simulate

    other = simulate(tmp_path / "t1", frames=80, width=96, height=72, traverse=1, quiet=True)
    rrd = tmp_path / "v.rrd"
    assert main(["view", str(tiny_map), str(tiny), "--save", str(rrd), "-q"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["view", str(tiny_map), str(other), "--save", str(rrd), "-q"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "not the sequence this map was built from" in err
    assert "timestamps differ" in err


# --- one line per failure, the traceback with --debug ---------------------------------------


def test_cli_failures_are_one_line(tiny, tiny_map, tmp_path, capsys):
    def fails(*argv: str, parts: tuple[str, ...] = ()) -> None:
        capsys.readouterr()
        assert main(list(argv)) == 1
        _one_error_line(capsys.readouterr().err, *parts)

    build = ["build", str(tiny), "--no-cache", *_FAST]
    fails(*build, "-o", str(tmp_path), parts=(str(tmp_path), "is a folder"))
    a_file = tmp_path / "file"
    a_file.write_text("x")
    fails(*build, "-o", str(a_file / "m.map"), parts=("m.map", "Not a directory"))
    fails(*build, "-o", str(tmp_path / ("x" * 300) / "m.map"), parts=("File name too long",))
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        fails(*build, "-o", str(ro / "m.map"), parts=("m.map", "Permission denied"))
    fails(*build, "-o", str(tmp_path / "m.map"), "--seed", "-1", parts=("seed must be",))
    fails(*build, "-o", str(tmp_path / "m.map"), "--n-features", "3000000000",
          parts=("n_features must be",))  # fmt: skip
    png = tiny / "images" / "000000.png"
    fails(*build, "-o", str(tmp_path / "m.map"), "--poses", str(png), parts=(str(png),))
    fails("evaluate", str(tiny_map), "--labels", str(png), parts=(str(png),))
    fails("evaluate-retrieval", str(png), "--radius", "1", parts=(str(png),))
    fails(
        "evaluate-localization", str(png), "--labels", str(tiny / "labels.txt"), parts=(str(png),)
    )
    fails("plot", str(tiny_map), "-o", str(tiny_map), parts=("is also an input",))
    fails("view", str(tiny_map), "--save", str(tiny_map), parts=("is also an input",))
    fails("plot", str(tiny_map), "-o", str(tmp_path / "p.png"), "--max-similarity", "99999999",
          parts=("--max-similarity must be",))  # fmt: skip
    fails("simulate", str(tmp_path / "big"), "--width", "100000", parts=("at most",))
    fails("simulate", str(tmp_path / "big"), "--seed", str(2**40), parts=("at most",))

    import cv2

    ones = tmp_path / "ones"
    ones.mkdir()
    for i in range(4):
        cv2.imwrite(str(ones / f"{i}.png"), np.zeros((1, 1, 3), np.uint8))
    fails("build", str(ones), "-o", str(tmp_path / "m.map"), "--merge", "none", "--preset", "bow",
          "--no-cache", parts=("0.png", "1 x 1 pixels"))  # fmt: skip
    assert not (tmp_path / "m.map").exists()


def test_unexpected_errors_ask_for_a_report_and_debug_shows_the_traceback(
    tiny_map, monkeypatch, capsys
):
    import topomap.io.mapfile as mf

    def broken(*a, **k):
        raise KeyError("region_colour")

    monkeypatch.setattr(mf, "export_map", broken)
    args = ["export", str(tiny_map), "-o", "never.graphml"]
    assert main(args) == 1
    err = capsys.readouterr().err
    _one_error_line(err, "internal error: KeyError", "please report", "--debug")
    assert main(["--debug", *args]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and ", in broken" in err
    assert err.strip().splitlines()[-1].startswith("topomap export: error: internal error")
    assert main([*args, "--debug"]) == 1  # after the command, too
    assert "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("exc", "line"),
    [
        (PermissionError(13, "Permission denied", "/x/m.map"), "/x/m.map: Permission denied"),
        (OSError(36, "File name too long", os.fsdecode(b"a\xff")), "a\\xff: File name too long"),
        (BrokenPipeError(32, "Broken pipe"), "broken pipe"),
        (UnicodeDecodeError("utf-8", b"\x89", 0, 1, "invalid start byte"), "not valid UTF-8"),
        (RecursionError("maximum recursion depth exceeded"), "nested too deeply"),
        (MemoryError(), "out of memory"),
        (OverflowError("int too large to convert to float"), "out of range"),
    ],
)
def test_foreseeable_exceptions_are_described(exc, line):
    from topomap.cli import describe_error

    assert line in describe_error(exc)


def test_opencv_errors_are_described():
    import cv2

    from topomap.cli import describe_error

    try:
        cv2.resize(np.zeros((1, 1), np.uint8), (0, 0), fx=0, fy=0)
    except cv2.error as exc:
        assert describe_error(exc).startswith("OpenCV cannot process an image (")
    else:
        pytest.skip("this OpenCV accepts the call")


def test_broken_pipe_is_one_line(tiny_map):
    args = ("export", str(tiny_map), "--format", "json", "-o", "-")
    proc = cli_process(*args, stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader goes away before the output is written
    err = proc.stderr.read().decode()
    assert proc.wait(60) == 1
    _one_error_line(err, "broken pipe")
