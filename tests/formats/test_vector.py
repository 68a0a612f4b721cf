from __future__ import annotations

import numpy as np
import pytest

from data.fixtures import smooth_pose, write_vector_sequence
from evo_toolkit.events.h5 import EventReader
from evo_toolkit.formats import vector
from evo_toolkit.utils.errors import DataFormatError


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_vector_sequence(tmp_path_factory.mktemp("vector"), "corner_slow", num_frames=10)


def test_paths(seq):
    p = vector.vector_paths(seq.root, "corner_slow")
    for k in ("events", "frame_timestamps", "gt", "intrinsics", "mocap_extrinsic", "joint_extrinsic"):
        assert p[k] == seq.paths[k] and p[k].is_file()


def test_gt_and_frames(seq):
    ts, T = vector.read_vector_gt(seq.paths["gt"])
    np.testing.assert_array_equal(ts, seq["gt_ts"])
    np.testing.assert_allclose(T, seq["T_world_body"], atol=1e-9)
    np.testing.assert_array_equal(vector.read_vector_frame_timestamps(seq.paths["frame_timestamps"]),
                                  seq["frame_ts"])


def test_calibration_and_event_poses(seq):
    cam = vector.read_ros_camera_info(seq.paths["intrinsics"])
    np.testing.assert_allclose(cam["K"], seq["K"])
    np.testing.assert_allclose(cam["dist"], seq["dist"])
    assert (cam["height"], cam["width"]) == (24, 32) and cam["distortion_model"] == "plumb_bob"
    Tcb = vector.read_vector_extrinsic(seq.paths["mocap_extrinsic"], "cam0", "T_cam_body")
    Tcc = vector.read_vector_extrinsic(seq.paths["joint_extrinsic"], "cam2", "T_cam0_cam2")
    np.testing.assert_allclose(Tcb, seq["T_cam0_body"])
    T = vector.event_camera_poses(seq["T_world_body"][:3], Tcb, Tcc)
    np.testing.assert_allclose(T, seq["T_world_body"][:3] @ np.linalg.inv(Tcb) @ Tcc, atol=1e-12)
    # a body translation along world x moves the event camera along world x by the same amount
    Tb = np.stack([smooth_pose(0.0), smooth_pose(0.0)])
    Tb[1, 0, 3] += 1.0
    Te = vector.event_camera_poses(Tb, Tcb, Tcc)
    np.testing.assert_allclose(Te[1, :3, 3] - Te[0, :3, 3], [1.0, 0, 0], atol=1e-12)


def test_events_dsec_layout_both_groupings(seq, tmp_path):
    ev = seq["events"]
    r = EventReader(seq.paths["events"], sensor_size=(24, 32))
    t0, t1 = int(seq["frame_ts"][2]), int(seq["frame_ts"][4])
    got = r.window(t0, t1)
    keep = (ev["t"] >= t0) & (ev["t"] < t1)
    np.testing.assert_array_equal(got.t.numpy(), ev["t"][keep])
    w2 = write_vector_sequence(tmp_path, "corner_slow", num_frames=5, root_level_events=True)
    r2 = EventReader(w2.paths["events"], sensor_size=(24, 32))
    assert len(r2) == len(w2["events"]["t"])


def test_undistort_map(seq):
    m, K_new = vector.undistort_rectify_map(seq["K"], seq["dist"], (24, 32))
    assert m.shape == (24, 32, 2) and m.dtype == np.float32 and K_new.shape == (3, 3)
    # re-distorting the undistorted points gives back the raw pixels
    import cv2
    pts = m.reshape(-1, 2).astype(np.float64)
    norm = (pts - K_new[:2, 2]) / np.diag(K_new)[:2]
    obj = np.concatenate([norm, np.ones((norm.shape[0], 1))], axis=1)
    back, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), seq["K"], seq["dist"])
    ys, xs = np.mgrid[0:24, 0:32]
    np.testing.assert_allclose(back.reshape(24, 32, 2), np.stack([xs, ys], -1), atol=1e-3)


def test_exception(tmp_path):
    (tmp_path / "gt.txt").write_text("# h\n# h\n1.0 0 0 0 0 0 0\n")
    with pytest.raises(DataFormatError, match="gt.txt:3: expected 8 values"):
        vector.read_vector_gt(tmp_path / "gt.txt")
    (tmp_path / "ts.txt").write_text("# a\n# b\n")
    with pytest.raises(DataFormatError, match="no two timestamps"):
        vector.read_vector_frame_timestamps(tmp_path / "ts.txt")
    (tmp_path / "c.yaml").write_text("image_width: 3\n")
    with pytest.raises(DataFormatError, match="camera_matrix"):
        vector.read_ros_camera_info(tmp_path / "c.yaml")
    (tmp_path / "e.yaml").write_text("cam0: {T_cam_body: [1, 2, 3]}\n")
    with pytest.raises(DataFormatError, match="4x4"):
        vector.read_vector_extrinsic(tmp_path / "e.yaml", "cam0", "T_cam_body")
    with pytest.raises(DataFormatError, match="missing 'cam2.T_cam0_cam2'"):
        vector.read_vector_extrinsic(tmp_path / "e.yaml", "cam2", "T_cam0_cam2")
