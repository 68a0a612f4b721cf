from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from evo_toolkit.formats import tartanair as ta
from evo_toolkit.simulation.esim import SimulatorInputError, log_intensity, simulate
from evo_toolkit.simulation.folder import (
    FolderFrames,
    _Warper,
    iter_folder_events,
    simulate_folder,
)
from evo_toolkit.utils.errors import DataFormatError

H, W = 24, 32
FX = W / 2.0  # the default 90° pinhole
DEPTH_M = 4.0
TX_M = 0.5  # camera moves right by 0.5 m per frame -> the scene moves left by FX * TX / Z = 2 px


def texture(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A smooth grey texture in [0, 255] on the plane (pixel coordinates of frame 0)."""
    return 127.5 + 90.0 * np.sin(0.45 * u + 0.2 * v) * np.cos(0.3 * v - 0.1 * u)


def frame_at(shift_px: float) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return texture(u + shift_px, v)


def make_folder(
    root: Path,
    n: int = 4,
    camera: str = "lcam_front",
    timestamps: np.ndarray | None = None,
    depth_pose: bool = False,
    tx_m: float = TX_M,
) -> Path:
    shift = FX * tx_m / DEPTH_M
    for i in range(n):
        img = np.round(frame_at(shift * i)).clip(0, 255).astype(np.uint8)
        ta.write_image(root / ta.image_dir(camera) / ta.image_name(i, camera), img)
        if depth_pose:
            ta.write_depth_png(
                root / ta.depth_dir(camera) / ta.depth_name(i, camera), np.full((H, W), DEPTH_M, np.float32)
            )
    if depth_pose:
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, 0, 3] = tx_m * np.arange(n)  # x right in our camera convention
        ta.write_poses(root / ta.pose_name(camera), T)
    if timestamps is not None:
        ta.write_timestamps(root / ta.timestamps_name(camera), timestamps)
    return root


class TestFolderFrames:
    def test_timestamps_from_fps_or_file(self, tmp_path: Path) -> None:
        make_folder(tmp_path / "a", n=3)
        assert FolderFrames(tmp_path / "a").timestamps_us.tolist() == [0, 100_000, 200_000]
        assert FolderFrames(tmp_path / "a", fps_in=30.0).timestamps_us.tolist() == [0, 33_333, 66_667]
        make_folder(tmp_path / "b", n=3, timestamps=np.array([5, 1005, 3005]))
        fr = FolderFrames(tmp_path / "b")
        assert fr.timestamps_us.tolist() == [5, 1005, 3005] and len(fr) == 3
        assert FolderFrames(tmp_path / "b", max_frames=2).timestamps_us.tolist() == [5, 1005]

    def test_intrinsics(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=2)
        fr = FolderFrames(tmp_path)
        assert fr.intrinsics(H, W) == (W / 2, W / 2, W / 2, H / 2)
        ta.write_meta(
            tmp_path / "meta.json", {"intrinsics": [10.0, 11.0, 12.0, 13.0], "height": H, "width": W}
        )
        assert fr.intrinsics(H, W) == (10.0, 11.0, 12.0, 13.0)

    def test_exception(self, tmp_path: Path) -> None:
        with pytest.raises(FileNotFoundError, match="image_lcam_front"):
            FolderFrames(tmp_path)
        make_folder(tmp_path / "one", n=1)
        with pytest.raises(DataFormatError, match="at least 2"):
            FolderFrames(tmp_path / "one")
        gap = make_folder(tmp_path / "gap", n=3)
        (gap / ta.image_dir("lcam_front") / ta.image_name(1)).unlink()
        ta.write_image(gap / ta.image_dir("lcam_front") / ta.image_name(5), np.zeros((H, W), np.uint8))
        with pytest.raises(FileNotFoundError, match="000001_lcam_front.png"):
            FolderFrames(gap)
        make_folder(tmp_path / "ts", n=3, timestamps=np.array([0, 10]))
        with pytest.raises(DataFormatError, match="2 timestamps for 3 images"):
            FolderFrames(tmp_path / "ts")
        with pytest.raises(SimulatorInputError, match="fps_in"):
            FolderFrames(tmp_path / "ts", fps_in=0.0, max_frames=2)


class TestSimulateFolder:
    def test_smoke_and_cardinality(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=3, depth_pose=True)
        for mode in ("none", "linear", "reprojection"):
            ev = simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample=mode, sample_rate_hz=100.0)
            assert ev.sensor_size == (H, W) and len(ev) > 50
            assert ev.t_start_us > 0 and ev.t_end_us <= 200_000
            assert bool((ev.t[1:] >= ev.t[:-1]).all())

    def test_none_equals_simulate_on_frames(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=4, timestamps=np.array([0, 7_000, 15_000, 40_000]))
        ev = simulate_folder(tmp_path, cp=0.15, cn=0.2, refractory_us=500)
        frames = np.stack([ta.read_image(p) for p in FolderFrames(tmp_path).image_paths])
        ref = simulate(frames, [0, 7_000, 15_000, 40_000], 0.15, 0.2, refractory_us=500)
        assert torch.equal(ev.t, ref.t) and torch.equal(ev.x, ref.x) and torch.equal(ev.p, ref.p)

    def test_linear_upsampling_matches_none(self, tmp_path: Path) -> None:
        # linear log interpolation at 1 kHz == what the simulator does between frames
        make_folder(tmp_path, n=3)
        a = simulate_folder(tmp_path, cp=0.2, cn=0.25, upsample="none")
        b = simulate_folder(tmp_path, cp=0.2, cn=0.25, upsample="linear", sample_rate_hz=1000.0)
        assert len(a) > 100
        assert abs(len(a) - len(b)) <= max(2, len(a) // 1000)  # exact ties may round differently
        key = lambda e: sorted(zip(e.y.tolist(), e.x.tolist(), e.p.tolist(), e.t.tolist()))  # noqa: E731
        ka, kb = key(a), key(b)
        if len(ka) == len(kb):
            assert all(p[:3] == q[:3] and abs(p[3] - q[3]) <= 1 for p, q in zip(ka, kb))

    def test_streaming_equals_whole(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=4, depth_pose=True)
        kwargs = dict(
            cp=0.2, cn=0.2, upsample="reprojection", sample_rate_hz=200.0, shot_noise_rate_hz=5.0, seed=3
        )
        whole = simulate_folder(tmp_path, **kwargs)
        parts = list(iter_folder_events(tmp_path, **kwargs))
        assert [(t0, t1) for t0, t1, _ in parts] == [(0, 100_000), (100_000, 200_000), (200_000, 300_000)]
        for t0, t1, ev in parts:
            if len(ev):
                assert ev.t_start_us > t0 and ev.t_end_us <= t1
        assert torch.equal(torch.cat([e.t for _, _, e in parts]), whole.t)

    def test_camera_by_name(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=3, camera="rcam_front")
        ev = simulate_folder(tmp_path, cp=0.2, cn=0.2, camera="rcam_front")
        assert len(ev) > 0
        with pytest.raises(FileNotFoundError, match="lcam_front"):
            simulate_folder(tmp_path, cp=0.2, cn=0.2)

    def test_exception(self, tmp_path: Path) -> None:
        make_folder(tmp_path, n=3)
        with pytest.raises(SimulatorInputError, match="upsample"):
            simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample="film")  # type: ignore[arg-type]
        with pytest.raises(SimulatorInputError, match="sample_rate_hz"):
            simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample="linear", sample_rate_hz=0.0)
        with pytest.raises(FileNotFoundError, match="pose_lcam_front"):
            simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample="reprojection")
        ta.write_image(
            tmp_path / ta.image_dir("lcam_front") / ta.image_name(2), np.zeros((H, W + 1), np.uint8)
        )
        with pytest.raises(DataFormatError, match="size"):
            simulate_folder(tmp_path, cp=0.2, cn=0.2)


class TestReprojection:
    def test_warp_synthesises_intermediate_view(self) -> None:
        # plane at 4 m, camera 0.5 m right per frame (2 px); the view at s = 0.5 is 1 px shifted
        k = (FX, FX, W / 2, H / 2)
        warper = _Warper(k, H, W, torch.device("cpu"))
        log0 = log_intensity(torch.from_numpy(frame_at(0.0) / 255.0))
        pts, valid = warper.points(torch.full((H, W), DEPTH_M))
        T_src_tgt = np.eye(4)
        T_src_tgt[0, 3] = 0.5 * TX_M  # target is half a frame to the right of the source
        warped = warper.warp(log0, pts, valid, T_src_tgt)
        truth = log_intensity(torch.from_numpy(frame_at(1.0) / 255.0))
        inner = (slice(None), slice(0, W - 2))  # the last columns are outside frame 0
        err_warp = float((warped - truth)[inner].abs().mean())
        log2 = log_intensity(torch.from_numpy(frame_at(2.0) / 255.0))
        err_blend = float((0.5 * (log0 + log2) - truth)[inner].abs().mean())
        assert err_warp < 0.2 * err_blend
        # invalid depth falls back to the unwarped frame
        pts_bad, valid_bad = warper.points(torch.full((H, W), float("inf")))
        assert torch.equal(warper.warp(log0, pts_bad, valid_bad, T_src_tgt), log0)

    def test_reprojection_closer_to_dense_truth(self, tmp_path: Path) -> None:
        # events from densely rendered frames (1 kHz) vs reprojection- and none-upsampled 10 Hz frames
        make_folder(tmp_path, n=3, depth_pose=True, tx_m=1.0)  # 4 px per frame
        shift = FX * 1.0 / DEPTH_M
        ts = np.arange(0, 200_001, 1_000)
        dense = np.stack([np.round(frame_at(shift * t / 100_000)).clip(0, 255).astype(np.uint8) for t in ts])
        truth = simulate(dense, ts, 0.2, 0.2)
        rep = simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample="reprojection", sample_rate_hz=1000.0)
        none = simulate_folder(tmp_path, cp=0.2, cn=0.2, upsample="none")

        def counts(ev):  # events per pixel (both polarities), away from the right border fallback
            c = torch.bincount(ev.y.long() * W + ev.x.long(), minlength=H * W).double()
            return c.reshape(H, W)[:, : W - 5]

        err_rep = float((counts(rep) - counts(truth)).abs().mean())
        err_none = float((counts(none) - counts(truth)).abs().mean())
        assert err_rep < 0.3 * err_none  # measured: 0.08 vs 0.69 events per pixel
        assert abs(len(rep) - len(truth)) < 0.2 * len(truth)
