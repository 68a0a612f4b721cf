from __future__ import annotations

import multiprocessing as mp
import pickle

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from data.fixtures import expected_dsec_window, write_dsec_sequence
from evo_toolkit.data.datasets.dsec import DSECFlow
from evo_toolkit.utils.errors import DataFormatError


@pytest.fixture
def dsec_train(tmp_path):
    return tmp_path, write_dsec_sequence(tmp_path, "zurich_city_01_a", num_flows=3, seed=1)


def _check_window(ev, exp):
    np.testing.assert_array_equal(ev.t.numpy(), exp["t"])
    np.testing.assert_array_equal(ev.p.numpy(), exp["p"])
    np.testing.assert_array_equal(ev.x.numpy(), exp["x"])
    np.testing.assert_array_equal(ev.y.numpy(), exp["y"])


class TestDSECFlow:
    def test_cardinality(self, dsec_train):
        root, w = dsec_train
        ds = DSECFlow(root, "train", num_bins=5)
        assert len(ds) == 3
        s = ds[1]
        assert s["voxel_t0"].shape == (5, 24, 32) and s["voxel_t0"].dtype == torch.float32
        assert s["voxel_t1"].shape == (5, 24, 32)
        assert s["flow"].shape == (2, 24, 32) and s["flow"].dtype == torch.float32
        assert s["flow_valid"].shape == (24, 32) and s["flow_valid"].dtype == torch.bool
        assert s["event_mask"].shape == (24, 32) and s["event_mask"].dtype == torch.bool
        assert s["intrinsics"].shape == (4,) and s["intrinsics"].dtype == torch.float32
        assert "T_prev_curr" not in s and "file_index" not in s

    def test_feature_exact_windows(self, dsec_train):
        root, w = dsec_train
        ds = DSECFlow(root, "train")
        for i in range(len(ds)):
            t0, t1 = int(w["from_us"][i]), int(w["to_us"][i])
            prev, curr = ds.window_events(i)
            assert curr.is_rectified and curr.x.dtype == torch.float32
            _check_window(prev, expected_dsec_window(w, t0 - 100_000, t0))
            _check_window(curr, expected_dsec_window(w, t0, t1))
            assert len(curr) > 0

    def test_feature_sample_values(self, dsec_train):
        root, w = dsec_train
        ds = DSECFlow(root, "train", num_bins=4, normalize=False)
        s = ds[2]
        np.testing.assert_array_equal(s["flow"].numpy(), w["flow"][2])
        np.testing.assert_array_equal(s["flow_valid"].numpy(), w["valid"][2])
        assert s["t0_us"] == int(w["from_us"][2]) and s["timestamp_us"] == int(w["to_us"][2])
        assert s["dt_us"] == 100_000 and s["sequence"] == "zurich_city_01_a" and s["index"] == 2
        np.testing.assert_allclose(s["intrinsics"].numpy(),
                                   w["cam_to_cam"]["intrinsics"]["camRect0"]["camera_matrix"], rtol=1e-6)
        exp = expected_dsec_window(w, s["t0_us"], s["timestamp_us"])
        # un-normalised voxel mass = polarity sum of the events whose splat corners all stay inside
        # the sensor; here: compare with the representation applied to the exact expected events
        from evo_toolkit.events import Events
        from evo_toolkit.representations import events_to_voxel_grid
        ref = events_to_voxel_grid(Events.from_numpy(exp["x"], exp["y"], exp["t"], exp["p"], 24, 32),
                                   num_bins=4, normalize=False)
        torch.testing.assert_close(s["voxel_t1"], ref)
        m = np.zeros((24, 32), bool)
        xi, yi = np.rint(exp["x"]).astype(int), np.rint(exp["y"]).astype(int)
        k = (xi >= 0) & (xi < 32) & (yi >= 0) & (yi < 24)
        m[yi[k], xi[k]] = True
        np.testing.assert_array_equal(s["event_mask"].numpy(), m)

    def test_feature_no_rectify(self, dsec_train):
        root, w = dsec_train
        ds = DSECFlow(root, "train", rectify=False)
        prev, curr = ds.window_events(0)
        assert not curr.is_rectified
        _check_window(curr, expected_dsec_window(w, int(w["from_us"][0]), int(w["to_us"][0]), rectify=False))
        np.testing.assert_allclose(ds[0]["intrinsics"].numpy(),
                                   w["cam_to_cam"]["intrinsics"]["cam0"]["camera_matrix"], rtol=1e-6)

    def test_feature_test_split_eraft_layout(self, tmp_path):
        w = write_dsec_sequence(tmp_path, "thun_01_a", split="test", num_flows=2, layout="eraft",
                                with_calibration=False)
        ds = DSECFlow(tmp_path, "test", num_bins=3)
        assert len(ds) == 2
        s = ds[1]
        assert s["file_index"] == int(w["file_index"][1])
        assert "flow" not in s and "flow_valid" not in s and "intrinsics" not in s
        exp = expected_dsec_window(w, int(w["from_us"][1]), int(w["to_us"][1]))
        _check_window(ds.window_events(1)[1], exp)

    def test_feature_several_sequences_and_selection(self, tmp_path):
        write_dsec_sequence(tmp_path, "a_seq", num_flows=2, seed=2)
        write_dsec_sequence(tmp_path, "b_seq", num_flows=3, seed=3)
        assert len(DSECFlow(tmp_path, "train", num_bins=2)) == 5
        ds = DSECFlow(tmp_path / "train", "train", sequences=["b_seq"], num_bins=2)
        assert len(ds) == 3 and ds.sample_info(0) == ("b_seq", 0)

    def test_feature_transform(self, dsec_train):
        root, _ = dsec_train
        ds = DSECFlow(root, "train", num_bins=2, transform=lambda s: {**s, "tag": 1})
        assert ds[0]["tag"] == 1

    def test_exception(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            DSECFlow(tmp_path / "nope")
        with pytest.raises(FileNotFoundError, match="no DSEC sequence"):
            DSECFlow(tmp_path)
        w = write_dsec_sequence(tmp_path, "s", num_flows=2)
        with pytest.raises(FileNotFoundError, match="other"):
            DSECFlow(tmp_path, sequences=["other"])
        with pytest.raises(ValueError):
            DSECFlow(tmp_path, split="val")  # type: ignore[arg-type]
        sorted(w.paths["flow_dir"].glob("*.png"))[0].unlink()
        with pytest.raises(DataFormatError, match="1 flow PNGs but 2 rows"):
            DSECFlow(tmp_path)
        w.paths["rectify_map"].unlink()
        with pytest.raises(FileNotFoundError, match="rectify_map.h5"):
            DSECFlow(tmp_path)

    def test_exception_malformed_events(self, tmp_path):
        w = write_dsec_sequence(tmp_path, "s", num_flows=1)
        with h5py.File(w.paths["events"], "r+") as f:
            del f["events/p"]
        ds = DSECFlow(tmp_path, num_bins=2)
        with pytest.raises(DataFormatError, match="events/p"):
            ds[0]

    def test_pickle_and_spawn_workers(self, dsec_train):
        root, w = dsec_train
        ds = DSECFlow(root, "train", num_bins=2)
        ds[0]  # opens the file in this process
        ds2 = pickle.loads(pickle.dumps(ds))
        torch.testing.assert_close(ds2[1]["voxel_t1"], ds[1]["voxel_t1"])
        loader = DataLoader(ds, batch_size=None, num_workers=2,
                            multiprocessing_context=mp.get_context("spawn"))
        got = {int(s["index"]): s["flow"] for s in loader}
        assert sorted(got) == [0, 1, 2]
        np.testing.assert_array_equal(got[1].numpy(), w["flow"][1])
