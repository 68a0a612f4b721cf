"""``evo-toolkit simulate``: a simulated event dataset (TartanAir-v2-style folders + events.h5)."""

from __future__ import annotations

from typing import Any

__all__ = ["simulate_command"]


def simulate_command(
    output: str,
    num_sequences: int = 4,
    contrast_range: tuple[float, float] = (0.15, 1.0),
    accelerator: str = "cpu",
    devices: str = "1",
    strategy: str = "auto",
    num_nodes: int = 1,
    **options: Any,
) -> list[dict[str, Any]]:
    """Write ``num_sequences`` simulated sequences under ``output`` (finished ones reused), a line each.

    Simulation runs as ``Trainer.predict`` (:func:`evo_toolkit.simulation.writer.simulate_dataset`),
    so it shards across devices.

    Args:
        output: the dataset root.
        num_sequences: how many sequences.
        contrast_range: ``(low, high)`` of the drawn positive threshold (``contrast_low`` /
            ``contrast_high`` of :class:`~evo_toolkit.simulation.writer.SimulatorSettings`).
        accelerator: Lightning accelerator (``"cpu"``, ``"gpu"``, ``"auto"``).
        devices: Lightning devices.
        strategy: Lightning strategy (``"ddp"`` shards the sequences).
        num_nodes: Lightning nodes.
        **options: by name, the keyword arguments of
            :func:`~evo_toolkit.simulation.writer.make_sequence_specs` (``seed``, ``duration_s``,
            ``height``, ``width``, ``speeds``, ``render_rate_hz``, ...) and the other fields of
            :class:`~evo_toolkit.simulation.writer.SimulatorSettings` (``refractory_us``, ``log_eps``,
            the noise rates, ``compression``, ``sampling``, ...); their defaults where left out.

    Returns:
        One summary row per sequence (:func:`evo_toolkit.simulation.writer.simulate_dataset`).

    Raises:
        TypeError: for an option that is neither.
    """
    from evo_toolkit.simulation.writer import (
        SimulatorSettings,
        make_sequence_specs,
        sequence_spec_options,
        simulate_dataset,
    )

    spec_options = sequence_spec_options(options)
    settings_options = {k: v for k, v in options.items() if k not in spec_options}
    low, high = contrast_range
    settings = SimulatorSettings(contrast_low=low, contrast_high=high, **settings_options)
    specs = make_sequence_specs(num_sequences, **spec_options)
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
