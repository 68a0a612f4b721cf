"""``evo-toolkit simulate``: a simulated event dataset (TartanAir-v2-style folders + events.h5)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["simulate_command"]


def simulate_command(
    output: str,
    num_sequences: int = 4,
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
    contrast_range: tuple[float, float] = (0.15, 1.0),
    refractory_us: int = 1000,
    log_eps: float = 1e-3,
    threshold_sigma: float = 0.0,
    shot_noise_rate_hz: float = 0.0,
    hot_pixel_fraction: float = 0.0,
    leak_rate_hz: float = 0.0,
    compression: str | None = "blosc-zstd",
    sampling: str = "fixed",
    max_displacement_px: float = 1.0,
    keyframe_displacement_px: float | None = None,
    accelerator: str = "cpu",
    devices: str = "1",
    strategy: str = "auto",
    num_nodes: int = 1,
) -> list[dict[str, Any]]:
    """Write ``num_sequences`` simulated sequences under ``output`` (finished ones reused), a line each.

    The sequence specs come from :func:`evo_toolkit.simulation.writer.make_sequence_specs`, the
    simulator settings from the contrast and noise arguments; simulation runs as ``Trainer.predict``
    (``accelerator``/``devices``/``strategy``/``num_nodes``), so it shards across devices.

    Returns:
        One summary row per sequence (:func:`evo_toolkit.simulation.writer.simulate_dataset`).
    """
    from evo_toolkit.simulation.writer import SimulatorSettings, make_sequence_specs, simulate_dataset

    settings = SimulatorSettings(
        contrast_low=contrast_range[0],
        contrast_high=contrast_range[1],
        refractory_us=refractory_us,
        log_eps=log_eps,
        threshold_sigma=threshold_sigma,
        shot_noise_rate_hz=shot_noise_rate_hz,
        hot_pixel_fraction=hot_pixel_fraction,
        leak_rate_hz=leak_rate_hz,
        compression=compression,
        sampling=sampling,
        max_displacement_px=max_displacement_px,
        keyframe_displacement_px=keyframe_displacement_px,
    )
    specs = make_sequence_specs(
        num_sequences,
        seed=seed,
        duration_s=duration_s,
        height=height,
        width=width,
        fov_deg=fov_deg,
        speeds=speeds,
        lightings=lightings,
        render_rate_hz=render_rate_hz,
        gt_rate_hz=gt_rate_hz,
        prefix=prefix,
    )
    rows = simulate_dataset(
        specs,
        output,
        settings,
        accelerator=accelerator,
        devices=devices,
        strategy=strategy,
        num_nodes=num_nodes,
    )
    for r in rows:
        state = "reused" if r["skipped"] else "written"
        print(
            f"{r['name']}: {r['num_events']:,} events, {r['num_frames']} GT frames, "
            f"{r['events_per_pixel_per_s']:.2f} ev/px/s, Cp={r['cp']:.3f} Cn={r['cn']:.3f} ({state})"
        )
    print(f"dataset: {output} (index.json lists the sequences)")
    return rows
