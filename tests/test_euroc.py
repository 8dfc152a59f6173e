"""EuRoC / ASL folders: nanosecond stamps, ground truth by time, clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.io.formats.euroc import read_euroc
from topomap.io.sequences import detect_format, read_sequence

T0 = 1_403_636_579_763_555_584  # a EuRoC MH_01 stamp: beyond float64's integer range


def _euroc(root, n=5, pose_rows=None, source="state_groundtruth_estimate0"):
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    lines = ["#timestamp [ns],filename"]
    for i in range(n):
        t = T0 + i * 50_000_000
        rand = np.random.default_rng(i).integers(0, 256, (120, 160), dtype=np.uint8)
        img = cv2.GaussianBlur(rand, (3, 3), 0)
        img[0, 0] = 10 * i  # tells the frames apart
        cv2.imwrite(str(cam / "data" / f"{t}.png"), img)
        lines.append(f"{t},{t}.png")
    (cam / "data.csv").write_text("\n".join(lines) + "\n")
    gt = root / "mav0" / source
    gt.mkdir()
    rows = pose_rows if pose_rows is not None else range(n)
    head = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], ..."
    body = []
    for i in rows:
        yaw = 0.1 * i
        body.append(
            f"{T0 + i * 50_000_000 + 1_000_000},{i},{2 * i},0.5,"
            f"{np.cos(yaw / 2)},0,0,{np.sin(yaw / 2)},0,0,0"
        )
    (gt / "data.csv").write_text(head + "\n" + "\n".join(body) + "\n")
    return root


def test_frames_times_and_ground_truth(tmp_path):
    root = _euroc(tmp_path / "MH")
    assert detect_format(root) == "euroc" and detect_format(root / "mav0") == "euroc"
    seq = read_sequence(root)
    assert len(seq) == 5 and seq.names[0] == str(T0)
    np.testing.assert_allclose(np.diff(seq.timestamps), 0.05, atol=1e-6)
    np.testing.assert_allclose(seq.positions, [[i, 2 * i, 0.5] for i in range(5)])
    np.testing.assert_allclose(seq.headings, 0.1 * np.arange(5), atol=1e-9)
    assert seq.image(3)[0, 0, 0] == 30


def test_position_only_leica(tmp_path):
    root = tmp_path / "V1"
    _euroc(root)
    (root / "mav0" / "state_groundtruth_estimate0" / "data.csv").unlink()
    (root / "mav0" / "state_groundtruth_estimate0").rmdir()
    leica = root / "mav0" / "leica0"
    leica.mkdir()
    rows = [f"{T0 + i * 50_000_000},{i},0,0" for i in range(5)]
    (leica / "data.csv").write_text(
        "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m]\n" + "\n".join(rows) + "\n"
    )
    seq = read_euroc(root)
    assert seq.headings is None and seq.positions[:, 0].tolist() == [0, 1, 2, 3, 4]


def test_unmatched_frames(tmp_path):
    root = _euroc(tmp_path / "MH", pose_rows=[0, 1, 2])
    with pytest.raises(InputError, match=f"no pose within 0.02 s of frame {T0 + 150_000_000}"):
        read_euroc(root)
    assert len(read_euroc(root, unmatched="drop")) == 3


def test_bad_tables(tmp_path):
    with pytest.raises(InputError, match="not a EuRoC / ASL folder"):
        read_euroc(tmp_path)
    root = _euroc(tmp_path / "MH")
    table = root / "mav0" / "cam0" / "data.csv"
    table.write_text(table.read_text() + "12.5,x.png\n")
    with pytest.raises(InputError, match=r"line 7: timestamp '12\.5' is not whole nanoseconds"):
        read_euroc(root)


def test_cli_reader_options(tmp_path):
    import subprocess
    import sys

    from childproc import child_env

    root = _euroc(tmp_path / "MH", n=8)
    env = {**child_env(), "TOPOMAP_CACHE": str(tmp_path / "cache")}

    def build(*extra):
        out = tmp_path / "m.topomap"
        cmd = [sys.executable, "-m", "topomap.cli", "build", str(root), "-o", str(out)]
        return subprocess.run(
            [*cmd, "--levels", "2", "-q", *extra], capture_output=True, text=True, env=env
        )

    strict = build("--max-time-diff", "0.0001")
    assert strict.returncode == 1 and "no pose within 0.0001 s of frame" in strict.stderr
    dropped = build("--max-time-diff", "0.0001", "--unmatched", "drop")
    assert dropped.returncode == 1 and "no frame is within 0.0001 s of a pose" in dropped.stderr
    ok = build("--max-time-diff", "0.01")
    assert ok.returncode == 0, ok.stderr
