"""One flag name per concept: old spellings still work, with a note; every --help has an example."""

from __future__ import annotations

import pytest

from topomap.cli import EXAMPLES, main

FAST = ["--levels", "2", "--consensus", "1", "-q", "--no-cache"]
COMMANDS = [c for c in [*EXAMPLES, "view", "plot"] if " " not in c]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from topomap.sim import simulate

    return simulate(
        tmp_path_factory.mktemp("flags") / "w", frames=80, width=160, height=120, quiet=True
    )


@pytest.fixture(scope="module")
def built(seq, tmp_path_factory):
    out = tmp_path_factory.mktemp("flags-map") / "w.topomap"
    assert main(["build", str(seq), *FAST, "-o", str(out)]) == 0
    return out


def _help(capsys, *argv: str) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_help_ends_with_an_example(capsys, command):
    text = _help(capsys, command)
    assert "\nexample:\n  topomap " + command in text
    assert text.rstrip().splitlines()[-1].lstrip().startswith("topomap ")
    if command not in (
        "inspect",
        "evaluate",
        "evaluate-localization",
        "evaluate-retrieval",
        "vocabulary",
    ):
        assert "(default: " in text  # options with defaults show them


@pytest.mark.parametrize("command", ["train", "export"])
def test_vocabulary_subcommands_have_examples(capsys, command):
    text = _help(capsys, "vocabulary", command)
    assert "\nexample:\n  topomap vocabulary " + command in text


def test_every_command_has_an_example(capsys):
    import re

    listed = re.search(r"\{([a-z,-]+)\}", _help(capsys))
    assert listed is not None
    assert set(listed.group(1).split(",")) <= set(COMMANDS)


def test_top_level_help_has_an_example(capsys):
    assert "example:" in _help(capsys)


def test_deprecated_aliases_are_hidden_from_help(capsys):
    assert "--labels-file" not in _help(capsys, "build")
    assert "--sequence" not in _help(capsys, "retrieve")
    assert "--poses" not in _help(capsys, "evaluate-retrieval")
    assert "--seq " not in _help(capsys, "view")


def test_build_labels_and_old_labels_file(seq, tmp_path, capsys):
    labels = tmp_path / "labels.txt"
    labels.write_text((seq / "labels.txt").read_text().replace(" CR", " hall"))
    new, old = tmp_path / "new.topomap", tmp_path / "old.topomap"
    capsys.readouterr()
    assert main(["build", str(seq), *FAST, "--labels", str(labels), "-o", str(new)]) == 0
    assert "deprecated" not in capsys.readouterr().err
    assert main(["build", str(seq), *FAST, "--labels-file", str(labels), "-o", str(old)]) == 0
    err = capsys.readouterr().err
    assert "--labels-file is deprecated: use --labels" in err and len(err.splitlines()) == 1
    assert new.read_bytes() == old.read_bytes()
    from topomap.io.mapfile import load_map

    assert "hall" in set(load_map(new).labels or ())


def test_retrieve_seqslam_and_old_sequence(seq, tmp_path, capsys):
    args = ["retrieve", str(seq), str(seq), "--signature", "thumbnail", "-k", "3", "-q"]
    new, old = tmp_path / "new.csv", tmp_path / "old.csv"
    assert main([*args, "--seqslam", "5", "-o", str(new)]) == 0
    capsys.readouterr()
    assert main([*args, "--sequence", "5", "-o", str(old)]) == 0
    assert "--sequence is deprecated: use --seqslam" in capsys.readouterr().err

    def rows(p):  # the header's timings differ
        return [line for line in p.read_text().splitlines() if not line.startswith("#")]

    assert rows(new) == rows(old)


def test_evaluate_retrieval_radius_alone_and_old_poses_switch(seq, tmp_path, capsys):
    m = tmp_path / "m.csv"
    retrieve = ["retrieve", str(seq), str(seq), "--signature", "thumbnail", "-o", str(m), "-q"]
    assert main(retrieve) == 0
    capsys.readouterr()
    assert main(["evaluate-retrieval", str(m), "--radius", "1", "--json"]) == 0
    new = capsys.readouterr()
    assert main(["evaluate-retrieval", str(m), "--poses", "--radius", "1", "--json"]) == 0
    old = capsys.readouterr()
    assert new.out == old.out and "--poses is deprecated" in old.err
    assert main(["evaluate-retrieval", str(m)]) == 2  # no ground truth: a usage error
    err = capsys.readouterr().err
    assert "--gt FILE or --radius" in err and len(err.splitlines()) == 1


def test_view_sequence_positional_and_old_seq(seq, built, tmp_path, capsys):
    pytest.importorskip("rerun")
    for argv in (
        [str(built), str(seq), "--save"],
        [str(built), "--seq", str(seq), "--save"],
        [str(built), "--camera-every", "40", "--save"],  # SEQUENCE after the options
    ):
        rrd = tmp_path / f"{len(argv)}-{argv[1][:2]}.rrd"
        args = ["view", *argv, str(rrd), "-q"]
        if "--camera-every" in argv:
            args.append(str(seq))
        capsys.readouterr()
        assert main(args) == 0, argv
        assert rrd.stat().st_size > 0
        assert ("--seq is deprecated" in capsys.readouterr().err) == ("--seq" in argv)
    capsys.readouterr()
    both = ["view", str(built), str(seq), "--seq", str(seq), "--save", str(tmp_path / "x.rrd")]
    assert main(both) == 2
    assert "not both" in capsys.readouterr().err


def test_usage_errors_exit_2(seq, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["build", str(seq), "--levels", "x"])
    assert exit_.value.code == 2
    with pytest.raises(SystemExit) as exit_:
        main(["view", "m.topomap", "a", "b", "--save", "x.rrd"])
    assert exit_.value.code == 2
    capsys.readouterr()
    assert main(["build", str(seq)]) == 2
    bad_param = ["retrieve", str(seq), str(seq), "--param", "nokey", "-o", "x.csv", "-q"]
    assert main(bad_param) == 2
    assert "key=value" in capsys.readouterr().err
