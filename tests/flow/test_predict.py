"""predict_flow and the frozen (traced, optimised) inference path against the modules' forward."""

from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow import ERAFT, EVFlowNet
from evo_toolkit.flow.predict import FrozenFlow, frozen_flow, predict_flow


@pytest.fixture
def eraft_small():
    torch.manual_seed(0)
    return ERAFT(preset="small").eval()


def test_frozen_eraft_equals_forward(eraft_small):
    g = torch.Generator().manual_seed(1)
    batch = {
        "voxel_t0": torch.randn(1, 15, 100, 120, generator=g),
        "voxel_t1": torch.randn(1, 15, 100, 120, generator=g),
    }
    with torch.no_grad():
        ref, ref_low = predict_flow(eraft_small, batch, iters=3)
    out, low = predict_flow(eraft_small, batch, iters=3, frozen=True)
    assert len(out) == len(ref) == 3
    for a, b in zip(out, ref):
        assert a.shape == b.shape
        assert float((a - b).abs().max()) <= 1e-4  # px
    assert float((low - ref_low).abs().max()) <= 1e-4
    # a warm start is part of the traced signature
    with torch.no_grad():
        ref_w, _ = predict_flow(eraft_small, batch, iters=2, flow_init=ref_low)
    out_w, _ = predict_flow(eraft_small, batch, iters=2, flow_init=ref_low, frozen=True)
    assert float((out_w[-1] - ref_w[-1]).abs().max()) <= 1e-4


def test_frozen_cache_follows_the_weights(eraft_small):
    x = (torch.randn(1, 15, 128, 128), torch.randn(1, 15, 128, 128))
    first = frozen_flow(eraft_small, x, iters=1)
    assert frozen_flow(eraft_small, x, iters=1) is first  # same signature: cached
    with torch.no_grad():
        for p in eraft_small.parameters():
            p.mul_(0.5)  # in-place update bumps the version counters
    second = frozen_flow(eraft_small, x, iters=1)
    assert second is not first
    with torch.no_grad():
        ref = eraft_small(*x, iters=1)[1][-1]
    assert float((second(*x)[-1] - ref).abs().max()) <= 1e-4


def test_frozen_evflownet_equals_forward():
    torch.manual_seed(0)
    net = EVFlowNet().eval()
    batch = {"histogram": torch.rand(2, 2, 64, 96)}
    with torch.no_grad():
        ref, _ = predict_flow(net, batch)
    out, low = predict_flow(net, batch, frozen=True)
    assert low is None and len(out) == len(ref)
    for a, b in zip(out, ref):
        assert float((a - b).abs().max()) <= 1e-4


def test_frozen_rejects_training_mode(eraft_small):
    eraft_small.train()
    with pytest.raises(ValueError, match="training mode"):
        FrozenFlow(eraft_small, (torch.randn(1, 15, 128, 128), torch.randn(1, 15, 128, 128)))
    amp = ERAFT(preset="small", mixed_precision=True).eval()
    with pytest.raises(ValueError, match="mixed precision"):
        FrozenFlow(amp, (torch.randn(1, 15, 128, 128), torch.randn(1, 15, 128, 128)))
