"""``evo-toolkit stats``: dataset statistics (events/px/s, event rate, flow magnitude), JSON and plots."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["stats_command"]


def stats_command(
    roots: Sequence[str],
    labels: Sequence[str] | None = None,
    output: str | None = None,
    camera: str = "lcam_front",
) -> dict[str, list[Any]]:
    """Statistics of each dataset root, printed and written; several roots are overlaid in one plot.

    Args:
        roots: dataset roots (searched for ``events_<camera>/events.h5``).
        labels: one label per root (default: the folder names).
        output: where ``stats.json`` and the plots go (default ``ROOT/stats`` of the first root; with
            several roots one sub-folder per label).
        camera: the camera folder suffix.

    Returns:
        label -> per-sequence statistics (:func:`evo_toolkit.simulation.stats.dataset_stats`).

    Raises:
        ValueError: if ``labels`` does not have one entry per root.
    """
    from evo_toolkit.simulation.stats import dataset_stats, plot_distributions

    paths = [Path(r) for r in roots]
    names = list(labels) if labels else [r.name or str(r) for r in paths]
    if len(names) != len(paths):
        raise ValueError(f"--labels: {len(names)} labels for {len(paths)} datasets")
    out = Path(output) if output else paths[0] / "stats"
    per_dataset = {}
    for root, label in zip(paths, names, strict=True):
        sub = out if len(paths) == 1 else out / label
        per_dataset[label] = dataset_stats(root, camera=camera, output=sub, progress=True)
        print(f"== {label} ({root})")
        print(f"{'sequence':40s} {'events':>12s} {'ev/px/s':>9s} {'flow mean px':>13s}")
        for s in per_dataset[label]:
            print(f"{s.name:40s} {s.num_events:12,d} {s.events_per_pixel_per_s:9.2f} {s.flow_mean_px:13.2f}")
    if len(paths) > 1:
        plot_distributions(per_dataset, out / "stats_distributions.png")
    print(f"written: {out} (stats.json, stats_distributions.png = thesis Figs. 3.2/3.3, per-sequence plots)")
    return per_dataset
