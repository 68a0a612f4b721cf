from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest
import torch
from torch import nn

from evo_toolkit.flow import (
    ERAFT,
    EVFlowNet,
    load_eraft_state_dict,
    load_official_eraft,
    load_official_evflownet,
    read_module_pickle_state_dict,
)
from evo_toolkit.utils.errors import CheckpointError


def _randomise(model: nn.Module, seed: int) -> nn.Module:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for t in model.state_dict().values():
            if t.is_floating_point():
                t.copy_(torch.randn(t.shape, generator=g) * 0.05)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.running_var.abs_().add_(0.5)
    return model


class TestLoadOfficialERAFT:
    def test_strict_load_identical_outputs(self, tmp_path: Path, rng: torch.Generator) -> None:
        src = _randomise(ERAFT(), 1).eval()
        path = tmp_path / "dsec.tar"
        torch.save({"model": src.state_dict()}, path)
        loaded = load_official_eraft(path)
        assert not loaded.training and loaded.in_channels == 15
        v0 = torch.randn(1, 15, 128, 128, generator=rng)
        v1 = torch.randn(1, 15, 128, 128, generator=rng)
        with torch.no_grad():
            a_low, a = src(v0, v1, iters=2)
            b_low, b = loaded(v0, v1, iters=2)
        assert torch.equal(a[-1], b[-1]) and torch.equal(a_low, b_low)

    def test_module_prefix_and_bins(self, tmp_path: Path) -> None:
        src = ERAFT(in_channels=5)
        path = tmp_path / "mvsec_45.tar"
        torch.save({"model": {f"module.{k}": v for k, v in src.state_dict().items()}}, path)
        loaded = load_official_eraft(path, iters=6)
        assert loaded.in_channels == 5 and loaded.iters == 6
        for k, v in src.state_dict().items():
            assert torch.equal(loaded.state_dict()[k], v)

    def test_mismatch_report(self, tmp_path: Path) -> None:
        sd = ERAFT().state_dict()
        sd.pop("cnet.layer2.0.downsample.1.weight")
        sd["update_block.extra.weight"] = torch.zeros(1)
        sd["update_block.mask.2.weight"] = torch.zeros(575, 256, 1, 1)
        path = tmp_path / "bad.tar"
        torch.save({"model": sd}, path)
        with pytest.raises(CheckpointError) as info:
            load_official_eraft(path)
        msg = str(info.value)
        assert "1 missing keys: cnet.layer2.0.downsample.1.weight" in msg
        assert "1 unexpected keys: update_block.extra.weight" in msg
        assert "update_block.mask.2.weight: checkpoint (575, 256, 1, 1) vs model (576, 256, 1, 1)" in msg

    def test_bad_files(self, tmp_path: Path) -> None:
        with pytest.raises(FileNotFoundError):
            load_official_eraft(tmp_path / "missing.tar")
        torch.save({"optimizer": {"lr": 1.0}}, tmp_path / "noweights.tar")
        with pytest.raises(CheckpointError, match="no state_dict"):
            load_official_eraft(tmp_path / "noweights.tar")
        (tmp_path / "junk.tar").write_bytes(b"not a checkpoint")
        with pytest.raises(CheckpointError):
            load_official_eraft(tmp_path / "junk.tar")

    def test_load_eraft_state_dict_small(self) -> None:
        src = ERAFT.small()
        dst = load_eraft_state_dict(ERAFT.small(), src.state_dict())
        assert all(torch.equal(dst.state_dict()[k], v) for k, v in src.state_dict().items())
        with pytest.raises(CheckpointError, match="shape mismatches"):
            load_eraft_state_dict(ERAFT(), src.state_dict())


class TestLoadOfficialEVFlowNet:
    def test_state_dict_file(self, tmp_path: Path, rng: torch.Generator) -> None:
        src = EVFlowNet(base_channels=4)
        torch.save({"state_dict": src.state_dict()}, tmp_path / "w.pth")
        loaded = load_official_evflownet(tmp_path / "w.pth")
        x = torch.rand(1, 2, 16, 16, generator=rng)
        with torch.no_grad():
            assert all(torch.equal(a, b) for a, b in zip(src(x), loaded(x)))

    def test_whole_pickled_module_without_its_classes(self, tmp_path: Path, rng: torch.Generator) -> None:
        # Pickle an nn.Module whose classes live in a throw-away module (as event_flow's MLflow model.pth),
        # then drop that module so the classes cannot be imported while loading.
        fake = types.ModuleType("fake_event_flow_models")
        exec(
            "import torch\n"
            "from torch import nn\n"
            "class ConvLayer(nn.Module):\n"
            "    def __init__(self, conv):\n"
            "        super().__init__(); self.conv2d = conv; self.activation = torch.tanh\n"
            "class Holder(nn.Module):\n"
            "    pass\n",
            fake.__dict__,
        )
        sys.modules["fake_event_flow_models"] = fake
        try:
            ref = EVFlowNet(base_channels=4)
            whole = fake.Holder()
            whole.multires_unet = fake.Holder()
            for group in ("encoders", "resblocks", "decoders", "preds"):
                src_list = getattr(ref.multires_unet, group)
                items = [fake.ConvLayer(m.conv2d) if hasattr(m, "conv2d") else m for m in src_list]
                setattr(whole.multires_unet, group, nn.ModuleList(items))
            whole.register_buffer("scratch", torch.zeros(3), persistent=False)
            torch.save(whole, tmp_path / "model.pth")
        finally:
            del sys.modules["fake_event_flow_models"]
        sd = read_module_pickle_state_dict(tmp_path / "model.pth")
        assert "scratch" not in sd and len(sd) == 32
        loaded = load_official_evflownet(tmp_path / "model.pth")
        x = torch.rand(1, 2, 16, 16, generator=rng)
        with torch.no_grad():
            assert all(torch.equal(a, b) for a, b in zip(ref(x), loaded(x)))

    def test_not_evflownet(self, tmp_path: Path) -> None:
        torch.save({"model": ERAFT.small().state_dict()}, tmp_path / "eraft.tar")
        with pytest.raises(CheckpointError, match="not an EV-FlowNet"):
            load_official_evflownet(tmp_path / "eraft.tar")
