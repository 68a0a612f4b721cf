from __future__ import annotations

import numpy as np
import pytest
import torch
from evo.tools import file_interface

from evo_toolkit.trajectory import Trajectory, read_kitti, read_kitti_poses, read_tum, write_kitti, write_tum
from evo_toolkit.utils.errors import DataFormatError
from trajectory.helpers import random_poses


@pytest.fixture
def traj():
    P = random_poses(np.random.default_rng(0), 25)
    ts = 1_305_031_102_175_304 + np.arange(25, dtype=np.int64) * 33_333  # epoch µs (TUM RGB-D style)
    return Trajectory(ts, P)


class TestTUM:
    def test_roundtrip(self, traj, tmp_path):
        p = write_tum(tmp_path / "sub" / "est.txt", traj)
        back = read_tum(p)
        assert torch.equal(back.timestamps_us, traj.timestamps_us)
        torch.testing.assert_close(back.poses, traj.poses, atol=1e-12, rtol=0)
        assert not list((tmp_path / "sub").glob("*.tmp"))

    def test_evo_reads_ours(self, traj, tmp_path):
        p = write_tum(tmp_path / "est.txt", traj)
        e = file_interface.read_tum_trajectory_file(str(p))
        np.testing.assert_allclose(np.stack(e.poses_se3), traj.poses.numpy(), atol=1e-12)
        np.testing.assert_allclose(e.timestamps, traj.timestamps_us.numpy() / 1e6, rtol=0, atol=1e-6)

    def test_quaternion_order(self, tmp_path):
        # 90 deg about z: TUM line has qx qy qz qw = 0 0 s s
        s = np.sqrt(0.5)
        f = tmp_path / "q.txt"
        f.write_text(f"# comment\n\n1.5 1 2 3 0 0 {s} {s}\n")
        t = read_tum(f)
        assert t.timestamps_us.tolist() == [1_500_000]
        np.testing.assert_allclose(t.rotations[0].numpy(), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
        assert t.positions[0].tolist() == [1.0, 2.0, 3.0]

    @pytest.mark.parametrize(
        ("text", "match"),
        [
            ("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", ":2: expected 8 fields"),
            ("1.0 0 0 x 0 0 0 1\n", ":1: pose has a non-numeric"),
            ("abc 0 0 0 0 0 0 1\n", ":1: timestamp"),
            ("1.0 0 0 0 0 0 0 1\n# c\n1.0 0 0 0 0 0 0 1\n", ":3: timestamp"),
            ("1.0 0 0 0 0 0 0 2\n", ":1: quaternion"),
            ("1.0 0 0 nan 0 0 0 1\n", ":1: pose has a NaN"),
            ("# only a comment\n", "no data lines"),
        ],
    )
    def test_malformed(self, tmp_path, text, match):
        f = tmp_path / "bad.txt"
        f.write_text(text)
        with pytest.raises(DataFormatError, match=match):
            read_tum(f)

    def test_missing(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_tum(tmp_path / "nope.txt")


class TestKITTI:
    def test_roundtrip(self, traj, tmp_path):
        p = write_kitti(tmp_path / "poses.txt", traj)
        P = read_kitti_poses(p)
        torch.testing.assert_close(P, traj.poses, atol=0, rtol=0)
        t = read_kitti(p, traj.timestamps_us)
        assert torch.equal(t.timestamps_us, traj.timestamps_us)
        e = file_interface.read_kitti_poses_file(str(p))
        np.testing.assert_allclose(np.stack(e.poses_se3), traj.poses.numpy(), atol=1e-15)

    def test_malformed(self, tmp_path):
        f = tmp_path / "bad.txt"
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
        with pytest.raises(DataFormatError, match=":2: expected 12 numbers"):
            read_kitti_poses(f)
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n")
        with pytest.raises(DataFormatError, match=":2: .*not a valid SE"):
            read_kitti_poses(f)
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
        with pytest.raises(DataFormatError, match="timestamps_us"):
            read_kitti(f, np.arange(2))
