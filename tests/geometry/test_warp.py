from __future__ import annotations

import pytest
import torch

from evo_toolkit.geometry.warp import BackwardWarp, backward_warp, flow_target_in_image
from evo_toolkit.utils.errors import ShapeError


class TestBackwardWarp:
    def test_smoke(self, device: torch.device, dtype: torch.dtype) -> None:
        img = torch.rand(2, 3, 8, 10, device=device, dtype=dtype)
        for mode in ("bilinear", "nearest"):
            for pad in ("zeros", "border", "reflection"):
                out = backward_warp(img, torch.zeros(2, 2, 8, 10, device=device, dtype=dtype), mode, pad)
                torch.testing.assert_close(out, img)

    def test_cardinality(self) -> None:
        assert backward_warp(torch.rand(2, 5, 7, 9), torch.rand(2, 2, 7, 9)).shape == (2, 5, 7, 9)
        assert flow_target_in_image(torch.rand(2, 2, 7, 9)).shape == (2, 7, 9)

    def test_exception(self) -> None:
        with pytest.raises(ShapeError):
            backward_warp(torch.rand(1, 1, 4, 4), torch.rand(1, 3, 4, 4))
        with pytest.raises(ValueError, match="share"):
            backward_warp(torch.rand(1, 1, 4, 4), torch.rand(1, 2, 4, 5))
        with pytest.raises(ValueError, match="mode"):
            backward_warp(torch.rand(1, 1, 4, 4), torch.rand(1, 2, 4, 4), mode="bicubic")  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            BackwardWarp(padding_mode="wrap")  # type: ignore[arg-type]

    def test_feature_shift(self, rng: torch.Generator) -> None:
        img = torch.rand(1, 1, 6, 8, generator=rng, dtype=torch.float64)
        flow = torch.zeros(1, 2, 6, 8, dtype=torch.float64)
        flow[:, 0] = 2.0
        flow[:, 1] = -1.0
        out = backward_warp(img, flow)
        torch.testing.assert_close(out[0, 0, 1:, :-2], img[0, 0, :-1, 2:])
        assert out[0, 0, 0].abs().max() < 1e-12
        inside = flow_target_in_image(flow)
        assert inside[0, 1:, :-2].all() and not inside[0, 0].any() and not inside[0, :, -2:].any()
        # half-pixel shift = average of the two neighbours (bilinear, pixel-centre convention)
        flow[:, 0] = 0.5
        flow[:, 1] = 0.0
        out = backward_warp(img, flow)
        torch.testing.assert_close(out[0, 0, :, :-1], 0.5 * (img[0, 0, :, :-1] + img[0, 0, :, 1:]))

    def test_module(self, rng: torch.Generator) -> None:
        img = torch.rand(1, 2, 5, 6, generator=rng)
        flow = torch.randn(1, 2, 5, 6, generator=rng)
        m = BackwardWarp(padding_mode="border")
        torch.testing.assert_close(m(img, flow), backward_warp(img, flow, padding_mode="border"))
        assert "border" in repr(m)

    @pytest.mark.grad
    def test_gradcheck(self, rng: torch.Generator) -> None:
        img = torch.rand(1, 2, 5, 6, generator=rng, dtype=torch.float64).requires_grad_(True)
        # keep sample points away from integer positions, where bilinear is not differentiable
        flow = (torch.rand(1, 2, 5, 6, generator=rng, dtype=torch.float64) * 0.8 + 0.1).requires_grad_(True)
        assert torch.autograd.gradcheck(backward_warp, (img, flow), fast_mode=True)
