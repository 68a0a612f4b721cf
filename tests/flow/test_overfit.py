"""Overfit tests: a few Adam steps on ONE learnable sample must drive the training loss down decisively.

They catch what shape and unit tests cannot: a detached graph, a loss that ignores the prediction, a
wrong sign between the inputs and the target, frozen parameters, NaN gradients. The sample is a voxel
pair (E-RAFT) or a two-channel count image (EV-FlowNet) of a smooth random texture translated by a
known integer displacement, with that displacement as the constant ground-truth flow: a target that is
consistent with the inputs. (A constant flow could also be fit through biases alone, so these tests
check that training works end to end, not that the networks generalise.)
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F

from evo_toolkit.flow import ERAFT, EVFlowNet, multiscale_flow_loss, sequence_loss

SHIFT_PX = (3, -2)  # (dx, dy): the newer input is the older one moved 3 px right and 2 px up


def _texture(channels: int, size: int, generator: torch.Generator) -> torch.Tensor:
    """(channels, size, size) smooth random texture: white noise at 1/4 resolution, bilinearly upsampled."""
    coarse = torch.randn(1, channels, size // 4, size // 4, generator=generator)
    return F.interpolate(coarse, size=(size, size), mode="bilinear", align_corners=False)[0]


def _translated_pair(
    channels: int, size: int, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch of one: (old (1,C,S,S), new (1,C,S,S), flow (1,2,S,S) px, valid (1,S,S) bool).

    ``new(x + dx, y + dy) = old(x, y)``, so the forward flow old -> new is ``(dx, dy)`` everywhere;
    pixels whose source wrapped around the border (``torch.roll``) are marked invalid.
    """
    dx, dy = SHIFT_PX
    old = _texture(channels, size, generator)
    new = torch.roll(old, shifts=(dy, dx), dims=(-2, -1))
    flow = torch.empty(2, size, size)
    flow[0], flow[1] = float(dx), float(dy)
    valid = torch.zeros(size, size, dtype=torch.bool)
    # pixel (x, y) of `old` lands at (x + dx, y + dy); valid where that stays inside the image
    valid[max(0, -dy) : size - max(0, dy), max(0, -dx) : size - max(0, dx)] = True
    return old[None], new[None], flow[None], valid[None]


def _adam_steps(
    model: torch.nn.Module, loss_fn: Callable[[], torch.Tensor], steps: int, lr: float
) -> list[float]:
    """Run ``steps`` Adam steps on ``loss_fn()``; return the loss of each step (before its update)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = loss_fn()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return losses


def _epe(pred: torch.Tensor, flow: torch.Tensor, valid: torch.Tensor) -> float:
    return float(torch.linalg.vector_norm(pred - flow, dim=1)[valid].mean())


class TestOverfitERAFT:
    def test_feature(self, rng: torch.Generator, device: torch.device) -> None:
        old, new, flow, valid = (t.to(device) for t in _translated_pair(15, 128, rng))
        torch.manual_seed(0)
        model = ERAFT.small(iters=2).to(device)
        # before and after are measured the same way: eval mode (BatchNorm running statistics), no grad;
        # the loss sees every iteration (gamma 0.8, RAFT's mean reduction)
        with torch.no_grad():
            first = model.eval()(old, new)[1]
        start, epe_start = float(sequence_loss(first, flow, valid)), _epe(first[-1], flow, valid)

        model.train()
        losses = _adam_steps(model, lambda: sequence_loss(model(old, new)[1], flow, valid), 25, 1e-3)

        with torch.no_grad():
            final = model.eval()(old, new)[1]
        end, epe_end = float(sequence_loss(final, flow, valid)), _epe(final[-1], flow, valid)
        assert all(math.isfinite(x) for x in losses)
        assert min(losses[-5:]) < 0.3 * losses[0], losses
        assert end < 0.3 * start, (start, end)
        assert epe_end < 0.3 * epe_start, (epe_start, epe_end)
        assert epe_end < 1.0  # the 3.6 px shift is recovered to well under a pixel


class TestOverfitEVFlowNet:
    def test_feature(self, rng: torch.Generator, device: torch.device) -> None:
        old, new, flow, valid = (t.to(device) for t in _translated_pair(1, 64, rng))
        # two input channels as EV-FlowNet's count image: here the older and the newer texture
        x = torch.cat((old, new), dim=1)
        torch.manual_seed(0)
        model = EVFlowNet(in_channels=2, base_channels=8).to(device)  # no norm layers: train == eval
        with torch.no_grad():
            first = model(x)
        start, epe_start = float(multiscale_flow_loss(first, flow, valid)), _epe(first[-1], flow, valid)

        # tanh * 128 px heads start tens of pixels off; lr 3e-3 brings the finest scale down in 40 steps
        losses = _adam_steps(model, lambda: multiscale_flow_loss(model(x), flow, valid), 40, 3e-3)

        with torch.no_grad():
            preds = model(x)
        end, epe_end = float(multiscale_flow_loss(preds, flow, valid)), _epe(preds[-1], flow, valid)
        assert all(math.isfinite(x) for x in losses)
        assert min(losses[-5:]) < 0.3 * losses[0], losses
        assert end < 0.3 * start, (start, end)
        assert epe_end < 0.3 * epe_start, (epe_start, epe_end)
