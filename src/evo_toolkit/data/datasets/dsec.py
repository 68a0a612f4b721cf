"""DSEC-Flow as a torch Dataset yielding the common sample dict (E-RAFT's input construction).

Folder layouts accepted under ``root`` (``docs/formats.md`` §2)::

    <root>/<split>/<seq>/events/left/{events.h5, rectify_map.h5}     (DSEC download layout)
    <root>/<split>/<seq>/events_left/{events.h5, rectify_map.h5}     (E-RAFT's test layout)
    <root>/<split>/<seq>/calibration/cam_to_cam.yaml                 (intrinsics; optional)
    train: <seq>/flow/forward/XXXXXX.png + <seq>/flow/forward_timestamps.txt
    test:  <seq>/test_forward_flow_timestamps.csv  (E-RAFT)  or
           <root>/<split>/test_forward_optical_flow_timestamps/<seq>.csv  or  <seq>/<seq>.csv

``<root>/<split>`` may also be ``root`` itself (a folder of sequences). Each row of the flow timestamp
file is one sample. Flow PNGs are paired with the rows in sorted file-name order (their names are
image indices, not row numbers) and their count must equal the row count.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from evo_toolkit.data.datasets._common import (
    apply_rectify_map,
    event_sample,
    reject_images,
)
from evo_toolkit.events import Events
from evo_toolkit.events.h5 import EventReader
from evo_toolkit.formats import dsec as fmt
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["DSECFlow", "DSECSequenceFiles", "find_dsec_sequence_files"]


class DSECSequenceFiles:
    """Paths of one DSEC sequence (``None`` for optional files that are absent).

    Attributes:
        name: sequence name.
        root: the sequence folder.
        events: ``events.h5`` of the left event camera.
        rectify_map: ``rectify_map.h5`` next to it.
        cam_to_cam: ``calibration/cam_to_cam.yaml`` or ``None``.
        flow_timestamps: train ``forward_timestamps.txt`` or test CSV, or ``None``.
        flow_dir: train ``flow/forward`` folder or ``None``.
    """

    def __init__(self, name: str, root: Path, events: Path, rectify_map: Path, cam_to_cam: Path | None,
                 flow_timestamps: Path | None, flow_dir: Path | None) -> None:
        self.name, self.root, self.events, self.rectify_map = name, root, events, rectify_map
        self.cam_to_cam, self.flow_timestamps, self.flow_dir = cam_to_cam, flow_timestamps, flow_dir

    def __repr__(self) -> str:
        return f"DSECSequenceFiles({self.name!r}, root={str(self.root)!r})"


def _first_existing(paths: Sequence[Path]) -> Path | None:
    for p in paths:
        if p.exists():
            return p
    return None


def find_dsec_sequence_files(
    seq_dir: str | os.PathLike, split: Literal["train", "test"]
) -> DSECSequenceFiles:
    """Locate the files of one DSEC sequence folder (see the module docstring for the layouts).

    Raises:
        FileNotFoundError: no ``events.h5`` in either layout.
    """
    d = Path(seq_dir)
    name = d.name
    ev_dir = _first_existing([d / "events" / "left", d / "events_left"])
    if ev_dir is None or not (ev_dir / "events.h5").is_file():
        raise FileNotFoundError(f"{d}: no events/left/events.h5 or events_left/events.h5")
    calib = _first_existing([d / "calibration" / "cam_to_cam.yaml", d / "cam_to_cam.yaml"])
    if split == "train":
        ts = _first_existing([d / "flow" / "forward_timestamps.txt"])
        flow_dir = d / "flow" / "forward" if (d / "flow" / "forward").is_dir() else None
    else:
        ts = _first_existing([d / "test_forward_flow_timestamps.csv",
                              d.parent / "test_forward_optical_flow_timestamps" / f"{name}.csv",
                              d / f"{name}.csv"])
        flow_dir = None
    return DSECSequenceFiles(name, d, ev_dir / "events.h5", ev_dir / "rectify_map.h5", calib, ts, flow_dir)


def _rectify_map_size(path: Path) -> tuple[int, int]:
    """``(H, W)`` of a ``rectify_map.h5`` without loading it (the file is closed again)."""
    try:
        with h5py.File(path, "r") as f:
            if "rectify_map" not in f:
                raise DataFormatError(f"{path}: missing dataset 'rectify_map'")
            shape = f["rectify_map"].shape
    except OSError as e:
        raise DataFormatError(f"{path}: not a readable HDF5 file ({e})") from e
    if len(shape) != 3 or shape[2] != 2:
        raise DataFormatError(f"{path}: rectify_map has shape {shape}, expected (H, W, 2)")
    return int(shape[0]), int(shape[1])


def _sensor_size(files: DSECSequenceFiles) -> tuple[int, int] | None:
    """Sensor ``(H, W)``: the rectify map's shape, else ``intrinsics.cam0.resolution`` ([W, H]), or None."""
    if files.rectify_map.is_file():
        return _rectify_map_size(files.rectify_map)
    if files.cam_to_cam is not None:
        res = fmt.read_cam_to_cam(files.cam_to_cam)["intrinsics"].get("cam0", {}).get("resolution")
        if isinstance(res, list) and len(res) == 2:
            return int(res[1]), int(res[0])
    return None


class DSECFlow(Dataset):
    """DSEC-Flow samples: two voxel grids (previous window, flow window) and, for train, the GT flow.

    Sample ``(sequence, row)`` of the forward-flow timestamp file with ``t0 = from_timestamp_us``,
    ``t1 = to_timestamp_us``:

    * ``voxel_t0``: events of ``[t0 - window_us, t0)`` (E-RAFT's ``event_volume_old``);
    * ``voxel_t1``: events of ``[t0, t1)`` (``event_volume_new``; context comes from this grid).
      E-RAFT uses ``[t0, t0 + 100 ms)``; DSEC's rows span ~100 ms, so the two agree up to the row's
      exact length, and ours matches the GT window exactly.
    * Events are read lazily with :class:`EventReader` (``t_offset`` added in int64), rectified through
      ``rectify_map.h5`` into camRect0 (float coordinates, nothing dropped here; the voxel grid drops
      splat corners outside the sensor as E-RAFT does) and turned into E-RAFT's DSEC voxel grid.

    Keys: ``voxel_t0``, ``voxel_t1`` ``(num_bins, H, W)`` float32; train: ``flow`` ``(2, H, W)``
    float32 px, ``flow_valid`` ``(H, W)`` bool; test: ``file_index`` int (submission file name);
    ``event_mask`` ``(H, W)`` bool (events in ``[t0, t1)``, rounded to pixels); ``dt_us``,
    ``t0_us``, ``timestamp_us`` (= t1) ints; ``intrinsics`` ``(4,)`` float32 (camRect0 with
    ``rectify=True``, raw cam0 otherwise; absent without ``cam_to_cam.yaml``); ``sequence``;
    ``index`` (the row in the sequence's timestamp file). No poses: DSEC-Flow has none.
    ``include_histogram=True`` adds ``histogram`` ``(2, H, W)`` float32: EV-FlowNet's per-polarity counts
    of the (rectified) events of ``[t0, t1)`` (float coordinates truncated, as
    :func:`~evo_toolkit.representations.events_to_histogram` documents).

    No frames: DSEC's images come from separate frame cameras (``cam1``/``cam2``, 1440x1080, another
    viewpoint), not from the event camera whose view the flow GT lives in, and the layouts read here
    (``docs/formats.md`` §2) hold only image *timestamps*. ``include_images=True`` therefore
    raises instead of returning unregistered frames.

    Args:
        root: DSEC root (holding ``train/``/``test/``) or a folder of sequences.
        split: ``"train"`` (GT flow) or ``"test"`` (benchmark rows with ``file_index``).
        sequences: names to use (default: every sequence folder with an event file).
        num_bins: voxel bins (E-RAFT: 15).
        window_us: length of the previous event window, µs (E-RAFT: 100 ms; the flow window is the
            ground truth's). ``delta_t_us`` is its old name (still accepted, with a warning).
        rectify: map events through ``rectify_map.h5`` (the GT flow lives in camRect0; with
            ``False`` the raw events do not align with it).
        normalize: voxel normalisation (E-RAFT: non-zero mean/std).
        transform: callable applied to each sample dict.
        include_histogram: add ``histogram`` (EV-FlowNet's 2-channel counts of ``[t0, t1)``).
        include_images: must stay ``False`` (see above).

    Raises:
        FileNotFoundError: missing root, sequence or required file (named).
        DataFormatError: malformed timestamps, PNG count != row count, or ``include_images=True``.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: Literal["train", "test"] = "train",
        sequences: Sequence[str] | None = None,
        num_bins: int = 15,
        window_us: int = 100_000,
        rectify: bool = True,
        normalize: bool = True,
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        include_histogram: bool = False,
        include_images: bool = False,
        delta_t_us: int | None = None,
    ) -> None:
        if delta_t_us is not None:
            warnings.warn("DSECFlow: 'delta_t_us' is now 'window_us'", DeprecationWarning, stacklevel=2)
            window_us = delta_t_us
        reject_images(
            include_images,
            "DSECFlow",
            "DSEC has no frames registered to the event camera (its frame cameras cam1/cam2 are 1440x1080 "
            "in another view; the layout holds only image timestamps). Use the event inputs, or a dataset "
            "with event-aligned frames (MVSEC, simulated)",
        )
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        if num_bins < 1:
            raise ValueError(f"num_bins must be >= 1, got {num_bins}")
        if window_us <= 0:
            raise ValueError(f"window_us must be > 0, got {window_us}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"DSEC root not found: {self.root}")
        base = self.root / split if (self.root / split).is_dir() else self.root
        self.split, self.num_bins, self.window_us = split, int(num_bins), int(window_us)
        self.rectify, self.normalize, self.transform = rectify, normalize, transform
        self.include_histogram = bool(include_histogram)
        if sequences is None:
            names = sorted(p.name for p in base.iterdir()
                           if p.is_dir() and ((p / "events" / "left" / "events.h5").is_file()
                                              or (p / "events_left" / "events.h5").is_file()))
            if not names:
                raise FileNotFoundError(f"{base}: no DSEC sequence (no <seq>/events/left/events.h5)")
        else:
            names = list(sequences)
        self.files: dict[str, DSECSequenceFiles] = {}
        self.timestamps: dict[str, fmt.FlowTimestamps] = {}
        self.flow_files: dict[str, list[Path]] = {}
        self.readers: dict[str, EventReader] = {}
        self._index: list[tuple[str, int]] = []
        for name in names:
            if not (base / name).is_dir():
                raise FileNotFoundError(f"DSEC sequence not found: {base / name}")
            f = find_dsec_sequence_files(base / name, split)
            if rectify and not f.rectify_map.is_file():
                raise FileNotFoundError(f"rectify map not found: {f.rectify_map}")
            if f.flow_timestamps is None:
                want = ("flow/forward_timestamps.txt" if split == "train"
                        else "test_forward_flow_timestamps.csv (or ../test_forward_optical_flow_timestamps/"
                             f"{name}.csv)")
                raise FileNotFoundError(f"{f.root}: missing {want}")
            ts = fmt.read_flow_timestamps(f.flow_timestamps)
            if split == "test" and ts.file_index is None:
                raise DataFormatError(f"{f.flow_timestamps}: test timestamps need a file_index column")
            if split == "train":
                if f.flow_dir is None:
                    raise FileNotFoundError(f"{f.root}: missing flow/forward/ (GT flow PNGs)")
                pngs = sorted(f.flow_dir.glob("*.png"))
                if len(pngs) != len(ts):
                    raise DataFormatError(f"{f.flow_dir}: {len(pngs)} flow PNGs but {len(ts)} rows in "
                                          f"{f.flow_timestamps}")
                self.flow_files[name] = pngs
            self.files[name], self.timestamps[name] = f, ts
            # DSEC event files carry no sensor size: take the rectify map's, else cam0's resolution
            size = _sensor_size(f)
            self.readers[name] = EventReader(f.events, sensor_size=size)  # lazy: opens on first use
            self._index.extend((name, i) for i in range(len(ts)))
        self._rectify_maps: dict[str, np.ndarray] = {}
        self._intrinsics: dict[str, np.ndarray | None] = {}

    # ------------------------------------------------------------------ pickling (DataLoader workers)
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_rectify_maps"] = {}
        return state

    def __len__(self) -> int:
        return len(self._index)

    def sample_info(self, index: int) -> tuple[str, int]:
        """``(sequence, row)`` of dataset item ``index``."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        return self._index[index]

    def _rectify_map(self, name: str) -> np.ndarray:
        if name not in self._rectify_maps:
            self._rectify_maps[name] = fmt.read_rectify_map(self.files[name].rectify_map)
        return self._rectify_maps[name]

    def intrinsics(self, name: str) -> np.ndarray | None:
        """``[fx, fy, cx, cy]`` float32 of the sequence (camRect0 if rectifying, else cam0), or ``None``."""
        if name not in self._intrinsics:
            path = self.files[name].cam_to_cam
            if path is None:
                self._intrinsics[name] = None
            else:
                cam = "camRect0" if self.rectify else "cam0"
                if cam == "camRect0":
                    calib = fmt.read_cam_to_cam(path)
                    self._intrinsics[name] = fmt.rectified_intrinsics(calib, cam, str(path))
                else:
                    calib = fmt.read_cam_to_cam(path)
                    try:
                        k = np.asarray(calib["intrinsics"]["cam0"]["camera_matrix"], np.float32).reshape(-1)
                    except (KeyError, TypeError, ValueError) as e:
                        raise DataFormatError(f"{path}: missing intrinsics.cam0.camera_matrix ({e})") from e
                    if k.shape != (4,):
                        raise DataFormatError(f"{path}: intrinsics.cam0.camera_matrix must be "
                                              "[fx, fy, cx, cy]")
                    self._intrinsics[name] = k
        return self._intrinsics[name]

    def window_events(self, index: int) -> tuple[Events, Events]:
        """The two event windows of item ``index``: ``[t0 - window_us, t0)`` and ``[t0, t1)`` (absolute µs).

        Coordinates are rectified (float32) when ``rectify=True``, raw integers otherwise.
        """
        name, row = self.sample_info(index)
        ts = self.timestamps[name]
        t0, t1 = int(ts.from_us[row]), int(ts.to_us[row])
        reader = self.readers[name]
        prev = reader.window(t0 - self.window_us, t0)
        curr = reader.window(t0, t1)
        if self.rectify:
            where = str(self.files[name].rectify_map)
            prev, curr = (apply_rectify_map(e, self._rectify_map(name), where) for e in (prev, curr))
        return prev, curr

    def __getitem__(self, index: int) -> dict[str, Any]:
        name, row = self.sample_info(index)
        ts = self.timestamps[name]
        t0, t1 = int(ts.from_us[row]), int(ts.to_us[row])
        prev, curr = self.window_events(index)
        sample = event_sample(
            prev, curr, (t0, t1), name, row, self.num_bins, self.normalize, "dsec", self.include_histogram
        )
        if self.split == "train":
            path = self.flow_files[name][row]
            flow, valid = fmt.read_flow_png(path)
            h, w = curr.height, curr.width
            if flow.shape[1:] != (h, w):
                raise DataFormatError(f"{path}: flow is {flow.shape[1:]} but the events are {(h, w)}")
            sample["flow"] = torch.from_numpy(flow)
            sample["flow_valid"] = torch.from_numpy(valid)
        else:
            sample["file_index"] = int(ts.file_index[row])  # type: ignore[index]
        k = self.intrinsics(name)
        if k is not None:
            sample["intrinsics"] = torch.from_numpy(k.copy())
        if self.transform is not None:
            sample = self.transform(sample)
        return sample
