from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure

from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.viz import plot_events_per_pixel_rate, plot_flow_magnitude_histogram, plot_trajectories


def helix(n=50):
    s = np.linspace(0, 2 * np.pi, n)
    return np.stack([np.cos(s), 0.1 * s, np.sin(s) + s], axis=1)


class TestPlotTrajectories:
    def test_smoke_and_save(self, tmp_path):
        est = helix()
        ref = est + 0.05
        path = tmp_path / "plots" / "traj.png"
        fig = plot_trajectories(est, ref, labels=["ours", "gt"], timestamps_s=np.arange(50) * 0.05,
                                title="demo", path=path)
        assert isinstance(fig, Figure)
        assert len(fig.axes) == 4
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert [p.name for p in path.parent.iterdir()] == ["traj.png"]  # no temporary file left

    def test_feature_plane(self):
        est = helix()
        for plane, (h, v) in {"xz": (0, 2), "xy": (0, 1), "zy": (2, 1)}.items():
            fig = plot_trajectories(torch.from_numpy(est), plane=plane)
            line = fig.axes[0].lines[0]
            np.testing.assert_allclose(line.get_xdata(), est[:, h])
            np.testing.assert_allclose(line.get_ydata(), est[:, v])
        fig = plot_trajectories(est)
        np.testing.assert_allclose(fig.axes[3].lines[0].get_ydata(), est[:, 2])  # z against sample index

    def test_feature_several_estimates(self):
        est = helix()
        fig = plot_trajectories([est, est * 1.1], est, labels=["a", "b", "gt"])
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert labels == ["a", "b", "gt"]

    def test_exception(self):
        with pytest.raises(ShapeError, match="estimate_positions"):
            plot_trajectories(np.zeros((5, 2)))
        with pytest.raises(ShapeError, match="timestamps_s"):
            plot_trajectories(helix(), timestamps_s=np.arange(3))
        with pytest.raises(ValueError, match="plane"):
            plot_trajectories(helix(), plane="xx")
        with pytest.raises(ValueError, match="labels"):
            plot_trajectories([helix(), helix()], labels=["one"])

    def test_no_pyplot_import(self):
        code = "import sys, evo_toolkit.viz; print('matplotlib.pyplot' in sys.modules)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert out.stdout.strip() == "False"


class TestStatisticsPlots:
    def test_flow_histogram(self, tmp_path, rng):
        flow = torch.randn(2, 2, 8, 8, generator=rng)
        valid = torch.rand(2, 8, 8, generator=rng) > 0.3
        fig = plot_flow_magnitude_histogram(flow, valid=valid, bins=10, path=tmp_path / "h.png")
        counts = sum(p.get_height() for p in fig.axes[0].patches)
        assert counts == int(valid.sum())
        assert (tmp_path / "h.png").is_file()
        mags = torch.linalg.vector_norm(flow, dim=1)
        fig2 = plot_flow_magnitude_histogram(mags, kind="magnitude", bins=10, log_scale=False)
        assert sum(p.get_height() for p in fig2.axes[0].patches) == mags.numel()
        with pytest.raises(ShapeError, match="valid"):
            plot_flow_magnitude_histogram(flow, valid=valid[0])
        with pytest.raises(ShapeError, match="flow"):
            plot_flow_magnitude_histogram(mags[0])
        with pytest.raises(ValueError, match="bins"):
            plot_flow_magnitude_histogram(flow, bins=0)

    def test_rate_image(self, tmp_path):
        img = np.zeros((6, 8))
        img[2, 3] = 40.0
        img[1, 1] = 2.0
        for log in (False, True):
            fig = plot_events_per_pixel_rate(img, log_scale=log, path=tmp_path / f"r{log}.png")
            assert len(fig.axes) == 2  # image + colour bar
        with pytest.raises(ShapeError):
            plot_events_per_pixel_rate(np.zeros((2, 2, 2)))


class TestSamplePreview:
    def test_panels_and_file(self, tmp_path):
        from evo_toolkit.viz import plot_sample_preview

        sample = {
            "voxel_t0": torch.randn(15, 16, 20),
            "voxel_t1": torch.randn(15, 16, 20),
            "image_t1": torch.rand(1, 16, 20),
            "flow": torch.randn(2, 16, 20),
            "flow_valid": torch.rand(16, 20) > 0.3,
            "sequence": "s",
            "index": 3,
        }
        fig = plot_sample_preview(sample, tmp_path / "p.png")
        assert len(fig.axes) == 4 and (tmp_path / "p.png").stat().st_size > 1000
        assert len(plot_sample_preview({"voxel_t1": sample["voxel_t1"]}).axes) == 1
        with pytest.raises(KeyError, match="voxel_t1"):
            plot_sample_preview({"flow": sample["flow"]})
