from __future__ import annotations

import numpy as np
import pytest
import torch
from evo.tools import file_interface
from kornia.geometry.conversions import rotation_matrix_to_quaternion

from evo_toolkit.trajectory import Trajectory, read_kitti, read_kitti_poses, read_tum, write_kitti, write_tum
from evo_toolkit.trajectory.io import (
    TrajectoryFileWarning,
    detect_trajectory_format,
    read_euroc,
    read_kitti_times,
    read_trajectory,
)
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
            ("1.0 0 0 x 0 0 0 1\n", r":1: field 4 \(tz\) 'x' is not a number"),
            ("abc 0 0 0 0 0 0 1\n", ":1: timestamp 'abc' is not a number"),
            ("1.0 0 0 0 0 0 0 2\n", ":1: quaternion .* norm 2, expected a unit"),
            ("1.0 0 0 0 0 0 0 0\n", ":1: quaternion .* norm 0"),
            ("1.0 0 0 nan 0 0 0 1\n", r":1: field 4 \(tz\) is 'nan' \(expected a finite"),
            ("1.0 0 inf 0 0 0 0 1\n", r":1: field 3 \(ty\) is 'inf'"),
            ("nan 0 0 0 0 0 0 1\n", ":1: timestamp 'nan' is not finite"),
            ("1e30 0 0 0 0 0 0 1\n", ":1: timestamp '1e30' is out of range"),
            ("1.0,0,0,,0,0,0,1\n", r":1: field 4 \(tz\) is empty"),
            ("# only a comment\n", "no data rows"),
            ("timestamp tx ty tz qx qy qz qw\n", "no data rows"),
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
        with pytest.raises(DataFormatError, match=":2: expected 12 fields"):
            read_kitti_poses(f)
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n")
        with pytest.raises(DataFormatError, match=":2: .*not a valid SE"):
            read_kitti_poses(f)
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
        with pytest.raises(DataFormatError, match="timestamps_us"):
            read_kitti(f, np.arange(2))
        f.write_text("1 0 0 0 0 1 0 0 0 0 1 nan\n")
        with pytest.raises(DataFormatError, match=r":1: field 12 \(t2\) is 'nan'"):
            read_kitti_poses(f)

    def test_times_file(self, traj, tmp_path):
        p = write_kitti(tmp_path / "poses.txt", traj)
        t = tmp_path / "times.txt"
        t.write_text(
            "".join(f"{x:.6e}\n" for x in (traj.timestamps_us.numpy() - 1_305_031_102_175_304) / 1e6)
        )
        back = read_kitti(p, t)
        expected = traj.timestamps_us - 1_305_031_102_175_304
        assert torch.equal(back.timestamps_us, expected)
        assert torch.equal(read_kitti_times(t), expected)
        t.write_text("0.0\n0.1\n")
        with pytest.raises(DataFormatError, match=r"25 poses but .*times.txt has \(2,\) timestamps"):
            read_kitti(p, t)
        t.write_text("0.0 1\n")
        with pytest.raises(DataFormatError, match="times.txt:1: expected 1 field"):
            read_kitti_times(t)

    def test_untimed_via_read_trajectory(self, traj, tmp_path):
        p = write_kitti(tmp_path / "poses.txt", traj)
        tf = read_trajectory(p)
        assert tf.format == "kitti" and not tf.timed
        assert tf.trajectory.timestamps_us.tolist() == list(range(25))


def _tum_line(t: str, x: float, q=(0.0, 0.0, 0.0, 1.0)) -> str:
    return f"{t} {x} 0 0 {q[0]} {q[1]} {q[2]} {q[3]}\n"


class TestRepairs:
    """Repeated / decreasing timestamps: sorted, first of each kept, with a warning that counts them."""

    def test_duplicates_dropped_with_count(self, tmp_path):
        f = tmp_path / "gt.txt"
        f.write_text(
            _tum_line("1.0", 0)
            + _tum_line("2.0", 1)
            + _tum_line("2.0", 9)
            + _tum_line("3.0", 2)
            + _tum_line("3.0000001", 7)
        )  # 3.0000001 s rounds to the same µs as 3.0
        with pytest.warns(TrajectoryFileWarning, match=r"dropped 2 pose\(s\) .*first at line 3"):
            tf = read_trajectory(f)
        assert tf.dropped_duplicates == 2 and tf.out_of_order == 0 and tf.num_rows == 5
        assert tf.trajectory.timestamps_us.tolist() == [1_000_000, 2_000_000, 3_000_000]
        assert tf.trajectory.positions[:, 0].tolist() == [0.0, 1.0, 2.0]  # first copy kept

    def test_out_of_order_sorted(self, tmp_path):
        f = tmp_path / "gt.txt"
        f.write_text(_tum_line("1.0", 0) + _tum_line("3.0", 2) + _tum_line("2.0", 1) + _tum_line("4.0", 3))
        with pytest.warns(TrajectoryFileWarning, match=r"1 pose\(s\) go back in time \(first at line 3\)"):
            t = read_tum(f)
        assert t.positions[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]

    def test_strict_raises(self, tmp_path):
        f = tmp_path / "gt.txt"
        f.write_text(_tum_line("1.0", 0) + "# c\n" + _tum_line("1.0", 1))
        with pytest.raises(DataFormatError, match=":3: timestamp 1000000 µs is not after"):
            read_tum(f, strict=True)

    def test_whitespace_comments_bom_crlf(self, tmp_path):
        f = tmp_path / "gt.txt"
        f.write_bytes(
            b"\xef\xbb\xbf# header\r\n\r\n   1.0   0  0 0\t0 0 0 1  \r\n  # indented comment\n"
            b"2.0 1 0 0 0 0 0 1\n"
        )
        t = read_tum(f)
        assert t.timestamps_us.tolist() == [1_000_000, 2_000_000]

    def test_binary_garbage(self, tmp_path):
        f = tmp_path / "gt.txt"
        f.write_bytes(b"\xff\xfe\x00garbage")
        with pytest.raises(DataFormatError, match="not UTF-8 text"):
            read_trajectory(f)
        with pytest.raises(DataFormatError, match="not a regular file"):
            read_tum(tmp_path)


class TestEuRoC:
    HEADER = (
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
        "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
        "b_a_RS_S_z [m s^-2]\n"
    )

    def _write(self, path, traj):
        q = rotation_matrix_to_quaternion(traj.rotations.contiguous())
        lines = [self.HEADER]
        for k, t in enumerate(traj.timestamps_us.tolist()):
            p = traj.positions[k].tolist()
            extra = [0.1 * k, -0.2, 0.3, 1e-3, 2e-3, 3e-3, 0.01, 0.02, 0.03]
            vals = [*p, *q[k].tolist(), *extra]
            lines.append(f"{t * 1000 + 392}," + ",".join(f"{v:.17g}" for v in vals) + "\n")
        path.write_text("".join(lines))

    def test_read(self, traj, tmp_path):
        f = tmp_path / "data.csv"
        self._write(f, traj)
        assert detect_trajectory_format(f) == "euroc"
        t = read_euroc(f)
        assert torch.equal(t.timestamps_us, traj.timestamps_us)  # ns -> µs, .392 rounds down
        torch.testing.assert_close(t.poses, traj.poses, atol=1e-12, rtol=0)
        e = file_interface.read_euroc_csv_trajectory(str(f))
        np.testing.assert_allclose(np.stack(e.poses_se3), t.poses.numpy(), atol=1e-12)

    def test_header_without_hash_and_eight_columns(self, tmp_path):
        f = tmp_path / "gt.csv"
        f.write_text("timestamp,x,y,z,qw,qx,qy,qz\n1000000000,0,0,0,1,0,0,0\n2000000500,1,0,0,1,0,0,0\n")
        assert detect_trajectory_format(f) == "euroc"
        t = read_euroc(f)
        assert t.timestamps_us.tolist() == [1_000_000, 2_000_000]  # 2000000.5 µs: half-even -> even

    def test_truncated_row(self, traj, tmp_path):
        f = tmp_path / "data.csv"
        self._write(f, traj)
        text = f.read_text()
        f.write_text(text[: text.rindex(",")])  # the last row loses its last column
        with pytest.raises(
            DataFormatError, match=r":26: 16 fields, but the first data row \(line 2\) has 17"
        ):
            read_euroc(f)


class TestDetect:
    @pytest.mark.parametrize(
        ("text", "fmt"),
        [
            ("# t x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n", "tum"),
            ("1.0,0,0,0,0,0,0,1\n", "tum"),
            ("1 0 0 0 0 1 0 0 0 0 1 0\n", "kitti"),
            ("1403636579758555392,0,0,0,1,0,0,0\n", "euroc"),
        ],
    )
    def test_detect(self, tmp_path, text, fmt):
        f = tmp_path / "x.txt"
        f.write_text(text)
        assert detect_trajectory_format(f) == fmt
        assert read_trajectory(f).format == fmt

    def test_undetectable(self, tmp_path):
        f = tmp_path / "x.txt"
        f.write_text("1 2 3\n")
        with pytest.raises(DataFormatError, match=r"cannot detect .* \(3 fields\)"):
            read_trajectory(f)
        with pytest.raises(DataFormatError, match="unknown trajectory format 'g2o'"):
            read_trajectory(f, "g2o")
