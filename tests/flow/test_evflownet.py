from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from evo_toolkit.flow import EVFlowNet
from evo_toolkit.utils.errors import ShapeError


def _expected_table() -> dict[str, tuple[int, ...]]:
    """docs/models.md §3: multires_unet.* with base 32, 2 input channels, kernel 3."""
    t: dict[str, tuple[int, ...]] = {}

    def conv(key: str, cout: int, cin: int, k: int) -> None:
        t[f"multires_unet.{key}.weight"] = (cout, cin, k, k)
        t[f"multires_unet.{key}.bias"] = (cout,)

    for i, (cin, cout) in enumerate([(2, 64), (64, 128), (128, 256), (256, 512)]):
        conv(f"encoders.{i}.conv2d", cout, cin, 3)
    for i in range(2):
        conv(f"resblocks.{i}.conv1", 512, 512, 3)
        conv(f"resblocks.{i}.conv2", 512, 512, 3)
    for i, (cin, cout) in enumerate([(1024, 256), (514, 128), (258, 64), (130, 32)]):
        conv(f"decoders.{i}.conv2d", cout, cin, 3)
    for i, cin in enumerate([256, 128, 64, 32]):
        conv(f"preds.{i}.conv2d", 2, cin, 1)
    return t


class TestEVFlowNet:
    def test_state_dict_table(self) -> None:
        net = EVFlowNet()
        got = {k: tuple(v.shape) for k, v in net.state_dict().items()}
        assert len(got) == 32
        assert got == _expected_table()
        assert sum(p.numel() for p in net.parameters()) == 14_128_552

    def test_cardinality_upsampled(self, rng: torch.Generator) -> None:
        net = EVFlowNet(base_channels=4)
        out = net(torch.rand(2, 2, 32, 48, generator=rng))
        assert len(out) == 4 and all(o.shape == (2, 2, 32, 48) for o in out)

    def test_native_scales_and_nearest(self, rng: torch.Generator) -> None:
        net = EVFlowNet(base_channels=4, upsample_outputs=False)
        x = torch.rand(1, 2, 32, 48, generator=rng)
        native = net(x)
        assert [tuple(o.shape[-2:]) for o in native] == [(4, 6), (8, 12), (16, 24), (32, 48)]
        net.upsample_outputs = True
        up = net(x)
        for n, u in zip(native, up):
            f = 32 // n.shape[-2]
            torch.testing.assert_close(u, n.repeat_interleave(f, -2).repeat_interleave(f, -1))

    def test_bounded_by_flow_scaling(self, rng: torch.Generator) -> None:
        net = EVFlowNet(base_channels=4, flow_scaling=3.0)
        with torch.no_grad():
            for p in net.multires_unet.preds.parameters():
                p.mul_(1000.0)  # saturate the tanh
            out = net(torch.rand(1, 2, 16, 16, generator=rng) * 10)
        assert all(o.abs().max() <= 3.0 for o in out)
        assert out[-1].abs().max() > 2.9

    def test_matches_reference_forward(self, rng: torch.Generator) -> None:
        # an independent functional re-statement of the reference's forward (spec §1c)
        net = EVFlowNet(base_channels=4, flow_scaling=128.0)
        u = net.multires_unet
        x = torch.rand(1, 2, 32, 32, generator=rng)
        skips, y = [], x
        for e in u.encoders:
            y = F.relu(F.conv2d(y, e.conv2d.weight, e.conv2d.bias, stride=2, padding=1))
            skips.append(y)
        for r in u.resblocks:
            y = F.relu(r.conv2(F.relu(r.conv1(y))) + y)
        preds = []
        for i in range(4):
            y = torch.cat([y, skips[3 - i]], 1)
            if i:
                y = torch.cat([preds[-1], y], 1)
            d = u.decoders[i].conv2d
            y = F.relu(d(F.interpolate(y, scale_factor=2, mode="bilinear", align_corners=False)))
            preds.append(torch.tanh(u.preds[i].conv2d(y)))
        ref = [F.interpolate(p, scale_factor=32 / p.shape[-1]) * 128.0 for p in preds]
        for a, b in zip(net(x), ref):
            torch.testing.assert_close(a, b)

    def test_exception(self) -> None:
        net = EVFlowNet(base_channels=4)
        with pytest.raises(ShapeError, match="multiples of 16"):
            net(torch.zeros(1, 2, 30, 32))
        with pytest.raises(ShapeError, match="2 channels"):
            net(torch.zeros(1, 5, 32, 32))
        with pytest.raises(ValueError):
            EVFlowNet(kernel_size=4)

    @pytest.mark.grad
    def test_backward(self, rng: torch.Generator) -> None:
        net = EVFlowNet(base_channels=4)
        out = net(torch.rand(1, 2, 16, 16, generator=rng))
        sum(o.square().mean() for o in out).backward()
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


def test_inference_paths_match_the_reference_ops() -> None:
    """Under inference the decoders convolve without upsampling and the residual blocks use F(2x2, 3x3);
    with autograd every layer runs the reference ops. The flows agree to float rounding."""
    torch.manual_seed(0)
    net = EVFlowNet().eval()  # the reference widths: the Winograd paths apply
    x = torch.rand(1, 2, 64, 80, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        fast = net(x)
    ref = net(x.requires_grad_(True))
    for a, b in zip(fast, ref):
        assert float((a - b.detach()).abs().max()) <= 1e-4  # px


def test_a_model_built_under_inference_mode_matches() -> None:
    """Inference-tensor weights (no version counters): the transformed filters are recomputed, same flows."""
    torch.manual_seed(6)
    net = EVFlowNet().eval()
    x = torch.rand(1, 2, 64, 96, generator=torch.Generator().manual_seed(6))
    with torch.inference_mode():
        ref = net(x)[-1]
        built = EVFlowNet().eval()
        built.load_state_dict(net.state_dict())
        assert all(p.is_inference() for p in built.parameters())
        got, again = built(x)[-1], built(x)[-1]
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=0)
    assert torch.equal(got, again)
