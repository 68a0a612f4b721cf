from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from data.fixtures import smooth_pose, vector_extrinsics, write_vector_sequence
from evo_toolkit.data.datasets.vector import VECtorOdometry
from evo_toolkit.formats.vector import undistort_rectify_map


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_vector_sequence(tmp_path_factory.mktemp("vector"), "corner_slow", num_frames=12)


def _T_world_ev(w, t_us):
    Tcb, Tcc = vector_extrinsics()
    return smooth_pose((t_us - w["t_base_us"]) / 1e6) @ np.linalg.inv(Tcb) @ Tcc


class TestVECtorOdometry:
    def test_cardinality(self, seq):
        ds = VECtorOdometry(seq.root, "corner_slow", dt_frames=2, num_bins=3)
        assert len(ds) == 10
        s = ds[0]
        assert s["voxel_t0"].shape == (3, 24, 32) and s["voxel_t1"].shape == (3, 24, 32)
        assert s["T_prev_curr"].dtype == torch.float64 and s["intrinsics"].shape == (4,)
        assert "flow" not in s

    def test_feature_poses_and_windows(self, seq):
        ds = VECtorOdometry(seq.root, "corner_slow", dt_frames=2, num_bins=3, undistort=False)
        ev = seq["events"]
        for j in (0, 5, len(ds) - 1):
            s = ds[j]
            t0, t1 = s["t0_us"], s["timestamp_us"]
            assert (t0, t1) == (int(seq["frame_ts"][s["index"]]), int(seq["frame_ts"][s["index"] + 2]))
            # interpolation between 120 Hz samples of the body pose: exact up to the lever arm's curvature
            np.testing.assert_allclose(s["T_world_cam"].numpy(), _T_world_ev(seq, t1), atol=1e-6)
            exp = np.linalg.inv(_T_world_ev(seq, t0)) @ _T_world_ev(seq, t1)
            np.testing.assert_allclose(s["T_prev_curr"].numpy(), exp, atol=1e-6)
            prev, curr = ds.window_events(j)
            keep = (ev["t"] >= t0) & (ev["t"] < t1)
            np.testing.assert_array_equal(curr.t.numpy(), ev["t"][keep])
            np.testing.assert_array_equal(curr.x.numpy(), ev["x"][keep])
            keep0 = (ev["t"] >= 2 * t0 - t1) & (ev["t"] < t0)
            np.testing.assert_array_equal(prev.t.numpy(), ev["t"][keep0])
        K = seq["K"]
        np.testing.assert_allclose(ds[0]["intrinsics"].numpy(), [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])

    def test_feature_undistort(self, seq):
        ds = VECtorOdometry(seq.root, "corner_slow", num_bins=2)
        _, curr = ds.window_events(1)
        assert curr.is_rectified
        m, K_new = undistort_rectify_map(seq["K"], seq["dist"], (24, 32))
        ev = seq["events"]
        _, t0, t1 = ds.window(1)
        keep = (ev["t"] >= t0) & (ev["t"] < t1)
        np.testing.assert_array_equal(curr.x.numpy(), m[ev["y"][keep], ev["x"][keep], 0])
        np.testing.assert_allclose(ds[1]["intrinsics"].numpy(), [K_new[0, 0], K_new[1, 1], K_new[0, 2],
                                                                 K_new[1, 2]], rtol=1e-6)

    def test_feature_frame_range_and_pickle(self, seq):
        ds = VECtorOdometry(seq.root, "corner_slow", dt_frames=1, num_bins=2, frame_range=(3, 8), stride=2)
        assert [ds.window(i)[0] for i in range(len(ds))] == [3, 5, 7]
        ds2 = pickle.loads(pickle.dumps(ds))
        torch.testing.assert_close(ds2[1]["voxel_t1"], ds[1]["voxel_t1"])

    def test_exception(self, seq, tmp_path):
        with pytest.raises(FileNotFoundError, match="corner_fast1.synced.left_event.hdf5"):
            VECtorOdometry(seq.root, "corner_fast")
        with pytest.raises(ValueError, match="frame_range"):
            VECtorOdometry(seq.root, "corner_slow", frame_range=(5, 50))
        w = write_vector_sequence(tmp_path, "units_dolly", num_frames=6)
        w.paths["joint_extrinsic"].unlink()
        with pytest.raises(FileNotFoundError, match="small_scale_joint_camera_extrinsic_results.yaml"):
            VECtorOdometry(tmp_path, "units_dolly")
