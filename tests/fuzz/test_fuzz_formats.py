"""Fuzz: the dataset codecs (MVSEC, DSEC, VECtor, TartanAir-v2) on mutated copies of valid files.

Every reader gets a valid seed file written by the project's own writer (or the dataset's layout by
hand); hypothesis then edits it (text readers: tokens replaced by NaN/inf/huge/empty values, lines
dropped, repeated, swapped, truncated, huge lines; binary readers: truncation and overwritten bytes).
MVSEC's HDF5 files and TartanAir's event npz are also generated dataset by dataset.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from hypothesis import strategies as st

from evo_toolkit.events import Events
from evo_toolkit.formats import dsec, mvsec, tartanair, vector

from .harness import fuzz_tests, mutate_bytes, mutate_text, run_case

# ------------------------------------------------------------------------------------------- seeds
_MVSEC_CALIB = """cam0:
  T_cam_imu:
  - [0.9998, -0.0110, 0.0149, 0.0006]
  - [0.0111, 0.9999, -0.0054, -0.0046]
  - [-0.0148, 0.0056, 0.9998, -0.0157]
  - [0.0, 0.0, 0.0, 1.0]
  camera_model: pinhole
  distortion_coeffs: [-0.048031442223833355, 0.011330957517194437, -0.055378166304281135,
    0.021500973881459395]
  distortion_model: equidistant
  intrinsics: [226.38018519795807, 226.15002947047415, 173.6470807871759, 133.73271487507847]
  resolution: [346, 260]
  rostopic: /davis/left/image_raw
"""
_CAM_TO_CAM = """intrinsics:
  cam0:
    camera_matrix: [553.46, 553.27, 317.61, 237.34]
    distortion_coeffs: [-0.0957, 0.1967, 0.0003, -0.0005]
    distortion_model: radtan
    resolution: [640, 480]
  camRect0:
    camera_matrix: [569.78, 569.78, 335.04, 221.90]
    resolution: [640, 480]
extrinsics:
  R_rect0:
  - [0.9999, -0.0037, 0.0125]
  - [0.0037, 0.9999, 0.0006]
  - [-0.0125, -0.0005, 0.9999]
"""
_CAMERA_INFO = """image_width: 640
image_height: 480
camera_name: left_event_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [327.32749, 0.0, 304.97749, 0.0, 327.46184, 235.37621, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.031982, 0.041966, -0.000507, -0.001031, 0.0]
"""
_EXTRINSIC = """%YAML:1.0
cam0:
  T_cam_body: !!opencv-matrix
    rows: 4
    cols: 4
    dt: d
    data: [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, -0.02, 0.0, 0.0, 1.0, 0.03, 0.0, 0.0, 0.0, 1.0]
"""
_VECTOR_GT = "".join(f"{1643091527.0 + 0.01 * k:.6f} {0.1 * k} 0.2 0.3 0 0 0 1\n" for k in range(6))
_VECTOR_FRAME_TS = "# exposure start, exposure end\n# seconds\n" + "".join(
    f"{1643091527.0 + 0.033 * k:.6f} {1643091527.01 + 0.033 * k:.6f}\n" for k in range(6)
)
_FLOW_TS = "# from_timestamp_us, to_timestamp_us\n" + "".join(
    f"{49599300523 + 100000 * k}, {49599400523 + 100000 * k}\n" for k in range(5)
)
_IMAGE_TS = "".join(f"{49599300523 + 50000 * k}\n" for k in range(6))
_TA_POSES = "".join(f"{0.1 * k} 0.0 {0.05 * k} 0.0 0.0 0.0 1.0\n" for k in range(6))
_TA_TIMESTAMPS = "".join(f"{100000 * k}\n" for k in range(6))

_H, _W = 6, 8


def _write_seeds(d: Path) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    out: dict[str, Path] = {}

    def text(name: str, s: str) -> None:
        (d / name).write_text(s)
        out[name] = d / name

    text("camchain-imucam-indoor_flying.yaml", _MVSEC_CALIB)
    text("cam_to_cam.yaml", _CAM_TO_CAM)
    text("left_event_camera_intrinsic_results.yaml", _CAMERA_INFO)
    text("camera_mocap_extrinsic_results1.yaml", _EXTRINSIC)
    text("seq1.synced.gt.txt", _VECTOR_GT)
    text("timestamp.txt", _VECTOR_FRAME_TS)
    text("forward_timestamps.txt", _FLOW_TS)
    text("image_timestamps.txt", _IMAGE_TS)
    text("pose_lcam_front.txt", _TA_POSES)
    text("timestamps_lcam_front.txt", _TA_TIMESTAMPS)
    meta = {"format": tartanair.META_FORMAT, "version": tartanair.META_VERSION, "height": _H, "width": _W,
            "intrinsics": [320.0, 320.0, 320.0, 320.0], "complete": True}  # fmt: skip
    text("meta.json", json.dumps(meta, indent=2))
    flow = rng.normal(size=(2, _H, _W)).astype(np.float32)
    out["dsec_flow.png"] = dsec.write_flow_png(d / "dsec_flow.png", flow, np.ones((_H, _W), bool))
    disp = (rng.integers(0, 4000, size=(_H, _W))).astype(np.uint16)
    cv2.imwrite(str(d / "disparity.png"), disp)
    out["disparity.png"] = d / "disparity.png"
    out["rectify_map.h5"] = dsec.write_rectify_map(d / "rectify_map.h5", rng.random((_H, _W, 2)) * 5)
    out["ta_flow.png"] = tartanair.write_flow_png(d / "ta_flow.png", flow)
    out["depth.png"] = tartanair.write_depth_png(d / "depth.png", rng.random((_H, _W)).astype(np.float32) + 1)
    out["image.png"] = tartanair.write_image(
        d / "image.png", rng.integers(0, 255, (_H, _W, 3), dtype=np.uint8)
    )
    np.save(d / "000000_000001_flow.npy", flow.transpose(1, 2, 0))
    out["000000_000001_flow.npy"] = d / "000000_000001_flow.npy"
    t = np.sort(rng.integers(0, 10**5, 20))
    ev = Events.from_numpy(
        rng.integers(0, _W, 20), rng.integers(0, _H, 20), t, rng.choice([-1, 1], 20), _H, _W
    )
    out["000000_000001_event_cam.npz"] = tartanair.write_event_npz(d / "000000_000001_event_cam.npz", ev)
    np.savez(d / "seq_gt_flow_dist.npz", timestamps=1.5e9 + 0.05 * np.arange(3),
             x_flow_dist=rng.normal(size=(3, _H, _W)), y_flow_dist=rng.normal(size=(3, _H, _W)))  # fmt: skip
    out["seq_gt_flow_dist.npz"] = d / "seq_gt_flow_dist.npz"
    with h5py.File(d / "seq_data.hdf5", "w") as f:
        n = 30
        ev4 = np.stack([rng.integers(0, _W, n), rng.integers(0, _H, n), 1.5e9 + np.sort(rng.random(n)) * 0.1,
                        rng.choice([-1.0, 1.0], n)], axis=1)  # fmt: skip
        f.create_dataset("davis/left/events", data=ev4, chunks=(8, 4))
        f.create_dataset("davis/left/image_raw", data=rng.integers(0, 255, (2, _H, _W), dtype=np.uint8))
        f.create_dataset("davis/left/image_raw_ts", data=1.5e9 + np.array([0.0, 0.05]))
    out["seq_data.hdf5"] = d / "seq_data.hdf5"
    with h5py.File(d / "seq_gt.hdf5", "w") as f:
        P = np.tile(np.eye(4), (4, 1, 1))
        P[:, 0, 3] = np.arange(4)
        f.create_dataset("davis/left/pose", data=P)
        f.create_dataset("davis/left/pose_ts", data=1.5e9 + 0.05 * np.arange(4))
        f.create_dataset("davis/left/depth_image_rect", data=rng.random((2, _H, _W)).astype(np.float32))
        f.create_dataset("davis/left/depth_image_rect_ts", data=1.5e9 + 0.05 * np.arange(2))
    out["seq_gt.hdf5"] = d / "seq_gt.hdf5"
    return out


# ------------------------------------------------------------------------------------------ checks
def _finite(*arrays: np.ndarray) -> None:
    for a in arrays:
        assert np.isfinite(np.asarray(a, dtype=np.float64)).all()


def _events_ok(ev: Events) -> None:
    if len(ev):
        assert bool((ev.t[1:] >= ev.t[:-1]).all())
        assert int(ev.x.min()) >= 0 and int(ev.x.max()) < ev.width
        assert int(ev.y.min()) >= 0 and int(ev.y.max()) < ev.height


def _mvsec_events(p: Path) -> None:
    ev = mvsec.read_mvsec_events(p)
    _events_ok(ev)
    r = mvsec.MVSECEventReader(p)
    try:
        if len(r):
            _events_ok(r.window(r.t_start_us, r.t_start_us + 30_000))
    finally:
        r.close()
    ts = mvsec.read_mvsec_image_timestamps(p)
    assert ts.dtype == np.int64
    imgs = mvsec.read_mvsec_images(p)
    assert imgs.dtype == np.uint8


def _mvsec_gt(p: Path) -> None:
    ts, P = mvsec.read_mvsec_poses(p)
    _finite(P)
    assert ts.shape == (P.shape[0],)
    ts, depth = mvsec.read_mvsec_depth(p)
    assert depth.dtype == np.float32


def _mvsec_flow(p: Path) -> None:
    ts, fx, fy = mvsec.read_mvsec_gt_flow(p)
    assert ts.dtype == np.int64 and fx.shape == fy.shape


def _mvsec_calib(p: Path) -> None:
    c = mvsec.read_mvsec_calibration(p)
    assert c["intrinsics"].shape == (4,)


def _cam_to_cam(p: Path) -> None:
    k = dsec.rectified_intrinsics(dsec.read_cam_to_cam(p), where=str(p))
    _finite(k)


def _dsec_flow(p: Path) -> None:
    flow, valid = dsec.read_flow_png(p)
    _finite(flow)


def _flow_ts(p: Path) -> None:
    ft = dsec.read_flow_timestamps(p)
    assert (ft.to_us > ft.from_us).all()


def _image_ts(p: Path) -> None:
    t = dsec.read_image_timestamps(p)
    assert t.dtype == np.int64


def _vector_gt(p: Path) -> None:
    ts, T = vector.read_vector_gt(p)
    _finite(T)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)


def _camera_info(p: Path) -> None:
    info = vector.read_ros_camera_info(p)
    _finite(info["K"], info["dist"])


def _extrinsic(p: Path) -> None:
    _finite(vector.read_vector_extrinsic(p, "cam0", "T_cam_body"))


def _ta_poses(p: Path) -> None:
    _finite(tartanair.read_poses(p))


def _ta_event_npz(p: Path) -> None:
    _events_ok(tartanair.read_event_npz(p, _H, _W))


def _ta_flow_npy(p: Path) -> None:
    flow, valid = tartanair.read_flow_npy(p)
    assert flow.shape[0] == 2 and valid.shape == flow.shape[1:]


READERS: dict[str, tuple[str, str, Callable[[Path], object]]] = {
    # name: (seed file, mutation kind, read + check)
    "mvsec: data hdf5": ("seq_data.hdf5", "bytes", _mvsec_events),
    "mvsec: gt hdf5": ("seq_gt.hdf5", "bytes", _mvsec_gt),
    "mvsec: gt flow npz": ("seq_gt_flow_dist.npz", "bytes", _mvsec_flow),
    "mvsec: calibration yaml": ("camchain-imucam-indoor_flying.yaml", "text", _mvsec_calib),
    "dsec: cam_to_cam yaml": ("cam_to_cam.yaml", "text", _cam_to_cam),
    "dsec: flow png": ("dsec_flow.png", "bytes", _dsec_flow),
    "dsec: disparity png": ("disparity.png", "bytes", dsec.read_disparity_png),
    "dsec: rectify map h5": ("rectify_map.h5", "bytes", lambda p: _finite(dsec.read_rectify_map(p))),
    "dsec: flow timestamps": ("forward_timestamps.txt", "text", _flow_ts),
    "dsec: image timestamps": ("image_timestamps.txt", "text", _image_ts),
    "vector: gt": ("seq1.synced.gt.txt", "text", _vector_gt),
    "vector: frame timestamps": ("timestamp.txt", "text", vector.read_vector_frame_timestamps),
    "vector: camera info yaml": ("left_event_camera_intrinsic_results.yaml", "text", _camera_info),
    "vector: extrinsic yaml": ("camera_mocap_extrinsic_results1.yaml", "text", _extrinsic),
    "tartanair: poses": ("pose_lcam_front.txt", "text", _ta_poses),
    "tartanair: timestamps": ("timestamps_lcam_front.txt", "text", tartanair.read_timestamps),
    "tartanair: meta json": ("meta.json", "text", tartanair.read_meta),
    "tartanair: event npz": ("000000_000001_event_cam.npz", "bytes", _ta_event_npz),
    "tartanair: flow png": ("ta_flow.png", "bytes", tartanair.read_flow_png),
    "tartanair: depth png": ("depth.png", "bytes", tartanair.read_depth_png),
    "tartanair: image": ("image.png", "bytes", tartanair.read_image),
    "tartanair: flow npy": ("000000_000001_flow.npy", "bytes", _ta_flow_npy),
}


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, Path]:
    return _write_seeds(tmp_path_factory.mktemp("format_seeds"))


def _mutated_body(seeds, tmp_path_factory, reader, data) -> None:
    seed_name, kind, read = READERS[reader]
    d = tmp_path_factory.getbasetemp() / "fuzz_formats"
    d.mkdir(exist_ok=True)
    f = d / seed_name
    seed = seeds[seed_name].read_bytes()
    if kind == "text":
        f.write_bytes(data.draw(mutate_text(seed.decode())).encode("utf-8", "surrogatepass"))
    else:
        f.write_bytes(data.draw(mutate_bytes(seed)))
    run_case(reader, lambda: read(f), f)


_fast, _slow = fuzz_tests(60, 600, data=st.data())(_mutated_body)
test_format_readers = pytest.mark.parametrize("reader", sorted(READERS))(_fast)
test_format_readers_slow = pytest.mark.parametrize("reader", sorted(READERS))(_slow)


def test_seeds_read(seeds) -> None:
    """The unmutated seeds are valid files (else the fuzzer would only test error paths)."""
    for seed_name, _, read in READERS.values():
        read(seeds[seed_name])  # raises if the seed is not a valid file


# --------------------------------------------------------------------- generated MVSEC / TartanAir
_VALUES = st.one_of(
    st.integers(-3, 12).map(float),
    st.sampled_from([np.nan, np.inf, -np.inf, 0.5, 1e300, -1e300, 2.0**63, 1.5e9]),
)


@st.composite
def _mvsec_layout(draw) -> dict:
    n = draw(st.integers(0, 12))
    dtype = draw(st.sampled_from(["float64", "float64", "float32", "int64", "uint8"]))
    cols = draw(st.sampled_from([4, 4, 4, 3, 5]))
    rows = []
    t = 1.5e9
    for _ in range(n):
        t += draw(st.sampled_from([0.001, 0.002, 0.0, -0.001, 1e10]))
        x = draw(st.integers(-1, _W).map(float) | _VALUES)
        y = draw(st.integers(-1, _H).map(float) | _VALUES)
        row = [x, y, t, draw(st.sampled_from([1.0, -1.0, 1.0, -1.0, 0.0, 2.0, np.nan]))]
        rows.append((row + [0.0])[:cols])
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.asarray(rows, dtype=np.float64).reshape(n, cols).astype(dtype)
    return {"events": a, "image": draw(st.sampled_from(["ok", "none", "2d"])),
            "ts": draw(st.sampled_from(["ok", "none", "decreasing", "nan", "2d"]))}  # fmt: skip


def _mvsec_layout_body(tmp_path_factory, spec) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_mvsec"
    d.mkdir(exist_ok=True)
    f = d / "gen_data.hdf5"
    with h5py.File(f, "w") as h:
        h.create_dataset("davis/left/events", data=spec["events"])
        if spec["image"] == "ok":
            h.create_dataset("davis/left/image_raw", data=np.zeros((2, _H, _W), np.uint8))
        elif spec["image"] == "2d":
            h.create_dataset("davis/left/image_raw", data=np.zeros((_H, _W), np.uint8))
        ts = {"ok": [1.5e9, 1.5e9 + 0.05], "decreasing": [1.5e9, 1.4e9], "nan": [np.nan, 1.5e9],
              "2d": [[1.5e9]], "none": None}[spec["ts"]]  # fmt: skip
        if ts is not None:
            h.create_dataset("davis/left/image_raw_ts", data=np.asarray(ts))

    def read() -> None:
        ev = mvsec.read_mvsec_events(f)
        _events_ok(ev)
        a = spec["events"]
        assert len(ev) <= a.shape[0]
        mvsec.read_mvsec_image_timestamps(f)

    run_case("mvsec: generated events layout", read, f)


test_mvsec_layouts, test_mvsec_layouts_slow = fuzz_tests(150, 1500, spec=_mvsec_layout())(_mvsec_layout_body)


@st.composite
def _npz_layout(draw) -> dict:
    n = draw(st.integers(0, 10))
    dtype = draw(st.sampled_from(["int64", "int64", "int32", "uint64", "float64", "int8"]))
    cols = draw(st.sampled_from([4, 4, 4, 3]))
    el = st.integers(-3, 10) | st.sampled_from([2**40, -(2**40), 2**62, 2**63 - 1])
    a = np.asarray(draw(st.lists(st.lists(el, min_size=cols, max_size=cols), min_size=n, max_size=n)),
                   dtype=object).reshape(n, cols)  # fmt: skip
    with np.errstate(invalid="ignore", over="ignore"):
        try:
            arr = a.astype(np.float64).astype(dtype)
        except (OverflowError, ValueError):
            arr = np.zeros((n, cols), dtype)
    return {"key": draw(st.sampled_from(["event_data", "event_data", "events"])), "a": arr}


def _npz_layout_body(tmp_path_factory, spec) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_ta_npz"
    d.mkdir(exist_ok=True)
    f = d / "000000_000001_event_cam.npz"
    np.savez(f, **{spec["key"]: spec["a"]})
    out = run_case("tartanair: generated event npz", lambda: tartanair.read_event_npz(f, _H, _W), f)
    if out is not None:
        _events_ok(out)
        a = spec["a"].astype(np.int64)
        assert sorted(out.t.tolist()) == sorted(a[:, 0].tolist())


test_ta_npz_layouts, test_ta_npz_layouts_slow = fuzz_tests(100, 1000, spec=_npz_layout())(_npz_layout_body)
