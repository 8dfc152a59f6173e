"""The command line end to end on a small synthetic world: outputs, errors, no side effects."""

from __future__ import annotations

import hashlib
import json

import pytest

from topomap.cli import main


@pytest.fixture(scope="module")
def built(small_world, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "w.topomap"
    assert (
        main(["build", str(small_world), "-o", str(out), "-q", "--levels", "3", "--no-cache"]) == 0
    )
    return out


def test_build_evaluate_export(built, small_world, tmp_path, capsys):
    capsys.readouterr()
    assert main(["evaluate", str(built), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_places"] == 7 and -1 <= report["ari"] <= 1
    assert main(["evaluate", str(built), "--labels", str(small_world / "labels.txt")]) == 0
    assert "mis-clustered" in capsys.readouterr().out
    assert main(["export", str(built), "--format", "json", "-o", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["format"] == "topomap-map-export"


def test_localize_leaves_the_map_unchanged(built, small_world, tmp_path, capsys):
    from topomap.io.localization_files import read_localization_csv
    from topomap.io.mapfile import load_map

    before = hashlib.sha256(built.read_bytes()).hexdigest()
    regions = load_map(built).regions
    for method in ("feature", "bow"):
        out = tmp_path / f"{method}.csv"
        args = ["localize", str(built), str(small_world), "-o", str(out), "-q", "--no-cache"]
        assert main([*args, "--method", method, "--search", "approx"]) == 0
        capsys.readouterr()
        labels = str(small_world / "labels.txt")
        assert main(["evaluate-localization", str(out), "--labels", labels, "--json"]) == 0
        score = json.loads(capsys.readouterr().out)
        assert score["n_frames"] == len(regions)
        # sanity: the map's own frames land in their own region
        own = (read_localization_csv(out).region == regions).mean()
        assert own >= (0.99 if method == "feature" else 0.9), (method, own)
    assert hashlib.sha256(built.read_bytes()).hexdigest() == before


def test_bow_voting_without_region_vocabularies_is_a_clear_error(small_world, tmp_path, capsys):
    m = tmp_path / "novocab.topomap"
    args = ["build", str(small_world), "-o", str(m), "-q", "--levels", "2", "--no-cache"]
    assert main([*args, "--region-vocabulary-alpha", "0"]) == 0
    capsys.readouterr()
    out = tmp_path / "r.csv"
    code = main(["localize", str(m), str(small_world), "-o", str(out), "--method", "bow", "-q"])
    err = capsys.readouterr().err
    assert code == 1 and "no per-region vocabularies" in err and "\n" == err[-1]
    assert not out.exists()


def test_bad_inputs_give_one_line_errors(tmp_path, capsys):
    assert main(["build", str(tmp_path / "nowhere"), "-o", str(tmp_path / "m"), "-q"]) == 1
    err = capsys.readouterr().err.strip()
    assert "nowhere" in err and len(err.splitlines()) == 1
    (tmp_path / "bad.topomap").write_bytes(b"PK\x03\x04garbage")
    assert main(["evaluate", str(tmp_path / "bad.topomap")]) == 1
    assert "bad.topomap" in capsys.readouterr().err


def test_retrieve_and_evaluate_retrieval(small_world, tmp_path, capsys):
    out = tmp_path / "m.csv"
    gt = str(small_world / "gt_poses.csv")
    args = ["retrieve", str(small_world), str(small_world), "--signature", "thumbnail"]
    assert main([*args, "-o", str(out), "-q", "--db-poses", gt, "--query-poses", gt]) == 0
    capsys.readouterr()
    assert main(["evaluate-retrieval", str(out), "--radius", "1", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["recall_at"]["1"] == 1.0  # every frame retrieves itself (distance 0)


def test_retrieve_params_go_to_the_signature(small_world, tmp_path, capsys):
    from topomap.io.retrieval_files import read_matches
    from topomap.io.sequences import read_sequence
    from topomap.retrieval import retrieve
    from topomap.signatures import create_signature

    out = tmp_path / "m.csv"
    args = ["retrieve", str(small_world), str(small_world), "--signature", "hog", "-q"]
    # hog's `block` (cells per block), not retrieve()'s block of queries
    assert main([*args, "--param", "block=1", "-o", str(out)]) == 0
    seq = read_sequence(small_world)
    want = retrieve(seq, seq, create_signature("hog", block=1))
    assert read_matches(out).indices.tolist() == want.indices.tolist()
    capsys.readouterr()
    assert main([*args, "--param", "k=3", "-o", str(tmp_path / "k.csv")]) == 1
    err = capsys.readouterr().err
    assert "'k'" in err and "internal error" not in err


def test_simulate_random_building(tmp_path, capsys):
    out = tmp_path / "r"
    args = ["simulate", str(out), "--building", "random", "--world-seed", "42", "-q"]
    assert main([*args, "--frames", "5", "--width", "48", "--height", "36"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["building"] == "random" and manifest["world_seed"] == 42
    assert manifest["params"]["plan"]["name"] == "random"
    assert len(list((out / "images").glob("*.png"))) == 5
    capsys.readouterr()
    with pytest.raises(SystemExit):  # argparse rejects an unknown building
        main(["simulate", str(tmp_path / "x"), "--building", "castle"])
    assert "invalid choice" in capsys.readouterr().err
