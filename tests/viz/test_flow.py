from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.viz import flow_to_color, make_colorwheel


def raft_semantics_numpy(u, v):
    """RAFT flow_compute_color, re-written in float64 numpy (u, v already normalised)."""
    wheel = make_colorwheel(dtype=torch.float64).numpy()
    ncols = wheel.shape[0]
    rad = np.sqrt(u**2 + v**2)
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1) / 2 * (ncols - 1) + 1
    k0 = np.floor(fk).astype(np.int64)
    k1 = k0 + 1
    k1[k1 == ncols] = 1
    f = fk - k0
    out = np.zeros((*u.shape, 3), np.uint8)
    for i in range(3):
        col = (1 - f) * wheel[k0, i] / 255.0 + f * wheel[k1, i] / 255.0
        col = np.where(rad <= 1, 1 - rad * (1 - col), col * 0.75)
        out[..., i] = np.floor(255 * col)
    return out


def color_of(u, v, **kw):
    flow = torch.tensor([u, v], dtype=torch.float32).view(2, 1, 1)
    return flow_to_color(flow, **kw)[0, 0].tolist()


class TestColorwheel:
    def test_cardinality(self):
        wheel = make_colorwheel()
        assert wheel.shape == (55, 3) and wheel.dtype == torch.float32

    def test_feature_segments(self):
        wheel = make_colorwheel(dtype=torch.float64)
        starts = {0: (255, 0, 0), 15: (255, 255, 0), 21: (0, 255, 0), 25: (0, 255, 255), 36: (0, 0, 255),
                  49: (255, 0, 255)}
        for i, rgb in starts.items():
            assert wheel[i].tolist() == list(rgb), i
        assert wheel[1].tolist() == [255, math.floor(255 / 15), 0]
        assert wheel[54].tolist() == [255, 0, 255 - math.floor(255 * 5 / 6)]
        assert bool((wheel.max(dim=1).values == 255).all())


class TestFlowToColor:
    def test_smoke(self):
        flow = torch.randn(2, 5, 7)
        for out in ("uint8", "float"):
            for m in (None, 3.0):
                img = flow_to_color(flow, max_flow_px=m, output=out)
                assert img.shape == (5, 7, 3)

    def test_cardinality(self):
        flow = torch.randn(3, 2, 4, 6)
        img = flow_to_color(flow)
        assert img.shape == (3, 3, 4, 6) and img.dtype == torch.uint8
        assert flow_to_color(flow[0]).shape == (4, 6, 3)
        assert flow_to_color(flow, output="float").dtype == torch.float32

    def test_exception(self):
        with pytest.raises(ShapeError, match="flow"):
            flow_to_color(torch.zeros(3, 4, 4))
        with pytest.raises(ShapeError, match="flow"):
            flow_to_color(torch.zeros(4, 4))
        with pytest.raises(ValueError, match="max_flow_px"):
            flow_to_color(torch.zeros(2, 4, 4), max_flow_px=0)
        with pytest.raises(ValueError, match="output"):
            flow_to_color(torch.zeros(2, 4, 4), output="png")
        with pytest.raises(ShapeError, match="valid"):
            flow_to_color(torch.zeros(2, 4, 4), valid=torch.ones(4, 5, dtype=torch.bool))

    def test_feature_hues(self):
        right = color_of(1.0, 0.0)
        assert right[0] == 255 and right[1] < 40 and right[2] == 0  # red
        down = color_of(0.0, 1.0)
        assert down[0] > 200 and down[1] > 200 and down[2] < 30  # yellow (image y points down)
        left = color_of(-1.0, 0.0)
        assert left[0] < 30 and left[1] > 150 and left[2] == 255  # cyan
        up = color_of(0.0, -1.0)
        assert up[1] == 0 and up[2] == 255 and up[0] < 150  # blue / violet
        # the angle pi exactly (v = -0.0, u < 0 after negation) is the same direction as -pi
        assert color_of(1.0, -0.0) == right

    def test_feature_zero_flow_white_and_saturation(self):
        assert flow_to_color(torch.zeros(2, 3, 3)).unique().tolist() == [255]
        flow = torch.zeros(2, 1, 2)
        flow[0, 0, 0], flow[0, 0, 1] = 0.5, 1.0
        img = flow_to_color(flow)[0]
        # half the radius: halfway between white and the full colour
        assert img[1].tolist()[1] < img[0].tolist()[1] < 255
        assert img[0].tolist()[0] == 255

    def test_feature_max_flow(self):
        # fixed normalisation: radius 2 with max 1 is outside the wheel -> colour x 0.75
        assert color_of(2.0, 0.0, max_flow_px=1.0) == [191, 12, 0]
        assert color_of(0.5, 0.0, max_flow_px=1.0) == color_of(1.0, 0.0, max_flow_px=2.0)

    def test_feature_equals_raft_semantics(self, rng):
        flow = torch.randn(2, 16, 16, generator=rng, dtype=torch.float64) * 5
        img = flow_to_color(flow).numpy().astype(int)
        u, v = flow[0].numpy(), flow[1].numpy()
        rad_max = np.sqrt(u**2 + v**2).max() + 1e-5
        ref = raft_semantics_numpy(u / rad_max, v / rad_max).astype(int)
        assert np.abs(img - ref).max() <= 1

    def test_feature_batch_and_valid(self, rng):
        flow = torch.randn(2, 2, 5, 5, generator=rng)
        batch = flow_to_color(flow)
        for b in range(2):
            assert torch.equal(batch[b].permute(1, 2, 0), flow_to_color(flow[b]))
        valid = torch.ones(5, 5, dtype=torch.bool)
        valid[0, 0] = False
        img = flow_to_color(flow[0], valid=valid)
        assert img[0, 0].tolist() == [0, 0, 0]

    def test_device(self, device, rng):
        flow = torch.randn(2, 2, 6, 6, generator=rng)
        out = flow_to_color(flow.to(device))
        assert out.device.type == device.type
        assert (out.cpu().int() - flow_to_color(flow).int()).abs().max() <= 1
