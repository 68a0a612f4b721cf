"""Dataset statistics: events per pixel per second, event rate over time, polarity balance, flow magnitude.

The numbers the thesis reports for its TartanAir-v2 Event dataset (events/px/s, flow-magnitude
distribution), computed by streaming over a sequence folder written by
:mod:`evo_toolkit.simulation.writer` (or any TartanAir-v2-style folder with ``events_<cam>/events.h5``
and ``flow_<cam>/*.png``), never loading a whole event file. Plots are written with matplotlib
(``Figure`` objects, no GUI backend).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evo_toolkit.events.h5 import EventReader
from evo_toolkit.formats import tartanair as tfmt
from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import write_json_atomic
from evo_toolkit.viz.trajectory import save_figure

__all__ = [
    "FLOW_BIN_EDGES_PX",
    "RATE_BIN_EDGES",
    "SequenceStats",
    "dataset_stats",
    "plot_dataset_stats",
    "plot_distributions",
    "plot_sequence_stats",
    "sequence_stats",
]

#: Events-per-pixel-per-second histogram bin edges (log-spaced, 0.01 to 10^4 ev/px/s; a first bin [0, 0.01)
#: holds silent pixels, the last is open).
RATE_BIN_EDGES = np.concatenate([[0.0], np.logspace(-2, 4, 61), [np.inf]])

#: Flow-magnitude histogram bin edges in px (per ground-truth interval); the last bin is open.
FLOW_BIN_EDGES_PX = np.concatenate([np.arange(0.0, 20.0, 0.5), np.arange(20.0, 100.0, 2.0), [100.0, np.inf]])


@dataclass
class SequenceStats:
    """Statistics of one sequence.

    Attributes:
        name: sequence folder name.
        height, width: sensor size.
        duration_s: time spanned by the events (first to last event) in s.
        num_events: total events; ``num_positive`` of them with p = +1.
        events_per_pixel: ``(H, W)`` int64 event counts.
        rate_bin_us: width of the event-rate bins; ``event_rate_hz``: ``(K,)`` events/s per bin.
        flow_hist: ``(len(FLOW_BIN_EDGES_PX) - 1,)`` int64 counts of valid-pixel flow magnitudes (px
            per ground-truth interval); ``flow_sum``/``flow_count``/``flow_max`` summarise them.
    """

    name: str
    height: int
    width: int
    duration_s: float
    num_events: int
    num_positive: int
    events_per_pixel: np.ndarray
    rate_bin_us: int
    event_rate_hz: np.ndarray
    flow_hist: np.ndarray = field(default_factory=lambda: np.zeros(len(FLOW_BIN_EDGES_PX) - 1, np.int64))
    flow_sum: float = 0.0
    flow_count: int = 0
    flow_max: float = 0.0

    @property
    def rate_hist(self) -> np.ndarray:
        """``(len(RATE_BIN_EDGES) - 1,)`` int64 pixel counts per events/px/s bin (thesis Fig. 3.2)."""
        rate_map = self.events_per_pixel / max(self.duration_s, 1e-12)
        return np.histogram(rate_map, bins=RATE_BIN_EDGES)[0]

    @property
    def events_per_pixel_per_s(self) -> float:
        """Mean events per pixel per second over the whole sensor."""
        return self.num_events / max(self.duration_s, 1e-12) / (self.height * self.width)

    @property
    def positive_fraction(self) -> float:
        """Fraction of events with p = +1 (NaN without events)."""
        return self.num_positive / self.num_events if self.num_events else float("nan")

    @property
    def flow_mean_px(self) -> float:
        """Mean flow magnitude over valid pixels in px (NaN without flow)."""
        return self.flow_sum / self.flow_count if self.flow_count else float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars (no per-pixel arrays)."""
        rate_map = self.events_per_pixel / max(self.duration_s, 1e-12)
        return {
            "name": self.name,
            "height": self.height,
            "width": self.width,
            "duration_s": self.duration_s,
            "num_events": self.num_events,
            "events_per_pixel_per_s": self.events_per_pixel_per_s,
            "events_per_pixel_per_s_median": float(np.median(rate_map)),
            "events_per_pixel_per_s_p99": float(np.percentile(rate_map, 99)),
            "active_pixel_fraction": float((self.events_per_pixel > 0).mean()),
            "positive_fraction": self.positive_fraction,
            "event_rate_hz_peak": float(self.event_rate_hz.max()) if self.event_rate_hz.size else 0.0,
            "flow_mean_px": self.flow_mean_px,
            "flow_max_px": self.flow_max,
            "flow_valid_pixels": self.flow_count,
        }


def sequence_stats(
    sequence_dir: str | os.PathLike,
    camera: str = "lcam_front",
    rate_bin_us: int = 10_000,
    chunk_events: int = 2_000_000,
) -> SequenceStats:
    """Stream over a sequence folder and compute its :class:`SequenceStats`.

    Args:
        sequence_dir: folder with ``events_<camera>/events.h5`` and optionally ``flow_<camera>/*.png``.
        camera: camera name of the TartanAir-v2 layout.
        rate_bin_us: bin width of the event-rate curve in µs.
        chunk_events: events read per chunk (memory bound).

    Raises:
        FileNotFoundError: if the event file is missing.
        DataFormatError: if a flow file is malformed, or its size differs from the sensor's.
    """
    if rate_bin_us <= 0:
        raise ValueError(f"rate_bin_us must be > 0, got {rate_bin_us}")
    seq = Path(sequence_dir)
    ev_path = seq / f"events_{camera}" / "events.h5"
    if not ev_path.is_file():
        raise FileNotFoundError(f"{seq}: no event file {ev_path.relative_to(seq)}")
    with EventReader(ev_path) as reader:
        height, width = reader.sensor_size
        counts = np.zeros(height * width, np.int64)
        rate_counts = np.zeros(0, np.int64)
        n = n_pos = 0
        t_first = t_last = None
        for ev in reader.iter_chunks(chunk_events):
            if len(ev) == 0:
                continue
            x = ev.x.numpy().astype(np.int64)
            y = ev.y.numpy().astype(np.int64)
            t = ev.t.numpy()
            counts += np.bincount(y * width + x, minlength=height * width)
            n += len(ev)
            n_pos += int((ev.p.numpy() > 0).sum())
            t_first = int(t[0]) if t_first is None else t_first
            t_last = int(t[-1])
            b = (t - t_first) // rate_bin_us
            bc = np.bincount(b)
            if len(bc) > len(rate_counts):
                rate_counts = np.pad(rate_counts, (0, len(bc) - len(rate_counts)))
            rate_counts[: len(bc)] += bc
    duration_s = (t_last - t_first) * 1e-6 if n else 0.0
    stats = SequenceStats(
        name=seq.name,
        height=height,
        width=width,
        duration_s=duration_s,
        num_events=n,
        num_positive=n_pos,
        events_per_pixel=counts.reshape(height, width),
        rate_bin_us=rate_bin_us,
        event_rate_hz=rate_counts / (rate_bin_us * 1e-6),
    )
    for flow_path in sorted((seq / f"flow_{camera}").glob("*_flow.png")):
        flow, valid = tfmt.read_flow_png(flow_path)
        if flow.shape[1:] != (height, width):
            raise DataFormatError(f"{flow_path}: flow of size {flow.shape[1:]}, expected {(height, width)}")
        mag = np.sqrt((np.asarray(flow, np.float64) ** 2).sum(0))[np.asarray(valid, bool)]
        stats.flow_hist += np.histogram(mag, bins=FLOW_BIN_EDGES_PX)[0]
        stats.flow_sum += float(mag.sum())
        stats.flow_count += int(mag.size)
        stats.flow_max = max(stats.flow_max, float(mag.max()) if mag.size else 0.0)
    return stats


def dataset_stats(
    root: str | os.PathLike,
    camera: str = "lcam_front",
    output: str | os.PathLike | None = None,
    progress: bool = True,
) -> list[SequenceStats]:
    """Statistics of every sequence folder under ``root`` (those with an event file), optionally written.

    With ``output``, writes ``stats.json`` (per-sequence summaries and the dataset totals),
    ``stats_<sequence>.png`` per sequence and ``stats_dataset.png`` there.

    Raises:
        FileNotFoundError: if ``root`` holds no sequence with ``events_<camera>/events.h5``.
    """
    from tqdm.auto import tqdm

    root = Path(root)
    seqs = sorted(p.parent.parent for p in root.glob(f"**/events_{camera}/events.h5"))
    if not seqs:
        raise FileNotFoundError(f"{root}: no sequence with events_{camera}/events.h5 found")
    all_stats = [sequence_stats(s, camera) for s in tqdm(seqs, desc="statistics", disable=not progress)]
    if output is not None:
        out = Path(output)
        out.mkdir(parents=True, exist_ok=True)
        total_events = sum(s.num_events for s in all_stats)
        flow_count = sum(s.flow_count for s in all_stats)
        doc = {
            "root": str(root),
            "camera": camera,
            "sequences": [s.summary() for s in all_stats],
            "dataset": {
                "num_sequences": len(all_stats),
                "num_events": total_events,
                "events_per_pixel_per_s": _mean_rate(all_stats),
                "flow_mean_px": sum(s.flow_sum for s in all_stats) / flow_count
                if flow_count
                else float("nan"),
                "flow_bin_edges_px": [float(e) for e in FLOW_BIN_EDGES_PX[:-1]] + ["inf"],
                "flow_hist": [int(v) for v in sum(s.flow_hist for s in all_stats)],
                "rate_bin_edges_ev_px_s": [float(e) for e in RATE_BIN_EDGES[:-1]] + ["inf"],
                "rate_hist": [int(v) for v in sum(s.rate_hist for s in all_stats)],
            },
        }
        write_json_atomic(out / "stats.json", doc)
        for s in all_stats:
            plot_sequence_stats(s, out / f"stats_{s.name}.png")
        plot_dataset_stats(all_stats, out / "stats_dataset.png")
        plot_distributions({root.name or str(root): all_stats}, out / "stats_distributions.png")
    return all_stats


def _flow_hist_axes(ax, hist: np.ndarray) -> None:
    edges = FLOW_BIN_EDGES_PX.copy()
    edges[-1] = edges[-2] + 2.0
    total = max(int(hist.sum()), 1)
    ax.bar(edges[:-1], hist / total, width=np.diff(edges), align="edge", color="tab:blue")
    ax.set_xlabel("flow magnitude [px per GT interval] (last bin: >= 100)")
    ax.set_ylabel("fraction of valid pixels")
    ax.set_yscale("log")


def plot_sequence_stats(stats: SequenceStats, path: str | os.PathLike) -> Path:
    """Three panels: events/px/s map, event rate over time, flow-magnitude histogram (PNG at ``path``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 4), layout="constrained")
    ax0, ax1, ax2 = fig.subplots(1, 3)
    rate_map = stats.events_per_pixel / max(stats.duration_s, 1e-12)
    im = ax0.imshow(rate_map, cmap="magma")
    fig.colorbar(im, ax=ax0, label="events / px / s")
    ax0.set_title(f"{stats.name}: {stats.events_per_pixel_per_s:.2f} ev/px/s (mean)")
    ax0.set_axis_off()
    tt = np.arange(len(stats.event_rate_hz)) * stats.rate_bin_us * 1e-6
    ax1.plot(tt, stats.event_rate_hz / 1e6, color="tab:red")
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("event rate [Mev/s]")
    ax1.set_title(f"{stats.num_events:,} events, {100 * stats.positive_fraction:.1f}% positive")
    _flow_hist_axes(ax2, stats.flow_hist)
    ax2.set_title(f"flow: mean {stats.flow_mean_px:.2f} px, max {stats.flow_max:.1f} px")
    return save_figure(fig, path, dpi=110)


def plot_dataset_stats(all_stats: list[SequenceStats], path: str | os.PathLike) -> Path:
    """Dataset panels: events/px/s per sequence (bars) and the pooled flow-magnitude histogram."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4), layout="constrained")
    ax0, ax1 = fig.subplots(1, 2)
    names = [s.name for s in all_stats]
    ax0.bar(range(len(names)), [s.events_per_pixel_per_s for s in all_stats], color="tab:purple")
    ax0.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax0.set_ylabel("events / px / s")
    ax0.set_title("event density per sequence")
    _flow_hist_axes(ax1, sum(s.flow_hist for s in all_stats))
    ax1.set_title("flow magnitude, all sequences")
    return save_figure(fig, path, dpi=110)


def plot_distributions(datasets: dict[str, list[SequenceStats]], path: str | os.PathLike) -> Path:
    """The thesis' Figures 3.2 and 3.3 for one or several datasets, overlaid.

    Left: distribution of events per pixel per second over all pixels of all sequences (log bins;
    silent pixels are the leftmost bar's share). Right: distribution of ground-truth flow magnitude over
    all valid pixels. Each dataset is normalised to fractions, so datasets of different sizes compare.

    Args:
        datasets: label -> the :class:`SequenceStats` of its sequences.
        path: PNG destination.
    """
    from matplotlib.figure import Figure

    if not datasets:
        raise ValueError("plot_distributions: no dataset given")
    fig = Figure(figsize=(12, 4), layout="constrained")
    ax0, ax1 = fig.subplots(1, 2)
    centers = np.sqrt(RATE_BIN_EDGES[1:-2] * RATE_BIN_EDGES[2:-1])  # log-centres of the closed bins
    flow_edges = FLOW_BIN_EDGES_PX.copy()
    flow_edges[-1] = flow_edges[-2] + 2.0
    for label, stats in datasets.items():
        rate = sum(s.rate_hist for s in stats)
        ax0.step(
            np.concatenate([[RATE_BIN_EDGES[1] / 2], centers]),
            rate[:-1] / max(rate.sum(), 1),
            where="mid",
            label=f"{label} (mean {_mean_rate(stats):.2f} ev/px/s)",
        )
        flow = sum(s.flow_hist for s in stats)
        ax1.step(flow_edges[:-1], flow / max(flow.sum(), 1), where="post", label=label)
    ax0.set_xscale("log")
    ax0.set_xlabel("events / pixel / s")
    ax0.set_ylabel("fraction of pixels")
    ax0.set_title("events per pixel per second (Fig. 3.2)")
    ax0.legend(fontsize=8)
    ax1.set_yscale("log")
    ax1.set_xlabel("flow magnitude [px per GT interval] (last bin: >= 100)")
    ax1.set_ylabel("fraction of valid pixels")
    ax1.set_title("optical-flow magnitude (Fig. 3.3)")
    ax1.legend(fontsize=8)
    return save_figure(fig, path, dpi=110)


def _mean_rate(stats: list[SequenceStats]) -> float:
    px_s = sum(s.duration_s * s.height * s.width for s in stats)
    return sum(s.num_events for s in stats) / px_s if px_s else float("nan")
