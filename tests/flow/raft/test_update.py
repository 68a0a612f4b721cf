from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow.raft import UpdateBlock


@pytest.fixture(scope="module")
def block() -> UpdateBlock:
    torch.manual_seed(0)
    return (
        UpdateBlock(
            corr_channels=2 * 49, hidden_dim=32, context_dim=24, motion_dims=(40, 36, 20, 12, 30), head_dim=48
        )
        .double()
        .eval()
    )


def _inputs(rng: torch.Generator, b: int = 2, h: int = 6, w: int = 7) -> tuple[torch.Tensor, ...]:
    def r(c: int) -> torch.Tensor:
        return torch.randn(b, c, h, w, generator=rng, dtype=torch.float64)

    return r(32), r(24), r(2 * 49), r(2)


def test_step_equals_forward(block: UpdateBlock, rng: torch.Generator) -> None:
    net, inp, corr, flow = _inputs(rng)
    with torch.no_grad():
        ref = block(net, inp, corr, flow)
        prepared = block.prepare(inp)
        ours = block.step(net, prepared, corr, flow)
        no_mask = block.step(net, prepared, corr, flow, with_mask=False)
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    assert no_mask[1] is None
    assert torch.equal(no_mask[0], ours[0]) and torch.equal(no_mask[2], ours[2])


def test_prepared_context_is_reused_across_steps(block: UpdateBlock, rng: torch.Generator) -> None:
    net, inp, corr, flow = _inputs(rng)
    prepared = block.prepare(inp)
    with torch.no_grad():
        for _ in range(3):  # a few refinement steps with one preparation
            ref_net, _, ref_delta = block(net, inp, corr, flow)
            net, _, delta = block.step(net, prepared, corr, flow)
            torch.testing.assert_close(net, ref_net, atol=1e-12, rtol=0)
            flow = flow + delta
            torch.testing.assert_close(delta, ref_delta, atol=1e-12, rtol=0)


def test_prepare_checks_the_context_width(block: UpdateBlock, rng: torch.Generator) -> None:
    with pytest.raises(ValueError, match="context has 62 channels"):
        block.gru.prepare(torch.zeros(1, 62, 4, 4, dtype=torch.float64))


def test_packed_step_on_channels_last_maps_matches_the_reference() -> None:
    """``eraft-small``'s widths in float32 inference: the GRU has no Winograd path, so the whole step runs
    on channels-last maps with packed filters (flow/packedconv.py); same outputs to float rounding."""
    torch.manual_seed(0)
    block = UpdateBlock(
        corr_channels=4 * 49, hidden_dim=64, context_dim=64, motion_dims=(96, 64, 64, 32, 64), head_dim=128
    ).eval()
    gen = torch.Generator().manual_seed(3)
    net = torch.randn(1, 64, 16, 20, generator=gen).tanh()
    inp = torch.randn(1, 64, 16, 20, generator=gen).relu()
    corr, flow = torch.randn(1, 196, 16, 20, generator=gen), torch.randn(1, 2, 16, 20, generator=gen)
    with torch.inference_mode():
        prepared = block.prepare(inp)
        assert all(p.packed is not None and p.line is None for p in prepared)
        ref_net, ref_mask, ref_delta = block(net, inp, corr, flow)
        got_net, got_mask, got_delta = block.step(net, prepared, corr, flow)
        again = block.step(got_net, prepared, corr, flow)  # the state comes back channels-last
        ref_again = block(ref_net, inp, corr, flow)
    assert got_delta.is_contiguous() and got_mask.is_contiguous()  # what callers read is NCHW
    pairs = [(got_net, ref_net), (got_mask, ref_mask), (got_delta, ref_delta), *zip(again, ref_again)]
    for got, ref in pairs:
        torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-5)
    with torch.no_grad():
        block.gru.convq1.weight.mul_(0.5)  # a weight change packs the gates again
        ref_net = block(net, inp, corr, flow)[0]
        got_net = block.step(net, block.prepare(inp), corr, flow)[0]
    torch.testing.assert_close(got_net, ref_net, rtol=1e-4, atol=1e-5)
    assert all(p.packed is None for p in block.prepare(inp))  # gradients needed: the reference ops
