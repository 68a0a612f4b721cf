"""Dataset writer: render a sequence, simulate its events, write a TartanAir-v2-style folder (resumable).

One sequence becomes one folder (the layout ``data/datasets/tartanair.py`` reads)::

    <root>/<sequence>/
      image_lcam_front/000000_lcam_front.png         8-bit frame-camera images at the ground-truth rate
                                                     (exposure blur, shot/read noise, clipping: what a
                                                     frame camera would see; events come from the ideal
                                                     renders)
      depth_lcam_front/000000_lcam_front_depth.png   float32 z-depth (m), TartanAir-v2 4-channel PNG
      flow_lcam_front/000000_000001_flow.png         forward flow i -> i+1 (TartanAir-v2 16-bit encoding)
      pose_lcam_front.txt                            camera-in-world poses, NED, ``x y z qx qy qz qw``
      timestamps_lcam_front.txt                      integer µs of each ground-truth frame
      events_lcam_front/events.h5                    DSEC-layout events (``evo_toolkit.events.h5``)
      meta.json                                      spec, intrinsics, simulator settings, counts

Resumability: a sequence is written under a temporary name, ``<root>/.<sequence>.partial/``, and renamed
to ``<root>/<sequence>/`` only when complete, so a folder under the real name is always finished (and a
rerun skips it). Inside the temporary folder every ground-truth file is written atomically, so a file
that exists is complete and is skipped on a rerun. Events are simulated in segments of
``frames_per_segment`` rendered frames; after each segment the events go to
``_sim/events_#####.h5`` and the simulator state (reference levels, refractory clocks, RNG) to
``_sim/state.pt``, both atomically. A killed run restarts from the last finished segment and
produces exactly the events an uninterrupted run would: killing it loses nothing done.

Scaling: :func:`simulate_dataset` runs :class:`SimulationTask` through ``lightning.Trainer.predict``
over a :class:`SequenceSpecDataset`; Lightning's distributed sampler shards the sequences over
devices and nodes (``strategy="ddp"``), and :class:`DatasetIndexWriter` (a ``BasePredictionWriter``)
records one summary line per sequence and merges them into ``index.json``.
"""

from __future__ import annotations

import inspect
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import lightning as L
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from evo_toolkit.events.h5 import EventReader, EventWriter, write_events
from evo_toolkit.events.types import Events
from evo_toolkit.formats import tartanair as tfmt
from evo_toolkit.simulation.esim import EventSimulator, sample_contrast_thresholds
from evo_toolkit.simulation.sampling import KeyframeReprojector, adaptive_render_timestamps
from evo_toolkit.simulation.sequence import SequenceRenderer, SequenceSpec
from evo_toolkit.utils.errors import EvoToolkitError
from evo_toolkit.utils.io import replace_dir, torch_save_atomic, write_json_atomic

__all__ = [
    "CAMERA",
    "META_FORMAT",
    "DatasetIndexWriter",
    "SequenceSpecDataset",
    "SimulationTask",
    "SimulatorSettings",
    "make_sequence_specs",
    "read_meta",
    "sequence_spec_options",
    "simulate_dataset",
    "write_sequence",
]

CAMERA = "lcam_front"
META_FORMAT = tfmt.META_FORMAT


@dataclass(frozen=True)
class SimulatorSettings:
    """Event-simulator settings of a dataset (the thesis' defaults).

    Args:
        contrast_low, contrast_high: range from which the positive threshold ``Cp`` is drawn per
            sequence (thesis: 0.15-1.0); ``Cn`` is ``Cp`` offset by a small random amount
            (:func:`~evo_toolkit.simulation.esim.sample_contrast_thresholds`).
        cp, cn: fixed thresholds instead of drawing them (both or neither).
        refractory_us: per-pixel refractory period in µs (thesis: 1 ms).
        log_eps: ``eps`` of the log intensity ``ln(I/255 + eps)``.
        threshold_sigma: per-pixel threshold mismatch (Gaussian sigma, in log-intensity units).
        shot_noise_rate_hz: shot-noise events per pixel per second.
        hot_pixel_fraction: fraction of pixels that fire spontaneously.
        leak_rate_hz: reference-level leak rate (positive leak events), per pixel per second.
        frames_per_segment: rendered frames per resumable segment (and per render batch).
        compression: HDF5 compression of ``events.h5`` (DSEC's Blosc-zstd, or ``None``).
        simulate_events: ``False`` writes ground truth only (frames, depth, flow, poses; no
            ``events.h5``), about 50x cheaper at 1 kHz sampling: for stage 1 of the pose fine-tuning,
            which trains on ground-truth flow.
        sampling: ``"fixed"``: render every sample of the sequence's ``render_rate_hz`` grid (the
            thesis: 1 kHz); ``"adaptive"``: only the samples that keep every pixel's displacement
            between consecutive samples within ``max_displacement_px`` (vid2e's criterion, computed
            from the exact depth and poses:
            :func:`~evo_toolkit.simulation.sampling.adaptive_render_timestamps`), several times
            cheaper for slow motion.
        max_displacement_px: the adaptive bound (pixels).
        keyframe_displacement_px: with ``sampling="adaptive"``, render only the key frames of a
            coarser adaptive schedule with this bound (pixels; e.g. 8) and re-project the samples in
            between from the two bracketing key frames with their exact depth
            (:class:`~evo_toolkit.simulation.sampling.KeyframeReprojector`); ``None`` renders every
            sample.
    """

    contrast_low: float = 0.15
    contrast_high: float = 1.0
    cp: float | None = None
    cn: float | None = None
    refractory_us: int = 1000
    log_eps: float = 1e-3
    threshold_sigma: float = 0.0
    shot_noise_rate_hz: float = 0.0
    hot_pixel_fraction: float = 0.0
    leak_rate_hz: float = 0.0
    frames_per_segment: int = 50
    compression: Literal["blosc-zstd"] | None = "blosc-zstd"
    simulate_events: bool = True
    sampling: Literal["fixed", "adaptive"] = "fixed"
    max_displacement_px: float = 1.0
    keyframe_displacement_px: float | None = None

    def __post_init__(self) -> None:
        if (self.cp is None) != (self.cn is None):
            raise ValueError("SimulatorSettings: give both cp and cn, or neither (then they are drawn)")
        if not 0 < self.contrast_low <= self.contrast_high:
            raise ValueError(
                f"SimulatorSettings: need 0 < contrast_low <= contrast_high, got "
                f"{self.contrast_low}, {self.contrast_high}"
            )
        if self.frames_per_segment < 1:
            raise ValueError(
                f"SimulatorSettings.frames_per_segment must be >= 1, got {self.frames_per_segment}"
            )
        if self.refractory_us < 0:
            raise ValueError(f"SimulatorSettings.refractory_us must be >= 0, got {self.refractory_us}")
        if self.sampling not in ("fixed", "adaptive"):
            raise ValueError(
                f"SimulatorSettings.sampling must be 'fixed' or 'adaptive', got {self.sampling!r}"
            )
        if self.keyframe_displacement_px is not None and (
            self.sampling != "adaptive" or not self.keyframe_displacement_px >= self.max_displacement_px
        ):
            raise ValueError(
                "SimulatorSettings.keyframe_displacement_px needs sampling='adaptive' and a bound >= "
                f"max_displacement_px ({self.max_displacement_px}), got {self.keyframe_displacement_px}"
            )
        if not self.max_displacement_px > 0:
            raise ValueError(
                f"SimulatorSettings.max_displacement_px must be > 0, got {self.max_displacement_px}"
            )

    def render_schedule(self, renderer: SequenceRenderer) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Sample timestamps ``(M,)`` int64 µs of a sequence, and the rendered key frames among them.

        Returns:
            ``(samples, keyframes)``: ``keyframes`` is ``None`` when every sample is rendered.
        """
        if self.sampling == "fixed":
            return torch.as_tensor(renderer.render_timestamps_us, dtype=torch.int64), None
        samples = adaptive_render_timestamps(renderer, max_displacement_px=self.max_displacement_px)
        if self.keyframe_displacement_px is None:
            return samples, None
        keys = adaptive_render_timestamps(renderer, max_displacement_px=self.keyframe_displacement_px)
        return torch.unique(torch.cat([samples, keys])), keys

    def thresholds(self, seed: int) -> tuple[float, float]:
        """``(cp, cn)`` for a sequence: the fixed pair, or one drawn reproducibly from ``seed``."""
        if self.cp is not None and self.cn is not None:
            return float(self.cp), float(self.cn)
        cp, cn = sample_contrast_thresholds(seed, low=self.contrast_low, high=self.contrast_high)
        return float(cp), float(cn)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the settings."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimulatorSettings:
        """Settings from :meth:`to_dict` output (unknown keys raise)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"SimulatorSettings: unknown keys {sorted(unknown)}")
        return cls(**d)

    def simulator(self, cp: float, cn: float, seed: int) -> EventSimulator:
        """An :class:`EventSimulator` with these settings (the fields of :data:`_SIMULATOR_FIELDS`)."""
        return EventSimulator(cp, cn, seed=seed, **{k: getattr(self, k) for k in _SIMULATOR_FIELDS})


#: The :class:`SimulatorSettings` fields that are :class:`EventSimulator` arguments of the same name.
_SIMULATOR_FIELDS = (
    "refractory_us",
    "log_eps",
    "threshold_sigma",
    "shot_noise_rate_hz",
    "hot_pixel_fraction",
    "leak_rate_hz",
)


# ------------------------------------------------------------------------------------------ helpers
def _same_settings(stored: Any, settings: SimulatorSettings) -> bool:
    """Whether stored settings (a dict, possibly written before a field existed) equal ``settings``."""
    try:
        return isinstance(stored, dict) and SimulatorSettings.from_dict(stored) == settings
    except (TypeError, ValueError):
        return False


def read_meta(sequence_dir: str | os.PathLike) -> dict[str, Any]:
    """Read and check the ``meta.json`` of a simulated sequence (``formats.tartanair.read_meta``).

    Raises:
        FileNotFoundError: if there is no ``meta.json``.
        DataFormatError: if it is not valid JSON or a required field is missing or wrong.
    """
    return tfmt.read_meta(Path(sequence_dir) / "meta.json")


def _write_ground_truth(renderer: SequenceRenderer, seq_dir: Path, progress: bool) -> None:
    """Write images, depth, flow (skipping files that exist), poses and timestamps."""
    n = len(renderer.gt_timestamps_us)
    poses = []
    for i in tqdm(range(n), desc=f"{renderer.spec.name}: ground truth", disable=not progress, leave=False):
        img_p = seq_dir / f"image_{CAMERA}" / tfmt.image_name(i, CAMERA)
        depth_p = seq_dir / f"depth_{CAMERA}" / tfmt.depth_name(i, CAMERA)
        flow_p = seq_dir / f"flow_{CAMERA}" / tfmt.flow_name(i, i + 1)
        need_flow = i < n - 1 and not flow_p.is_file()
        if img_p.is_file() and depth_p.is_file() and not need_flow:
            poses.append(
                torch.as_tensor(renderer.pose(int(renderer.gt_timestamps_us[i])), dtype=torch.float64)
            )
            continue
        gt = renderer.ground_truth(i)
        poses.append(torch.as_tensor(gt["T_world_cam"], dtype=torch.float64))
        if not img_p.is_file():
            tfmt.write_image(img_p, torch.as_tensor(renderer.frame(i)).to(torch.uint8).cpu().numpy())
        if not depth_p.is_file():
            tfmt.write_depth_png(depth_p, torch.as_tensor(gt["depth"]).float().cpu().numpy())
        if need_flow:
            tfmt.write_flow_png(
                flow_p,
                torch.as_tensor(gt["flow"]).float().cpu().numpy(),
                torch.as_tensor(gt["flow_valid"]).bool().cpu().numpy(),
            )
    tfmt.write_poses(seq_dir / f"pose_{CAMERA}.txt", torch.stack(poses).numpy())
    tfmt.write_timestamps(seq_dir / f"timestamps_{CAMERA}.txt", renderer.gt_timestamps_us)


def _to_frame(image: torch.Tensor) -> torch.Tensor:
    """Rendered float image in [0, 1] -> uint8 frame as an 8-bit sensor readout would give."""
    return image.clamp(0, 1).mul(255).round().to(torch.uint8)


def _simulate_events(
    renderer: SequenceRenderer,
    seq_dir: Path,
    settings: SimulatorSettings,
    cp: float,
    cn: float,
    seed: int,
    device: torch.device,
    progress: bool,
) -> tuple[Path, int, int]:
    """Simulate the events of a sequence segment by segment (resumable) and assemble ``events.h5``.

    Returns:
        ``(events.h5 path, number of events, number of rendered samples)``.
    """
    partial = seq_dir / "_sim"
    partial.mkdir(parents=True, exist_ok=True)
    state_path = partial / "state.pt"
    schedule_path = partial / "schedule.pt"
    if schedule_path.is_file():
        schedule = torch.load(schedule_path, map_location="cpu", weights_only=True)
        ts, keys = schedule["samples"], schedule["keyframes"]
    else:
        ts, keys = settings.render_schedule(renderer)
        torch_save_atomic({"samples": ts, "keyframes": keys}, schedule_path)
    source = renderer if keys is None else KeyframeReprojector(renderer, keys)
    height, width = renderer.spec.height, renderer.spec.width
    sim = settings.simulator(cp, cn, seed)
    seg_len = settings.frames_per_segment
    if state_path.is_file():
        state = torch.load(state_path, map_location="cpu", weights_only=True)
        sim.load_state_dict(state["simulator"])
        next_frame, segment = int(state["next_frame"]), int(state["segment"])
    else:
        first = source.render_images(ts[:1])[0]
        sim.reset(_to_frame(torch.as_tensor(first)).to(device), int(ts[0]))
        next_frame, segment = 1, 0
    bar = tqdm(
        total=len(ts),
        initial=next_frame,
        desc=f"{renderer.spec.name}: events",
        unit="frame",
        disable=not progress,
        leave=False,
    )
    while next_frame < len(ts):
        stop = min(next_frame + seg_len, len(ts))
        chunk_ts = ts[next_frame:stop]
        images = torch.as_tensor(source.render_images(chunk_ts))
        pieces = [sim.step(_to_frame(images[k]).to(device), int(chunk_ts[k])) for k in range(len(chunk_ts))]
        seg_events = Events.concat(pieces) if pieces else Events.empty(height, width)
        write_events(partial / f"events_{segment:05d}.h5", seg_events.to("cpu"), compression=None)
        next_frame, segment = stop, segment + 1
        torch_save_atomic(
            {"simulator": sim.state_dict(), "next_frame": next_frame, "segment": segment}, state_path
        )
        bar.update(len(chunk_ts))
    bar.close()
    out = seq_dir / f"events_{CAMERA}" / "events.h5"
    out.parent.mkdir(parents=True, exist_ok=True)
    with EventWriter(out, height=height, width=width, compression=settings.compression) as w:
        for k in range(segment):
            with EventReader(partial / f"events_{k:05d}.h5") as r:
                for chunk in r.iter_chunks():
                    w.append(chunk)
        count = len(w)
    return out, count, len(ts)


def write_sequence(
    spec: SequenceSpec,
    root: str | os.PathLike,
    settings: SimulatorSettings | None = None,
    device: torch.device | str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Render ``spec``, simulate its events and write the sequence folder ``root/spec.name``.

    A finished folder (``meta.json`` complete, same spec and settings) is left as it is; an unfinished
    one is resumed (see the module docstring).

    Args:
        spec: the sequence (scene, trajectory, lighting, resolution, rates).
        root: dataset root; the sequence goes to ``root / spec.name``.
        settings: simulator settings (defaults: the thesis').
        device: where the simulator runs (the renderer follows its own device handling).
        progress: show progress bars.
        overwrite: replace a finished folder made with a different spec or settings instead of raising.

    Returns:
        The summary written into ``meta.json`` plus ``"path"`` and ``"skipped"``.

    Raises:
        EvoToolkitError: if the folder holds a finished sequence with another spec/settings and
            ``overwrite`` is false.
    """
    settings = settings or SimulatorSettings()
    device = torch.device(device) if device is not None else torch.device("cpu")
    final_dir = Path(root) / spec.name
    if (final_dir / "meta.json").is_file():
        meta = read_meta(final_dir)
        same = meta.get("spec") == spec.to_dict() and _same_settings(meta.get("settings"), settings)
        if same and meta.get("complete"):
            return {**meta, "path": str(final_dir), "skipped": True}
        if not overwrite:
            raise EvoToolkitError(
                f"{final_dir} holds a finished sequence made with another spec or settings; "
                "pass overwrite=True (CLI: --overwrite) to replace it"
            )
    elif final_dir.exists() and not overwrite:
        raise EvoToolkitError(f"{final_dir} exists but is not a finished simulated sequence (no meta.json)")
    seq_dir = Path(root) / f".{spec.name}.partial"
    spec_file = seq_dir / "_sim" / "job.json"
    if spec_file.is_file() and json.loads(spec_file.read_text()) != {
        "spec": spec.to_dict(),
        "settings": settings.to_dict(),
    }:
        shutil.rmtree(seq_dir)  # an unfinished run of another spec: start again
    spec_file.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(spec_file, {"spec": spec.to_dict(), "settings": settings.to_dict()}, sort_keys=True)
    renderer = SequenceRenderer(spec)
    cp, cn = settings.thresholds(spec.seed)
    _write_ground_truth(renderer, seq_dir, progress)
    if settings.simulate_events:
        events_path, count, num_samples = _simulate_events(
            renderer, seq_dir, settings, cp, cn, spec.seed, device, progress
        )
        events_file: str | None = str(events_path.relative_to(seq_dir))
    else:
        count, events_file, num_samples = 0, None, len(renderer.gt_timestamps_us)
    duration_s = (int(renderer.render_timestamps_us[-1]) - int(renderer.render_timestamps_us[0])) * 1e-6
    meta = {
        "complete": True,
        "spec": spec.to_dict(),
        "settings": settings.to_dict(),
        "camera": CAMERA,
        "height": spec.height,
        "width": spec.width,
        "intrinsics": [float(v) for v in renderer.camera.as_vector()],
        "simulator": {
            "cp": cp,
            "cn": cn,
            "refractory_us": settings.refractory_us,
            "log_eps": settings.log_eps,
            "render_rate_hz": spec.render_rate_hz,
            "sampling": settings.sampling,
        },
        "num_frames": len(renderer.gt_timestamps_us),
        "num_rendered_frames": num_samples,
        "num_events": count,
        "duration_s": duration_s,
        "events_per_pixel_per_s": count / max(duration_s, 1e-9) / (spec.height * spec.width),
        "events_file": events_file,
        "images": "frame camera (exposure blur, shot/read noise, 8-bit); events from ideal renders",
    }
    tfmt.write_meta(seq_dir / "meta.json", meta)
    meta = read_meta(seq_dir)
    shutil.rmtree(seq_dir / "_sim", ignore_errors=True)
    replace_dir(seq_dir, final_dir)  # replaces a different finished sequence when overwrite=True
    return {**meta, "path": str(final_dir), "skipped": False}


# --------------------------------------------------------------------------------- dataset specs
def make_sequence_specs(
    num_sequences: int,
    seed: int = 0,
    duration_s: float = 2.0,
    height: int = 480,
    width: int = 640,
    fov_deg: float = 90.0,
    speeds: Sequence[str] = ("slow", "fast", "aggressive"),
    lightings: Sequence[str] = ("bright", "dim", "low_light", "flicker", "hdr"),
    render_rate_hz: float = 1000.0,
    gt_rate_hz: float = 10.0,
    prefix: str = "seq",
) -> list[SequenceSpec]:
    """Specs for a varied dataset: speed and lighting presets cycled, one seed per sequence.

    Sequence ``k`` gets ``speeds[k % len(speeds)]``, ``lightings[k % len(lightings)]`` (with the
    default 3 speeds and 5 lightings, the first 15 sequences cover every combination once) and seed
    ``seed * 100_003 + k`` (so datasets made with different seeds do not share scenes).
    """
    if num_sequences < 1:
        raise ValueError(f"num_sequences must be >= 1, got {num_sequences}")
    if not speeds or not lightings:
        raise ValueError("speeds and lightings must not be empty")
    specs = []
    for k in range(num_sequences):
        speed = speeds[k % len(speeds)]
        lighting = lightings[k % len(lightings)]
        specs.append(
            SequenceSpec(
                name=f"{prefix}_{k:03d}_{speed}_{lighting}",
                seed=seed * 100_003 + k,
                height=height,
                width=width,
                fov_deg=fov_deg,
                duration_s=duration_s,
                speed=speed,
                lighting=lighting,
                render_rate_hz=render_rate_hz,
                gt_rate_hz=gt_rate_hz,
            )
        )
    return specs


def sequence_spec_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`make_sequence_specs` among ``options``, picked by name.

    For callers that hold the dataset's options in one flat mapping (a command's parsed arguments, a
    datamodule's hyper-parameters); the other keys are left out.

    Example:
        >>> sequence_spec_options({"seed": 3, "height": 24, "num_bins": 15, "refractory_us": 0})
        {'seed': 3, 'height': 24}
    """
    return {k: v for k, v in options.items() if k in _SPEC_OPTIONS}


_SPEC_OPTIONS = frozenset(inspect.signature(make_sequence_specs).parameters) - {"num_sequences"}


# ------------------------------------------------------------------------ Lightning (Trainer.predict)
class SequenceSpecDataset(Dataset):
    """A dataset of sequence specs (as dicts), one item per sequence to simulate."""

    def __init__(self, specs: Sequence[SequenceSpec]) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("SequenceSpecDataset: sequence names must be unique")
        self.specs = [s.to_dict() for s in specs]

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return dict(self.specs[index])


class SimulationTask(L.LightningModule):
    """``predict_step`` = write one sequence folder, on the device Lightning gives this rank."""

    def __init__(
        self, output_root: str, settings: dict[str, Any] | None = None, progress: bool = True
    ) -> None:
        super().__init__()
        self.output_root = str(output_root)
        self.settings = SimulatorSettings.from_dict(settings or {})
        self.progress = progress

    def predict_step(self, batch: dict[str, Any], batch_idx: int = 0) -> dict[str, Any]:
        """Predictions for one batch."""
        spec = SequenceSpec.from_dict(batch)
        summary = write_sequence(
            spec, self.output_root, self.settings, device=self.device, progress=self.progress
        )
        return {
            k: summary[k] for k in ("path", "num_events", "num_frames", "skipped", "events_per_pixel_per_s")
        } | {
            "name": spec.name,
            "cp": summary["simulator"]["cp"],
            "cn": summary["simulator"]["cn"],
        }


class DatasetIndexWriter(BasePredictionWriter):
    """Record one JSON line per finished sequence (per rank) and merge them into ``index.json``."""

    def __init__(self, output_root: str) -> None:
        super().__init__(write_interval="batch")
        self.output_root = Path(output_root)

    def write_on_batch_end(
        self, trainer, pl_module, prediction, batch_indices, batch, batch_idx, dataloader_idx
    ):
        """Append the finished sequence's summary to this rank's index file."""
        self.output_root.mkdir(parents=True, exist_ok=True)
        with open(self.output_root / f".index_rank{trainer.global_rank}.jsonl", "a") as fh:
            fh.write(json.dumps(prediction, sort_keys=True) + "\n")

    def on_predict_epoch_end(self, trainer, pl_module) -> None:
        """Merge every rank's summaries into ``index.json`` (rank 0, after a barrier)."""
        trainer.strategy.barrier()
        if trainer.global_rank != 0:
            return
        rows: dict[str, dict] = {}
        index = self.output_root / "index.json"
        if index.is_file():
            rows = {r["name"]: r for r in json.loads(index.read_text())["sequences"]}
        for part in sorted(self.output_root.glob(".index_rank*.jsonl")):
            for line in part.read_text().splitlines():
                if line.strip():
                    r = json.loads(line)
                    rows[r["name"]] = r
            part.unlink()
        write_json_atomic(
            index, {"format": META_FORMAT, "sequences": [rows[k] for k in sorted(rows)]}, sort_keys=True
        )


def simulate_dataset(
    specs: Sequence[SequenceSpec],
    output_root: str | os.PathLike,
    settings: SimulatorSettings | None = None,
    accelerator: str = "cpu",
    devices: int | str = 1,
    strategy: str = "auto",
    num_nodes: int = 1,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Write a whole dataset through ``Trainer.predict`` (shards over devices/nodes with DDP).

    Returns:
        One summary dict per sequence handled by this rank (also merged into ``output_root/index.json``).
    """
    settings = settings or SimulatorSettings()
    root = Path(output_root)
    task = SimulationTask(str(root), settings.to_dict(), progress=progress)
    loader = DataLoader(SequenceSpecDataset(specs), batch_size=None, shuffle=False, num_workers=0)
    trainer = L.Trainer(
        accelerator=accelerator,
        devices=devices,
        strategy=strategy,
        num_nodes=num_nodes,
        logger=False,
        enable_checkpointing=False,
        enable_model_summary=False,
        enable_progress_bar=progress,
        callbacks=[DatasetIndexWriter(str(root))],
        inference_mode=True,
    )
    preds = trainer.predict(task, dataloaders=loader, return_predictions=True)
    return list(preds or [])
