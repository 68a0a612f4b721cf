from __future__ import annotations

import pytest
import torch

from evo_toolkit.events import Events
from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.viz import events_to_image, voxel_to_image


class TestEventsToImage:
    def test_feature_colours(self):
        ev = Events.from_numpy(x=[0, 1, 1, 2, 2], y=[0, 0, 0, 1, 1], t=[0, 1, 2, 3, 4], p=[1, -1, -1, 1, -1],
                               height=2, width=3)
        img = events_to_image(ev)
        assert img.shape == (2, 3, 3) and img.dtype == torch.uint8
        assert img[0, 0].tolist() == [255, 0, 0]  # positive -> red
        assert img[0, 1].tolist() == [0, 0, 255]  # negative -> blue
        assert img[1, 2].tolist() == [255, 255, 255]  # tie -> background
        assert img[1, 0].tolist() == [255, 255, 255]
        assert events_to_image(ev, background="black")[1, 0].tolist() == [0, 0, 0]

    def test_feature_rectified_outside_dropped(self):
        ev = Events.from_numpy(x=[0.7, 5.0], y=[0.2, 0.0], t=[0, 1], p=[1, 1], height=1, width=2)
        assert events_to_image(ev)[0].tolist() == [[255, 0, 0], [255, 255, 255]]

    def test_exception(self):
        with pytest.raises(ValueError, match="background"):
            events_to_image(Events.empty(2, 2), background="grey")

    def test_device(self, device):
        ev = Events.from_numpy(x=[0], y=[0], t=[0], p=[-1], height=1, width=1).to(device)
        out = events_to_image(ev)
        assert out.device.type == device.type and out[0, 0].tolist() == [0, 0, 255]


class TestVoxelToImage:
    def test_feature(self):
        v = torch.zeros(3, 2, 2)
        v[0, 0, 0] = 2.0
        v[1, 0, 0] = 2.0
        v[2, 1, 1] = -4.0
        img = voxel_to_image(v, percentile=100.0)
        assert img.shape == (2, 2, 3)
        assert img[0, 0].tolist() == [255, 0, 0]
        assert img[1, 1].tolist() == [0, 0, 255]
        assert img[0, 1].tolist() == [255, 255, 255]
        assert voxel_to_image(torch.zeros(2, 3, 3)).unique().tolist() == [255]
        assert voxel_to_image(v[0]).shape == (2, 2, 3)

    def test_exception(self):
        with pytest.raises(ShapeError):
            voxel_to_image(torch.zeros(1, 2, 3, 4))
        with pytest.raises(ValueError, match="percentile"):
            voxel_to_image(torch.zeros(2, 2, 2), percentile=0)
