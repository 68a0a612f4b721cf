from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow.raft.upsample import ConvexUpsample, convex_upsample, forward_interpolate
from evo_toolkit.utils.errors import ShapeError


class TestConvexUpsample:
    def test_cardinality(self, rng: torch.Generator) -> None:
        flow = torch.randn(2, 2, 3, 4, generator=rng)
        mask = torch.randn(2, 576, 3, 4, generator=rng)
        assert convex_upsample(flow, mask).shape == (2, 2, 24, 32)
        assert convex_upsample(flow, torch.randn(2, 36, 3, 4, generator=rng), factor=2).shape == (2, 2, 6, 8)

    def test_feature_constant_flow(self, rng: torch.Generator) -> None:
        # interior of a constant field: any convex combination gives factor * value
        flow = torch.full((1, 2, 5, 5), 1.5)
        up = convex_upsample(flow, torch.randn(1, 576, 5, 5, generator=rng))
        torch.testing.assert_close(up[..., 8:32, 8:32], torch.full((1, 2, 24, 24), 12.0))

    def test_feature_one_hot_mask_picks_neighbour(self) -> None:
        # all weight on the centre neighbour (k=4): nearest upsampling x factor
        flow = torch.arange(2 * 3 * 4, dtype=torch.float32).view(1, 2, 3, 4)
        mask = torch.full((1, 9, 2, 2, 3, 4), -1e4)
        mask[:, 4] = 1e4
        up = convex_upsample(flow, mask.view(1, 36, 3, 4), factor=2)
        torch.testing.assert_close(up, 2 * flow.repeat_interleave(2, -1).repeat_interleave(2, -2))

    def test_module(self, rng: torch.Generator) -> None:
        flow = torch.randn(1, 2, 3, 3, generator=rng)
        mask = torch.randn(1, 576, 3, 3, generator=rng)
        torch.testing.assert_close(ConvexUpsample(8)(flow, mask), convex_upsample(flow, mask))
        assert "factor=8" in repr(ConvexUpsample(8))

    def test_exception(self) -> None:
        with pytest.raises(ShapeError, match="mask"):
            convex_upsample(torch.zeros(1, 2, 3, 3), torch.zeros(1, 575, 3, 3))
        with pytest.raises(ShapeError):
            convex_upsample(torch.zeros(1, 3, 3, 3), torch.zeros(1, 576, 3, 3))

    @pytest.mark.grad
    def test_gradcheck(self, rng: torch.Generator) -> None:
        flow = torch.randn(1, 2, 2, 3, generator=rng, dtype=torch.float64, requires_grad=True)
        mask = torch.randn(1, 36, 2, 3, generator=rng, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(
            lambda f, m: convex_upsample(f, m, factor=2), (flow, mask), fast_mode=True
        )


class TestForwardInterpolate:
    def test_zero_flow_identity(self) -> None:
        flow = torch.zeros(2, 2, 4, 5)
        torch.testing.assert_close(forward_interpolate(flow), flow)

    def test_integer_shift(self) -> None:
        flow = torch.zeros(1, 2, 4, 5)
        flow[:, 0] = 1.0  # every vector moves one pixel right
        out = forward_interpolate(flow)
        assert torch.all(out[:, 0, :, 1:] == 1.0)
        assert torch.all(out[:, :, :, 0] == 0.0)  # nothing lands in the first column
        assert torch.all(out[:, 1] == 0.0)

    def test_subpixel_weights(self) -> None:
        # a single non-zero vector (0.25, 0) from (1,1): lands on (1,1) w=.75 and (2,1) w=.25
        flow = torch.zeros(1, 2, 3, 4)
        flow[0, 0, 1, 1] = 0.25
        out = forward_interpolate(flow)
        # pixel (x=2, y=1) also receives its own zero vector (weight 1 x 4 floor/ceil combinations)
        expected = 0.25 * 0.25 * 2 / (0.25 * 2 + 4.0)
        assert abs(out[0, 0, 1, 2].item() - expected) < 1e-6
        assert out.shape == flow.shape
