"""Extra dataset inputs: EV-FlowNet histograms and grayscale frames (include_histogram, include_images)."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from data.fixtures import write_dsec_sequence, write_mvsec_sequence, write_vector_sequence
from evo_toolkit.data.augment import CenterCrop, RandomCrop, hflip_sample, vflip_sample
from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.datamodules import FolderDataModule, SimulatedDataModule
from evo_toolkit.data.datasets.dsec import DSECFlow
from evo_toolkit.data.datasets.mvsec import MVSECFlow, MVSECOdometry
from evo_toolkit.data.datasets.tartanair import TartanAirV2
from evo_toolkit.data.datasets.vector import VECtorOdometry
from evo_toolkit.events import Events
from evo_toolkit.events.h5 import write_events
from evo_toolkit.formats import tartanair as ta
from evo_toolkit.representations import events_to_histogram
from evo_toolkit.utils.errors import DataFormatError

H, W, N, DT = 6, 8, 5, 50_000


def _events(seed: int, n: int = 500) -> Events:
    rng = np.random.default_rng(seed)
    return Events.from_numpy(
        x=rng.integers(0, W, n), y=rng.integers(0, H, n), t=np.sort(rng.integers(0, (N - 1) * DT, n)),
        p=rng.choice([-1, 1], n), height=H, width=W,
    )


def _frames(seed: int) -> np.ndarray:
    return np.random.default_rng(100 + seed).integers(0, 256, size=(N, H, W), dtype=np.uint8)


def _write_sim(seq: Path, seed: int) -> tuple[Events, np.ndarray]:
    """A tiny simulated-layout sequence (meta.json, frames, flow, poses, timestamps, events.h5)."""
    ev, frames = _events(seed), _frames(seed)
    T = np.tile(np.eye(4), (N, 1, 1))
    T[:, 2, 3] = 0.1 * np.arange(N)
    for i in range(N):
        ta.write_image(seq / ta.image_dir() / ta.image_name(i), frames[i])
        if i < N - 1:
            ta.write_flow_png(seq / ta.flow_dir() / ta.flow_name(i, i + 1),
                              np.full((2, H, W), 0.5 * i, np.float32), np.ones((H, W), bool))
    ta.write_poses(seq / ta.pose_name(), T)
    ta.write_timestamps(seq / ta.timestamps_name(), np.arange(N, dtype=np.int64) * DT)
    write_events(seq / ta.events_dir() / "events.h5", ev, compression=None)
    ta.write_meta(seq / "meta.json", {"height": H, "width": W, "intrinsics": [4.0, 4.0, 3.5, 2.5],
                                      "complete": True, "num_frames": N, "num_events": len(ev)})
    return ev, frames


@pytest.fixture
def sim(tmp_path: Path) -> tuple[Path, dict[str, tuple[Events, np.ndarray]]]:
    written = {name: _write_sim(tmp_path / name, seed) for seed, name in enumerate(("seq_a", "seq_b"))}
    return tmp_path, written


class TestTartanAirExtras:
    def test_smoke_defaults_unchanged(self, sim):
        root, _ = sim
        s = TartanAirV2(root, num_bins=3)[0]
        assert not {"histogram", "image_t0", "image_t1"} & set(s)

    def test_cardinality(self, sim):
        root, _ = sim
        s = TartanAirV2(root, num_bins=3, include_histogram=True, include_images=True)[0]
        assert s["histogram"].shape == (2, H, W) and s["histogram"].dtype == torch.float32
        for k in ("image_t0", "image_t1"):
            assert s[k].shape == (1, H, W) and s[k].dtype == torch.float32
        assert s["voxel_t1"].shape == (3, H, W) and s["flow"].shape == (2, H, W)

    def test_feature_histogram_is_the_flow_window(self, sim):
        root, written = sim
        ds = TartanAirV2(root, num_bins=3, include_histogram=True)
        for j in range(len(ds)):
            s = ds[j]
            ev = written[s["sequence"]][0].slice_time(s["t0_us"], s["timestamp_us"])
            assert torch.equal(s["histogram"], events_to_histogram(ev))
            assert s["histogram"][0].sum().item() == int((ev.p > 0).sum())
            assert s["histogram"][1].sum().item() == int((ev.p < 0).sum())

    def test_feature_images_are_the_frames_at_t0_t1(self, sim):
        root, written = sim
        ds = TartanAirV2(root, num_bins=3, include_images=True)
        for j in range(len(ds)):
            s = ds[j]
            frames, i = written[s["sequence"]][1], s["index"]
            assert s["t0_us"] == i * DT and s["timestamp_us"] == (i + 1) * DT
            np.testing.assert_allclose(s["image_t0"][0].numpy(), frames[i] / 255.0, atol=1e-7)
            np.testing.assert_allclose(s["image_t1"][0].numpy(), frames[i + 1] / 255.0, atol=1e-7)
            assert 0.0 <= s["image_t0"].min() and s["image_t1"].max() <= 1.0

    def test_feature_colour_frames_become_gray(self, tmp_path):
        _write_sim(tmp_path / "seq", 0)
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[..., 0] = 200  # pure red
        for i in range(N):
            ta.write_image(tmp_path / "seq" / ta.image_dir() / ta.image_name(i), rgb)
        s = TartanAirV2(tmp_path, num_bins=2, include_images=True)[0]
        # BT.601 luma of pure red 200: 0.299 * 200 = 59.8 -> 60
        assert s["image_t0"].unique().tolist() == pytest.approx([60 / 255.0])

    def test_feature_collate_and_loader(self, sim):
        root, _ = sim
        ds = TartanAirV2(root, num_bins=3, include_histogram=True, include_images=True)
        b = collate_samples([ds[0], ds[1], ds[2]])
        assert b["histogram"].shape == (3, 2, H, W) and b["image_t1"].shape == (3, 1, H, W)

    def test_exception(self, sim):
        root, _ = sim
        missing = root / "seq_b" / ta.image_dir() / ta.image_name(3)
        missing.unlink()
        TartanAirV2(root, num_bins=3)  # frames are only needed when asked for
        with pytest.raises(FileNotFoundError, match="000003_lcam_front.png"):
            TartanAirV2(root, num_bins=3, include_images=True)

    def test_exception_wrong_frame_size(self, sim):
        root, _ = sim
        ta.write_image(root / "seq_a" / ta.image_dir() / ta.image_name(1), np.zeros((H + 1, W), np.uint8))
        ds = TartanAirV2(root, sequences=["seq_a"], num_bins=3, include_images=True)
        with pytest.raises(DataFormatError, match="000001_lcam_front.png"):
            ds[0]


class TestAugmentExtras:
    def _sample(self, sim) -> dict:
        root, _ = sim
        return TartanAirV2(root, num_bins=3, include_histogram=True, include_images=True)[1]

    def test_feature_flips(self, sim):
        s = self._sample(sim)
        for flip, dim in ((hflip_sample, -1), (vflip_sample, -2)):
            out = flip(s)
            for k in ("histogram", "image_t0", "image_t1", "voxel_t1"):
                assert torch.equal(out[k], torch.flip(s[k], dims=(dim,)))
            assert out["histogram"].min() >= 0  # counts are mirrored, never negated
        # the caller's tensors are untouched
        assert torch.equal(s["histogram"], self._sample(sim)["histogram"])

    def test_feature_crops(self, sim):
        s = self._sample(sim)
        out = RandomCrop((4, 5), generator=torch.Generator().manual_seed(1))(s)
        shapes = {k: tuple(out[k].shape[-2:]) for k in ("histogram", "image_t0", "image_t1", "flow")}
        assert set(shapes.values()) == {(4, 5)}
        c = CenterCrop((4, 4))(s)
        top, left = (H - 4) // 2, (W - 4) // 2
        assert torch.equal(c["histogram"], s["histogram"][:, top:top + 4, left:left + 4])
        assert torch.equal(c["image_t0"], s["image_t0"][:, top:top + 4, left:left + 4])


class TestDSECExtras:
    def test_feature_histogram(self, tmp_path):
        write_dsec_sequence(tmp_path, "zurich_city_01_a", num_flows=2, seed=1)
        ds = DSECFlow(tmp_path, "train", num_bins=3, include_histogram=True)
        s = ds[1]
        _, curr = ds.window_events(1)
        assert curr.is_rectified and s["histogram"].shape == (2, 24, 32)
        assert torch.equal(s["histogram"], events_to_histogram(curr))
        assert "image_t0" not in s

    def test_exception_images(self, tmp_path):
        write_dsec_sequence(tmp_path, "zurich_city_01_a", num_flows=1, seed=1)
        with pytest.raises(DataFormatError, match="include_images"):
            DSECFlow(tmp_path, "train", include_images=True)


@pytest.fixture(scope="module")
def mvsec(tmp_path_factory):
    root = tmp_path_factory.mktemp("mvsec_extras")
    return root, write_mvsec_sequence(root, "indoor_flying1", num_images=20)


class TestMVSECExtras:
    @pytest.mark.parametrize("dt", [1, 4])
    def test_feature_flow_dataset(self, mvsec, dt):
        root, w = mvsec
        ds = MVSECFlow(root, "indoor_flying1", dt_frames=dt, num_bins=2, frame_range=(2, 15),
                       include_histogram=True, include_images=True)
        for j in (0, len(ds) - 1):
            s = ds[j]
            i = s["index"]
            assert s["image_t0"].shape == (1, 26, 34) and s["image_t0"].dtype == torch.float32
            np.testing.assert_allclose(s["image_t0"][0].numpy(), w["images"][i] / 255.0, atol=1e-7)
            np.testing.assert_allclose(s["image_t1"][0].numpy(), w["images"][i + dt] / 255.0, atol=1e-7)
            assert (s["t0_us"], s["timestamp_us"]) == (w["image_ts"][i], w["image_ts"][i + dt])
            _, curr = ds.window_events(j)
            assert torch.equal(s["histogram"], events_to_histogram(curr))
            assert s["histogram"].sum().item() == len(curr)

    def test_feature_odometry_dataset(self, mvsec):
        root, w = mvsec
        ds = MVSECOdometry(root, "indoor_flying1", dt_frames=2, num_bins=2, include_images=True)
        s = ds[3]
        i = s["index"]
        np.testing.assert_allclose(s["image_t1"][0].numpy(), w["images"][i + 2] / 255.0, atol=1e-7)
        assert "histogram" not in s and "T_prev_curr" in s

    def test_exception_missing_frames(self, mvsec, tmp_path):
        root, w = mvsec
        copy = tmp_path / "indoor_flying"
        shutil.copytree(Path(w.paths["data"]).parent, copy)
        with h5py.File(copy / "indoor_flying1_data.hdf5", "a") as f:
            del f["davis/left/image_raw"]
        MVSECFlow(tmp_path, "indoor_flying1", dt_frames=1, num_bins=2, frame_range=(2, 10))
        with pytest.raises(DataFormatError, match="image_raw"):
            MVSECFlow(tmp_path, "indoor_flying1", dt_frames=1, num_bins=2, frame_range=(2, 10),
                      include_images=True)


class TestVECtorExtras:
    def test_feature_histogram(self, tmp_path):
        w = write_vector_sequence(tmp_path, "corner_slow", num_frames=8)
        ds = VECtorOdometry(w.root, "corner_slow", dt_frames=2, num_bins=2, include_histogram=True)
        s = ds[2]
        _, curr = ds.window_events(2)
        assert s["histogram"].shape == (2, 24, 32)
        assert torch.equal(s["histogram"], events_to_histogram(curr))

    def test_exception_images(self, tmp_path):
        w = write_vector_sequence(tmp_path, "corner_slow", num_frames=6)
        with pytest.raises(DataFormatError, match="include_images"):
            VECtorOdometry(w.root, "corner_slow", include_images=True)


class TestDataModuleExtras:
    def test_feature_folder_datamodule(self, sim):
        root, _ = sim
        dm = FolderDataModule(train_root=str(root), val_root=str(root), num_bins=3, batch_size=2,
                              include_histogram=True, include_images=True, crop_size=(4, 4))
        dm.setup("fit")
        train = next(iter(dm.train_dataloader()))
        assert train["histogram"].shape == (2, 2, 4, 4) and train["image_t0"].shape == (2, 1, 4, 4)
        val = next(iter(dm.val_dataloader()))
        assert val["image_t1"].shape == (2, 1, H, W)
        assert dm.hparams.include_histogram and dm.hparams.include_images

    def test_feature_simulated_datamodule_reads_existing_data(self, sim, tmp_path):
        root, _ = sim
        (tmp_path / "sim" / "train").mkdir(parents=True)
        shutil.copytree(root / "seq_a", tmp_path / "sim" / "train" / "seq_a")
        dm = SimulatedDataModule(root=str(tmp_path / "sim"), generate=False, val_sequences=0,
                                 test_sequences=0, num_bins=3, include_histogram=True, flip=False)
        dm.prepare_data()
        dm.setup("fit")
        b = next(iter(dm.train_dataloader()))
        assert b["histogram"].shape[1:] == (2, H, W) and "image_t0" not in b
