from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from data.fixtures import smooth_pose, write_mvsec_sequence
from evo_toolkit.data.datasets.mvsec import MVSECFlow, MVSECOdometry
from evo_toolkit.utils.errors import DataFormatError


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("mvsec")
    return root, write_mvsec_sequence(root, "indoor_flying1", num_images=30)


def _expected_flow(w, t0, t1):
    """Analytic EV-FlowNet GT for the fixture's spatially constant per-interval flows."""
    ts = w["gt_ts"]
    fk = lambda k: np.array([0.5 + 0.1 * k, -0.3 + 0.05 * k])  # noqa: E731
    i = int(np.searchsorted(ts, t0, side="right")) - 1
    if ts[i + 1] - ts[i] > t1 - t0:
        return fk(i) * (t1 - t0) / (ts[i + 1] - ts[i])
    total = np.zeros(2)
    for k in range(ts.size - 1):
        overlap = min(t1, ts[k + 1]) - max(t0, ts[k])
        if overlap > 0:
            total += fk(k) * overlap / (ts[k + 1] - ts[k])
    return total


class TestMVSECFlow:
    def test_cardinality(self, seq):
        root, w = seq
        ds = MVSECFlow(root, "indoor_flying1", dt_frames=1, num_bins=5, frame_range=(2, 25))
        assert len(ds) == 23
        s = ds[0]
        assert s["voxel_t0"].shape == (5, 26, 34) and s["voxel_t1"].dtype == torch.float32
        assert s["flow"].shape == (2, 26, 34) and s["flow_valid"].shape == (26, 34)
        assert s["T_prev_curr"].shape == (4, 4) and s["T_prev_curr"].dtype == torch.float64
        assert s["intrinsics"].shape == (4,) and s["index"] == 2
        assert len(MVSECFlow(root, "indoor_flying1", dt_frames=4, num_bins=2, frame_range=(2, 25))) == 20
        ds4 = MVSECFlow(root, "indoor_flying1", dt_frames=4, num_bins=2, frame_range=(2, 25), stride=4)
        assert len(ds4) == 5

    @pytest.mark.parametrize("dt", [1, 4])
    def test_feature_flow_and_windows(self, seq, dt):
        root, w = seq
        ds = MVSECFlow(root, "indoor_flying1", dt_frames=dt, num_bins=3, frame_range=(1, 28))
        ev = w["events"]
        for j in (0, 7, len(ds) - 1):
            s = ds[j]
            i = s["index"]
            t0, t1 = int(w["image_ts"][i]), int(w["image_ts"][i + dt])
            assert (s["t0_us"], s["timestamp_us"], s["dt_us"]) == (t0, t1, t1 - t0)
            np.testing.assert_allclose(s["flow"][:, 13, 17].numpy(), _expected_flow(w, t0, t1),
                                       rtol=1e-5, atol=2e-6)
            assert not s["flow_valid"][0, 0] and s["flow_valid"][13, 17]
            assert (s["flow"][:, 0, 0] == 0).all()
            prev, curr = ds.window_events(j)
            keep = (ev["t"] >= t0) & (ev["t"] < t1)
            np.testing.assert_array_equal(curr.t.numpy(), ev["t"][keep])
            keep0 = (ev["t"] >= 2 * t0 - t1) & (ev["t"] < t0)
            np.testing.assert_array_equal(prev.x.numpy(), ev["x"][keep0])
            m = np.zeros((26, 34), bool)
            m[ev["y"][keep], ev["x"][keep]] = True
            np.testing.assert_array_equal(s["event_mask"].numpy(), m)
            # poses: the fixture's trajectory is exactly interpolable
            tb = w["t_base_us"]
            exp = np.linalg.inv(smooth_pose((t0 - tb) / 1e6)) @ smooth_pose((t1 - tb) / 1e6)
            np.testing.assert_allclose(s["T_prev_curr"].numpy(), exp, atol=1e-9)

    def test_feature_voxel_mode(self, seq):
        root, w = seq
        from evo_toolkit.representations import events_to_voxel_grid
        ds = MVSECFlow(root, "indoor_flying1", dt_frames=1, num_bins=4, frame_range=(2, 10), normalize=False)
        _, curr = ds.window_events(3)
        torch.testing.assert_close(ds[3]["voxel_t1"], events_to_voxel_grid(curr, 4, False, mode="mvsec"))
        ds2 = MVSECFlow(root, "indoor_flying1", dt_frames=1, num_bins=4, frame_range=(2, 10),
                        voxel_mode="dsec")
        torch.testing.assert_close(ds2[3]["voxel_t1"], events_to_voxel_grid(curr, 4, True, mode="dsec"))

    def test_feature_intrinsics_without_calibration(self, tmp_path):
        w = write_mvsec_sequence(tmp_path, "indoor_flying2", num_images=12, with_calibration=False,
                                 with_gt=False)
        s = MVSECFlow(tmp_path, "indoor_flying2", frame_range="all", num_bins=2)[0]
        np.testing.assert_allclose(s["intrinsics"].numpy(), w["intrinsics"])
        assert "T_prev_curr" not in s
        w2 = write_mvsec_sequence(tmp_path, "outdoor_day1", num_images=12, with_calibration=False)
        assert "intrinsics" not in MVSECFlow(tmp_path, "outdoor_day1", frame_range="all", num_bins=2)[0]
        assert w2.paths["data"].parent.name == "outdoor_day"

    def test_exception(self, seq, tmp_path):
        root, _ = seq
        with pytest.raises(DataFormatError, match="needs 2200 images, the file has 30"):
            MVSECFlow(root, "indoor_flying1", dt_frames=1)  # the evaluation window of the real sequence
        with pytest.raises(ValueError, match="dt"):
            MVSECFlow(root, "indoor_flying1", dt_frames=2, frame_range="all")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="no evaluation frame range"):
            MVSECFlow(_copy_as(root, tmp_path, "indoor_flying9"), "indoor_flying9")
        with pytest.raises(FileNotFoundError, match="indoor_flying7_data.hdf5"):
            MVSECFlow(root, "indoor_flying7")
        write_mvsec_sequence(tmp_path, "indoor_flying3", num_images=10, with_flow=False)
        with pytest.raises(FileNotFoundError, match="gt_flow_dist.npz"):
            MVSECFlow(tmp_path, "indoor_flying3", frame_range="all")

    def test_pickle(self, seq):
        root, _ = seq
        ds = MVSECFlow(root, "indoor_flying1", dt_frames=1, num_bins=2, frame_range=(2, 8))
        a = ds[1]
        b = pickle.loads(pickle.dumps(ds))[1]
        torch.testing.assert_close(a["flow"], b["flow"])
        torch.testing.assert_close(a["voxel_t1"], b["voxel_t1"])


def _copy_as(root, tmp_path, name):
    import shutil
    d = tmp_path / "copy" / "indoor_flying"
    d.mkdir(parents=True)
    shutil.copy(root / "indoor_flying" / "indoor_flying1_data.hdf5", d / f"{name}_data.hdf5")
    shutil.copy(root / "indoor_flying" / "indoor_flying1_gt_flow_dist.npz", d / f"{name}_gt_flow_dist.npz")
    return tmp_path / "copy"


class TestMVSECOdometry:
    def test_feature(self, seq):
        root, w = seq
        ds = MVSECOdometry(root, "indoor_flying1", dt_frames=2, num_bins=3)
        assert len(ds) == 28 and "flow" not in ds[0]
        tb = w["t_base_us"]
        for j in (0, 13, len(ds) - 1):
            s = ds[j]
            t0, t1 = s["t0_us"], s["timestamp_us"]
            np.testing.assert_allclose(s["T_world_cam"].numpy(), smooth_pose((t1 - tb) / 1e6), atol=1e-9)
            exp = np.linalg.inv(smooth_pose((t0 - tb) / 1e6)) @ smooth_pose((t1 - tb) / 1e6)
            np.testing.assert_allclose(s["T_prev_curr"].numpy(), exp, atol=1e-9)
        so = MVSECOdometry(root, "indoor_flying1", pose_source="odometry", num_bins=2)[0]
        exp_o = smooth_pose((so["timestamp_us"] - tb) / 1e6)
        np.testing.assert_allclose(so["T_world_cam"].numpy()[:3, 3], exp_o[:3, 3] + 0.01, atol=1e-9)
        assert "flow" in MVSECOdometry(root, "indoor_flying1", num_bins=2, with_flow=True)[0]

    def test_exception(self, tmp_path):
        write_mvsec_sequence(tmp_path, "indoor_flying1", num_images=10, with_gt=False)
        with pytest.raises(FileNotFoundError, match="indoor_flying1_gt.hdf5"):
            MVSECOdometry(tmp_path, "indoor_flying1")
