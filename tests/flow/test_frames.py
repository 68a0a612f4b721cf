"""FrameRAFT (RAFT on frames, built on ERAFT), its predict_flow dispatch and official-RAFT loading."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from evo_toolkit.flow import ERAFT, EVFlowNet, FrameRAFT, load_official_raft
from evo_toolkit.flow.predict import predict_flow
from evo_toolkit.utils.errors import CheckpointError, ShapeError

H, W = 32, 48  # pads to 32x64; corr_levels=2 keeps the coarsest correlation level >= 2x2


def _tiny(**kw) -> FrameRAFT:
    torch.manual_seed(0)
    kw.setdefault("preset", "small")
    kw.setdefault("corr_levels", 2)
    kw.setdefault("iters", 2)
    return FrameRAFT(**kw).eval()


def _images(b: int = 1, c: int = 1, h: int = H, w: int = W, seed: int = 0
            ) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, c, h, w, generator=g), torch.rand(b, c, h, w, generator=g)


class TestFrameRAFT:
    @pytest.mark.parametrize("in_channels", [1, 3])
    @pytest.mark.parametrize("context_from", ["old", "new"])
    def test_smoke(self, in_channels, context_from, device):
        net = _tiny(in_channels=in_channels, context_from=context_from).to(device)
        i0, i1 = _images(c=in_channels)
        with torch.no_grad():
            low, preds = net(i0.to(device), i1.to(device))
        assert torch.isfinite(preds[-1]).all() and torch.isfinite(low).all()
        assert isinstance(net, ERAFT) and net.context_from == context_from

    def test_cardinality(self, device):
        net = _tiny().to(device)
        i0, i1 = _images(b=2)
        with torch.no_grad():
            low, preds = net(i0.to(device), i1.to(device), iters=3)
        assert low.shape == (2, 2, 4, 8)  # 1/8 of the padded 32x64 grid
        assert len(preds) == 3 and all(p.shape == (2, 2, H, W) for p in preds)
        assert preds[-1].device.type == torch.device(device).type

    def test_exception(self):
        net = _tiny()
        i0, i1 = _images()
        with pytest.raises(ShapeError, match="image_t1"):
            net(i0, i1[..., :-1])
        with pytest.raises(ShapeError, match="channel"):
            net(torch.rand(1, 3, H, W), torch.rand(1, 3, H, W))
        with pytest.raises(ShapeError, match="image_t0"):
            net(i0[0], i1[0])
        with pytest.raises(TypeError, match="floating"):
            net((i0 * 255).to(torch.uint8), i1)
        with pytest.raises(ShapeError, match="minimum"):
            FrameRAFT(preset="small", iters=1)(*_images())  # 4 levels need >= 128 px
        with pytest.raises(ValueError, match="in_channels"):
            FrameRAFT(in_channels=2)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="context_from"):
            ERAFT(preset="small", context_from="first")  # type: ignore[arg-type]

    def test_feature_is_eraft_on_normalised_frames_with_first_image_context(self):
        frame = _tiny()
        eraft = ERAFT(in_channels=1, preset="small", corr_levels=2, iters=2, context_from="old").eval()
        eraft.load_state_dict(frame.state_dict(), strict=True)
        i0, i1 = _images(h=32, w=64)  # a multiple of 32: no padding anywhere
        with torch.no_grad():
            lf, pf = frame(i0, i1)
            le, pe = eraft(2 * i0 - 1, 2 * i1 - 1)
        assert torch.equal(lf, le) and all(torch.equal(a, b) for a, b in zip(pf, pe))

    def test_feature_context_reads_the_first_image(self):
        seen = []
        i0, i1 = _images(h=32, w=64)
        for ctx in ("old", "new"):
            net = _tiny(context_from=ctx)
            hook = net.cnet.register_forward_pre_hook(lambda m, args: seen.append(args[0].clone()))
            with torch.no_grad():
                net(i0, i1)
            hook.remove()
        assert torch.equal(seen[0], 2 * i0 - 1) and torch.equal(seen[1], 2 * i1 - 1)

    def test_feature_replicate_padding_top_left(self):
        net = _tiny()
        eraft = ERAFT(in_channels=1, preset="small", corr_levels=2, iters=2, context_from="old").eval()
        eraft.load_state_dict(net.state_dict(), strict=True)
        i0, i1 = _images(h=40, w=50)  # pads to 64x64: 24 rows on top, 14 columns on the left
        with torch.no_grad():
            low, preds = net(i0, i1)
            p0 = F.pad(2 * i0 - 1, (14, 0, 24, 0), mode="replicate")
            p1 = F.pad(2 * i1 - 1, (14, 0, 24, 0), mode="replicate")
            ref_low, ref = eraft(p0, p1)
        assert preds[-1].shape == (1, 2, 40, 50) and low.shape == (1, 2, 8, 8)
        torch.testing.assert_close(preds[-1], ref[-1][..., 24:, 14:], rtol=0, atol=0)
        torch.testing.assert_close(low, ref_low, rtol=0, atol=0)

    def test_feature_gray_input_to_rgb_model(self):
        net = _tiny(in_channels=3)
        i0, i1 = _images()
        with torch.no_grad():
            _, gray = net(i0, i1)
            _, rgb = net(i0.repeat(1, 3, 1, 1), i1.repeat(1, 3, 1, 1))
        assert torch.equal(gray[-1], rgb[-1])

    def test_feature_warm_start_and_backward(self):
        net = _tiny().train()
        i0, i1 = _images(b=2)
        low, preds = net(i0, i1)
        preds[-1].abs().mean().backward()
        assert net.fnet.conv1.weight.grad is not None and net.cnet.conv1.weight.grad is not None
        net.eval()
        with torch.no_grad():
            low2, _ = net(i0, i1, flow_init=low.detach())
        assert low2.shape == low.shape
        with pytest.raises(ShapeError, match="flow_init"):
            net(i0, i1, flow_init=torch.zeros(2, 2, 4, 6))

    def test_feature_raft_parameter_count(self):
        # RAFT's full model (3-channel input, 4 levels, radius 4): 5,257,536 parameters; this is the
        # E-RAFT count of docs/models.md §1 (5,332,800 for 15 bins) minus 2 * 64 * 7 * 7 * 12 input weights.
        net = FrameRAFT(in_channels=3)
        assert sum(p.numel() for p in net.parameters()) == 5_257_536
        assert set(net.state_dict()) == set(ERAFT(in_channels=3).state_dict())


class TestPredictFlowDispatch:
    def test_module_equals_forward(self):
        net = _tiny()
        i0, i1 = _images(b=2)
        batch = {"image_t0": i0, "image_t1": i1, "voxel_t0": torch.randn(2, 15, H, W)}
        with torch.no_grad():
            preds, low = predict_flow(net, batch, iters=2)
            ref_low, ref = net(i0, i1, iters=2)
        assert torch.equal(preds[-1], ref[-1]) and torch.equal(low, ref_low) and len(preds) == 2

    def test_exception_missing_frames(self):
        with pytest.raises(KeyError, match="include_images"):
            v = torch.zeros(1, 15, H, W)
            predict_flow(_tiny(), {"voxel_t0": v, "voxel_t1": v})

    def test_other_backbones_unchanged(self):
        eraft = ERAFT(in_channels=2, preset="small", corr_levels=2, iters=1).eval()
        ev = EVFlowNet(base_channels=2).eval()
        v = torch.randn(1, 2, H, W)
        i0, i1 = _images()
        batch = {"voxel_t0": v, "voxel_t1": v, "image_t0": i0, "image_t1": i1}
        with torch.no_grad():
            assert predict_flow(eraft, batch)[0][-1].shape == (1, 2, H, W)
            assert predict_flow(ev, batch)[1] is None
        with pytest.raises(TypeError, match="FrameRAFT"):
            predict_flow(torch.nn.Identity(), batch)


class TestLoadOfficialRAFT:
    def test_feature_round_trip_with_dataparallel_prefix(self, tmp_path):
        src = _tiny(in_channels=3)
        path = tmp_path / "raft-tiny.pth"
        torch.save({f"module.{k}": v for k, v in src.state_dict().items()}, path)
        net = load_official_raft(path, preset="small", corr_levels=2, iters=2)
        assert not net.training and net.in_channels == 3 and net.context_from == "old"
        i0, i1 = _images(c=3)
        with torch.no_grad():
            assert torch.equal(net(i0, i1)[1][-1], src(i0, i1)[1][-1])

    def test_exception(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            load_official_raft(tmp_path / "missing.pth")
        path = tmp_path / "gray.pth"
        torch.save(_tiny(in_channels=1).state_dict(), path)
        with pytest.raises(CheckpointError, match="3-channel"):
            load_official_raft(path, preset="small", corr_levels=2)
        torch.save(_tiny(in_channels=3).state_dict(), path)
        with pytest.raises(CheckpointError, match="shape mismatches"):
            load_official_raft(path, preset="small")  # file has 2 correlation levels, model 4
        (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
        with pytest.raises(CheckpointError, match="cannot be read"):
            load_official_raft(tmp_path / "junk.pth")
