from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import pytest
import torch

from evo_toolkit.pose import TartanVOPoseNet, extract_pose_state_dict, load_official_tartanvo
from evo_toolkit.utils.errors import CheckpointError


@pytest.fixture(scope="module")
def source_net() -> TartanVOPoseNet:
    torch.manual_seed(7)
    return TartanVOPoseNet().eval()


def _vonet_state_dict(net: TartanVOPoseNet, prefix: str = "") -> OrderedDict[str, torch.Tensor]:
    """A state_dict laid out like the official VONet: flowNet.* (PWC, a few entries) + flowPoseNet.*."""
    sd: OrderedDict[str, torch.Tensor] = OrderedDict()
    sd[f"{prefix}flowNet.conv1a.0.weight"] = torch.randn(16, 3, 3, 3)
    sd[f"{prefix}flowNet.conv1a.0.bias"] = torch.randn(16)
    sd[f"{prefix}flowNet.predict_flow6.weight"] = torch.randn(2, 565, 3, 3)
    for k, v in net.state_dict().items():
        sd[f"{prefix}flowPoseNet.{k}"] = v.clone()
    return sd


def _same_weights(a: TartanVOPoseNet, b: TartanVOPoseNet) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


class TestLoadOfficialTartanVO:
    def test_strict_load_file(self, source_net: TartanVOPoseNet, tmp_path: Path) -> None:
        # The released format: torch.save of the DataParallel-wrapped VONet state_dict.
        path = tmp_path / "tartanvo_1914.pkl"
        torch.save(_vonet_state_dict(source_net, prefix="module."), path)
        net = load_official_tartanvo(path)
        assert isinstance(net, TartanVOPoseNet) and not net.training
        assert _same_weights(net, source_net)
        x = torch.randn(1, 4, 112, 160)
        with torch.no_grad():
            torch.testing.assert_close(net(x), source_net(x), rtol=0, atol=0)

    @pytest.mark.parametrize("layout", ["vonet", "vonet_dataparallel", "standalone", "nested"])
    def test_strict_load_layouts(self, layout: str, source_net: TartanVOPoseNet) -> None:
        if layout == "vonet":
            obj: dict = _vonet_state_dict(source_net)
        elif layout == "vonet_dataparallel":
            obj = _vonet_state_dict(source_net, prefix="module.")
        elif layout == "standalone":
            obj = source_net.state_dict()
        else:
            obj = {"state_dict": _vonet_state_dict(source_net), "epoch": torch.tensor(3)}
        assert _same_weights(load_official_tartanvo(obj), source_net)

    def test_extract(self, source_net: TartanVOPoseNet) -> None:
        pose = extract_pose_state_dict(_vonet_state_dict(source_net, "module."))
        assert list(pose) == list(source_net.state_dict())
        assert len(pose) == 120

    def test_missing_key(self, source_net: TartanVOPoseNet) -> None:
        sd = _vonet_state_dict(source_net)
        del sd["flowPoseNet.layer3.2.conv2.weight"]
        with pytest.raises(CheckpointError, match=r"1 missing keys: layer3\.2\.conv2\.weight"):
            load_official_tartanvo(sd)

    def test_unexpected_key(self, source_net: TartanVOPoseNet) -> None:
        sd = _vonet_state_dict(source_net)
        sd["flowPoseNet.layer6.0.conv1.0.weight"] = torch.zeros(1)
        with pytest.raises(CheckpointError, match="unexpected keys: layer6.0.conv1.0.weight"):
            load_official_tartanvo(sd)

    def test_shape_mismatch(self, source_net: TartanVOPoseNet) -> None:
        sd = _vonet_state_dict(source_net)
        sd["flowPoseNet.voflow_rot.2.weight"] = torch.zeros(4, 32)
        with pytest.raises(
            CheckpointError, match=r"voflow_rot\.2\.weight: checkpoint \(4, 32\) vs model \(3, 32\)"
        ):
            load_official_tartanvo(sd)

    def test_flow_only_checkpoint(self) -> None:
        # A checkpoint without the pose network (e.g. PWC weights only) is reported, not half-loaded.
        with pytest.raises(CheckpointError, match="120 missing keys"):
            load_official_tartanvo({"flowNet.conv1a.0.weight": torch.zeros(16, 3, 3, 3)})

    def test_file_errors(self, tmp_path: Path) -> None:
        with pytest.raises(FileNotFoundError, match="not found"):
            load_official_tartanvo(tmp_path / "missing.pkl")
        bad = tmp_path / "garbage.pkl"
        bad.write_bytes(b"not a torch file")
        with pytest.raises(CheckpointError, match="garbage.pkl"):
            load_official_tartanvo(bad)
        not_dict = tmp_path / "list.pkl"
        torch.save([torch.zeros(1)], not_dict)
        with pytest.raises(CheckpointError, match="state_dict"):
            load_official_tartanvo(not_dict)
        with pytest.raises(CheckpointError, match="non-empty"):
            load_official_tartanvo({})
        with pytest.raises(CheckpointError, match="not tensors"):
            extract_pose_state_dict({"flowPoseNet.a": 1.0})
