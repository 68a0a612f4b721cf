from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.pose import UpToScaleLoss, up_to_scale_loss, up_to_scale_loss_terms
from evo_toolkit.utils.errors import ShapeError


class TestUpToScaleLoss:
    def test_hand_computation(self, dtype: torch.dtype) -> None:
        pred = torch.tensor([[0.0, 2.0, 0.0, 1.0, 0.0, 0.0], [3.0, 0.0, 4.0, 0.0, 0.0, 0.0]], dtype=dtype)
        gt = torch.tensor([[5.0, 0.0, 0.0, 1.0, 3.0, 4.0], [0.6, 0.0, 0.8, 0.0, 0.0, 0.0]], dtype=dtype)
        trans, rot = up_to_scale_loss_terms(pred, gt)
        # sample 0: directions (0,1,0) vs (1,0,0) -> sqrt(2); rotation diff (0,-3,-4) -> 5
        # sample 1: same direction (0.6, 0, 0.8) -> 0; rotation equal -> 0
        torch.testing.assert_close(trans, torch.tensor([math.sqrt(2.0), 0.0], dtype=dtype))
        torch.testing.assert_close(rot, torch.tensor([5.0, 0.0], dtype=dtype))
        torch.testing.assert_close(
            up_to_scale_loss(pred, gt), torch.tensor((math.sqrt(2) + 5.0) / 2, dtype=dtype)
        )
        torch.testing.assert_close(
            up_to_scale_loss(pred, gt, reduction="sum"), torch.tensor(math.sqrt(2) + 5.0, dtype=dtype)
        )
        torch.testing.assert_close(
            up_to_scale_loss(pred, gt, trans_weight=2.0, rot_weight=0.1, reduction="none"),
            torch.tensor([2 * math.sqrt(2) + 0.5, 0.0], dtype=dtype),
        )

    def test_scale_invariance(self, rng: torch.Generator) -> None:
        pred, gt = torch.randn(4, 6, generator=rng), torch.randn(4, 6, generator=rng)
        scaled = torch.cat((pred[:, :3] * 7.5, pred[:, 3:]), dim=1)
        torch.testing.assert_close(up_to_scale_loss(scaled, gt), up_to_scale_loss(pred, gt))

    def test_opposite_direction_is_two(self) -> None:
        gt = torch.tensor([[1.0, 2.0, 2.0, 0.0, 0.0, 0.0]])
        pred = torch.cat((-0.1 * gt[:, :3], gt[:, 3:]), dim=1)
        torch.testing.assert_close(up_to_scale_loss(pred, gt), torch.tensor(2.0))

    def test_epsilon(self) -> None:
        # A zero translation is divided by eps, not by 0: the loss stays finite (direction term = 1).
        pred = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
        gt = torch.tensor([[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]])
        torch.testing.assert_close(up_to_scale_loss(pred, gt), torch.tensor(1.0))
        tiny = torch.tensor([[1e-7, 0.0, 0.0, 0.0, 0.0, 0.0]])
        # |t| = 1e-7 < eps = 1e-6: normalised to length 0.1, distance to (0,0,1) = sqrt(1.01)
        torch.testing.assert_close(up_to_scale_loss(tiny, gt), torch.tensor(math.sqrt(1.01)))

    def test_module_equals_functional(self, rng: torch.Generator) -> None:
        pred, gt = torch.randn(3, 6, generator=rng), torch.randn(3, 6, generator=rng)
        for kwargs in (
            {},
            {"trans_weight": 0.5, "rot_weight": 3.0, "reduction": "none"},
            {"reduction": "sum"},
        ):
            torch.testing.assert_close(
                UpToScaleLoss(**kwargs)(pred, gt), up_to_scale_loss(pred, gt, **kwargs)
            )
        assert "rot_weight=1.0" in repr(UpToScaleLoss())

    def test_exception(self) -> None:
        with pytest.raises(ShapeError):
            up_to_scale_loss(torch.zeros(2, 6), torch.zeros(3, 6))
        with pytest.raises(ShapeError, match="pred"):
            up_to_scale_loss(torch.zeros(2, 3), torch.zeros(2, 3))
        with pytest.raises(ValueError, match="reduction"):
            up_to_scale_loss(torch.zeros(2, 6), torch.zeros(2, 6), reduction="max")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="reduction"):
            UpToScaleLoss(reduction="avg")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="eps"):
            UpToScaleLoss(eps=0.0)

    def test_gradcheck(self, rng: torch.Generator) -> None:
        pred = torch.randn(4, 6, generator=rng, dtype=torch.float64).requires_grad_()
        gt = torch.randn(4, 6, generator=rng, dtype=torch.float64).requires_grad_()
        assert torch.autograd.gradcheck(lambda a, b: up_to_scale_loss(a, b, reduction="none"), (pred, gt))
        assert torch.autograd.gradcheck(lambda a, b: up_to_scale_loss(a, b), (pred, gt), fast_mode=True)

    def test_device(self, device: torch.device) -> None:
        loss = up_to_scale_loss(torch.randn(2, 6).to(device), torch.randn(2, 6).to(device))
        assert loss.device.type == device.type and loss.dim() == 0
