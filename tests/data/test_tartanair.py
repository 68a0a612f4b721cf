from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from evo_toolkit.data.datasets.tartanair import TartanAirV2, find_sequences
from evo_toolkit.events import Events
from evo_toolkit.events.h5 import write_events
from evo_toolkit.formats import tartanair as ta
from evo_toolkit.representations import events_to_voxel_grid
from evo_toolkit.utils.errors import DataFormatError

H, W, N, DT = 6, 8, 5, 50_000
INTR = [4.0, 4.0, 3.5, 2.5]


def _events(seed: int = 0, n: int = 400) -> Events:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, (N - 1) * DT, size=n))
    return Events.from_numpy(
        x=rng.integers(0, W, size=n), y=rng.integers(0, H, size=n), t=t,
        p=rng.choice([-1, 1], size=n), height=H, width=W,
    )


def _poses() -> np.ndarray:
    T = np.tile(np.eye(4), (N, 1, 1))
    T[:, 2, 3] = 0.1 * np.arange(N)  # forward along the optical axis
    T[:, 0, 3] = 0.02 * np.arange(N) ** 2
    return T


def _flow(i: int) -> tuple[np.ndarray, np.ndarray]:
    f = np.zeros((2, H, W), np.float32)
    f[0], f[1] = 0.5 * i, -0.25
    valid = np.ones((H, W), bool)
    valid[0, i % W] = False
    return f, valid


def write_sim_sequence(seq: Path, events: Events, with_flow: bool = True, with_meta: bool = True,
                       with_timestamps: bool = True, npz: bool = False) -> Path:
    """A tiny sequence in the simulated (or, with_meta=False, real TartanAir-v2) layout."""
    for i in range(N):
        ta.write_image(seq / ta.image_dir() / ta.image_name(i), np.full((H, W), 10 * i, np.uint8))
        if with_flow and i < N - 1:
            ta.write_flow_png(seq / ta.flow_dir() / ta.flow_name(i, i + 1), *_flow(i))
    ta.write_poses(seq / ta.pose_name(), _poses())
    if with_timestamps:
        ta.write_timestamps(seq / ta.timestamps_name(), np.arange(N, dtype=np.int64) * DT)
    if npz:
        for k in range(N - 1):
            ta.write_event_npz(seq / ta.events_dir() / ta.event_npz_name(k, k + 1),
                               events.slice_time(k * DT, (k + 1) * DT))
    else:
        write_events(seq / ta.events_dir() / "events.h5", events, compression=None)
    if with_meta:
        ta.write_meta(seq / "meta.json", {"height": H, "width": W, "intrinsics": INTR, "complete": True,
                                          "num_frames": N, "num_events": len(events)})
    return seq


@pytest.fixture
def sim_root(tmp_path: Path) -> Path:
    write_sim_sequence(tmp_path / "seq_a", _events(0))
    write_sim_sequence(tmp_path / "seq_b", _events(1))
    return tmp_path


class TestTartanAirV2:
    def test_smoke(self, sim_root):
        ds = TartanAirV2(sim_root, num_bins=3)
        assert len(ds) == 2 * (N - 2)  # pair 0 has no previous window
        assert [s.name for s in ds.sequences] == ["seq_a", "seq_b"]
        assert "samples=6" in repr(ds)

    def test_cardinality(self, sim_root):
        s = TartanAirV2(sim_root, num_bins=3)[0]
        assert s["voxel_t0"].shape == (3, H, W) and s["voxel_t0"].dtype == torch.float32
        assert s["voxel_t1"].shape == (3, H, W)
        assert s["flow"].shape == (2, H, W) and s["flow"].dtype == torch.float32
        assert s["flow_valid"].shape == (H, W) and s["flow_valid"].dtype == torch.bool
        assert s["event_mask"].shape == (H, W) and s["event_mask"].dtype == torch.bool
        assert s["T_prev_curr"].shape == (4, 4) and s["T_prev_curr"].dtype == torch.float64
        assert s["T_world_cam"].shape == (4, 4) and s["T_world_cam"].dtype == torch.float64
        assert s["intrinsics"].dtype == torch.float32 and s["intrinsics"].tolist() == INTR
        got = (s["sequence"], s["index"], s["dt_us"], s["t0_us"], s["timestamp_us"])
        assert got == ("seq_a", 1, DT, DT, 2 * DT)
        assert all(isinstance(s[k], int) for k in ("index", "dt_us", "t0_us", "timestamp_us"))

    def test_feature_windows_and_targets(self, sim_root):
        ev = _events(1)
        ds = TartanAirV2(sim_root, sequences=["seq_b"], num_bins=4, normalize=False)
        for j in range(len(ds)):
            s = ds[j]
            i = s["index"]
            t0, t1 = i * DT, (i + 1) * DT
            cur, prev = ev.slice_time(t0, t1), ev.slice_time(t0 - DT, t0)
            torch.testing.assert_close(s["voxel_t1"], events_to_voxel_grid(cur, 4, normalize=False))
            torch.testing.assert_close(s["voxel_t0"], events_to_voxel_grid(prev, 4, normalize=False))
            # unnormalised voxel mass = polarity sum of the window
            assert float(s["voxel_t1"].sum()) == pytest.approx(float(cur.p.sum()), abs=1e-4)
            mask = torch.zeros(H, W, dtype=torch.bool)
            mask[cur.y.long(), cur.x.long()] = True
            assert torch.equal(s["event_mask"], mask)
            f, v = _flow(i)
            f[:, ~v] = 0.0  # invalid pixels are stored as zero flow
            assert torch.equal(s["flow"], torch.from_numpy(f))
            assert torch.equal(s["flow_valid"], torch.from_numpy(v))
            T = _poses()
            torch.testing.assert_close(s["T_prev_curr"], torch.from_numpy(np.linalg.inv(T[i]) @ T[i + 1]))
            torch.testing.assert_close(s["T_world_cam"], torch.from_numpy(T[i + 1]))
            assert s["T_prev_curr"][2, 3] == pytest.approx(0.1)  # forward motion = +z

    def test_feature_normalized_voxels(self, sim_root):
        s = TartanAirV2(sim_root, num_bins=3)[0]
        nz = s["voxel_t1"][s["voxel_t1"] != 0]
        assert abs(float(nz.mean())) < 1e-4 and float(nz.std()) == pytest.approx(1.0, abs=1e-3)

    def test_feature_transform_and_negative_index(self, sim_root):
        ds = TartanAirV2(sim_root, num_bins=2, transform=lambda s: {**s, "tagged": True})
        s = ds[-1]
        assert s["tagged"] and s["sequence"] == "seq_b" and s["index"] == N - 2

    def test_feature_npz_equals_h5(self, tmp_path):
        ev = _events(3)
        write_sim_sequence(tmp_path / "h5" / "s", ev)
        write_sim_sequence(tmp_path / "npz" / "s", ev, npz=True)
        a = TartanAirV2(tmp_path / "h5", num_bins=3)
        b = TartanAirV2(tmp_path / "npz", num_bins=3, events_source="npz")
        assert len(a) == len(b)
        for j in range(len(a)):
            sa, sb = a[j], b[j]
            for k in ("voxel_t0", "voxel_t1", "event_mask", "flow"):
                assert torch.equal(sa[k], sb[k]), k

    def test_feature_real_tartanair_layout(self, tmp_path):
        # <root>/<Env>/Data_easy/P000 without meta.json or timestamps: needs frame_rate_hz and intrinsics
        seq = tmp_path / "AbandonedFactory" / "Data_easy" / "P000"
        write_sim_sequence(seq, _events(4), with_meta=False, with_timestamps=False, npz=True)
        assert find_sequences(tmp_path) == [seq]
        with pytest.raises(FileNotFoundError, match="frame_rate_hz"):
            TartanAirV2(tmp_path, events_source="npz")
        with pytest.raises(DataFormatError, match="intrinsics"):
            TartanAirV2(tmp_path, events_source="npz", frame_rate_hz=20.0)
        ds = TartanAirV2(tmp_path, events_source="npz", frame_rate_hz=20.0, intrinsics=INTR, num_bins=2)
        s = ds[0]
        assert s["sequence"] == "AbandonedFactory/Data_easy/P000" and s["dt_us"] == DT and s["t0_us"] == DT

    def test_feature_default_intrinsics_640(self, tmp_path):
        seq = tmp_path / "P001"
        ta.write_image(seq / ta.image_dir() / ta.image_name(0), np.zeros((640, 640), np.uint8))
        ta.write_poses(seq / ta.pose_name(), _poses())
        write_events(seq / ta.events_dir() / "events.h5", Events.empty(640, 640), compression=None)
        ds = TartanAirV2(tmp_path, frame_rate_hz=20.0, require_flow=False, num_bins=1)
        assert ds.sequences[0].intrinsics == (320.0, 320.0, 320.0, 320.0)
        s = ds[0]
        assert "flow" not in s and "flow_valid" not in s  # absent, not faked
        assert s["voxel_t1"].shape == (1, 640, 640) and not s["event_mask"].any()

    def test_feature_root_is_a_sequence(self, sim_root):
        ds = TartanAirV2(sim_root / "seq_a", num_bins=2)
        assert [s.name for s in ds.sequences] == ["seq_a"] and len(ds) == N - 2

    def test_feature_pickle_after_use(self, sim_root):
        ds = TartanAirV2(sim_root, num_bins=2)
        before = ds[2]
        ds2 = pickle.loads(pickle.dumps(ds))  # open h5 handles must not travel (DataLoader workers)
        after = ds2[2]
        assert torch.equal(before["voxel_t1"], after["voxel_t1"])

    def test_feature_require_flow(self, tmp_path):
        seq = write_sim_sequence(tmp_path / "s", _events(5))
        (seq / ta.flow_dir() / ta.flow_name(2, 3)).unlink()
        with pytest.raises(FileNotFoundError, match="000002_000003_flow.png"):
            TartanAirV2(tmp_path)
        s = TartanAirV2(tmp_path, require_flow=False, num_bins=2)[0]
        assert "flow" not in s and "T_prev_curr" in s

    def test_exception(self, sim_root, tmp_path):
        with pytest.raises(FileNotFoundError, match="not found"):
            TartanAirV2(tmp_path / "nope")
        with pytest.raises(FileNotFoundError, match=r"seq_c.*available"):
            TartanAirV2(sim_root, sequences=["seq_c"])
        with pytest.raises(ValueError, match="events_source"):
            TartanAirV2(sim_root, events_source="zip")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="window"):
            TartanAirV2(sim_root, window="fixed")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="num_bins"):
            TartanAirV2(sim_root, num_bins=0)
        with pytest.raises(FileNotFoundError, match="event file"):
            TartanAirV2(sim_root, events_source="npz")
        ds = TartanAirV2(sim_root, num_bins=2)
        with pytest.raises(IndexError):
            ds[len(ds)]
        empty = tmp_path / "empty"
        empty.mkdir()
        with pytest.raises(FileNotFoundError, match="no sequence folders"):
            TartanAirV2(empty)

    def test_exception_malformed(self, tmp_path):
        seq = write_sim_sequence(tmp_path / "s", _events(6))
        ta.write_poses(seq / ta.pose_name(), _poses()[:3])
        with pytest.raises(DataFormatError, match="3 poses but 5 timestamps"):
            TartanAirV2(tmp_path)
        ta.write_poses(seq / ta.pose_name(), _poses())
        ta.write_meta(seq / "meta.json", {"height": H, "width": W, "intrinsics": INTR, "complete": False})
        with pytest.raises(DataFormatError, match="not complete"):
            TartanAirV2(tmp_path)
        ta.write_meta(seq / "meta.json", {"height": H, "width": W + 1, "intrinsics": INTR, "complete": True})
        ds = TartanAirV2(tmp_path, num_bins=2)
        with pytest.raises(DataFormatError, match="flow 000001_000002_flow.png"):
            ds[0]
        (seq / "meta.json").write_text('{"format": "other"}')
        with pytest.raises(DataFormatError, match="'format'"):
            TartanAirV2(tmp_path)


class TestIntegration:
    def test_dataloader_with_augment_and_collate(self, sim_root):
        from torch.utils.data import DataLoader

        from evo_toolkit.data.augment import Compose, RandomCrop, RandomHorizontalFlip
        from evo_toolkit.data.collate import collate_samples

        aug = Compose([RandomCrop((4, 6)), RandomHorizontalFlip(0.5)])
        ds = TartanAirV2(sim_root, num_bins=3, transform=aug)
        batches = list(DataLoader(ds, batch_size=4, shuffle=False, collate_fn=collate_samples))
        b = batches[0]
        assert b["voxel_t1"].shape == (4, 3, 4, 6) and b["flow"].shape == (4, 2, 4, 6)
        assert b["T_prev_curr"].shape == (4, 4, 4) and b["intrinsics"].shape == (4, 4)
        assert b["sequence"] == ["seq_a"] * 3 + ["seq_b"] and b["index"].tolist() == [1, 2, 3, 1]
        assert sum(len(x["sequence"]) for x in batches) == len(ds)

    @pytest.mark.slow
    def test_spawn_workers(self, sim_root):
        import multiprocessing as mp

        from torch.utils.data import DataLoader

        from evo_toolkit.data.collate import collate_samples

        ds = TartanAirV2(sim_root, num_bins=2)
        ref = [ds[i]["voxel_t1"] for i in range(len(ds))]  # opens the h5 handles in this process first
        loader = DataLoader(ds, batch_size=1, num_workers=2, collate_fn=collate_samples,
                            multiprocessing_context=mp.get_context("spawn"))
        got = [b["voxel_t1"][0] for b in loader]
        assert all(torch.equal(a, b) for a, b in zip(ref, got)) and len(got) == len(ref)

    @pytest.mark.slow  # renders and simulates a sequence (~30 s on a loaded CPU)
    def test_reads_simulation_writer_output(self, tmp_path):
        seq_mod = pytest.importorskip("evo_toolkit.simulation.sequence")
        from evo_toolkit.simulation.writer import SimulatorSettings, write_sequence

        spec = seq_mod.SequenceSpec(name="tiny", seed=3, height=24, width=32, duration_s=0.25,
                                    speed="fast", render_rate_hz=400.0, gt_rate_hz=20.0)
        write_sequence(spec, tmp_path, SimulatorSettings(compression=None, frames_per_segment=100),
                       progress=False)
        ds = TartanAirV2(tmp_path, num_bins=5)
        assert len(ds) >= 2
        s = ds[0]
        n = ds.sequences[0].timestamps_us.size
        assert s["voxel_t1"].shape == (5, 24, 32) and s["flow"].shape == (2, 24, 32)
        assert s["dt_us"] == 50_000 and s["sequence"] == "tiny" and n == len(ds) + 2
        assert s["intrinsics"].tolist() == pytest.approx(
            [float(v) for v in seq_mod.SequenceRenderer(spec).camera.as_vector()])
        renderer = seq_mod.SequenceRenderer(spec)
        T0 = np.asarray(renderer.pose(int(ds.sequences[0].timestamps_us[1])), dtype=np.float64)
        T1 = np.asarray(renderer.pose(int(ds.sequences[0].timestamps_us[2])), dtype=np.float64)
        np.testing.assert_allclose(s["T_prev_curr"].numpy(), np.linalg.inv(T0) @ T1, atol=1e-9)
