from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow.raft.encoders import BasicEncoder, InstanceNorm2d, ResidualBlock
from evo_toolkit.flow.raft.update import SepConvGRU, UpdateBlock


class TestBasicEncoder:
    @pytest.mark.parametrize("norm", ["instance", "batch", "none"])
    def test_cardinality(self, norm: str, rng: torch.Generator) -> None:
        enc = BasicEncoder(in_channels=3, output_dim=16, norm_fn=norm, dims=(8, 12, 16))  # type: ignore[arg-type]
        out = enc(torch.randn(2, 3, 32, 40, generator=rng))
        assert out.shape == (2, 16, 4, 5)

    def test_instance_norm_has_no_state(self) -> None:
        enc = BasicEncoder(in_channels=3, output_dim=16, norm_fn="instance", dims=(8, 12, 16))
        assert not any("norm" in k for k in enc.state_dict())

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="dims"):
            BasicEncoder(dims=(8, 12))
        with pytest.raises(ValueError, match="norm_fn"):
            ResidualBlock(4, 4, norm_fn="group")  # type: ignore[arg-type]


class TestUpdateBlock:
    def test_cardinality(self, rng: torch.Generator) -> None:
        blk = UpdateBlock(
            corr_channels=18, hidden_dim=8, context_dim=6, motion_dims=(8, 8, 8, 4, 10), head_dim=12
        )
        net = torch.randn(1, 8, 4, 5, generator=rng)
        out_net, mask, delta = blk(
            net, torch.randn(1, 6, 4, 5), torch.randn(1, 18, 4, 5), torch.randn(1, 2, 4, 5)
        )
        assert out_net.shape == net.shape and mask.shape == (1, 576, 4, 5) and delta.shape == (1, 2, 4, 5)

    def test_gru_keeps_hidden_in_range(self, rng: torch.Generator) -> None:
        gru = SepConvGRU(hidden_dim=4, input_dim=3)
        h = torch.tanh(torch.randn(1, 4, 6, 6, generator=rng))
        out = gru(h, torch.randn(1, 3, 6, 6, generator=rng))
        assert out.abs().max() <= 1.0  # convex combination of tanh-bounded states


def test_instance_norm_keeps_channels_last_and_its_values():
    gen = torch.Generator().manual_seed(0)
    x = (torch.randn(3, 8, 10, 12, generator=gen) * 3 + 1).requires_grad_()
    xc = x.detach().contiguous(memory_format=torch.channels_last).requires_grad_()
    norm = InstanceNorm2d(8)
    ref, out = torch.nn.InstanceNorm2d(8)(x), norm(xc)
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    g = torch.randn(ref.shape, generator=gen)
    (ref * g).sum().backward()
    (out * g).sum().backward()
    torch.testing.assert_close(xc.grad, x.grad, rtol=1e-4, atol=1e-5)
    assert torch.equal(norm(x.detach()), torch.nn.InstanceNorm2d(8)(x.detach()))  # NCHW: the plain path
    assert norm.state_dict() == {}


@pytest.mark.parametrize("norm_fn", ["instance", "batch"])
def test_encoder_channels_last_gives_the_nchw_features(norm_fn):
    torch.manual_seed(0)
    enc = BasicEncoder(15, 32, norm_fn=norm_fn, dims=(16, 24, 32)).eval()
    x = torch.randn(2, 15, 64, 96)
    with torch.no_grad():
        enc.channels_last = False
        ref = enc(x)
        enc.channels_last = True
        out = enc(x)
    assert out.is_contiguous() and out.shape == ref.shape
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-4)
    assert BasicEncoder(15, 32, norm_fn=norm_fn, dims=(16, 24, 32)).channels_last is None  # default: on CPU


def test_folded_batch_norms_match_the_norms() -> None:
    """Eval-mode context encoder: folding the batch norms changes only float rounding; the folded
    parameters follow the statistics; training mode and autograd keep the norms."""
    torch.manual_seed(0)
    enc = BasicEncoder(15, 64, norm_fn="batch", dims=(16, 24, 32))
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(2, 15, 32, 48, generator=gen)
    for _ in range(2):  # non-trivial running statistics
        enc(x)
    enc.eval()
    with torch.no_grad():
        enc.fold_norms = False
        ref = enc(x)
        enc.fold_norms = True
        folded = enc(x)
        torch.testing.assert_close(folded, ref, atol=1e-4, rtol=1e-4)
        enc.layer1[0].norm1.running_mean.add_(0.5)  # a statistic changes: the folded copy is refreshed
        enc.fold_norms = False
        ref2 = enc(x)
        enc.fold_norms = True
        torch.testing.assert_close(enc(x), ref2, atol=1e-4, rtol=1e-4)
    assert not torch.allclose(ref, ref2)
    assert not any("folded" in k for k in enc.state_dict())
    out = enc(x)  # autograd: the norms themselves
    enc.fold_norms = False
    assert torch.equal(out, enc(x))


@pytest.mark.parametrize("norm_fn", ["instance", "batch"])
def test_inference_forward_equals_the_autograd_forward(norm_fn) -> None:
    """Without autograd the blocks add the residual in place and convolve through oneDNN: same values."""
    torch.manual_seed(2)
    enc = BasicEncoder(15, 32, norm_fn=norm_fn, dims=(16, 24, 32)).eval()
    x = torch.randn(1, 15, 40, 56, generator=torch.Generator().manual_seed(3))
    with_grad = enc(x)
    with torch.inference_mode():
        fast = enc(x)
    torch.testing.assert_close(fast, with_grad.detach(), atol=1e-4, rtol=1e-4)
    assert with_grad.requires_grad


@pytest.mark.parametrize("relu", [False, True])
def test_in_place_instance_norm_equals_the_module(relu, monkeypatch) -> None:
    from evo_toolkit.flow.raft import encoders

    gen = torch.Generator().manual_seed(5)
    x = (torch.randn(2, 24, 33, 47, generator=gen) * 3 + 2).contiguous(memory_format=torch.channels_last)
    ref = InstanceNorm2d(24)(x.contiguous())
    if relu:
        ref = torch.relu(ref)
    outs = []
    for threads in (1, 2):  # serial and parallel drivers, the same values
        monkeypatch.setattr(encoders, "NORM_VALUES_PER_THREAD", 1)
        monkeypatch.setattr(torch, "get_num_threads", lambda t=threads: t)
        y = x.clone(memory_format=torch.channels_last)
        with torch.inference_mode():
            assert encoders.instance_norm_(y, 1e-5, relu)
        outs.append(y)
    torch.testing.assert_close(outs[0], ref, atol=1e-5, rtol=1e-5)
    assert torch.equal(outs[0], outs[1])
    assert outs[0].is_contiguous(memory_format=torch.channels_last)


def test_in_place_instance_norm_leaves_other_inputs_alone(monkeypatch) -> None:
    from evo_toolkit.flow.raft import encoders

    x = torch.randn(1, 8, 6, 7)
    before = x.clone()
    assert not encoders.instance_norm_(x, 1e-5)  # NCHW
    xl = x.contiguous(memory_format=torch.channels_last)
    assert not encoders.instance_norm_(xl.double(), 1e-5)  # float64
    assert not encoders.instance_norm_(xl.clone().requires_grad_(), 1e-5)  # autograd
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    assert not encoders.instance_norm_(xl, 1e-5)
    assert torch.equal(x, before) and torch.equal(xl, before)
