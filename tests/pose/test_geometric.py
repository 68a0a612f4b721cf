import math

import pytest
import torch

from evo_toolkit.geometry.flow import flow_from_depth_pose
from evo_toolkit.geometry.se3 import pose_from_translation_rotvec, rotation_angle
from evo_toolkit.pose.geometric import GeometricPoseHead, relative_pose_from_flow
from evo_toolkit.utils.errors import ShapeError

H, W = 60, 80
K = torch.tensor([40.0, 40.0, 40.0, 30.0], dtype=torch.float64)


def _depth() -> torch.Tensor:
    yy, xx = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    return (2.0 + 1.5 * torch.sin(xx / 9.0) + 0.8 * torch.cos(yy / 6.0)).double()[None]


def _rigid_flow(motion: list[float]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    T = pose_from_translation_rotvec(torch.tensor([motion], dtype=torch.float64))
    flow, valid = flow_from_depth_pose(_depth(), T, K)
    return flow, valid, T


def _errors(T_est: torch.Tensor, T_gt: torch.Tensor) -> tuple[float, float]:
    rot = math.degrees(float(rotation_angle(T_est[0, :3, :3].double().T @ T_gt[0, :3, :3])))
    tg, te = T_gt[0, :3, 3], T_est[0, :3, 3].double()
    if float(tg.norm()) == 0:
        return rot, float("nan")
    cos = float(tg @ te / (tg.norm() * te.norm()))
    return rot, math.degrees(math.acos(max(-1.0, min(1.0, cos))))


MOTIONS = {
    "pure_rotation": [0.0, 0.0, 0.0, 0.01, -0.02, 0.005],
    "pure_translation": [0.05, 0.01, 0.1, 0.0, 0.0, 0.0],
    "mixed": [0.02, -0.01, 0.03, 0.01, 0.03, -0.01],
}


class TestGeometricPose:
    @pytest.mark.parametrize("name", list(MOTIONS))
    def test_feature_exact_on_rigid_flow(self, name):
        flow, valid, T = _rigid_flow(MOTIONS[name])
        T_est, info = relative_pose_from_flow(flow, K[None], valid.double())
        rot, direction = _errors(T_est, T)
        assert rot < 1e-5
        if name == "pure_rotation":
            assert bool(info.pure_rotation[0])
        else:
            assert direction < 1e-3
            assert not bool(info.pure_rotation[0])
        assert float(T_est[0, :3, 3].norm()) == pytest.approx(1.0)

    @pytest.mark.parametrize("name", ["pure_translation", "mixed"])
    def test_feature_outliers(self, name):
        flow, valid, T = _rigid_flow(MOTIONS[name])
        g = torch.Generator().manual_seed(1)
        bad = torch.rand(H, W, generator=g) < 0.2
        noisy = flow.clone()
        noisy[0, :, bad] += 10.0 * torch.randn(2, int(bad.sum()), generator=g, dtype=flow.dtype)
        rot, direction = _errors(relative_pose_from_flow(noisy, K[None], valid.double())[0], T)
        assert rot < 0.05
        assert direction < 1.0

    def test_feature_invalid_pixels_excluded(self):
        # pixels marked invalid hold flow 0 (as the simulator's ground truth does): excluded by the weights
        flow, valid, T = _rigid_flow(MOTIONS["mixed"])
        corrupted = flow.clone()
        corrupted[0, :, :, : W // 4] = 0.0
        weights = valid.double().clone()
        weights[0, :, : W // 4] = 0.0
        rot, direction = _errors(relative_pose_from_flow(corrupted, K[None], weights)[0], T)
        assert rot < 1e-5 and direction < 1e-3

    def test_module_scale_and_batch(self):
        f1, v1, T1 = _rigid_flow(MOTIONS["mixed"])
        f2, v2, T2 = _rigid_flow(MOTIONS["pure_translation"])
        head = GeometricPoseHead()
        out = head(
            torch.cat([f1, f2]).float(),
            K[None].repeat(2, 1).float(),
            scale=torch.tensor([0.5, 2.0]),
            weights=torch.cat([v1, v2]).float(),
        )
        assert out.T_prev_curr.shape == (2, 4, 4) and out.motion.shape == (2, 6)
        assert out.T_prev_curr.dtype == torch.float32
        norms = out.T_prev_curr[:, :3, 3].norm(dim=-1)
        assert torch.allclose(norms, torch.tensor([0.5, 2.0]), atol=1e-5)
        assert _errors(out.T_prev_curr[:1], T1)[1] < 1e-2
        assert _errors(out.T_prev_curr[1:], T2)[1] < 1e-2
        assert head.last_info is not None and head.last_info.num_points.shape == (2,)

    def test_smoke_deterministic(self):
        flow, valid, _ = _rigid_flow(MOTIONS["mixed"])
        noisy = flow + 0.3 * torch.randn(
            flow.shape, generator=torch.Generator().manual_seed(0), dtype=flow.dtype
        )
        a = relative_pose_from_flow(noisy, K[None])[0]
        b = relative_pose_from_flow(noisy, K[None])[0]
        assert torch.equal(a, b)

    def test_exception(self):
        flow, valid, _ = _rigid_flow(MOTIONS["mixed"])
        with pytest.raises(ShapeError):
            relative_pose_from_flow(flow[0], K[None])
        with pytest.raises(ValueError, match="non-negative"):
            relative_pose_from_flow(flow, K[None], -valid.double())
        with pytest.raises(ValueError, match="at least 8"):
            relative_pose_from_flow(flow, K[None], torch.zeros(1, H, W, dtype=torch.float64))
        with pytest.raises(ValueError, match="intrinsics"):
            relative_pose_from_flow(flow, K[None].repeat(2, 1))
