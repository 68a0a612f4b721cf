from __future__ import annotations

from pathlib import Path

import pytest
import torch

from evo_toolkit.pose import (
    FlowPoseHead,
    PoseHeadOutput,
    TartanVOPoseNet,
    motion_to_matrix,
    postprocess_pose,
    prepare_pose_input,
)
from evo_toolkit.utils.errors import CheckpointError, ShapeError


@pytest.fixture(scope="module")
def head() -> FlowPoseHead:
    torch.manual_seed(1)
    return FlowPoseHead()


class TestFlowPoseHead:
    def test_smoke_and_cardinality(self, head: FlowPoseHead, rng: torch.Generator) -> None:
        flow = torch.randn(2, 2, 260, 346, generator=rng)
        K = torch.tensor([[226.0, 226.0, 173.0, 130.0], [230.0, 231.0, 170.0, 128.0]])
        out = head(flow, K)
        assert isinstance(out, PoseHeadOutput)
        assert out.raw.shape == (2, 6) and out.motion.shape == (2, 6) and out.T_prev_curr.shape == (2, 4, 4)
        torch.testing.assert_close(out.T_prev_curr[:, 3], torch.tensor([[0.0, 0.0, 0.0, 1.0]]).expand(2, 4))
        R = out.T_prev_curr[:, :3, :3]
        torch.testing.assert_close(R @ R.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-5, rtol=0)

    def test_module_equals_functional(self, head: FlowPoseHead, rng: torch.Generator) -> None:
        flow = torch.randn(1, 2, 480, 640, generator=rng) * 3.0
        K = torch.tensor([[560.0, 560.0, 320.0, 240.0]])
        out = head(flow, K, scale=torch.tensor([0.7]))
        raw = head.pose_net(prepare_pose_input(flow, K))
        motion = postprocess_pose(raw, scale=torch.tensor([0.7]))
        torch.testing.assert_close(out.raw, raw)
        torch.testing.assert_close(out.motion, motion)
        torch.testing.assert_close(out.T_prev_curr, motion_to_matrix(motion))
        torch.testing.assert_close(out.T_prev_curr[:, :3, 3].norm(dim=1), torch.tensor([0.7]))

    def test_no_scale_keeps_network_magnitude(self, head: FlowPoseHead) -> None:
        out = head(torch.zeros(1, 2, 480, 640), torch.tensor([[320.0, 320.0, 320.0, 240.0]]))
        torch.testing.assert_close(out.motion[:, :3], out.raw[:, :3] * 0.13)
        torch.testing.assert_close(out.motion[:, 3:], out.raw[:, 3:] * 0.013)

    def test_backward(self, rng: torch.Generator) -> None:
        head = FlowPoseHead()
        flow = torch.randn(2, 2, 480, 640, generator=rng).requires_grad_()
        K = torch.tensor([[320.0, 320.0, 320.0, 240.0]]).expand(2, 4)
        out = head(flow, K, scale=1.0)
        (out.raw.square().sum() + out.T_prev_curr.sum()).backward()
        assert flow.grad is not None and torch.isfinite(flow.grad).all() and flow.grad.abs().sum() > 0
        assert all(p.grad is not None for p in head.parameters())

    def test_state_dict_and_injection(self) -> None:
        net = TartanVOPoseNet()
        head = FlowPoseHead(pose_net=net)
        assert head.pose_net is net
        keys = list(head.state_dict())
        assert len(keys) == 120 and all(k.startswith("pose_net.") for k in keys)

    def test_weights(self, tmp_path: Path) -> None:
        torch.manual_seed(3)
        net = TartanVOPoseNet()
        path = tmp_path / "tartanvo.pkl"
        torch.save({f"flowPoseNet.{k}": v for k, v in net.state_dict().items()}, path)
        head = FlowPoseHead(weights=str(path))
        for k, v in net.state_dict().items():
            assert torch.equal(head.pose_net.state_dict()[k], v)
        torch.save({"flowPoseNet.firstconv.0.0.weight": torch.zeros(1)}, path)
        with pytest.raises(CheckpointError, match="missing keys"):
            FlowPoseHead(weights=str(path))

    def test_exception(self, head: FlowPoseHead) -> None:
        with pytest.raises(ValueError, match="either"):
            FlowPoseHead(pose_net=TartanVOPoseNet(), weights="x.pkl")
        with pytest.raises(ValueError, match="pose_std"):
            FlowPoseHead(pose_std=(1.0,))
        with pytest.raises(ValueError, match="flow_norm"):
            FlowPoseHead(flow_norm=-1.0)
        with pytest.raises(ShapeError, match="intrinsics"):
            head(torch.zeros(1, 2, 480, 640), torch.zeros(4))

    def test_dtype_device(self, device: torch.device, dtype: torch.dtype) -> None:
        head = FlowPoseHead().to(device=device, dtype=dtype)
        out = head(
            torch.zeros(1, 2, 448, 640, device=device, dtype=dtype),
            torch.tensor([[320.0, 320.0, 320.0, 224.0]], device=device, dtype=dtype),
            scale=0.5,
        )
        assert out.T_prev_curr.dtype == dtype and out.T_prev_curr.device.type == device.type


def test_built_from_config() -> None:
    # LightningCLI builds injected modules with jsonargparse from the typed __init__ signatures.
    jsonargparse = pytest.importorskip("jsonargparse")
    from evo_toolkit.pose import UpToScaleLoss

    parser = jsonargparse.ArgumentParser(exit_on_error=False)
    parser.add_class_arguments(FlowPoseHead, "head")
    parser.add_class_arguments(UpToScaleLoss, "loss")
    cfg = parser.parse_args(
        ["--head.flow_norm=10", "--head.pose_std=[1,1,1,0.1,0.1,0.1]", "--loss.reduction=sum"]
    )
    instantiate = getattr(parser, "instantiate", None) or parser.instantiate_classes
    built = instantiate(cfg)
    assert isinstance(built.head, FlowPoseHead) and built.head.flow_norm == 10.0
    assert built.head.pose_std.tolist() == pytest.approx([1, 1, 1, 0.1, 0.1, 0.1])
    assert built.loss.reduction == "sum"
    with pytest.raises(jsonargparse.ArgumentError):
        parser.parse_args(["--loss.reduction=avg"])
