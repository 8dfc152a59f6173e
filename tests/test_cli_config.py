"""``topomap build --config FILE`` and ``--print-config``: files, precedence, errors."""

from __future__ import annotations

import json

import pytest

from topomap.cli import main
from topomap.io.configfile import config_to_toml, read_config
from topomap.mapping import PRESETS, MapConfig

FAST = ["--levels", "2", "--consensus", "1", "-q", "--no-cache"]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from topomap.sim import simulate

    return simulate(
        tmp_path_factory.mktemp("cfg") / "w", frames=80, width=160, height=120, quiet=True
    )


def _printed(capsys, *argv: str) -> str:
    capsys.readouterr()
    assert main(["build", *argv, "--print-config"]) == 0
    return capsys.readouterr().out


def test_printed_config_builds_the_same_map_bytes(seq, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(_printed(capsys, str(seq), *FAST))
    a, b = tmp_path / "a.topomap", tmp_path / "b.topomap"
    assert main(["build", str(seq), "--config", str(cfg), "-o", str(a), "-q", "--no-cache"]) == 0
    assert main(["build", str(seq), *FAST, "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_print_config_lists_every_field_as_toml_or_json(capsys):
    text = _printed(capsys, "--levels", "3", "--no-keep-features")
    keys = [line.split(" = ")[0] for line in text.splitlines()]
    assert keys == [f.name for f in MapConfig.__dataclass_fields__.values()]
    assert "levels = 3" in text and "keep_features = false" in text
    capsys.readouterr()
    assert main(["build", "--print-config", "--print-format", "json", "--preset", "paper"]) == 0
    assert MapConfig.from_dict(json.loads(capsys.readouterr().out)) == PRESETS["paper"]


def test_precedence_defaults_then_file_then_flags(tmp_path, capsys):
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"levels": 3, "knn": 7, "signature_params": {"k": 2}}))
    text = _printed(capsys, "--config", str(cfg), "--knn", "9")
    assert "levels = 3" in text and "knn = 9" in text and "branching = 10" in text
    assert "signature_params = { k = 2 }" in text


def test_toml_round_trip_of_every_preset(tmp_path):
    for name, config in PRESETS.items():
        p = tmp_path / f"{name}.toml"
        p.write_text(config_to_toml(config))
        assert read_config(p, MapConfig()) == config
    odd = MapConfig(signature="x", signature_params=(("a b", 'q"\\'), ("n", [1, 2.5])))
    p.write_text(config_to_toml(odd))
    assert read_config(p, MapConfig()) == MapConfig(
        signature="x", signature_params=(("a b", 'q"\\'), ("n", [1, 2.5]))
    )


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("lvls = 3\n", "unknown key 'lvls'"),
        ('levels = "3"\n', "key 'levels': expected a whole number"),
        ("levels = 3.5\n", "key 'levels': expected a whole number"),
        ("resolution = true\n", "key 'resolution': expected a number"),
        ("keep_features = 1\n", "key 'keep_features': expected true or false"),
        ("merge = 3\n", "key 'merge': expected a string"),
        ("signature_params = 3\n", "key 'signature_params'"),
        ("levels = 99\n", "levels must be"),
        ('projection = "fisheye"\n', "projection must be 'auto', 'perspective' or 'equirect'"),
        ("levels = \n", "not valid TOML"),
    ],
)
def test_bad_config_files_are_one_line_errors(seq, tmp_path, capsys, text, expected):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    capsys.readouterr()
    code = main(["build", str(seq), "--config", str(cfg), "-o", str(tmp_path / "m"), "-q"])
    err = capsys.readouterr().err
    assert code == 1 and len(err.splitlines()) == 1
    assert str(cfg) in err and expected in err
    assert not (tmp_path / "m").exists()


def test_json_and_suffix_errors(tmp_path, capsys):
    for name, text, expected in [
        ("c.json", "[1]", "one object"),
        ("c.json", "{", "not valid JSON"),
        ("c.yaml", "levels: 3", "ends in .toml or .json"),
    ]:
        cfg = tmp_path / name
        cfg.write_text(text)
        capsys.readouterr()
        assert main(["build", "--config", str(cfg), "--print-config"]) == 1
        err = capsys.readouterr().err
        assert expected in err and str(cfg) in err and len(err.splitlines()) == 1


def test_build_without_sequence_or_output_is_a_usage_error(seq, capsys):
    capsys.readouterr()
    assert main(["build", str(seq), "-q"]) == 2
    err = capsys.readouterr().err
    assert "-o/--output" in err and len(err.splitlines()) == 1


# --- --time-offset -------------------------------------------------------------------------


def _tum_copy(seq, root, shift: float = 0.0):
    """The simulated sequence as a TUM folder (rgb.txt, groundtruth.txt), poses ``shift`` later."""
    import math
    import shutil

    from topomap.io.sequences import read_sequence

    s = read_sequence(seq)
    (root / "rgb").mkdir(parents=True)
    rgb, gt = [], []
    for name, t, p, h in zip(s.names, s.timestamps, s.positions, s.headings, strict=True):
        shutil.copy(seq / "images" / f"{name}.png", root / "rgb" / f"{name}.png")
        rgb.append(f"{t:.6f} rgb/{name}.png")
        q = f"0 0 {math.sin(h / 2):.9f} {math.cos(h / 2):.9f}"
        gt.append(f"{t + shift:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {q}")
    (root / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    shutil.copy(seq / "labels.txt", root / "labels.txt")
    return root


def test_time_offset_undoes_a_shifted_pose_clock(seq, tmp_path, capsys):
    plain = _tum_copy(seq, tmp_path / "plain")
    shifted = tmp_path / "shifted.txt"
    _tum_copy(seq, tmp_path / "s", shift=0.5)
    shifted.write_text((tmp_path / "s" / "groundtruth.txt").read_text())
    a, b = tmp_path / "a.topomap", tmp_path / "b.topomap"
    assert main(["build", str(plain), *FAST, "-o", str(a)]) == 0
    args = ["build", str(plain), *FAST, "--poses", str(shifted), "-o", str(b)]
    capsys.readouterr()
    assert main(args) == 1  # 0.5 s apart: no pose within --max-time-diff
    assert "no pose within 0.02 s" in capsys.readouterr().err
    assert main([*args, "--time-offset", "-0.5"]) == 0
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("command", ["build", "localize", "retrieve", "view"])
def test_time_offset_on_every_command_that_reads_poses(capsys, command):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "--time-offset SECONDS" in text and "--max-time-diff" in text


def test_time_offset_is_ignored_with_a_warning_where_poses_are_not_timed(seq):
    from topomap.errors import TopomapWarning
    from topomap.io.sequences import read_sequence

    with pytest.warns(TopomapWarning, match="time_offset 0.5 s has no effect"):
        read_sequence(seq, time_offset=0.5)
