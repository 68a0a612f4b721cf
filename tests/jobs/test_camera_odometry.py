from __future__ import annotations

import numpy as np
import pytest

from evo_toolkit.cli import main
from evo_toolkit.trajectory.io import read_tum


def _events_txt(path, n=3000, h=128, w=128, seconds=0.4):  # the model needs >= 128 x 128
    rng = np.random.default_rng(0)
    t = np.sort(rng.integers(0, int(seconds * 1e6), n))
    x, y, p = rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n)
    path.write_text(f"{w} {h}\n" + "".join(f"{a / 1e6:.6f} {b} {c} {d}\n" for a, b, c, d in zip(t, x, y, p)))
    return path


@pytest.mark.slow
def test_odometry_on_a_camera_file(tmp_path, capsys):
    data = _events_txt(tmp_path / "events.txt")
    out = tmp_path / "odo"
    args = ["odometry", "--data", str(data), "--output", str(out), "--intrinsics", "100", "100", "64", "64",
            "--frame-rate-hz", "10", "--num-bins", "15"]  # fmt: skip
    assert main(args) == 0
    traj = read_tum(out / "events_estimate.tum")
    assert len(traj) == 3 and np.isfinite(traj.poses.numpy()).all()  # 4 windows of 100 ms: 2 pairs + start
    assert (out / "events.h5").is_file() and "no ground truth" in capsys.readouterr().out


def test_conversion_cached_until_the_source_changes(tmp_path, capsys):
    from evo_toolkit.jobs.camera_odometry import _cached_h5, is_event_file

    data = _events_txt(tmp_path / "events.txt", n=50)
    assert is_event_file(data) and not is_event_file(tmp_path)
    h5 = _cached_h5(data, tmp_path / "o", None, None, progress=False)
    assert _cached_h5(data, tmp_path / "o", None, None, progress=False) == h5
    assert "reusing" in capsys.readouterr().out
    _events_txt(data, n=60)
    _cached_h5(data, tmp_path / "o", None, None, progress=False)
    assert "converted" in capsys.readouterr().out
    assert _cached_h5(h5, tmp_path / "p", None, None, progress=False) == h5  # an .h5 is used as it is


def test_exception(tmp_path, capsys):
    data = _events_txt(tmp_path / "events.txt", n=10)
    assert main(["odometry", "--data", str(data), "--output", str(tmp_path / "o")]) == 2
    assert "--intrinsics" in capsys.readouterr().err
    folder = tmp_path / "folder"
    folder.mkdir()
    assert main(["odometry", "--data", str(folder), "--intrinsics", "1", "1", "1", "1"]) == 2
    assert "only for a camera recording" in capsys.readouterr().err


@pytest.mark.parametrize("flag", [["--flow-source", "ground_truth"]])
def test_exception_ground_truth_options(tmp_path, capsys, flag):
    data = _events_txt(tmp_path / "events.txt", n=10)
    assert main(["odometry", "--data", str(data), "--intrinsics", "1", "1", "1", "1", *flag]) == 2
    assert "ground-truth flow" in capsys.readouterr().err
