from __future__ import annotations

import h5py
import numpy as np
import pytest

from data.fixtures import write_mvsec_sequence
from evo_toolkit.formats import mvsec
from evo_toolkit.utils.errors import DataFormatError


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_mvsec_sequence(tmp_path_factory.mktemp("mvsec"), "indoor_flying1", num_images=30)


class TestEvents:
    def test_feature_exact_window(self, seq):
        ev = seq["events"]
        t0, t1 = int(seq["image_ts"][3]), int(seq["image_ts"][7])
        got = mvsec.read_mvsec_events(seq.paths["data"], t0 / 1e6, t1 / 1e6)
        keep = (ev["t"] >= t0) & (ev["t"] < t1)
        assert got.sensor_size == (26, 34) and got.t.dtype.is_floating_point is False
        np.testing.assert_array_equal(got.t.numpy(), ev["t"][keep])  # µs of ROS time, exact
        np.testing.assert_array_equal(got.x.numpy(), ev["x"][keep])
        np.testing.assert_array_equal(got.y.numpy(), ev["y"][keep])
        np.testing.assert_array_equal(got.p.numpy(), ev["p"][keep])
        assert len(mvsec.read_mvsec_events(seq.paths["data"])) == len(ev["t"])

    def test_feature_reader_search_large(self, tmp_path):
        # more rows than one search block: exercises the bisection
        w = write_mvsec_sequence(tmp_path, "outdoor_day1", num_images=12, events_per_ms=60, with_gt=False,
                                 with_flow=False, with_calibration=False)
        r = mvsec.MVSECEventReader(w.paths["data"])
        ev = w["events"]
        assert len(r) == len(ev["t"]) > 8192
        for t0, t1 in [(int(ev["t"][100]), int(ev["t"][9000])), (int(ev["t"][0]) - 5, int(ev["t"][-1]) + 1)]:
            i0, i1 = r.index_range(t0, t1)
            assert (i0, i1) == tuple(np.searchsorted(ev["t"], [t0, t1], side="left"))
        assert r.t_start_us == int(ev["t"][0]) and r.t_end_us == int(ev["t"][-1])

    def test_exception(self, tmp_path):
        with h5py.File(tmp_path / "a_data.hdf5", "w") as f:
            f.create_dataset("davis/left/events", data=np.zeros((3, 3)))
        with pytest.raises(DataFormatError, match=r"a_data.hdf5: davis/left/events has shape"):
            mvsec.read_mvsec_events(tmp_path / "a_data.hdf5")
        with h5py.File(tmp_path / "b_data.hdf5", "w") as f:
            f.create_dataset("davis/left/events", data=np.zeros((3, 4), np.int32))
        with pytest.raises(DataFormatError, match="dtype"):
            mvsec.read_mvsec_events(tmp_path / "b_data.hdf5")
        with h5py.File(tmp_path / "c_data.hdf5", "w") as f:
            f.create_dataset("davis/right/events", data=np.zeros((3, 4)))
        with pytest.raises(DataFormatError, match="missing dataset 'davis/left/events'"):
            mvsec.read_mvsec_events(tmp_path / "c_data.hdf5")
        with h5py.File(tmp_path / "d_data.hdf5", "w") as f:
            f.create_dataset("davis/left/events", data=np.array([[1.5, 2, 1.0, 1]]))
        with pytest.raises(DataFormatError, match="non-integer"):
            mvsec.read_mvsec_events(tmp_path / "d_data.hdf5")
        (tmp_path / "e_data.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 20)
        with pytest.raises(DataFormatError, match="e_data.hdf5: not a readable HDF5"):
            mvsec.read_mvsec_events(tmp_path / "e_data.hdf5")
        with pytest.raises(FileNotFoundError):
            mvsec.read_mvsec_events(tmp_path / "none.hdf5")


class TestImagesPosesDepth:
    def test_feature(self, seq):
        np.testing.assert_array_equal(mvsec.read_mvsec_image_timestamps(seq.paths["data"]), seq["image_ts"])
        imgs = mvsec.read_mvsec_images(seq.paths["data"], [0, 5])
        np.testing.assert_array_equal(imgs, seq["images"][[0, 5]])
        ts, T = mvsec.read_mvsec_poses(seq.paths["gt"])
        np.testing.assert_array_equal(ts, seq["gt_ts"])
        np.testing.assert_array_equal(T, seq["poses"])
        _, To = mvsec.read_mvsec_poses(seq.paths["gt"], "odometry")
        np.testing.assert_array_equal(To, seq["odometry"])
        dts, depth = mvsec.read_mvsec_depth(seq.paths["gt"], index=2)
        assert depth.shape == (26, 34) and np.isnan(depth[:2]).all()
        np.testing.assert_array_equal(depth[2:], seq["depth"][2, 2:])
        np.testing.assert_array_equal(dts, seq["gt_ts"])

    def test_exception(self, tmp_path):
        with h5py.File(tmp_path / "g.hdf5", "w") as f:
            f.create_dataset("davis/left/pose", data=np.zeros((2, 3, 4)))
            f.create_dataset("davis/left/pose_ts", data=np.zeros(2))
        with pytest.raises(DataFormatError, match="expected \\(P, 4, 4\\)"):
            mvsec.read_mvsec_poses(tmp_path / "g.hdf5")
        with h5py.File(tmp_path / "h.hdf5", "w") as f:
            f.create_dataset("davis/left/pose", data=np.zeros((2, 4, 4)))
            f.create_dataset("davis/left/pose_ts", data=np.zeros(2))
        with pytest.raises(DataFormatError, match="homogeneous"):
            mvsec.read_mvsec_poses(tmp_path / "h.hdf5")
        with h5py.File(tmp_path / "i.hdf5", "w") as f:
            f.create_dataset("davis/left/pose", data=np.tile(np.eye(4), (2, 1, 1)))
        with pytest.raises(DataFormatError, match="pose_ts"):
            mvsec.read_mvsec_poses(tmp_path / "i.hdf5")


class TestGTFlow:
    def test_feature_read(self, seq):
        ts, fx, fy = mvsec.read_mvsec_gt_flow(seq.paths["flow"])
        np.testing.assert_array_equal(ts, seq["gt_ts"])
        assert fx.dtype == np.float32 and fx.shape == seq["flow_x"].shape
        np.testing.assert_allclose(fx, seq["flow_x"], rtol=1e-6)

    def test_feature_scaled_single_interval(self, seq):
        ts, fx, fy = mvsec.read_mvsec_gt_flow(seq.paths["flow"])
        t0, t1 = int(ts[2]) + 5_000, int(ts[2]) + 35_000  # inside interval 2 (50 ms)
        f = mvsec.estimate_corresponding_gt_flow(fx, fy, ts, t0, t1)
        np.testing.assert_allclose(f[:, 10, 10], [(0.5 + 0.2) * 0.6, (-0.3 + 0.1) * 0.6], rtol=1e-5)
        assert (f[:, :3, :3] == 0).all()
        # EV-FlowNet quirk: a 30 ms window crossing into the next interval still uses interval i only
        f2 = mvsec.estimate_corresponding_gt_flow(fx, fy, ts, int(ts[2]) + 40_000, int(ts[2]) + 70_000)
        np.testing.assert_allclose(f2[0, 10, 10], (0.5 + 0.2) * 0.6, rtol=1e-5)

    def test_feature_propagated(self, seq):
        ts, fx, fy = mvsec.read_mvsec_gt_flow(seq.paths["flow"])
        t0, t1 = int(ts[1]) + 20_000, int(ts[4]) + 10_000  # 30/50 of k=1, k=2, k=3 full, 10/50 of k=4
        f = mvsec.estimate_corresponding_gt_flow(fx, fy, ts, t0, t1)
        ex = 0.6 * 0.6 + 0.7 + 0.8 + 0.2 * 0.9
        ey = 0.6 * -0.25 + -0.2 + -0.15 + 0.2 * -0.1
        np.testing.assert_allclose(f[:, 12, 15], [ex, ey], rtol=1e-5)
        assert (f[:, 0, 0] == 0).all()  # no GT at the start pixel

    def test_exception(self, seq, tmp_path):
        ts, fx, fy = mvsec.read_mvsec_gt_flow(seq.paths["flow"])
        with pytest.raises(ValueError, match="outside"):
            mvsec.estimate_corresponding_gt_flow(fx, fy, ts, int(ts[0]) - 10, int(ts[1]))
        np.savez(tmp_path / "a.npz", timestamps=np.zeros(2), x_flow_dist=np.zeros((2, 3, 3)))
        with pytest.raises(DataFormatError, match="y_flow_dist"):
            mvsec.read_mvsec_gt_flow(tmp_path / "a.npz")
        data = seq.paths["flow"].read_bytes()
        (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
        with pytest.raises(DataFormatError, match="t.npz"):
            mvsec.read_mvsec_gt_flow(tmp_path / "t.npz")


def test_calibration(seq, tmp_path):
    c = mvsec.read_mvsec_calibration(seq.paths["calib"])
    np.testing.assert_allclose(c["intrinsics"], mvsec.INDOOR_FLYING_INTRINSICS, rtol=1e-6)
    assert c["distortion_model"] == "equidistant" and c["resolution"] == (34, 26)
    np.testing.assert_allclose(c["distortion_coeffs"], mvsec.INDOOR_FLYING_DISTORTION)
    (tmp_path / "c.yaml").write_text("cam1: {intrinsics: [1, 2, 3, 4], resolution: [3, 4]}\n")
    with pytest.raises(DataFormatError, match="no 'cam0'"):
        mvsec.read_mvsec_calibration(tmp_path / "c.yaml")
    assert mvsec.seconds_to_us([1.5e9 + 0.123456]).tolist() == [1_500_000_000_123_456]
