from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow.raft.encoders import BasicEncoder, ResidualBlock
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
