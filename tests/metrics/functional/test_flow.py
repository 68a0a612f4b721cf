from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from evo_toolkit.metrics.functional import (
    angular_error,
    end_point_error,
    mvsec_outlier_percentage,
    mvsec_valid_mask,
    n_pixel_accuracy,
    outlier_percentage,
)
from evo_toolkit.utils.errors import ShapeError


def _hand_case(dtype=torch.float32, device="cpu"):
    """1x2x2x2: errors (0, 1, 2.5, 5) px at the four pixels; last pixel invalid."""
    gt = torch.zeros(1, 2, 2, 2, dtype=dtype)
    gt[0, 0] = torch.tensor([[10.0, 0.0], [0.0, 40.0]])
    pred = gt.clone()
    pred[0, 0, 0, 1] += 1.0  # epe 1
    pred[0, 0, 1, 0] += 1.5  # epe 2.5 (3-4-5 scaled by 0.5)
    pred[0, 1, 1, 0] += 2.0
    pred[0, 0, 1, 1] += 3.0  # epe 5
    pred[0, 1, 1, 1] += 4.0
    valid = torch.tensor([[[True, True], [True, False]]])
    return pred.to(device), gt.to(device), valid.to(device)


class TestFlowFunctional:
    def test_hand_epe(self, dtype, device):
        pred, gt, valid = _hand_case(dtype, device)
        assert float(end_point_error(pred, gt)) == pytest.approx((0 + 1 + 2.5 + 5) / 4)
        assert float(end_point_error(pred, gt, valid)) == pytest.approx(3.5 / 3)
        ev = torch.tensor([[[False, True], [True, True]]], device=device)
        assert float(end_point_error(pred, gt, valid, event_mask=ev)) == pytest.approx(3.5 / 2)

    def test_hand_accuracy_and_outliers_strictness(self, device):
        pred, gt, valid = _hand_case(device=device)
        # EPE exactly 1 is neither < 1 nor > 1
        assert float(n_pixel_accuracy(pred, gt, valid, n=1)) == pytest.approx(1 / 3)
        assert float(outlier_percentage(pred, gt, valid, threshold=1)) == pytest.approx(100 / 3)
        assert float(n_pixel_accuracy(pred, gt, None, n=3)) == pytest.approx(3 / 4)
        assert float(outlier_percentage(pred, gt, None, threshold=3)) == pytest.approx(25.0)

    def test_hand_mvsec(self):
        pred, gt, valid = _hand_case()
        # gt != 0 only at (0,0) [epe 0] and (1,1) [epe 5 > 3 and > 0.05 * 40 = 2]
        assert mvsec_valid_mask(gt).tolist() == [[[True, False], [False, True]]]
        assert float(mvsec_outlier_percentage(pred, gt)) == pytest.approx(50.0)
        assert float(mvsec_outlier_percentage(pred, gt, valid)) == pytest.approx(0.0)
        big, pred_big = gt.clone(), pred.clone()
        big[0, 0, 1, 1] += 160.0  # same epe 5, but 5% of |gt| ~ 10 > 5: not an outlier
        pred_big[0, 0, 1, 1] += 160.0
        assert float(mvsec_outlier_percentage(pred_big, big)) == pytest.approx(0.0)
        assert float(mvsec_outlier_percentage(pred, gt, exclude_zero_gt=False)) == pytest.approx(25.0)

    def test_angular_error_hand(self):
        pred = torch.zeros(1, 2, 1, 1)
        gt = torch.zeros(1, 2, 1, 1)
        gt[0, 0] = 1.0  # (0,0,1) vs (1,0,1): 45 deg
        assert float(angular_error(pred, gt)) == pytest.approx(45.0, abs=1e-5)

    def test_angular_error_matches_arccos(self, rng):
        pred = torch.randn(2, 2, 8, 8, generator=rng, dtype=torch.float64) * 3
        gt = torch.randn(2, 2, 8, 8, generator=rng, dtype=torch.float64) * 3
        u, v, ug, vg = pred[:, 0], pred[:, 1], gt[:, 0], gt[:, 1]
        c = (1 + u * ug + v * vg) / torch.sqrt((1 + u**2 + v**2) * (1 + ug**2 + vg**2))
        ref = torch.rad2deg(torch.arccos(c.clamp(-1, 1))).mean()
        assert float(angular_error(pred, gt)) == pytest.approx(float(ref), rel=1e-9)

    def test_numpy_loop_reference(self, rng):
        pred = torch.randn(3, 2, 6, 7, generator=rng) * 4
        gt = torch.randn(3, 2, 6, 7, generator=rng) * 4
        valid = torch.rand(3, 6, 7, generator=rng) > 0.3
        P, G, V = pred.double().numpy(), gt.double().numpy(), valid.numpy()
        errs, per_sample = [], []
        for b in range(3):
            s = []
            for y in range(6):
                for x in range(7):
                    if V[b, y, x]:
                        e = math.hypot(P[b, 0, y, x] - G[b, 0, y, x], P[b, 1, y, x] - G[b, 1, y, x])
                        errs.append(e)
                        s.append(e)
            per_sample.append(np.mean(s))
        errs = np.array(errs)
        assert float(end_point_error(pred, gt, valid)) == pytest.approx(errs.mean(), rel=1e-5)
        assert float(end_point_error(pred, gt, valid, reduction="samples")) == pytest.approx(
            np.mean(per_sample), rel=1e-5
        )
        for n in (1, 3, 5):
            assert float(n_pixel_accuracy(pred, gt, valid, n)) == pytest.approx((errs < n).mean(), abs=1e-6)
            assert float(outlier_percentage(pred, gt, valid, n)) == pytest.approx(
                100 * (errs > n).mean(), abs=1e-4
            )

    def test_samples_reduction_skips_empty(self):
        pred, gt, _ = _hand_case()
        pred2, gt2 = torch.cat([pred, pred]), torch.cat([gt, gt])
        valid = torch.zeros(2, 2, 2, dtype=torch.bool)
        valid[0] = True
        assert float(end_point_error(pred2, gt2, valid, reduction="samples")) == pytest.approx(8.5 / 4)

    def test_empty_is_nan(self):
        pred, gt, _ = _hand_case()
        assert math.isnan(float(end_point_error(pred, gt, torch.zeros(1, 2, 2, dtype=torch.bool))))

    def test_exception(self):
        pred, gt, valid = _hand_case()
        with pytest.raises(ShapeError, match="pred"):
            end_point_error(pred[:, :1], gt)
        with pytest.raises(ShapeError, match="same shape"):
            end_point_error(pred, gt[..., :1])
        with pytest.raises(ShapeError, match="valid"):
            end_point_error(pred, gt, valid[0])
        with pytest.raises(ShapeError, match="event_mask"):
            end_point_error(pred, gt, valid, event_mask=torch.ones(1, 3, 2, dtype=torch.bool))
        with pytest.raises(ValueError, match="reduction"):
            end_point_error(pred, gt, reduction="mean")  # type: ignore[arg-type]

    @pytest.mark.grad
    def test_gradcheck(self, rng):
        pred = torch.randn(1, 2, 3, 3, generator=rng, dtype=torch.float64).requires_grad_()
        gt = torch.randn(1, 2, 3, 3, generator=rng, dtype=torch.float64)
        assert torch.autograd.gradcheck(lambda p: end_point_error(p, gt), (pred,), fast_mode=True)
        assert torch.autograd.gradcheck(lambda p: angular_error(p, gt), (pred,), fast_mode=True)
