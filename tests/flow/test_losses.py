from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow import (
    MultiScaleFlowLoss,
    SequenceLoss,
    downsample_flow_gt,
    multiscale_flow_loss,
    sequence_loss,
)
from evo_toolkit.utils.errors import ShapeError


class TestSequenceLoss:
    def test_hand_computation(self) -> None:
        gt = torch.zeros(1, 2, 2, 2)
        gt[0, :, 1, 1] = 500.0  # above max_flow: masked
        valid = torch.tensor([[[True, True], [False, True]]])  # pixel (1,0) invalid
        p1 = torch.ones(1, 2, 2, 2)  # |err| = 1 everywhere
        p2 = torch.full((1, 2, 2, 2), 3.0)
        # kept pixels: (0,0), (0,1) -> 2 pixels x 2 channels; RAFT mean divides by all 8 elements
        w1, w2 = 0.8, 1.0
        expected = w1 * (4 * 1.0) / 8 + w2 * (4 * 3.0) / 8
        got = sequence_loss([p1, p2], gt, valid, gamma=0.8, max_flow_px=400.0)
        assert abs(got.item() - expected) < 1e-6
        per_valid = sequence_loss([p1, p2], gt, valid, gamma=0.8, reduction="valid")
        assert abs(per_valid.item() - (w1 * 1.0 + w2 * 3.0)) < 1e-6

    def test_matches_raft_formula(self, rng: torch.Generator) -> None:
        preds = [torch.randn(2, 2, 5, 6, generator=rng) for _ in range(3)]
        gt = 10 * torch.randn(2, 2, 5, 6, generator=rng)
        valid = torch.rand(2, 5, 6, generator=rng)  # float validity, RAFT thresholds at 0.5
        mag = gt.square().sum(1).sqrt()
        v = (valid >= 0.5) & (mag < 12.0)
        ref = sum(0.8 ** (3 - i - 1) * (v[:, None] * (p - gt).abs()).mean() for i, p in enumerate(preds))
        torch.testing.assert_close(sequence_loss(preds, gt, valid, max_flow_px=12.0), ref)

    def test_module(self, rng: torch.Generator) -> None:
        preds = [torch.randn(1, 2, 3, 3, generator=rng)]
        gt = torch.randn(1, 2, 3, 3, generator=rng)
        ok = torch.ones(1, 3, 3, dtype=torch.bool)
        torch.testing.assert_close(
            SequenceLoss(0.5, None)(preds, gt, ok), sequence_loss(preds, gt, ok, 0.5, None)
        )

    def test_no_valid_pixels(self) -> None:
        gt = torch.zeros(1, 2, 2, 2)
        none = torch.zeros(1, 2, 2, dtype=torch.bool)
        assert sequence_loss([gt + 1], gt, none).item() == 0.0
        assert sequence_loss([gt + 1], gt, none, reduction="valid").item() == 0.0

    def test_exception(self) -> None:
        gt = torch.zeros(1, 2, 2, 2)
        ok = torch.ones(1, 2, 2, dtype=torch.bool)
        with pytest.raises(ValueError):
            sequence_loss([], gt, ok)
        with pytest.raises(ShapeError, match="predictions\\[0\\]"):
            sequence_loss([torch.zeros(1, 2, 3, 3)], gt, ok)
        with pytest.raises(ShapeError, match="valid"):
            sequence_loss([gt], gt, ok[0])
        with pytest.raises(ValueError, match="gamma"):
            SequenceLoss(gamma=1.5)

    def test_gradient_flows_to_all_iterations(self, rng: torch.Generator) -> None:
        preds = [torch.randn(1, 2, 3, 3, generator=rng, requires_grad=True) for _ in range(2)]
        loss = sequence_loss(preds, torch.zeros(1, 2, 3, 3), torch.ones(1, 3, 3, dtype=torch.bool))
        loss.backward()
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in preds)


class TestMultiScaleFlowLoss:
    def test_downsample_flow_gt(self) -> None:
        gt = torch.arange(2 * 4 * 4, dtype=torch.float32).view(1, 2, 4, 4)
        valid = torch.ones(1, 4, 4, dtype=torch.bool)
        valid[0, 0, 0] = False
        valid[0, 2:, 2:] = False  # a fully invalid block
        down, ok = downsample_flow_gt(gt, valid, 2)
        assert down.shape == (1, 2, 2, 2)
        assert ok.tolist() == [[[True, True], [True, False]]]
        assert down[0, 0, 0, 0].item() == pytest.approx((1 + 4 + 5) / 3)  # mean of the valid three
        assert down[0, 0, 0, 1].item() == pytest.approx((2 + 3 + 6 + 7) / 4)  # full-res px, not /2
        with pytest.raises(ShapeError):
            downsample_flow_gt(gt, valid, 3)

    def test_zero_at_downsampled_gt(self, rng: torch.Generator) -> None:
        gt = torch.randn(1, 2, 8, 8, generator=rng)
        valid = torch.ones(1, 8, 8, dtype=torch.bool)
        preds = [downsample_flow_gt(gt, valid, f)[0] for f in (8, 4, 2, 1)]
        assert multiscale_flow_loss(preds, gt, valid, penalty="l1").item() == pytest.approx(0.0, abs=1e-6)

    def test_hand_l1_and_charbonnier(self) -> None:
        gt = torch.zeros(1, 2, 4, 4)
        valid = torch.ones(1, 4, 4, dtype=torch.bool)
        coarse = torch.ones(1, 2, 2, 2)  # per-pixel L1 = 2
        full = torch.full((1, 2, 4, 4), 0.5)  # per-pixel L1 = 1
        got = multiscale_flow_loss([coarse, full], gt, valid, weights=[0.5, 1.0], penalty="l1")
        assert got.item() == pytest.approx(0.5 * 2 + 1.0)
        ch = MultiScaleFlowLoss(penalty="charbonnier", eps=1e-3, alpha=0.45)([full], gt, valid)
        assert ch.item() == pytest.approx(2 * (0.25 + 1e-6) ** 0.45, rel=1e-5)

    def test_exception(self) -> None:
        gt = torch.zeros(1, 2, 4, 4)
        ok = torch.ones(1, 4, 4, dtype=torch.bool)
        with pytest.raises(ShapeError, match="integer downscaling"):
            multiscale_flow_loss([torch.zeros(1, 2, 3, 3)], gt, ok)
        with pytest.raises(ValueError, match="weights"):
            multiscale_flow_loss([gt], gt, ok, weights=[1.0, 2.0])
        with pytest.raises(ValueError, match="penalty"):
            MultiScaleFlowLoss(penalty="l2")  # type: ignore[arg-type]
