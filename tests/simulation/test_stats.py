"""Dataset statistics over a TartanAir-v2-style folder with events.h5 and flow PNGs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evo_toolkit.events import Events
from evo_toolkit.events.h5 import write_events
from evo_toolkit.formats import tartanair as tfmt
from evo_toolkit.simulation.stats import FLOW_BIN_EDGES_PX, dataset_stats, sequence_stats
from evo_toolkit.utils.errors import DataFormatError

H, W = 6, 8


def _make_sequence(root, name="s0", flow_value=(3.0, 4.0)):
    seq = root / name
    # 5 events: pixel (1, 2) x3, pixel (7, 5) x2; 0.5 s span; 3 positive
    ev = Events.from_numpy(
        [1, 1, 7, 1, 7],
        [2, 2, 5, 2, 5],
        [0, 100_000, 200_000, 300_000, 500_000],
        [1, -1, 1, 1, -1],
        height=H,
        width=W,
    )
    write_events(seq / "events_lcam_front" / "events.h5", ev)
    flow = np.zeros((2, H, W), np.float32)
    flow[0], flow[1] = flow_value
    valid = np.ones((H, W), bool)
    valid[0] = False  # one invalid row
    tfmt.write_flow_png(seq / "flow_lcam_front" / tfmt.flow_name(0, 1), flow, valid)
    return seq


class TestSequenceStats:
    def test_feature(self, tmp_path):
        st = sequence_stats(_make_sequence(tmp_path), rate_bin_us=100_000)
        assert (st.height, st.width, st.num_events, st.num_positive) == (H, W, 5, 3)
        assert st.duration_s == pytest.approx(0.5)
        assert (
            st.events_per_pixel[2, 1] == 3
            and st.events_per_pixel[5, 7] == 2
            and st.events_per_pixel.sum() == 5
        )
        assert st.events_per_pixel_per_s == pytest.approx(5 / 0.5 / (H * W))
        assert st.event_rate_hz.tolist() == pytest.approx([10.0, 10.0, 10.0, 10.0, 0.0, 10.0])
        # |(3, 4)| = 5 px over the (H-1)*W valid pixels
        assert st.flow_count == (H - 1) * W and st.flow_mean_px == pytest.approx(5.0, abs=1e-3)
        assert st.flow_hist.sum() == (H - 1) * W
        assert st.flow_hist[np.searchsorted(FLOW_BIN_EDGES_PX, 5.0, side="right") - 1] == (H - 1) * W
        s = st.summary()
        assert s["active_pixel_fraction"] == pytest.approx(2 / (H * W)) and s["positive_fraction"] == 0.6

    def test_chunked_equals_one_pass(self, tmp_path):
        seq = _make_sequence(tmp_path)
        a, b = sequence_stats(seq, chunk_events=2), sequence_stats(seq)
        np.testing.assert_array_equal(a.events_per_pixel, b.events_per_pixel)
        np.testing.assert_array_equal(a.event_rate_hz, b.event_rate_hz)

    def test_exception(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="events_lcam_front"):
            sequence_stats(tmp_path)
        with pytest.raises(ValueError, match="rate_bin_us"):
            sequence_stats(_make_sequence(tmp_path), rate_bin_us=0)
        seq = _make_sequence(tmp_path, "s1")
        tfmt.write_flow_png(
            seq / "flow_lcam_front" / tfmt.flow_name(1, 2),
            np.zeros((2, 3, 3), np.float32),
            np.ones((3, 3), bool),
        )
        with pytest.raises(DataFormatError, match="000001_000002_flow.png"):
            sequence_stats(seq)


class TestDatasetStats:
    def test_writes_json_and_plots(self, tmp_path):
        _make_sequence(tmp_path / "data", "a")
        _make_sequence(tmp_path / "data", "b", flow_value=(0.0, 1.0))
        stats = dataset_stats(tmp_path / "data", output=tmp_path / "out", progress=False)
        assert [s.name for s in stats] == ["a", "b"]
        doc = json.loads((tmp_path / "out" / "stats.json").read_text())
        assert doc["dataset"]["num_events"] == 10
        assert doc["dataset"]["flow_mean_px"] == pytest.approx(3.0, abs=1e-3)
        assert sum(doc["dataset"]["rate_hist"]) == 2 * H * W  # every pixel of both sequences
        for name in ("stats_a.png", "stats_b.png", "stats_dataset.png", "stats_distributions.png"):
            assert (tmp_path / "out" / name).stat().st_size > 1000

    def test_overlay_of_datasets(self, tmp_path):
        from evo_toolkit.simulation.stats import plot_distributions

        a = dataset_stats(_make_sequence(tmp_path / "d1", "a").parent, progress=False)
        b = dataset_stats(_make_sequence(tmp_path / "d2", "b", flow_value=(0.0, 1.0)).parent, progress=False)
        path = plot_distributions({"first": a, "second": b}, tmp_path / "overlay.png")
        assert path.stat().st_size > 1000
        with pytest.raises(ValueError):
            plot_distributions({}, tmp_path / "none.png")

    def test_rate_hist(self, tmp_path):
        st = sequence_stats(_make_sequence(tmp_path))
        h = st.rate_hist
        assert h.sum() == H * W and h[0] == H * W - 2  # 46 silent pixels, rates 6 and 4 ev/px/s
        from evo_toolkit.simulation.stats import RATE_BIN_EDGES

        for rate in (6.0, 4.0):
            assert h[np.searchsorted(RATE_BIN_EDGES, rate, side="right") - 1] >= 1

    def test_empty_root(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="no sequence"):
            dataset_stats(tmp_path, progress=False)
