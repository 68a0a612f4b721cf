from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from evo_toolkit.pose import (
    crop_plan,
    intrinsics_layer,
    intrinsics_layers,
    pose_input_intrinsics,
    prepare_pose_input,
    resize_crop_downscale,
)
from evo_toolkit.utils.errors import ShapeError


def _official_pipeline(flow_hw2: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Numpy/cv2 re-statement of TartanVO's make_intrinsics_layer + CropCenter + DownscaleFlow.

    The flow is resized together with the layer; its values are rescaled by the resize factors
    (our extension; TartanVO itself never resizes a flow). Returns (112, 160, 4).
    """
    h, w = flow_hw2.shape[:2]
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    layer = np.stack(((uu.astype(np.float32) - cx + 0.5) / fx, (vv.astype(np.float32) - cy + 0.5) / fy), -1)
    flow = flow_hw2.astype(np.float32)
    th, tw = 448, 640
    sh = th / h if th > h else 1.0
    sw = tw / w if tw > w else 1.0
    nh, nw = h, w
    if sh > 1 or sw > 1:
        s = max(sh, sw)
        nw, nh = int(round(w * s)), int(round(h * s))
        layer = cv2.resize(layer, (nw, nh), interpolation=cv2.INTER_LINEAR)
        flow = cv2.resize(flow, (nw, nh), interpolation=cv2.INTER_LINEAR) * np.array(
            [nw / w, nh / h], np.float32
        )
    x1, y1 = int((nw - tw) / 2), int((nh - th) / 2)
    layer = layer[y1 : y1 + th, x1 : x1 + tw]
    flow = flow[y1 : y1 + th, x1 : x1 + tw]
    layer = cv2.resize(layer, (0, 0), fx=0.25, fy=0.25, interpolation=cv2.INTER_LINEAR)
    flow = cv2.resize(flow, (0, 0), fx=0.25, fy=0.25, interpolation=cv2.INTER_LINEAR)
    return np.concatenate((flow / 20.0, layer), axis=-1)


class TestIntrinsicsLayer:
    def test_hand_values(self) -> None:
        layer = intrinsics_layer(3, 4, fx=2.0, fy=4.0, cx=1.5, cy=1.0)
        assert layer.shape == (2, 3, 4) and layer.dtype == torch.float32
        # channel 0: (u - 1.5 + 0.5) / 2 for u = 0..3; channel 1: (v - 1 + 0.5) / 4 for v = 0..2
        torch.testing.assert_close(layer[0], torch.tensor([-0.5, 0.0, 0.5, 1.0]).expand(3, 4))
        torch.testing.assert_close(layer[1], torch.tensor([-0.125, 0.125, 0.375])[:, None].expand(3, 4))

    def test_tartanair_defaults(self) -> None:
        layer = intrinsics_layer(480, 640, 320.0, 320.0, 320.0, 240.0, dtype=torch.float64)
        assert layer[0, 0, 0].item() == pytest.approx(-319.5 / 320.0)
        assert layer[0, 0, 639].item() == pytest.approx(319.5 / 320.0)
        assert layer[1, 479, 0].item() == pytest.approx(239.5 / 320.0)

    def test_batched(self, device: torch.device, dtype: torch.dtype) -> None:
        K = torch.tensor([[2.0, 4.0, 1.5, 1.0], [10.0, 20.0, 0.0, 3.0]], dtype=dtype, device=device)
        layers = intrinsics_layers(K, 3, 4)
        assert layers.shape == (2, 2, 3, 4) and layers.dtype == dtype and layers.device.type == device.type
        for b in range(2):
            ref = intrinsics_layer(3, 4, *K[b].tolist(), dtype=dtype, device=device)
            torch.testing.assert_close(layers[b], ref)

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="focal"):
            intrinsics_layer(3, 4, 0.0, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="size"):
            intrinsics_layer(0, 4, 1.0, 1.0, 0.0, 0.0)
        with pytest.raises(ShapeError, match="intrinsics"):
            intrinsics_layers(torch.ones(2, 3), 3, 4)


class TestCropPlan:
    @pytest.mark.parametrize(
        ("hw", "plan"),
        [
            ((448, 640), ((448, 640), (0, 0))),
            ((480, 640), ((480, 640), (16, 0))),  # DSEC / TartanAir: crop 16 rows top and bottom
            ((480, 752), ((480, 752), (16, 56))),  # EuRoC
            ((260, 346), ((481, 640), (16, 0))),  # MVSEC: up-scaled by 640/346
            ((376, 1241), ((448, 1479), (0, 419))),  # KITTI-like: up-scaled by 448/376
        ],
    )
    def test_cases(self, hw: tuple[int, int], plan: tuple) -> None:
        assert crop_plan(*hw) == plan

    def test_exception(self) -> None:
        with pytest.raises(ValueError):
            crop_plan(0, 10)


class TestPreparePoseInput:
    @pytest.mark.parametrize("hw", [(480, 640), (260, 346), (376, 500), (500, 700)])
    def test_matches_official_pipeline(self, hw: tuple[int, int], rng: torch.Generator) -> None:
        # A smooth random field: cv2 computes resize source coordinates in float32 (~3e-5 px at
        # x ~ 300), which on white noise alone would differ by 1e-4 from the exact interpolation.
        amp, phase = torch.rand(2, 2, 1, 1, generator=rng) * 5.0, torch.rand(2, 1, 1, generator=rng) * 6.0
        v, u = torch.meshgrid(torch.arange(hw[0]), torch.arange(hw[1]), indexing="ij")
        flow = (amp[0] * torch.sin(u / 41.0 + phase) + amp[1] * torch.cos(v / 29.0 - phase))[None]
        K = (320.0, 310.0, hw[1] / 2 + 3.3, hw[0] / 2 - 2.1)
        out = prepare_pose_input(flow, torch.tensor([K]))
        ref = _official_pipeline(flow[0].permute(1, 2, 0).numpy(), *K)
        assert out.shape == (1, 4, 112, 160)
        np.testing.assert_allclose(out[0].permute(1, 2, 0).numpy(), ref, atol=1e-5, rtol=1e-5)

    @pytest.mark.parametrize("hw", [(480, 640), (260, 346), (376, 1241)])
    def test_layer_equals_effective_intrinsics(self, hw: tuple[int, int]) -> None:
        K = torch.tensor(
            [[300.0, 305.0, 170.0, 130.0], [500.0, 480.0, 0.5 * hw[1], 0.5 * hw[0]]], dtype=torch.float64
        )
        out = prepare_pose_input(torch.zeros(2, 2, *hw, dtype=torch.float64), K)
        K_eff = pose_input_intrinsics(K, *hw)
        torch.testing.assert_close(out[:, 2:], intrinsics_layers(K_eff, 112, 160), atol=1e-9, rtol=1e-9)

    def test_effective_intrinsics_dsec(self) -> None:
        K = torch.tensor([[560.0, 560.0, 320.0, 240.0]])
        torch.testing.assert_close(
            pose_input_intrinsics(K, 480, 640), torch.tensor([[140.0, 140.0, 80.0, 56.0]])
        )

    def test_flow_scaling(self, dtype: torch.dtype) -> None:
        K = torch.tensor([[320.0, 320.0, 320.0, 240.0]], dtype=dtype)
        flow = torch.empty(1, 2, 480, 640, dtype=dtype)
        flow[:, 0], flow[:, 1] = 8.0, -4.0
        out = prepare_pose_input(flow, K)
        assert out.dtype == dtype
        # Downscaling by 4 does not rescale the values, then /20.
        torch.testing.assert_close(out[0, 0], torch.full((112, 160), 0.4, dtype=dtype))
        torch.testing.assert_close(out[0, 1], torch.full((112, 160), -0.2, dtype=dtype))
        # An up-scaled (MVSEC-size) flow is multiplied by the resize factors (our extension).
        small = torch.empty(1, 2, 260, 346, dtype=dtype)
        small[:, 0], small[:, 1] = 8.0, -4.0
        out = prepare_pose_input(small, K, flow_norm=1.0)
        torch.testing.assert_close(out[0, 0], torch.full((112, 160), 8.0 * 640 / 346, dtype=dtype))
        torch.testing.assert_close(out[0, 1], torch.full((112, 160), -4.0 * 481 / 260, dtype=dtype))

    def test_linear_ramp_flow_keeps_geometry(self) -> None:
        # flow_x = u (pixel column) at 480x640 -> at the 112x160 input, column j sees the
        # crop-centre column 4j + 1.5 (bilinear, align_corners=False).
        u = torch.arange(640, dtype=torch.float64).expand(480, 640)
        flow = torch.stack((u, torch.zeros_like(u)))[None]
        out = prepare_pose_input(
            flow, torch.tensor([[1.0, 1.0, 0.0, 0.0]], dtype=torch.float64), flow_norm=1.0
        )
        torch.testing.assert_close(out[0, 0, 0], 4.0 * torch.arange(160, dtype=torch.float64) + 1.5)

    def test_does_not_modify_inputs(self) -> None:
        flow = torch.ones(1, 2, 260, 346)
        K = torch.tensor([[300.0, 300.0, 173.0, 130.0]])
        prepare_pose_input(flow, K)
        assert torch.equal(flow, torch.ones(1, 2, 260, 346))

    def test_exception(self) -> None:
        K = torch.tensor([[320.0, 320.0, 320.0, 240.0]])
        with pytest.raises(ShapeError, match="flow"):
            prepare_pose_input(torch.zeros(1, 3, 480, 640), K)
        with pytest.raises(ShapeError, match="intrinsics"):
            prepare_pose_input(torch.zeros(1, 2, 480, 640), torch.zeros(1, 3))
        with pytest.raises(ShapeError, match="batch"):
            prepare_pose_input(torch.zeros(2, 2, 480, 640), K)
        with pytest.raises(ValueError, match="flow_norm"):
            prepare_pose_input(torch.zeros(1, 2, 480, 640), K, flow_norm=0.0)
        with pytest.raises(ValueError, match="flow_channels"):
            resize_crop_downscale(torch.zeros(1, 4, 480, 640), flow_channels=1)
        with pytest.raises(ValueError, match="downscale"):
            resize_crop_downscale(torch.zeros(1, 4, 480, 640), downscale=3)

    def test_gradcheck(self) -> None:
        flow = torch.randn(1, 2, 448, 640, dtype=torch.float64, requires_grad=True)
        K = torch.tensor([[300.0, 300.0, 320.0, 224.0]], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(lambda f, k: prepare_pose_input(f, k), (flow, K), fast_mode=True)

    def test_device(self, device: torch.device) -> None:
        K = torch.tensor([[320.0, 320.0, 320.0, 240.0]], device=device)
        out = prepare_pose_input(torch.zeros(1, 2, 480, 640, device=device), K)
        assert out.device.type == device.type
