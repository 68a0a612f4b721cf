"""Lightning DataModules: the built-in simulated dataset, and TartanAir-v2-style folders on disk.

Both yield the common sample dict (``evo_toolkit.data``) through
:class:`~evo_toolkit.data.datasets.tartanair.TartanAirV2`, batched by
:func:`~evo_toolkit.data.collate.collate_samples`. Generation of the built-in data happens in
``prepare_data`` (once per node, never in ``__init__``/``setup``), through the dataset writer, which
skips finished sequences, so a second run reuses the data.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import lightning as L
from torch.utils.data import DataLoader, Dataset

from evo_toolkit.data.augment import Compose, RandomCrop, RandomHorizontalFlip, RandomVerticalFlip
from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.datasets.tartanair import TartanAirV2
from evo_toolkit.data.resumable import ResumableDataLoader

__all__ = ["FolderDataModule", "SimulatedDataModule"]


class _FlowDataModuleBase(L.LightningDataModule):
    def __init__(
        self,
        num_bins: int,
        batch_size: int,
        num_workers: int,
        crop_size: Sequence[int] | None,
        flip: bool,
        require_flow: bool = True,
        include_histogram: bool = False,
        include_images: bool = False,
        include_events: bool = True,
    ) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if crop_size is not None and len(crop_size) != 2:
            raise ValueError(f"crop_size must be (height, width), got {crop_size}")
        self.num_bins = num_bins
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.crop_size = tuple(crop_size) if crop_size is not None else None
        self.flip = flip
        self.require_flow = require_flow
        self.include_histogram = include_histogram
        self.include_images = include_images
        self.include_events = include_events
        self.datasets: dict[str, Dataset] = {}

    def _train_transform(self):
        ops = []
        if self.crop_size is not None:
            ops.append(RandomCrop(self.crop_size))
        if self.flip:
            ops += [RandomHorizontalFlip(0.5), RandomVerticalFlip(0.1)]
        return Compose(ops) if ops else None

    def _make(self, root: Path, train: bool) -> Dataset:
        return TartanAirV2(
            root,
            num_bins=self.num_bins,
            transform=self._train_transform() if train else None,
            require_flow=self.require_flow,
            include_histogram=self.include_histogram,
            include_images=self.include_images,
            include_events=self.include_events,
        )

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        if split not in self.datasets:
            raise RuntimeError(f"{type(self).__name__}: no {split!r} data (set its root, then call setup)")
        if shuffle:  # the training loader: seeded per-epoch order, resumable mid-epoch (data/resumable.py)
            loader = ResumableDataLoader(
                self.datasets[split],
                batch_size=self.batch_size,
                seed=int(os.environ.get("PL_GLOBAL_SEED", 0)),  # seed_everything's value (0 when unset)
                num_workers=self.num_workers,
                collate_fn=collate_samples,
                persistent_workers=self.num_workers > 0,
                drop_last=len(self.datasets[split]) > self.batch_size,
            )
            if getattr(self, "_resume_state", None) is not None:
                loader.load_state_dict(self._resume_state)
                self._resume_state = None
            self._train_loader = loader
            return loader
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            persistent_workers=self.num_workers > 0,
            drop_last=shuffle and len(self.datasets[split]) > self.batch_size,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def state_dict(self) -> dict[str, Any]:
        """Where the training loader stands, and the global RNG states (exact resumption: data/resumable)."""
        loader = getattr(self, "_train_loader", None)
        if loader is None:
            return {}
        return {"train_loader": loader.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Keep the saved loader state until the training loader exists (it may already: then apply it)."""
        state = state_dict.get("train_loader")
        loader = getattr(self, "_train_loader", None)
        if state is not None and loader is not None:
            loader.load_state_dict(state)
        else:
            self._resume_state = state

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test" if "test" in self.datasets else "val", shuffle=False)


class SimulatedDataModule(_FlowDataModuleBase):
    """The built-in dataset: procedurally rendered sequences with simulated events (no download).

    ``prepare_data`` writes ``train``/``val``/``test`` splits under ``root`` with the dataset writer
    (:func:`evo_toolkit.simulation.writer.simulate_dataset`): speed and lighting presets cycled over
    sequences, contrast thresholds drawn per sequence from ``contrast_range`` as the thesis does,
    1 ms refractory period, ``render_rate_hz`` sampling. Finished sequences are reused.

    Args:
        root: dataset folder (relative paths are relative to the working directory).
        generate: write missing sequences in ``prepare_data`` (``False``: use what is there).
        train_sequences, val_sequences, test_sequences: sequences per split.
        duration_s: length of each sequence in s.
        height, width: sensor size in px (default 120x160: the CPU preset; 480x640 for full size).
        fov_deg: horizontal field of view of the pinhole camera.
        gt_rate_hz: ground-truth frame rate (flow, poses): one sample per pair of GT frames (default
            10 Hz, i.e. DSEC's 100 ms flow windows).
        render_rate_hz: frame sampling rate of the simulator (thesis: 1 kHz).
        seed: dataset seed (each split and sequence gets its own derived seed).
        contrast_range: ``(low, high)`` range of the positive threshold.
        refractory_us: refractory period in µs.
        speeds, lightings: presets cycled over sequences.
        num_bins: voxel-grid bins (E-RAFT: 15).
        batch_size, num_workers: DataLoader settings.
        crop_size: random crop ``(height, width)`` for training (``None``: full frames).
        flip: random flips in training (flow signs and poses follow).
        progress: show progress bars while writing the data.
        include_histogram: samples also carry ``histogram`` (EV-FlowNet's per-polarity counts of the
            flow window; needed to train :class:`~evo_toolkit.flow.EVFlowNet` on counts).
        include_images: samples also carry ``image_t0`` / ``image_t1`` (grayscale frames at ``t0`` /
            ``t1``; needed by the frame baseline :class:`~evo_toolkit.flow.FrameRAFT`).
        simulate_events: ``False`` writes and reads ground truth only (no events, no voxel grids;
            about 50x cheaper to generate): enough for stage 1 of the pose fine-tuning.
        sampling: ``"fixed"`` renders at ``render_rate_hz`` (the thesis); ``"adaptive"`` only as often as
            needed to keep every pixel within ``max_displacement_px`` between samples (vid2e's
            criterion; :func:`evo_toolkit.simulation.sampling.adaptive_render_timestamps`).
        max_displacement_px: the adaptive bound, pixels.
    """

    def __init__(
        self,
        root: str = "outputs/data/sim",
        generate: bool = True,
        train_sequences: int = 3,
        val_sequences: int = 1,
        test_sequences: int = 1,
        duration_s: float = 1.0,
        height: int = 120,
        width: int = 160,
        fov_deg: float = 90.0,
        gt_rate_hz: float = 10.0,
        render_rate_hz: float = 1000.0,
        seed: int = 0,
        contrast_range: tuple[float, float] = (0.15, 1.0),
        refractory_us: int = 1000,
        speeds: Sequence[str] = ("slow", "fast", "aggressive"),
        lightings: Sequence[str] = ("bright", "dim", "low_light", "flicker", "hdr"),
        num_bins: int = 15,
        batch_size: int = 2,
        num_workers: int = 0,
        crop_size: Sequence[int] | None = None,
        flip: bool = True,
        progress: bool = True,
        include_histogram: bool = False,
        include_images: bool = False,
        simulate_events: bool = True,
        sampling: Literal["fixed", "adaptive"] = "fixed",
        max_displacement_px: float = 1.0,
    ) -> None:
        super().__init__(
            num_bins,
            batch_size,
            num_workers,
            crop_size,
            flip,
            include_histogram=include_histogram,
            include_images=include_images,
            include_events=simulate_events,
        )
        self.save_hyperparameters()
        self.root = Path(root)
        self.split_sizes = {"train": train_sequences, "val": val_sequences, "test": test_sequences}

    def split_specs(self, split: str):
        """The sequence specs of one split (deterministic from the seed)."""
        from evo_toolkit.simulation.writer import make_sequence_specs, sequence_spec_options

        hp = self.hparams
        offset = {"train": 0, "val": 1, "test": 2}[split]
        options = {**sequence_spec_options(hp), "seed": hp.seed * 3 + offset, "prefix": split}
        return make_sequence_specs(self.split_sizes[split], **options)

    def prepare_data(self) -> None:
        """Write the missing sequences of every split (once per node)."""
        if not self.hparams.generate:
            return
        from evo_toolkit.simulation.writer import SimulatorSettings, write_sequence

        low, high = self.hparams.contrast_range
        settings = SimulatorSettings(
            contrast_low=low,
            contrast_high=high,
            refractory_us=self.hparams.refractory_us,
            simulate_events=self.hparams.simulate_events,
            sampling=self.hparams.sampling,
            max_displacement_px=self.hparams.max_displacement_px,
        )
        for split, n in self.split_sizes.items():
            if n <= 0:
                continue
            for spec in self.split_specs(split):
                write_sequence(spec, self.root / split, settings, progress=self.hparams.progress)

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets of the splits that have data."""
        for split, n in self.split_sizes.items():
            if n > 0 and split not in self.datasets:
                self.datasets[split] = self._make(self.root / split, train=split == "train")


class FolderDataModule(_FlowDataModuleBase):
    """TartanAir-v2-style trajectory folders (real TartanAir-v2, or written by ``evo-toolkit simulate``).

    Args:
        train_root, val_root, test_root: dataset roots per split (``None``: split absent).
        num_bins, batch_size, num_workers, crop_size, flip: as :class:`SimulatedDataModule`.
        require_flow: skip nothing and raise if a sample lacks flow ground truth (flow training);
            ``False`` for odometry-only data.
        include_histogram, include_images: as :class:`SimulatedDataModule`.
    """

    def __init__(
        self,
        train_root: str | None = None,
        val_root: str | None = None,
        test_root: str | None = None,
        num_bins: int = 15,
        batch_size: int = 2,
        num_workers: int = 0,
        crop_size: Sequence[int] | None = None,
        flip: bool = True,
        require_flow: bool = True,
        include_histogram: bool = False,
        include_images: bool = False,
    ) -> None:
        super().__init__(
            num_bins,
            batch_size,
            num_workers,
            crop_size,
            flip,
            require_flow,
            include_histogram=include_histogram,
            include_images=include_images,
        )
        self.save_hyperparameters()
        self.roots = {"train": train_root, "val": val_root, "test": test_root}

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets of the splits that have data."""
        for split, root in self.roots.items():
            if root is not None and split not in self.datasets:
                path = Path(root)
                if not path.is_dir():
                    raise FileNotFoundError(f"{split}_root: folder not found: {path}")
                self.datasets[split] = self._make(path, train=split == "train")
