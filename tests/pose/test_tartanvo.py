from __future__ import annotations

import pytest
import torch

from evo_toolkit.pose import TARTANVO_INPUT_HW, TartanVOPoseNet
from evo_toolkit.pose.tartanvo import BasicBlock
from evo_toolkit.utils.errors import ShapeError

# Key/shape table of the official VOFlowRes (castacks/tartanvo Network/VOFlowNet.py), see docs/models.md §4.
_STAGES = {1: (3, 32, 64), 2: (4, 64, 128), 3: (6, 128, 128), 4: (7, 128, 256), 5: (3, 256, 256)}


def _official_table() -> dict[str, tuple[int, ...]]:
    table: dict[str, tuple[int, ...]] = {}
    for i, (cin, cout) in enumerate([(4, 32), (32, 32), (32, 32)]):
        table[f"firstconv.{i}.0.weight"] = (cout, cin, 3, 3)
        table[f"firstconv.{i}.0.bias"] = (cout,)
    for s, (blocks, cin, cout) in _STAGES.items():
        for b in range(blocks):
            c_in = cin if b == 0 else cout
            table[f"layer{s}.{b}.conv1.0.weight"] = (cout, c_in, 3, 3)
            table[f"layer{s}.{b}.conv1.0.bias"] = (cout,)
            table[f"layer{s}.{b}.conv2.weight"] = (cout, cout, 3, 3)
            table[f"layer{s}.{b}.conv2.bias"] = (cout,)
            if b == 0:
                table[f"layer{s}.0.downsample.weight"] = (cout, cin, 1, 1)
                table[f"layer{s}.0.downsample.bias"] = (cout,)
    for head in ("voflow_trans", "voflow_rot"):
        table[f"{head}.0.0.weight"] = (128, 1536)
        table[f"{head}.0.0.bias"] = (128,)
        table[f"{head}.1.0.weight"] = (32, 128)
        table[f"{head}.1.0.bias"] = (32,)
        table[f"{head}.2.weight"] = (3, 32)
        table[f"{head}.2.bias"] = (3,)
    return table


@pytest.fixture(scope="module")
def net() -> TartanVOPoseNet:
    torch.manual_seed(0)
    return TartanVOPoseNet().eval()


class TestTartanVOPoseNet:
    def test_smoke(self, net: TartanVOPoseNet) -> None:
        out = net(torch.randn(1, 4, *TARTANVO_INPUT_HW))
        assert torch.isfinite(out).all()

    def test_cardinality(self, net: TartanVOPoseNet) -> None:
        assert net(torch.randn(3, 4, 112, 160)).shape == (3, 6)

    def test_state_dict_table(self, net: TartanVOPoseNet) -> None:
        sd = net.state_dict()
        table = _official_table()
        assert len(sd) == 120 == len(table)
        assert {k: tuple(v.shape) for k, v in sd.items()} == table

    def test_parameter_counts(self, net: TartanVOPoseNet) -> None:
        counts = {
            name: sum(p.numel() for p in getattr(net, name).parameters())
            for name in (
                "firstconv",
                "layer1",
                "layer2",
                "layer3",
                "layer4",
                "layer5",
                "voflow_trans",
                "voflow_rot",
            )
        }
        assert counts == {
            "firstconv": 19_680,
            "layer1": 205_248,
            "layer2": 1_115_264,
            "layer3": 1_787_520,
            "layer4": 7_999_232,
            "layer5": 3_606_272,
            "voflow_trans": 200_963,
            "voflow_rot": 200_963,
        }
        assert sum(p.numel() for p in net.parameters()) == 15_135_142
        assert not list(net.buffers())

    def test_exception(self, net: TartanVOPoseNet) -> None:
        with pytest.raises(ShapeError, match="x"):
            net(torch.zeros(1, 4, 120, 160))
        with pytest.raises(ShapeError):
            net(torch.zeros(1, 2, 112, 160))
        with pytest.raises(ShapeError):
            net(torch.zeros(4, 112, 160))

    def test_feature_spatial_sizes(self, net: TartanVOPoseNet) -> None:
        sizes = []
        x = net.firstconv(torch.zeros(1, 4, 112, 160))
        sizes.append(tuple(x.shape[-2:]))
        for i in range(1, 6):
            x = getattr(net, f"layer{i}")(x)
            sizes.append(tuple(x.shape[-2:]))
        assert sizes == [(56, 80), (28, 40), (14, 20), (7, 10), (4, 5), (2, 3)]

    def test_feature_heads_are_separate(self, net: TartanVOPoseNet) -> None:
        # Translation comes only from voflow_trans, rotation only from voflow_rot.
        x = torch.randn(2, 4, 112, 160)
        feat = net.firstconv(x)
        for i in range(1, 6):
            feat = getattr(net, f"layer{i}")(feat)
        feat = feat.flatten(1)
        out = net(x)
        torch.testing.assert_close(out[:, :3], net.voflow_trans(feat))
        torch.testing.assert_close(out[:, 3:], net.voflow_rot(feat))

    def test_basic_block_matches_definition(self) -> None:
        block = BasicBlock(8, 16, stride=2)
        x = torch.randn(1, 8, 9, 10)
        ref = torch.relu(block.conv2(torch.relu(block.conv1[0](x))) + block.downsample(x))
        torch.testing.assert_close(block(x), ref)
        assert block(x).shape == (1, 16, 5, 5)
        assert BasicBlock(16, 16).downsample is None

    def test_backward(self, dtype: torch.dtype) -> None:
        net = TartanVOPoseNet().to(dtype)
        x = torch.randn(1, 4, 112, 160, dtype=dtype, requires_grad=True)
        net(x).square().sum().backward()
        assert x.grad is not None and torch.isfinite(x.grad).all()
        assert all(p.grad is not None for p in net.parameters())

    def test_device(self, device: torch.device) -> None:
        net = TartanVOPoseNet().to(device)
        out = net(torch.randn(2, 4, 112, 160).to(device))
        assert out.device.type == device.type


class TestSmallPreset:
    def test_cardinality_and_size(self):
        net = TartanVOPoseNet("small")
        assert net(torch.zeros(2, 4, 112, 160)).shape == (2, 6)
        assert sum(p.numel() for p in net.parameters()) == 1_922_838
        # same key layout as the official network, only fewer blocks per stage
        std_keys = set(TartanVOPoseNet().state_dict())
        assert set(net.state_dict()) <= std_keys

    def test_exception(self):
        with pytest.raises(ValueError, match="preset"):
            TartanVOPoseNet("tiny")
