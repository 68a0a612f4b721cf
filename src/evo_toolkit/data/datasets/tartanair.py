"""TartanAir-v2 trajectory folders (and our simulated, TartanAir-v2-style folders) as a flow/pose dataset.

Two folder layouts are found under ``root`` (``docs/formats.md`` §5 and §6; the contract in
``simulation/writer.py``):

* real TartanAir-v2: ``<root>/<Env>/Data_<easy|hard>/P<NNN>/`` with ``image_<cam>/``, ``depth_<cam>/``,
  ``flow_lcam_front/``, ``pose_<cam>.txt`` and events;
* simulated: ``<root>/<sequence>/`` with the same files plus ``timestamps_<cam>.txt``,
  ``events_<cam>/events.h5`` and ``meta.json`` (which gives the size and intrinsics).

A folder is a sequence when it holds ``meta.json``, ``pose_<cam>.txt`` or ``timestamps_<cam>.txt``
(searched up to three levels deep; hidden folders such as ``.partial`` are skipped); ``root`` itself may
be a sequence. Sequence names are the folder paths relative to ``root`` (``"Env/Data_easy/P000"``).

**Samples** (the team's sample dict): sample ``(sequence, i)`` is the ground-truth frame pair
``(i, i + 1)``: ``t0 = ts[i]``, ``t1 = ts[i + 1]``, ``dt = t1 - t0``. ``voxel_t1`` holds the events of the
flow window ``[t0, t1)``, ``voxel_t0`` those of the window before it, ``[t0 - dt, t0)`` (E-RAFT's DSEC
convention). Pairs whose previous window would start before the first frame (for uniform frame rates:
pair 0) are **skipped**, so every sample has a real previous window instead of a zero or a duplicated
grid. ``flow``/``flow_valid`` come from ``flow_<cam>/<i>_<i+1>_flow.png``, ``event_mask`` marks the
pixels with at least one event in ``[t0, t1)``, ``T_prev_curr = inv(T_world_cam[i]) @ T_world_cam[i+1]``
and ``T_world_cam`` (at ``t1``) are in our camera convention (converted from NED by
:func:`evo_toolkit.formats.tartanair.read_poses`). ``index`` is ``i`` (the flow file's first frame).
Keys a dataset cannot provide are absent, decided for the whole dataset so that batches agree: no
flow keys unless every used pair of every sequence has a flow file, no pose keys unless every
sequence has a pose file.

**Extra inputs** (off by default): ``include_histogram=True`` adds ``histogram`` ``(2, H, W)`` float32,
EV-FlowNet's per-polarity event counts of the flow window ``[t0, t1)``
(:func:`evo_toolkit.representations.events_to_histogram`: channel 0 positive, channel 1 negative);
``include_images=True`` adds ``image_t0`` / ``image_t1`` ``(1, H, W)`` float32 in ``[0, 1]``, the
frames ``image_<cam>/<i>_<cam>.png`` and ``<i + 1>_<cam>.png`` at ``t0`` and ``t1`` (colour files are
converted to grayscale with OpenCV's BT.601 weights; 8-bit values / 255). Every frame a sample uses
must exist (checked at construction).

**Timestamps**: ``timestamps_<cam>.txt`` (integer µs, our addition). Real TartanAir-v2 folders have no
timestamp file and the spec states no frame rate, so there ``frame_rate_hz`` must be given
(``ts[i] = round(i * 1e6 / frame_rate_hz)``); the same clock is assumed for the npz events' ``t``
(unconfirmed).

**Events**: ``events_source="h5"`` reads ``events_<cam>/events.h5`` (DSEC layout) through
:class:`~evo_toolkit.events.h5.EventReader`, which opens lazily and drops its handle when pickled (safe
with DataLoader workers, spawn included). ``events_source="npz"`` reads the per-pair convention of the
``tartanair`` package's ``event_utils.py``: ``events_<cam>/<i>_<i+1>_event_cam.npz`` with ``event_data``
int ``(N, 4)`` ``[t µs, x, y, p 0/1]`` (the released zip layout is unconfirmed).

**Intrinsics**: ``meta.json``'s ``[fx, fy, cx, cy]``; otherwise the TartanAir-v2 pinhole default
fx = fy = 320, cx = cy = 320 for 640x640 images. The principal point is ambiguous in the TartanAir-v2
package (320 in its dataspec, 319.5 = W/2 - 0.5 in ``customizer.py``); we follow the dataspec and
``intrinsics=`` overrides it.
"""

from __future__ import annotations

import bisect
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from evo_toolkit.data.datasets._common import event_mask, gray_frame
from evo_toolkit.events import Events
from evo_toolkit.events.h5 import EventReader
from evo_toolkit.formats import tartanair as tfmt
from evo_toolkit.geometry.se3 import relative_pose
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["TartanAirV2", "TartanAirSequence", "find_sequences"]

Sample = dict[str, Any]
_MAX_DEPTH = 3


@dataclass(frozen=True)
class TartanAirSequence:
    """What :class:`TartanAirV2` knows about one sequence folder (all cheap, read at construction).

    Attributes:
        name: path relative to the dataset root (posix separators).
        path: the folder.
        timestamps_us: ``(N,)`` int64 µs of the ground-truth frames.
        height: image height in px.
        width: image width in px.
        intrinsics: ``(fx, fy, cx, cy)`` in px.
        poses: ``(N, 4, 4)`` float64 ``T_world_cam`` (our camera convention) or ``None``.
        has_flow: every used pair ``(i, i + 1)`` has a flow file.
        pairs: the frame indices ``i`` of the samples (pairs with a full previous window).
        simulated: the folder has our ``meta.json``.
    """

    name: str
    path: Path
    timestamps_us: np.ndarray
    height: int
    width: int
    intrinsics: tuple[float, float, float, float]
    poses: np.ndarray | None
    has_flow: bool
    pairs: tuple[int, ...]
    simulated: bool


def _is_sequence_dir(d: Path, camera: str) -> bool:
    return (
        (d / "meta.json").is_file()
        or (d / tfmt.pose_name(camera)).is_file()
        or (d / tfmt.timestamps_name(camera)).is_file()
    )


def find_sequences(root: str | os.PathLike, camera: str = "lcam_front") -> list[Path]:
    """Sequence folders under ``root`` (sorted; ``root`` itself if it is one).

    Raises:
        FileNotFoundError: if ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root not found (or not a folder): {root}")
    if _is_sequence_dir(root, camera):
        return [root]
    found: list[Path] = []

    def walk(d: Path, depth: int) -> None:
        for child in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if _is_sequence_dir(child, camera):
                found.append(child)
            elif depth < _MAX_DEPTH:
                walk(child, depth + 1)

    walk(root, 1)
    return found


def _pairs_with_previous_window(ts: np.ndarray) -> tuple[int, ...]:
    """Frame indices ``i`` of the pairs ``(i, i + 1)`` whose previous window starts at or after ``ts[0]``."""
    if ts.size < 2:
        return ()
    t0, t1 = ts[:-1], ts[1:]
    ok = (t0 - (t1 - t0)) >= ts[0]
    return tuple(int(i) for i in np.nonzero(ok)[0])


class TartanAirV2(Dataset):
    """TartanAir-v2 (or simulated TartanAir-v2-style) sequences as samples of consecutive GT frame pairs.

    See the module docstring for the layouts, the sample keys and the windows.

    Args:
        root: dataset root (or one sequence folder).
        sequences: sequence names (paths relative to ``root``) to use; ``None``: all found.
        camera: camera name (flow exists for ``lcam_front`` only in TartanAir-v2).
        num_bins: voxel-grid bins (E-RAFT: 15).
        window: how the flow window is chosen; ``"gt_frame"``: between consecutive GT frames (the only
            option: flow files exist for consecutive frames only).
        events_source: ``"h5"`` (``events_<cam>/events.h5``) or ``"npz"`` (per-pair
            ``events_<cam>/<i>_<j>_event_cam.npz``).
        transform: callable applied to each sample dict (e.g. :mod:`evo_toolkit.data.augment`).
        require_flow: raise if a used pair lacks its flow file (flow training); ``False``: samples of a
            dataset with incomplete flow have no flow keys.
        normalize: normalise the voxel grids (E-RAFT: yes).
        frame_rate_hz: frame rate for folders without ``timestamps_<cam>.txt`` (real TartanAir-v2).
        intrinsics: ``[fx, fy, cx, cy]`` overriding ``meta.json`` / the TartanAir-v2 default.
        include_histogram: add ``histogram`` (EV-FlowNet's 2-channel counts of ``[t0, t1)``).
        include_images: add ``image_t0`` / ``image_t1`` (grayscale frames at ``t0`` / ``t1``).
        include_events: read events and build ``voxel_t0`` / ``voxel_t1`` / ``event_mask`` (default).
            ``False`` gives ground-truth-only samples (flow, poses, intrinsics, images) and needs no
            event file: stage 1 of the pose fine-tuning trains on ground-truth flow alone.

    Raises:
        FileNotFoundError: root, a requested sequence, or a required file (named) is missing.
        DataFormatError: malformed files, or counts that disagree (poses vs timestamps).
        ValueError: bad options, or no samples at all.

    Example:
        >>> ds = TartanAirV2("data/sim/train")  # doctest: +SKIP
        >>> s = ds[0]; s["voxel_t1"].shape, s["flow"].shape, s["T_prev_curr"].dtype  # doctest: +SKIP
        (torch.Size([15, 480, 640]), torch.Size([2, 480, 640]), torch.float64)
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequences: Sequence[str] | None = None,
        camera: str = "lcam_front",
        num_bins: int = 15,
        window: Literal["gt_frame"] = "gt_frame",
        events_source: Literal["h5", "npz"] = "h5",
        transform: Callable[[Sample], Sample] | None = None,
        require_flow: bool = True,
        normalize: bool = True,
        frame_rate_hz: float | None = None,
        intrinsics: Sequence[float] | None = None,
        include_histogram: bool = False,
        include_images: bool = False,
        include_events: bool = True,
    ) -> None:
        super().__init__()
        if window != "gt_frame":
            raise ValueError(f"window must be 'gt_frame', got {window!r}")
        if events_source not in ("h5", "npz"):
            raise ValueError(f"events_source must be 'h5' or 'npz', got {events_source!r}")
        if isinstance(num_bins, bool) or not isinstance(num_bins, int) or num_bins < 1:
            raise ValueError(f"num_bins must be a positive int, got {num_bins!r}")
        if frame_rate_hz is not None and not frame_rate_hz > 0:
            raise ValueError(f"frame_rate_hz must be > 0, got {frame_rate_hz!r}")
        if intrinsics is not None and len(intrinsics) != 4:
            raise ValueError(f"intrinsics must be [fx, fy, cx, cy], got {intrinsics!r}")
        self.root = Path(root)
        self.camera = tfmt._check_cam(camera)
        self.num_bins = num_bins
        self.window = window
        self.events_source = events_source
        self.transform = transform
        self.require_flow = require_flow
        self.normalize = normalize
        self.frame_rate_hz = frame_rate_hz
        self.include_histogram = bool(include_histogram)
        self.include_images = bool(include_images)
        self.include_events = bool(include_events)
        if not self.include_events and self.include_histogram:
            raise ValueError("include_histogram=True needs include_events=True")
        self._intrinsics_override = tuple(float(v) for v in intrinsics) if intrinsics is not None else None

        dirs = find_sequences(self.root, camera)
        names = {self._name(d): d for d in dirs}
        if sequences is not None:
            missing = [s for s in sequences if s not in names]
            if missing:
                raise FileNotFoundError(
                    f"{self.root}: sequence(s) {missing} not found; available: {sorted(names)}"
                )
            dirs = [names[s] for s in sequences]
        if not dirs:
            raise FileNotFoundError(
                f"{self.root}: no sequence folders (with meta.json, {tfmt.pose_name(camera)} or "
                f"{tfmt.timestamps_name(camera)}) found"
            )
        self.sequences: list[TartanAirSequence] = [self._scan(d) for d in dirs]
        self.has_flow = all(s.has_flow for s in self.sequences)
        self.has_poses = all(s.poses is not None for s in self.sequences)
        self._readers: dict[str, EventReader] = {}
        if events_source == "h5" and self.include_events:
            for s in self.sequences:
                self._readers[s.name] = EventReader(self._h5_path(s), sensor_size=(s.height, s.width))
        self._cum = np.cumsum([0] + [len(s.pairs) for s in self.sequences]).tolist()
        if self._cum[-1] == 0:
            raise ValueError(
                f"{self.root}: no samples (each sample needs frames i-1..i+1: sequences need >= 3 frames)"
            )

    # ------------------------------------------------------------------ construction helpers
    def _name(self, d: Path) -> str:
        rel = d.relative_to(self.root).as_posix()
        return d.name if rel == "." else rel

    def _h5_path(self, s: TartanAirSequence) -> Path:
        p = s.path / tfmt.events_dir(self.camera) / "events.h5"
        if not p.is_file():
            raise FileNotFoundError(f"{s.name}: event file not found: {p} (events_source='h5')")
        return p

    def _scan(self, d: Path) -> TartanAirSequence:
        name = self._name(d)
        meta = None
        if (d / "meta.json").is_file():
            meta = tfmt.read_meta(d / "meta.json")
            if meta.get("complete") is not True:
                raise DataFormatError(f"{d / 'meta.json'}: sequence is not complete (unfinished simulation)")
        ts_path = d / tfmt.timestamps_name(self.camera)
        pose_path = d / tfmt.pose_name(self.camera)
        poses = tfmt.read_poses(pose_path) if pose_path.is_file() else None
        if ts_path.is_file():
            ts = tfmt.read_timestamps(ts_path)
        elif self.frame_rate_hz is not None:
            n = len(poses) if poses is not None else self._count_frames(d)
            ts = np.rint(np.arange(n) * (1e6 / self.frame_rate_hz)).astype(np.int64)
        else:
            raise FileNotFoundError(
                f"{name}: no timestamp file {ts_path}; real TartanAir-v2 folders need frame_rate_hz="
            )
        if poses is not None and len(poses) != len(ts):
            raise DataFormatError(
                f"{pose_path}: {len(poses)} poses but {len(ts)} timestamps in {ts_path.name}"
            )
        height, width, intr = self._geometry(d, meta)
        pairs = _pairs_with_previous_window(ts)
        flow_d = d / tfmt.flow_dir(self.camera)
        present = set(os.listdir(flow_d)) if flow_d.is_dir() else set()
        missing = [tfmt.flow_name(i, i + 1) for i in pairs if tfmt.flow_name(i, i + 1) not in present]
        if missing and self.require_flow:
            raise FileNotFoundError(
                f"{name}: {len(missing)} flow file(s) missing, first: {flow_d / missing[0]} "
                "(pass require_flow=False for data without flow)"
            )
        if self.include_images:
            img_d = d / tfmt.image_dir(self.camera)
            have_img = set(os.listdir(img_d)) if img_d.is_dir() else set()
            frames = sorted({k for i in pairs for k in (i, i + 1)})
            absent = [
                tfmt.image_name(k, self.camera)
                for k in frames
                if tfmt.image_name(k, self.camera) not in have_img
            ]
            if absent:
                raise FileNotFoundError(
                    f"{name}: {len(absent)} frame(s) missing for include_images=True, "
                    f"first: {img_d / absent[0]}"
                )
        if self.events_source == "npz":
            ev_d = d / tfmt.events_dir(self.camera)
            have = set(os.listdir(ev_d)) if ev_d.is_dir() else set()
            need = sorted({k for i in pairs for k in (i - 1, i) if k >= 0})
            lost = [tfmt.event_npz_name(k, k + 1) for k in need if tfmt.event_npz_name(k, k + 1) not in have]
            if lost:
                raise FileNotFoundError(f"{name}: {len(lost)} event file(s) missing, first: {ev_d / lost[0]}")
        return TartanAirSequence(
            name=name,
            path=d,
            timestamps_us=ts,
            height=height,
            width=width,
            intrinsics=intr,
            poses=poses,
            has_flow=not missing,
            pairs=pairs,
            simulated=meta is not None,
        )

    def _count_frames(self, d: Path) -> int:
        img_d = d / tfmt.image_dir(self.camera)
        if not img_d.is_dir():
            raise FileNotFoundError(f"{d}: cannot count frames: neither a pose file nor {img_d}")
        return sum(1 for f in os.listdir(img_d) if f.endswith(f"_{self.camera}.png"))

    def _geometry(self, d: Path, meta: dict | None) -> tuple[int, int, tuple[float, float, float, float]]:
        if meta is not None:
            h, w = int(meta["height"]), int(meta["width"])
            intr = tuple(float(v) for v in meta["intrinsics"])
        else:
            h, w = tfmt.TARTANAIR_V2_SIZE
            first = d / tfmt.image_dir(self.camera) / tfmt.image_name(0, self.camera)
            if first.is_file():
                h, w = tfmt.read_image(first).shape[:2]
            intr = tfmt.TARTANAIR_V2_INTRINSICS
            if (h, w) != tfmt.TARTANAIR_V2_SIZE and self._intrinsics_override is None:
                raise DataFormatError(
                    f"{d}: images are {h}x{w}, not TartanAir-v2's 640x640, and there is no meta.json: "
                    "pass intrinsics=[fx, fy, cx, cy]"
                )
        if self._intrinsics_override is not None:
            intr = self._intrinsics_override
        return h, w, intr  # type: ignore[return-value]

    # ------------------------------------------------------------------ Dataset API
    def __len__(self) -> int:
        return int(self._cum[-1])

    def locate(self, index: int) -> tuple[TartanAirSequence, int]:
        """``(sequence, i)`` of dataset sample ``index`` (``i`` = first frame of the pair)."""
        n = len(self)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"index {index} out of range for {n} samples")
        k = bisect.bisect_right(self._cum, int(index)) - 1
        seq = self.sequences[k]
        return seq, seq.pairs[int(index) - self._cum[k]]

    def events(self, seq: TartanAirSequence, t0_us: int, t1_us: int) -> Events:
        """The events of ``seq`` in ``[t0_us, t1_us)`` (µs, the frame-timestamp clock)."""
        if self.events_source == "h5":
            return self._readers[seq.name].window(int(t0_us), int(t1_us))
        ts = seq.timestamps_us
        # pairs k whose span [ts[k], ts[k+1]) overlaps the window
        k0 = max(int(np.searchsorted(ts, t0_us, side="right")) - 1, 0)
        k1 = min(int(np.searchsorted(ts, t1_us, side="left")), len(ts) - 1)
        ev_d = seq.path / tfmt.events_dir(self.camera)
        parts = [
            tfmt.read_event_npz(ev_d / tfmt.event_npz_name(k, k + 1), seq.height, seq.width)
            for k in range(k0, k1)
        ]
        parts = [p.slice_time(int(t0_us), int(t1_us)) for p in parts]
        if not parts:
            return Events.empty(seq.height, seq.width, coord_dtype=torch.int32)
        return Events.concat(parts)

    def __getitem__(self, index: int) -> Sample:
        seq, i = self.locate(index)
        ts = seq.timestamps_us
        t0, t1 = int(ts[i]), int(ts[i + 1])
        dt = t1 - t0
        import evo_toolkit.representations as rep  # lazy: keeps the dataset importable on its own

        sample: Sample = {}
        if self.include_events:
            ev_prev = self.events(seq, t0 - dt, t0)
            ev_curr = self.events(seq, t0, t1)
            sample["voxel_t0"] = rep.events_to_voxel_grid(
                ev_prev, num_bins=self.num_bins, normalize=self.normalize
            )
            sample["voxel_t1"] = rep.events_to_voxel_grid(
                ev_curr, num_bins=self.num_bins, normalize=self.normalize
            )
            sample["event_mask"] = event_mask(ev_curr)
        if self.include_histogram:
            sample["histogram"] = rep.events_to_histogram(ev_curr)
        if self.include_images:
            img_d = seq.path / tfmt.image_dir(self.camera)
            for key, k in (("image_t0", i), ("image_t1", i + 1)):
                path = img_d / tfmt.image_name(k, self.camera)
                sample[key] = gray_frame(tfmt.read_image(path, gray=True), (seq.height, seq.width), str(path))
        if self.has_flow:
            flow, valid = tfmt.read_flow_png(seq.path / tfmt.flow_dir(self.camera) / tfmt.flow_name(i, i + 1))
            if flow.shape[1:] != (seq.height, seq.width):
                raise DataFormatError(
                    f"{seq.name}: flow {tfmt.flow_name(i, i + 1)} is {flow.shape[1:]}, expected "
                    f"{(seq.height, seq.width)}"
                )
            sample["flow"] = torch.from_numpy(flow)
            sample["flow_valid"] = torch.from_numpy(valid)
        if self.has_poses and seq.poses is not None:
            T0, T1 = torch.from_numpy(seq.poses[i]), torch.from_numpy(seq.poses[i + 1].copy())
            sample["T_prev_curr"] = relative_pose(T0, T1)
            sample["T_world_cam"] = T1
        sample.update(
            intrinsics=torch.tensor(seq.intrinsics, dtype=torch.float32),
            dt_us=dt,
            t0_us=t0,
            timestamp_us=t1,
            sequence=seq.name,
            index=i,
        )
        return self.transform(sample) if self.transform is not None else sample

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(root={str(self.root)!r}, sequences={len(self.sequences)}, "
            f"samples={len(self)}, events_source={self.events_source!r}, flow={self.has_flow}, "
            f"poses={self.has_poses})"
        )
