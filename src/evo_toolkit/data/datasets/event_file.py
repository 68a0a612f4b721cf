"""One event recording (a DSEC-layout ``events.h5``) as a sequence of odometry samples, without ground truth.

For a user's own recording (``evo-toolkit odometry --data rec.raw``): the camera file is converted
once to ``events.h5`` (:func:`evo_toolkit.jobs.convert.convert_events`) and this dataset cuts it
into windows at a fixed rate. Sample ``i`` is the window pair of TartanAir-v2's datasets
(:class:`~evo_toolkit.data.datasets.tartanair.TartanAirV2`): ``t0 = t_start + (i + 1) * dt``,
``t1 = t0 + dt`` with ``dt = 1e6 / frame_rate_hz`` µs; ``voxel_t1`` holds the events of
``[t0, t1)``, ``voxel_t0`` those of ``[t0 - dt, t0)``. There are no ``flow`` / pose keys.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from evo_toolkit.data.datasets._common import event_mask
from evo_toolkit.events.h5 import EventReader

__all__ = ["EventFileSequence"]


class EventFileSequence(Dataset):
    """Odometry samples of one ``events.h5`` at ``frame_rate_hz`` (no ground truth).

    Args:
        path: the DSEC-layout event file.
        intrinsics: ``[fx, fy, cx, cy]`` in px of the event camera (TartanEVO's pose head needs them).
        frame_rate_hz: sample rate; each window lasts ``1 / frame_rate_hz`` s.
        num_bins: voxel-grid bins.
        normalize: voxel-grid normalisation (as the TartanAir-v2 datasets).
        t_start_us: first window start (default: the first event).
        t_end_us: windows end before this (default: the last event).
        name: the sequence name in the samples (default: the file's parent folder name).

    Raises:
        FileNotFoundError: no file.
        ValueError: bad rate or intrinsics, or a recording shorter than two windows.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        intrinsics: Sequence[float],
        frame_rate_hz: float = 10.0,
        num_bins: int = 15,
        normalize: bool = True,
        t_start_us: int | None = None,
        t_end_us: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__()
        if not frame_rate_hz > 0:
            raise ValueError(f"frame_rate_hz must be > 0, got {frame_rate_hz!r}")
        if len(intrinsics) != 4:
            raise ValueError(f"intrinsics must be [fx, fy, cx, cy], got {intrinsics!r}")
        self.reader = EventReader(path)
        self.path = Path(path)
        self.name = name or self.path.parent.name or self.path.stem
        self.intrinsics = tuple(float(v) for v in intrinsics)
        self.num_bins = num_bins
        self.normalize = normalize
        self.dt_us = round(1e6 / frame_rate_hz)
        if len(self.reader) == 0:
            raise ValueError(f"{self.path}: the file holds no events")
        t0 = self.reader.t_start_us if t_start_us is None else int(t_start_us)
        t1 = self.reader.t_end_us + 1 if t_end_us is None else int(t_end_us)
        self.t_start_us = t0
        self.num_samples = (t1 - t0) // self.dt_us - 1
        if self.num_samples < 1:
            raise ValueError(
                f"{self.path}: {(t1 - t0) / 1e6:.3f} s of events hold fewer than two windows of "
                f"{self.dt_us} µs (frame_rate_hz={frame_rate_hz})"
            )

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(height, width)``."""
        return self.reader.sensor_size

    def __len__(self) -> int:
        return self.num_samples

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"sample {index} out of range [0, {self.num_samples})")
        import evo_toolkit.representations as rep  # lazy, as the TartanAir-v2 dataset

        dt = self.dt_us
        t0 = self.t_start_us + (index + 1) * dt
        t1 = t0 + dt
        prev, curr = self.reader.window(t0 - dt, t0), self.reader.window(t0, t1)
        return {
            "voxel_t0": rep.events_to_voxel_grid(prev, num_bins=self.num_bins, normalize=self.normalize),
            "voxel_t1": rep.events_to_voxel_grid(curr, num_bins=self.num_bins, normalize=self.normalize),
            "event_mask": event_mask(curr),
            "intrinsics": torch.tensor(self.intrinsics, dtype=torch.float32),
            "dt_us": dt,
            "t0_us": t0,
            "timestamp_us": t1,
            "sequence": self.name,
            "index": index,
        }

    def __repr__(self) -> str:
        h, w = self.sensor_size
        return f"{type(self).__name__}({str(self.path)!r}, {h}x{w}, {len(self)} samples of {self.dt_us} µs)"
