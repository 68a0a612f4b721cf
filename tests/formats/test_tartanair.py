from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from evo_toolkit.events import Events
from evo_toolkit.formats import tartanair as ta
from evo_toolkit.geometry.frames import NED_FROM_CAM
from evo_toolkit.utils.errors import DataFormatError


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    """Random proper rigid transforms (camera convention)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = ta.quaternion_xyzw_to_matrix(q)
    T[:, :3, 3] = rng.normal(scale=5.0, size=(n, 3))
    return T


class TestNames:
    def test_names(self):
        assert ta.image_name(0) == "000000_lcam_front.png"
        assert ta.image_name(12, "rcam_front") == "000012_rcam_front.png"
        assert ta.depth_name(3) == "000003_lcam_front_depth.png"
        assert ta.flow_name(0, 1) == "000000_000001_flow.png"
        assert ta.event_npz_name(41, 42) == "000041_000042_event_cam.npz"
        assert ta.image_dir() == "image_lcam_front" and ta.depth_dir() == "depth_lcam_front"
        assert ta.flow_dir() == "flow_lcam_front" and ta.events_dir() == "events_lcam_front"
        assert ta.pose_name() == "pose_lcam_front.txt"
        assert ta.timestamps_name() == "timestamps_lcam_front.txt"
        assert "lcam_front" in ta.CAMERAS and "rcam_equirect" in ta.CAMERAS and len(ta.CAMERAS) == 16

    def test_exception(self):
        with pytest.raises(ValueError, match="non-negative"):
            ta.image_name(-1)
        with pytest.raises(ValueError, match="non-negative"):
            ta.flow_name(0, True)
        with pytest.raises(ValueError, match="camera"):
            ta.image_dir("../x")
        with pytest.raises(ValueError, match="camera entry"):
            ta.camera_entry("calib_dir")  # type: ignore[arg-type]

    def test_camera_entries(self):
        # each per-camera name function is camera_entry with its kind, and documented from the table
        for kind, (pattern, what) in ta.CAMERA_ENTRIES.items():
            f = getattr(ta, kind)
            assert kind in ta.__all__
            assert f("rcam_fish") == f(cam="rcam_fish") == pattern.format(cam="rcam_fish")
            assert ta.camera_entry(kind) == f() == pattern.format(cam="lcam_front")
            assert f.__doc__.startswith(what) and f() in f.__doc__


class TestFlowPng:
    def test_smoke_round_trip(self, tmp_path):
        rng = np.random.default_rng(0)
        flow = rng.uniform(-500, 500, size=(2, 6, 9)).astype(np.float32)
        valid = rng.random((6, 9)) > 0.3
        p = ta.write_flow_png(tmp_path / ta.flow_name(0, 1), flow, valid)
        out, v = ta.read_flow_png(p)
        assert out.shape == (2, 6, 9) and out.dtype == np.float32 and v.dtype == bool
        np.testing.assert_array_equal(v, valid)
        np.testing.assert_allclose(out[:, valid], flow[:, valid], atol=0.5 / 64 + 1e-6)
        assert (out[:, ~valid] == 0).all()

    def test_feature_encoding_is_cv2_order_over_64(self, tmp_path):
        flow = np.zeros((2, 1, 2), np.float32)
        flow[0, 0, 0], flow[1, 0, 0] = 1.0, -2.5
        valid = np.array([[True, False]])
        p = ta.write_flow_png(tmp_path / "f.png", flow, valid)
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)  # what TartanAir's own reader sees
        assert raw.dtype == np.uint16
        assert raw[0, 0].tolist() == [32768 + 64, 32768 - 160, 1]
        assert raw[0, 1].tolist() == [32768, 32768, 0]
        # TartanAir's decoder: (a[..., :2] - 32768) / 64, mask a[..., 2]
        np.testing.assert_array_equal((raw[..., :2].astype(np.float32) - 32768) / 64, flow.transpose(1, 2, 0))

    def test_feature_extremes_and_raw(self, tmp_path):
        flow = np.array([[[-512.0, 511.984375]], [[0.015625, 0.0]]], np.float32)
        p = ta.write_flow_png(tmp_path / "f.png", flow)
        out, mask = ta.read_flow_png_raw(p)
        np.testing.assert_array_equal(out, flow)
        assert mask.dtype == np.uint16 and mask.tolist() == [[1, 1]]
        _, valid0 = ta.read_flow_png(p, valid_value=0)
        assert not valid0.any()

    def test_feature_invalid_pixels_may_be_nan(self, tmp_path):
        flow = np.ones((2, 2, 2), np.float32)
        flow[:, 0, 0] = np.nan
        out, v = ta.read_flow_png(ta.write_flow_png(tmp_path / "f.png", flow))  # valid=None: finite pixels
        assert v.tolist() == [[False, True], [True, True]]
        assert out[:, 0, 0].tolist() == [0.0, 0.0]

    def test_feature_out_of_range_invalid(self, tmp_path):
        flow = np.zeros((2, 1, 2), np.float32)
        flow[0, 0, 1] = 600.0
        with pytest.raises(DataFormatError, match="outside the PNG range"):
            ta.write_flow_png(tmp_path / "f.png", flow)
        _, v = ta.read_flow_png(ta.write_flow_png(tmp_path / "f.png", flow, out_of_range="invalid"))
        assert v.tolist() == [[True, False]]

    def test_torch_input(self, tmp_path):
        flow = torch.full((2, 3, 4), 2.0)
        valid = torch.ones(3, 4, dtype=torch.bool)
        out, v = ta.read_flow_png(ta.write_flow_png(tmp_path / "f.png", flow, valid))
        assert (out == 2.0).all() and v.all()

    def test_exception(self, tmp_path):
        with pytest.raises(DataFormatError, match=r"\(2, H, W\)"):
            ta.write_flow_png(tmp_path / "f.png", np.zeros((3, 2, 2)))
        with pytest.raises(DataFormatError, match="valid has shape"):
            ta.write_flow_png(tmp_path / "f.png", np.zeros((2, 2, 2)), np.ones((2, 3), bool))
        bad = np.zeros((2, 2, 2))
        bad[0, 1, 1] = np.inf
        with pytest.raises(DataFormatError, match="not finite at valid pixel"):
            ta.write_flow_png(tmp_path / "f.png", bad, np.ones((2, 2), bool))
        with pytest.raises(ValueError, match="out_of_range"):
            ta.write_flow_png(tmp_path / "f.png", bad, out_of_range="clip")  # type: ignore[arg-type]
        with pytest.raises(FileNotFoundError, match="nope.png"):
            ta.read_flow_png(tmp_path / "nope.png")
        assert not (tmp_path / "f.png").exists()


class TestFlowNpy:
    def test_round_trip_v1(self, tmp_path):
        flow = np.random.default_rng(1).normal(size=(4, 5, 2)).astype(np.float32)
        mask = np.zeros((4, 5), np.uint8)
        mask[0, 0] = 10
        np.save(tmp_path / "000000_000001_flow.npy", flow)
        np.save(tmp_path / "000000_000001_mask.npy", mask)
        out, v = ta.read_flow_npy(tmp_path / "000000_000001_flow.npy", tmp_path / "000000_000001_mask.npy")
        np.testing.assert_array_equal(out, flow.transpose(2, 0, 1))
        assert v.sum() == 19 and not v[0, 0]
        _, v2 = ta.read_flow_npy(tmp_path / "000000_000001_flow.npy")
        assert v2.all()

    def test_exception(self, tmp_path):
        np.save(tmp_path / "f.npy", np.zeros((4, 5, 3), np.float32))
        with pytest.raises(DataFormatError, match="f.npy"):
            ta.read_flow_npy(tmp_path / "f.npy")
        np.save(tmp_path / "g.npy", np.zeros((4, 5, 2), np.float32))
        np.save(tmp_path / "m.npy", np.zeros((4, 4), np.uint8))
        with pytest.raises(DataFormatError, match="mask has shape"):
            ta.read_flow_npy(tmp_path / "g.npy", tmp_path / "m.npy")


class TestDepthPng:
    def test_round_trip_bit_exact(self, tmp_path):
        d = np.random.default_rng(0).uniform(0.1, 100.0, size=(5, 7)).astype(np.float32)
        d[0, 0], d[0, 1], d[1, 1] = np.inf, 10000.0, 0.0
        out = ta.read_depth_png(ta.write_depth_png(tmp_path / ta.depth_name(0), d))
        assert out.shape == (5, 7) and out.dtype == np.float32
        np.testing.assert_array_equal(out.view(np.uint32), d.view(np.uint32))

    def test_feature_byte_layout(self, tmp_path):
        # the cv2 BGRA array holds the little-endian float bytes 0..3; the file's RGBA = bytes 2, 1, 0, 3
        d = np.array([[1.5]], np.float32)
        p = ta.write_depth_png(tmp_path / "d.png", d)
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        assert raw.shape == (1, 1, 4) and raw.dtype == np.uint8
        assert raw[0, 0].tolist() == list(np.array([1.5], "<f4").tobytes())
        assert raw.view("<f4")[0, 0, 0] == 1.5  # TartanAir's decoder

    def test_exception(self, tmp_path):
        with pytest.raises(DataFormatError, match=r"\(H, W\)"):
            ta.write_depth_png(tmp_path / "d.png", np.zeros((2, 2, 1), np.float32))
        cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((2, 2, 3), np.uint8))
        with pytest.raises(DataFormatError, match="rgb.png"):
            ta.read_depth_png(tmp_path / "rgb.png")


class TestImage:
    def test_round_trip(self, tmp_path):
        rng = np.random.default_rng(0)
        g = rng.integers(0, 256, size=(4, 6), dtype=np.uint8)
        np.testing.assert_array_equal(ta.read_image(ta.write_image(tmp_path / ta.image_name(0), g)), g)
        rgb = rng.integers(0, 256, size=(4, 6, 3), dtype=np.uint8)
        p = ta.write_image(tmp_path / "c.png", rgb)
        np.testing.assert_array_equal(ta.read_image(p, gray=False), rgb)
        np.testing.assert_array_equal(ta.read_image(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        assert cv2.imread(str(p))[0, 0].tolist() == rgb[0, 0, ::-1].tolist()  # stored BGR, as cv2 expects
        assert ta.read_image(ta.write_image(tmp_path / "g.png", g), gray=False).shape == (4, 6, 3)

    def test_exception(self, tmp_path):
        with pytest.raises(DataFormatError, match="uint8"):
            ta.write_image(tmp_path / "a.png", np.zeros((2, 2), np.float32))
        with pytest.raises(DataFormatError, match="shape"):
            ta.write_image(tmp_path / "a.png", np.zeros((2, 2, 2), np.uint8))
        cv2.imwrite(str(tmp_path / "u16.png"), np.zeros((2, 2), np.uint16))
        with pytest.raises(DataFormatError, match="8-bit"):
            ta.read_image(tmp_path / "u16.png")


class TestQuaternion:
    def test_against_scipy(self):
        from scipy.spatial.transform import Rotation

        q = np.random.default_rng(0).normal(size=(50, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        ref = Rotation.from_quat(q).as_matrix()
        np.testing.assert_allclose(ta.quaternion_xyzw_to_matrix(q), ref, atol=1e-12)
        back = ta.matrix_to_quaternion_xyzw(ta.quaternion_xyzw_to_matrix(q))
        q_pos = np.where(q[:, 3:] < 0, -q, q)
        np.testing.assert_allclose(back, q_pos, atol=1e-12)

    def test_feature_near_pi_rotations(self):
        # every branch of Shepperd's method: rotations by ~pi about each axis, and the identity
        for q in ([1, 0, 0, 1e-9], [0, 1, 0, 0], [0, 0, 1, 1e-12], [0, 0, 0, 1], [0.5, 0.5, 0.5, -0.5]):
            q = np.asarray(q, float) / np.linalg.norm(q)
            r = ta.quaternion_xyzw_to_matrix(q)
            back = ta.quaternion_xyzw_to_matrix(ta.matrix_to_quaternion_xyzw(r))
            np.testing.assert_allclose(back, r, atol=1e-12)


class TestPoses:
    def test_round_trip(self, tmp_path):
        T = _random_poses(20)
        p = ta.write_poses(tmp_path / ta.pose_name(), T)
        np.testing.assert_allclose(ta.read_poses(p), T, atol=1e-12)
        lines = p.read_text().splitlines()
        assert len(lines) == 20 and all(len(s.split()) == 7 for s in lines)

    def test_round_trip_file_text(self, tmp_path):
        # NED file -> read -> write gives the same numbers (quaternions canonicalised to qw >= 0)
        rng = np.random.default_rng(3)
        q = rng.normal(size=(5, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        q[q[:, 3] < 0] *= -1
        rows = np.concatenate([rng.normal(size=(5, 3)), q], axis=1)
        src = tmp_path / "src.txt"
        src.write_text("".join(" ".join(f"{v:.10f}" for v in r) + "\n" for r in rows))
        out = ta.write_poses(tmp_path / "out.txt", ta.read_poses(src))
        np.testing.assert_allclose(np.loadtxt(out), rows, atol=1e-9)

    def test_feature_ned_forward_is_camera_z(self, tmp_path):
        # a camera flying north (NED x) with identity NED attitude moves along its optical axis (+z)
        src = tmp_path / "pose.txt"
        src.write_text("0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n2 3 0 0 0 0 1\n2 3 4 0 0 0 1\n")
        T = ta.read_poses(src)
        np.testing.assert_allclose(T[:, :3, :3], np.tile(np.eye(3), (4, 1, 1)), atol=1e-15)
        np.testing.assert_allclose(T[1, :3, 3], [0, 0, 2])  # north = forward = +z
        np.testing.assert_allclose(T[2, :3, 3], [3, 0, 2])  # east = right = +x
        np.testing.assert_allclose(T[3, :3, 3], [3, 4, 2])  # down = +y
        rel = np.linalg.inv(T[0]) @ T[1]
        np.testing.assert_allclose(rel[:3, 3], [0, 0, 2])

    def test_feature_matches_tartanair_optical_rotation(self, tmp_path):
        # TartanAir's customizer: R_world(NED)_optical = R(q) @ [[0,0,1],[1,0,0],[0,1,0]]; our world is
        # the NED world re-labelled by the same matrix C, so C @ R_ours == R(q) @ C.
        rng = np.random.default_rng(5)
        q = rng.normal(size=(6, 4))
        rows = np.concatenate([rng.normal(size=(6, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1)
        src = tmp_path / "pose.txt"
        np.savetxt(src, rows)
        C = NED_FROM_CAM.numpy()
        T = ta.read_poses(src)
        R_q = ta.quaternion_xyzw_to_matrix(rows[:, 3:])
        np.testing.assert_allclose(C @ T[:, :3, :3], R_q @ C, atol=1e-12)
        np.testing.assert_allclose(C @ T[:, :3, 3, None], rows[:, :3, None], atol=1e-12)

    def test_feature_yaw_in_ned_is_rotation_about_camera_y(self, tmp_path):
        # yaw (about NED down) by +90 deg: the camera turns right, i.e. rotation about camera +y (down)
        s = np.sqrt(0.5)
        src = tmp_path / "pose.txt"
        src.write_text(f"0 0 0 0 0 {s} {s}\n")
        R = ta.read_poses(src)[0, :3, :3]
        np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # forward becomes right
        np.testing.assert_allclose(R @ [0, 1, 0], [0, 1, 0], atol=1e-12)

    def test_torch_input(self, tmp_path):
        T = torch.from_numpy(_random_poses(3, seed=2))
        out = ta.read_poses(ta.write_poses(tmp_path / "p.txt", T))
        np.testing.assert_allclose(out, T.numpy(), atol=1e-12)

    def test_exception(self, tmp_path):
        p = tmp_path / "p.txt"
        p.write_text("0 0 0 0 0 0 1\n1 2 3\n")
        with pytest.raises(DataFormatError, match=r"p.txt:2: expected 7 values"):
            ta.read_poses(p)
        p.write_text("0 0 0 0 0 0 0\n")
        with pytest.raises(DataFormatError, match="zero quaternion"):
            ta.read_poses(p)
        p.write_text("0 0 nan 0 0 0 1\n")
        with pytest.raises(DataFormatError, match="not finite"):
            ta.read_poses(p)
        p.write_text("0 0 a 0 0 0 1\n")
        with pytest.raises(DataFormatError, match="cannot parse"):
            ta.read_poses(p)
        p.write_text("\n")
        with pytest.raises(DataFormatError, match="empty"):
            ta.read_poses(p)
        with pytest.raises(FileNotFoundError, match="missing.txt"):
            ta.read_poses(tmp_path / "missing.txt")
        T = _random_poses(2)
        with pytest.raises(DataFormatError, match=r"\(N, 4, 4\)"):
            ta.write_poses(tmp_path / "w.txt", T[0])
        bad = T.copy()
        bad[1, :3, :3] *= 2
        with pytest.raises(DataFormatError, match=r"T_world_cam\[1\] rotation"):
            ta.write_poses(tmp_path / "w.txt", bad)
        bad = T.copy()
        bad[0, :3, 0] *= -1  # reflection
        with pytest.raises(DataFormatError, match="det"):
            ta.write_poses(tmp_path / "w.txt", bad)
        bad = T.copy()
        bad[0, 3, 0] = 1.0
        with pytest.raises(DataFormatError, match="bottom rows"):
            ta.write_poses(tmp_path / "w.txt", bad)
        assert not (tmp_path / "w.txt").exists()


class TestTimestamps:
    def test_round_trip(self, tmp_path):
        ts = np.array([0, 50_000, 100_000, 49_599_300_523_000], np.int64)
        out = ta.read_timestamps(ta.write_timestamps(tmp_path / ta.timestamps_name(), ts))
        assert out.dtype == np.int64
        np.testing.assert_array_equal(out, ts)

    def test_exception(self, tmp_path):
        p = tmp_path / "t.txt"
        p.write_text("0\n0.05\n")
        with pytest.raises(DataFormatError, match="integer microseconds"):
            ta.read_timestamps(p)
        p.write_text("0\n10\n10\n")
        with pytest.raises(DataFormatError, match="timestamp 2"):
            ta.read_timestamps(p)
        with pytest.raises(DataFormatError, match="integer"):
            ta.write_timestamps(p, np.array([0.0, 1.0]))
        with pytest.raises(DataFormatError, match="strictly increase"):
            ta.write_timestamps(p, np.array([2, 1]))
        with pytest.raises(DataFormatError, match=r"\(N,\)"):
            ta.write_timestamps(p, np.zeros((2, 2), np.int64))


class TestEventNpz:
    def test_round_trip(self, tmp_path):
        ev = Events.from_numpy(x=[1, 5, 2], y=[0, 3, 4], t=[100, 150, 150], p=[1, -1, 1], height=5, width=6)
        p = ta.write_event_npz(tmp_path / ta.event_npz_name(0, 1), ev)
        data = np.load(p)["event_data"]
        assert data.shape == (3, 4) and data[:, 3].tolist() == [1, 0, 1]  # p stored as 0/1
        out = ta.read_event_npz(p, height=5, width=6)
        for k in ("x", "y", "t", "p"):
            assert getattr(out, k).tolist() == getattr(ev, k).tolist()
        assert out.p.dtype == torch.int8 and out.t.dtype == torch.int64

    def test_feature_unsorted_is_sorted(self, tmp_path):
        data = np.array([[300, 1, 1, 1], [100, 0, 0, 0], [200, 2, 1, 1]], np.int64)
        np.savez(tmp_path / "e.npz", event_data=data)
        ev = ta.read_event_npz(tmp_path / "e.npz", 2, 3)
        assert ev.t.tolist() == [100, 200, 300] and ev.p.tolist() == [-1, 1, 1]

    def test_exception(self, tmp_path):
        np.savez(tmp_path / "a.npz", other=np.zeros(3))
        with pytest.raises(DataFormatError, match="event_data"):
            ta.read_event_npz(tmp_path / "a.npz", 4, 4)
        np.savez(tmp_path / "b.npz", event_data=np.zeros((3, 3), np.int64))
        with pytest.raises(DataFormatError, match=r"\(N, 4\)"):
            ta.read_event_npz(tmp_path / "b.npz", 4, 4)
        np.savez(tmp_path / "c.npz", event_data=np.zeros((3, 4), np.float64))
        with pytest.raises(DataFormatError, match="integers"):
            ta.read_event_npz(tmp_path / "c.npz", 4, 4)
        np.savez(tmp_path / "d.npz", event_data=np.array([[0, 9, 0, 1]]))
        with pytest.raises(DataFormatError, match="d.npz: invalid events"):
            ta.read_event_npz(tmp_path / "d.npz", 4, 4)
        np.savez(tmp_path / "e.npz", event_data=np.array([[0, 1, 0, 2]]))
        with pytest.raises(DataFormatError, match="polarity"):
            ta.read_event_npz(tmp_path / "e.npz", 4, 4)
        (tmp_path / "f.npz").write_bytes(b"junk")
        with pytest.raises(DataFormatError, match="not a readable"):
            ta.read_event_npz(tmp_path / "f.npz", 4, 4)


class TestMeta:
    def test_round_trip(self, tmp_path):
        meta = {"spec": {"name": "s"}, "intrinsics": np.array([320, 320, 319.5, 239.5]), "height": 480,
                "width": 640, "simulator": {"cp": 0.2}, "num_frames": 3, "complete": True}
        out = ta.read_meta(ta.write_meta(tmp_path / "meta.json", meta))
        assert out["format"] == "evo_toolkit-sim" and out["version"] == 1
        assert out["intrinsics"] == [320.0, 320.0, 319.5, 239.5] and out["spec"] == {"name": "s"}

    def test_exception(self, tmp_path):
        p = tmp_path / "meta.json"
        good = {"format": "evo_toolkit-sim", "version": 1, "intrinsics": [1, 1, 0, 0],
                "height": 2, "width": 2}
        for key, value, match in (("format", "x", "'format'"), ("version", 2, "'version'"),
                                  ("height", 0, "'height'"), ("width", 2.0, "'width'"),
                                  ("intrinsics", [1, 2, 3], "'intrinsics'")):
            p.write_text(json.dumps({**good, key: value}))
            with pytest.raises(DataFormatError, match=match):
                ta.read_meta(p)
        p.write_text("{not json")
        with pytest.raises(DataFormatError, match="invalid JSON"):
            ta.read_meta(p)
        with pytest.raises(DataFormatError, match="'height'"):
            ta.write_meta(tmp_path / "new.json", {"intrinsics": [1, 1, 0, 0], "width": 2})
        assert not (tmp_path / "new.json").exists()
