"""Writers of tiny datasets in the published on-disk formats (DSEC, MVSEC, VECtor), for tests.

Each writer produces real-format files (exact dataset names and dtypes, Blosc/ZSTD for DSEC
events, 16-bit RGB PNGs, CSVs with ``#`` headers, YAML calibration) **without** going through the
evo_toolkit codecs where the format is simple enough to write by hand, so the readers are tested
against an independent writer. Each returns a :class:`Written` record of what it wrote (the exact
events, flows, poses, paths), so tests can check decoded values exactly.

Import from tests as ``from data.fixtures import write_dsec_sequence`` (``tests/`` is on ``sys.path``
under pytest's default import mode).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import h5py
import hdf5plugin
import numpy as np
import yaml

DSEC_T_OFFSET_US = 49_599_300_523  # > 2**32: catches uint32 + offset overflow (NumPy >= 2)


@dataclass
class Written:
    """What a fixture writer wrote: ``paths`` by role, plus the exact data (numpy arrays)."""

    root: Path
    name: str
    paths: dict[str, Path] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        return self.data[key]


# ============================================================================================ helpers
def _random_events(rng: np.random.Generator, n: int, t0_us: int, t1_us: int, height: int, width: int
                   ) -> dict[str, np.ndarray]:
    """Sorted random events with integer pixels, polarity in {-1, +1}, t in [t0_us, t1_us)."""
    t = np.sort(rng.integers(t0_us, t1_us, size=n)).astype(np.int64)
    return {"x": rng.integers(0, width, n).astype(np.int64), "y": rng.integers(0, height, n).astype(np.int64),
            "t": t, "p": rng.choice(np.array([-1, 1]), n).astype(np.int64)}


def write_dsec_events_h5(path: Path, ev: dict[str, np.ndarray], t_offset_us: int,
                         compression: Literal["blosc-zstd"] | None = "blosc-zstd",
                         root_level: bool = False) -> None:
    """Write DSEC's events.h5 by hand: ``events/{p,t,x,y}`` (u1, u4, u2, u2), ``ms_to_idx`` u8, ``t_offset``.

    ``root_level=True`` puts x/y/t/p at the file root instead of under ``events/`` (a layout DEVO's
    VECtor slicer also accepts). No ``height``/``width`` attributes: DSEC files have none.
    """
    t_rel = ev["t"] - t_offset_us
    if t_rel.size and (t_rel.min() < 0 or t_rel.max() > 2**32 - 1):
        raise ValueError("events do not fit uint32 relative to t_offset")
    kw = {"compression": hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)} \
        if compression else {}
    n_ms = int(t_rel[-1]) // 1000 + 1 if t_rel.size else 1
    ms_to_idx = np.searchsorted(t_rel, np.arange(n_ms, dtype=np.int64) * 1000, side="left").astype(np.uint64)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        g = f if root_level else f.create_group("events")
        chunk = {"chunks": (max(1, min(4096, t_rel.size)),)} if t_rel.size else {}
        g.create_dataset("p", data=(ev["p"] > 0).astype(np.uint8), **chunk, **kw)
        g.create_dataset("t", data=t_rel.astype(np.uint32), **chunk, **kw)
        g.create_dataset("x", data=ev["x"].astype(np.uint16), **chunk, **kw)
        g.create_dataset("y", data=ev["y"].astype(np.uint16), **chunk, **kw)
        f.create_dataset("ms_to_idx", data=ms_to_idx, **kw)
        f.create_dataset("t_offset", data=np.int64(t_offset_us))


def write_png16_rgb(path: Path, img_rgb: np.ndarray) -> None:
    """A 16-bit RGB PNG as imageio/FreeImage would write it (cv2 takes BGR, hence the flip)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(img_rgb[..., ::-1])):
        raise OSError(f"cv2 could not write {path}")


# ============================================================================================ DSEC
def dsec_rectify_map(height: int, width: int) -> np.ndarray:
    """A smooth, non-trivial rectify map ``(H, W, 2)`` float32 (some pixels map slightly outside)."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    xr = 1.02 * xx - 0.6 + 0.3 * np.sin(yy / 7.0)
    yr = 0.98 * yy + 0.4 + 0.2 * np.cos(xx / 5.0)
    return np.stack([xr, yr], axis=-1).astype(np.float32)


def write_dsec_sequence(
    root: Path | str,
    name: str = "zurich_city_01_a",
    split: Literal["train", "test"] = "train",
    height: int = 24,
    width: int = 32,
    num_flows: int = 3,
    events_per_ms: int = 2,
    t_offset_us: int = DSEC_T_OFFSET_US,
    layout: Literal["dsec", "eraft"] = "dsec",
    with_calibration: bool = True,
    compression: Literal["blosc-zstd"] | None = "blosc-zstd",
    seed: int = 0,
) -> Written:
    """Write one DSEC(-Flow) sequence under ``<root>/<split>/<name>/``.

    Events cover ``[t_offset, t_offset + (num_flows + 1.5) * 100 ms)``; flow row k spans
    ``[t_offset + (k + 1) * 100 ms, + 100 ms)`` (image indices ``2 (k + 1)`` at 20 Hz name the PNGs and
    are the test ``file_index``). Train: ``flow/forward/XXXXXX.png`` (values on the 1/128 grid, about
    a quarter invalid) and ``flow/forward_timestamps.txt``. Test: ``test_forward_flow_timestamps.csv``
    and ``image_timestamps.txt`` (E-RAFT's test layout).

    Returns:
        :class:`Written` with data ``events`` (dict x, y, t (absolute µs), p (±1)), ``rectify_map``,
        ``from_us``, ``to_us``, ``file_index``, ``flow`` (K, 2, H, W), ``valid`` (K, H, W),
        ``cam_to_cam``, ``image_timestamps``.
    """
    rng = np.random.default_rng(seed)
    d = Path(root) / split / name
    ev_dir = d / "events" / "left" if layout == "dsec" else d / "events_left"
    dur_us = int((num_flows + 1.5) * 100_000)
    ev = _random_events(rng, events_per_ms * dur_us // 1000, t_offset_us, t_offset_us + dur_us, height, width)
    out = Written(Path(root), name)
    out.paths["events"] = ev_dir / "events.h5"
    write_dsec_events_h5(out.paths["events"], ev, t_offset_us, compression)
    rmap = dsec_rectify_map(height, width)
    out.paths["rectify_map"] = ev_dir / "rectify_map.h5"
    with h5py.File(out.paths["rectify_map"], "w") as f:
        f.create_dataset("rectify_map", data=rmap)
    from_us = t_offset_us + 100_000 * np.arange(1, num_flows + 1, dtype=np.int64)
    to_us = from_us + 100_000
    file_index = 2 * np.arange(1, num_flows + 1, dtype=np.int64)
    image_ts = t_offset_us + 50_000 * np.arange(0, 2 * num_flows + 3, dtype=np.int64)
    out.data.update(events=ev, rectify_map=rmap, from_us=from_us, to_us=to_us, file_index=file_index,
                    image_timestamps=image_ts)
    if split == "train":
        flows, valids = [], []
        for k in range(num_flows):
            code = rng.integers(2**15 - 40 * 128, 2**15 + 40 * 128, size=(height, width, 2)).astype(np.uint16)
            valid = rng.random((height, width)) > 0.25
            img = np.zeros((height, width, 3), np.uint16)
            img[..., :2] = np.where(valid[..., None], code, 0)
            img[..., 2] = valid
            p = d / "flow" / "forward" / f"{int(file_index[k]):06d}.png"
            write_png16_rgb(p, img)
            flow = (code.astype(np.float64) - 2**15) / 128.0
            flows.append(np.where(valid[None], flow.transpose(2, 0, 1), 0.0).astype(np.float32))
            valids.append(valid)
        out.data.update(flow=np.stack(flows), valid=np.stack(valids))
        out.paths["flow_dir"] = d / "flow" / "forward"
        out.paths["flow_timestamps"] = d / "flow" / "forward_timestamps.txt"
        out.paths["flow_timestamps"].write_text(
            "# from_timestamp_us, to_timestamp_us\n" + "".join(f"{a}, {b}\n" for a, b in zip(from_us, to_us)))
        (d / "images").mkdir(parents=True, exist_ok=True)
        (d / "images" / "timestamps.txt").write_text("".join(f"{t}\n" for t in image_ts))
    else:
        out.paths["flow_timestamps"] = d / "test_forward_flow_timestamps.csv"
        out.paths["flow_timestamps"].write_text(
            "# from_timestamp_us, to_timestamp_us, file_index\n"
            + "".join(f"{a}, {b}, {c}\n" for a, b, c in zip(from_us, to_us, file_index)))
        (d / "image_timestamps.txt").write_text("".join(f"{t}\n" for t in image_ts))
    if with_calibration:
        calib = {
            "intrinsics": {
                "cam0": {"camera_matrix": [30.1, 30.2, width / 2 - 0.4, height / 2 + 0.3],
                         "distortion_coeffs": [-0.08, 0.11, 0.001, -0.0005],
                         "distortion_model": "radtan", "resolution": [width, height]},
                **{f"camRect{i}": {"camera_matrix": [29.5 + i, 29.5 + i, width / 2 + 0.1 * i,
                                                     height / 2 - 0.2],
                                   "resolution": [width, height]} for i in range(4)},
            },
            "extrinsics": {"R_rect0": np.eye(3).tolist(), "T_10": np.eye(4).tolist()},
            "disparity_to_depth": {"cams_03": np.eye(4).tolist(), "cams_12": np.eye(4).tolist()},
        }
        out.paths["cam_to_cam"] = d / "calibration" / "cam_to_cam.yaml"
        out.paths["cam_to_cam"].parent.mkdir(parents=True, exist_ok=True)
        out.paths["cam_to_cam"].write_text(yaml.safe_dump(calib, default_flow_style=None, sort_keys=False))
        out.data["cam_to_cam"] = calib
    out.paths["sequence"] = d
    return out


def expected_dsec_window(written: Written, t0_us: int, t1_us: int,
                         rectify: bool = True) -> dict[str, np.ndarray]:
    """The events a correct reader returns for ``[t0_us, t1_us)``, computed straight from what was written."""
    ev = written["events"]
    keep = (ev["t"] >= t0_us) & (ev["t"] < t1_us)
    out = {k: v[keep] for k, v in ev.items()}
    if rectify:
        xy = written["rectify_map"][out["y"], out["x"]]
        out["x"], out["y"] = xy[:, 0], xy[:, 1]
    return out


# ============================================================================================ MVSEC
MVSEC_T_BASE_US = 1_504_645_177_000_000  # ROS time of the fixture recording start (2017-09-05)


def _rot_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def smooth_pose(t_rel_s: float, v: tuple[float, float, float] = (0.4, -0.1, 0.25),
                axis: tuple[float, float, float] = (0.2, 1.0, 0.3), omega: float = 0.5) -> np.ndarray:
    """``T_world_cam`` at ``t_rel_s``: constant velocity and constant angular velocity about a fixed
    axis (so linear/slerp interpolation between samples is exact)."""
    T = np.eye(4)
    T[:3, :3] = _rot_axis_angle(np.asarray(axis), omega * t_rel_s)
    T[:3, 3] = np.asarray(v) * t_rel_s + np.array([1.0, 2.0, 0.5])
    return T


def write_mvsec_sequence(
    root: Path | str,
    name: str = "indoor_flying1",
    num_images: int = 40,
    height: int = 26,
    width: int = 34,
    image_rate_hz: float = 32.0,
    gt_rate_hz: float = 20.0,
    events_per_ms: int = 2,
    with_gt: bool = True,
    with_flow: bool = True,
    with_calibration: bool = True,
    seed: int = 0,
) -> Written:
    """Write an MVSEC sequence under ``<root>/<scene>/`` (``scene = name`` without the digits).

    ``<name>_data.hdf5`` (``davis/left/{events, image_raw, image_raw_ts, image_raw_event_inds}``),
    ``<name>_gt.hdf5`` (``davis/left/{pose, pose_ts, odometry, odometry_ts, depth_image_rect(_ts),
    depth_image_raw(_ts)}``), ``<name>_gt_flow_dist.npz`` (EV-FlowNet keys) and
    ``<scene>_calib/camchain-imucam-<scene>.yaml``. Timestamps: ROS seconds (float64) made from
    integer µs, so ``rint(t * 1e6)`` recovers them exactly. GT flow frame ``k`` is constant
    ``(0.5 + 0.1 k, -0.3 + 0.05 k)`` px except a 3x3 top-left block of zeros (no GT); poses follow
    :func:`smooth_pose` of the time since the recording start.

    Returns:
        :class:`Written` with data ``events`` (x, y, t µs, p), ``image_ts``, ``gt_ts`` (µs),
        ``flow_x``/``flow_y`` (D, H, W), ``poses`` (P, 4, 4), ``t_base_us``, ``intrinsics``.
    """
    rng = np.random.default_rng(seed)
    scene = name.rstrip("0123456789")
    d = Path(root) / scene
    d.mkdir(parents=True, exist_ok=True)
    t_base = MVSEC_T_BASE_US
    image_ts = t_base + 20_000 + np.rint(np.arange(num_images) * 1e6 / image_rate_hz).astype(np.int64)
    t_end = int(image_ts[-1]) + 80_000
    ev = _random_events(rng, events_per_ms * (t_end - t_base) // 1000, t_base, t_end, height, width)
    gt_ts = t_base + np.rint(np.arange(0, (t_end - t_base) / 1e6 * gt_rate_hz + 1) * 1e6 / gt_rate_hz
                             ).astype(np.int64)
    out = Written(Path(root), name)
    out.paths["data"] = d / f"{name}_data.hdf5"
    events_arr = np.stack([ev["x"], ev["y"], ev["t"] / 1e6, ev["p"]], axis=1).astype(np.float64)
    images = rng.integers(0, 256, size=(num_images, height, width), dtype=np.uint8)
    with h5py.File(out.paths["data"], "w") as f:
        g = f.create_group("davis/left")
        g.create_dataset("events", data=events_arr, chunks=(min(4096, len(events_arr)), 4))
        g.create_dataset("image_raw", data=images, compression="lzf", chunks=(1, height, width))
        g.create_dataset("image_raw_ts", data=image_ts / 1e6)
        g.create_dataset("image_raw_event_inds", data=np.searchsorted(events_arr[:, 2], image_ts / 1e6) - 1)
        g.create_dataset("imu", data=np.zeros((3, 6)))
        g.create_dataset("imu_ts", data=image_ts[:3] / 1e6)
    out.data.update(events=ev, image_ts=image_ts, images=images, gt_ts=gt_ts, t_base_us=t_base)
    if with_gt:
        poses = np.stack([smooth_pose((t - t_base) / 1e6) for t in gt_ts])
        odom = poses.copy()
        odom[:, :3, 3] += 0.01  # LOAM differs slightly from Cartographer
        depth = rng.uniform(0.5, 5.0, size=(gt_ts.size, height, width)).astype(np.float32)
        depth[:, :2, :] = np.nan
        out.paths["gt"] = d / f"{name}_gt.hdf5"
        with h5py.File(out.paths["gt"], "w") as f:
            g = f.create_group("davis/left")
            g.create_dataset("pose", data=poses)
            g.create_dataset("pose_ts", data=gt_ts / 1e6)
            g.create_dataset("odometry", data=odom)
            g.create_dataset("odometry_ts", data=gt_ts / 1e6)
            for kind in ("rect", "raw"):
                g.create_dataset(f"depth_image_{kind}", data=depth)
                g.create_dataset(f"depth_image_{kind}_ts", data=gt_ts / 1e6)
        out.data.update(poses=poses, odometry=odom, depth=depth)
    if with_flow:
        k = np.arange(gt_ts.size, dtype=np.float64)[:, None, None]
        fx = np.broadcast_to(0.5 + 0.1 * k, (gt_ts.size, height, width)).copy()
        fy = np.broadcast_to(-0.3 + 0.05 * k, (gt_ts.size, height, width)).copy()
        fx[:, :3, :3] = 0.0
        fy[:, :3, :3] = 0.0
        out.paths["flow"] = d / f"{name}_gt_flow_dist.npz"
        np.savez(out.paths["flow"], timestamps=gt_ts / 1e6, x_flow_dist=fx, y_flow_dist=fy)
        out.data.update(flow_x=fx, flow_y=fy)
    intr = [226.38018519795807, 226.15002947047415, 173.6470807871759, 133.73271487507847]
    out.data["intrinsics"] = np.asarray(intr, np.float32)
    if with_calibration:
        calib = {"cam0": {"camera_model": "pinhole", "intrinsics": intr,
                          "distortion_model": "equidistant",
                          "distortion_coeffs": [-0.048031442223833355, 0.011330957517194437,
                                                -0.055378166304281135, 0.021500973881459395],
                          "resolution": [width, height], "rostopic": "/davis/left/image_raw"}}
        out.paths["calib"] = d / f"{scene}_calib" / f"camchain-imucam-{scene}.yaml"
        out.paths["calib"].parent.mkdir(parents=True, exist_ok=True)
        out.paths["calib"].write_text(yaml.safe_dump(calib, default_flow_style=None, sort_keys=False))
    return out


# ============================================================================================ VECtor
VECTOR_T_BASE_US = 1_643_091_524_000_000


def vector_extrinsics() -> tuple[np.ndarray, np.ndarray]:
    """``(T_cam0_body, T_cam0_cam2)`` used by :func:`write_vector_sequence`."""
    T_cam0_body = np.eye(4)
    T_cam0_body[:3, :3] = _rot_axis_angle(np.array([1.0, 0.2, -0.4]), 0.7)
    T_cam0_body[:3, 3] = [0.05, -0.02, 0.11]
    T_cam0_cam2 = np.eye(4)
    T_cam0_cam2[:3, :3] = _rot_axis_angle(np.array([0.0, 1.0, 0.1]), 0.03)
    T_cam0_cam2[:3, 3] = [-0.06, 0.001, 0.002]
    return T_cam0_body, T_cam0_cam2


def write_vector_sequence(
    root: Path | str,
    name: str = "corner_slow",
    num_frames: int = 20,
    height: int = 24,
    width: int = 32,
    frame_rate_hz: float = 30.0,
    gt_rate_hz: float = 120.0,
    events_per_ms: int = 2,
    root_level_events: bool = False,
    seed: int = 0,
) -> Written:
    """Write a VECtor sequence as DEVO reads it, plus ``<root>/0_calib/`` (see ``formats/vector.py``).

    Events: DSEC-style h5 (Blosc) with a large ``t_offset``; frames: ``timestamp.txt`` with 2 header
    lines and (start, end = start + 10 ms) seconds; GT: 2 header lines, ``t px py pz qx qy qz qw``
    (xyzw) of ``T_world_body = smooth_pose(t - t_base)``.

    Returns:
        :class:`Written` with data ``events`` (absolute µs), ``frame_ts`` (µs, column means),
        ``gt_ts``, ``T_world_body``, ``T_cam0_body``, ``T_cam0_cam2``, ``K``, ``dist``, ``t_base_us``.
    """
    from evo_toolkit.formats.tartanair import matrix_to_quaternion_xyzw

    rng = np.random.default_rng(seed)
    r = Path(root)
    d = r / name
    t_base = VECTOR_T_BASE_US
    starts = t_base + 30_000 + np.rint(np.arange(num_frames) * 1e6 / frame_rate_hz).astype(np.int64)
    frame_ts = starts + 5_000
    t_end = int(frame_ts[-1]) + 50_000
    ev = _random_events(rng, events_per_ms * (t_end - t_base) // 1000, t_base, t_end, height, width)
    out = Written(r, name)
    out.paths["events"] = d / f"{name}1.synced.left_event.hdf5"
    write_dsec_events_h5(out.paths["events"], ev, t_base - 1000, root_level=root_level_events)
    cam_dir = d / f"{name}1.synced.left_camera"
    cam_dir.mkdir(parents=True, exist_ok=True)
    out.paths["frame_timestamps"] = cam_dir / "timestamp.txt"
    out.paths["frame_timestamps"].write_text(
        "# timestamps of the left camera\n# exposure_start[s] exposure_end[s]\n"
        + "".join(f"{s / 1e6:.6f} {(s + 10_000) / 1e6:.6f}\n" for s in starts))
    n_gt = int(np.ceil((t_end - t_base) / 1e6 * gt_rate_hz))
    gt_ts = t_base + np.rint(np.arange(n_gt) * 1e6 / gt_rate_hz).astype(np.int64)
    T_wb = np.stack([smooth_pose((t - t_base) / 1e6) for t in gt_ts])
    q = matrix_to_quaternion_xyzw(T_wb[:, :3, :3])
    out.paths["gt"] = d / f"{name}1.synced.gt.txt"
    out.paths["gt"].write_text(
        "# VECtor ground truth\n# timestamp[s] px py pz qx qy qz qw\n"
        + "".join(f"{t / 1e6:.6f} " + " ".join(f"{v:.12f}" for v in (*T[:3, 3], *qq)) + "\n"
                  for t, T, qq in zip(gt_ts, T_wb, q)))
    calib = r / "0_calib"
    calib.mkdir(parents=True, exist_ok=True)
    K = np.array([[25.0, 0, width / 2 - 0.5], [0, 25.5, height / 2 + 0.25], [0, 0, 1]])
    dist = np.array([-0.12, 0.05, 0.0008, -0.0004, 0.0])
    out.paths["intrinsics"] = calib / "left_event_camera_intrinsic_results.yaml"
    out.paths["intrinsics"].write_text(yaml.safe_dump({
        "image_width": width, "image_height": height, "camera_name": "left_event_camera",
        "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
        "distortion_model": "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": dist.tolist()},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
        "projection_matrix": {"rows": 3, "cols": 4,
                              "data": np.hstack([K, np.zeros((3, 1))]).ravel().tolist()},
    }, default_flow_style=None, sort_keys=False))
    T_cam0_body, T_cam0_cam2 = vector_extrinsics()
    out.paths["mocap_extrinsic"] = calib / "camera_mocap_extrinsic_results1.yaml"
    out.paths["mocap_extrinsic"].write_text(yaml.safe_dump({"cam0": {"T_cam_body": T_cam0_body.tolist()}},
                                                           default_flow_style=None))
    out.paths["joint_extrinsic"] = calib / "small_scale_joint_camera_extrinsic_results.yaml"
    out.paths["joint_extrinsic"].write_text(yaml.safe_dump(
        {"cam2": {"T_cam0_cam2": T_cam0_cam2.tolist()},
         "cam3": {"T_cam0_cam3": np.eye(4).tolist()}}, default_flow_style=None))
    out.data.update(events=ev, frame_ts=frame_ts, gt_ts=gt_ts, T_world_body=T_wb, T_cam0_body=T_cam0_body,
                    T_cam0_cam2=T_cam0_cam2, K=K, dist=dist, t_base_us=t_base)
    return out
