from __future__ import annotations

import pytest
import torch

from evo_toolkit.simulation.textures import (
    Blobs,
    Checkers,
    GradientNoise,
    Modulated,
    Stripes,
    Texture,
    gradient_noise,
    hash_uniform,
    random_texture,
)
from evo_toolkit.utils.errors import ShapeError

KINDS = ("noise", "blobs", "stripes", "checkers", "modulated")


class TestTextures:
    @pytest.mark.parametrize("kind", KINDS)
    def test_smoke(self, kind: str, device: torch.device, rng: torch.Generator) -> None:
        tex = random_texture(5, kind)  # type: ignore[arg-type]
        assert isinstance(tex, Texture)
        uv = (torch.rand(500, 2, generator=rng) * 4 - 2).to(device)
        a = tex(uv)
        b = tex(uv, torch.full((500,), 0.01, device=device))
        for x in (a, b):
            assert x.shape == (500,) and x.device == uv.device
            assert x.min() >= 0 and x.max() <= 1
        assert a.std() > 0.02  # textured, not flat
        assert tex.to_dict()["kind"] == kind

    def test_exception(self) -> None:
        with pytest.raises(ShapeError):
            GradientNoise(0)(torch.zeros(4, 3))
        with pytest.raises(ValueError, match="footprint"):
            Stripes()(torch.zeros(4, 2), torch.zeros(3))
        with pytest.raises(ValueError, match="kind"):
            random_texture(0, "marble")  # type: ignore[arg-type]

    def test_feature_deterministic_and_seeded(self, rng: torch.Generator) -> None:
        uv = torch.rand(300, 2, generator=rng) * 3
        torch.testing.assert_close(random_texture(11)(uv), random_texture(11)(uv))
        assert (GradientNoise(1)(uv) - GradientNoise(2)(uv)).abs().max() > 0.05
        h1 = hash_uniform(torch.arange(1000), 3)
        torch.testing.assert_close(h1, hash_uniform(torch.arange(1000), 3))
        assert 0.45 < h1.mean() < 0.55 and h1.min() >= 0 and h1.max() < 1

    def test_feature_noise_properties(self, rng: torch.Generator) -> None:
        p = torch.rand(20000, 2, generator=rng) * 40
        n = gradient_noise(p, 3)
        assert 0.15 < n.std() < 0.3 and n.abs().max() < 1.0
        # zero at lattice points, continuous in between
        lattice = torch.randint(-50, 50, (100, 2), generator=rng).float()
        assert gradient_noise(lattice, 3).abs().max() < 1e-6
        q = torch.rand(100, 2, generator=rng) * 10
        assert (gradient_noise(q + 1e-4, 3) - gradient_noise(q, 3)).abs().max() < 1e-3

    def test_feature_patterns(self) -> None:
        s = Stripes(period_m=1.0, angle_rad=0.0, low=0.0, high=1.0)
        uv = torch.tensor([[0.25, 0.0], [0.75, 0.0], [0.25, 5.0]])
        torch.testing.assert_close(s(uv), torch.tensor([1.0, 0.0, 1.0]))
        # a footprint much wider than the period averages to the mean albedo
        torch.testing.assert_close(s(uv, torch.full((3,), 50.0)), torch.full((3,), 0.5), atol=0.02, rtol=0)
        c = Checkers(period_m=1.0, low=0.0, high=1.0)
        uv = torch.tensor([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75]])
        torch.testing.assert_close(c(uv), torch.tensor([0.0, 1.0, 0.0]))
        # anti-aliasing fades fine noise octaves to the mean
        noise = GradientNoise(0, scale_m=0.05, octaves=3)
        grid = torch.rand(2000, 2) * 5
        assert noise(grid, torch.full((2000,), 1.0)).std() < 1e-6 < noise(grid).std()

    def test_feature_blobs_and_modulated(self, rng: torch.Generator) -> None:
        uv = torch.rand(5000, 2, generator=rng) * 10
        b = Blobs(1, low=0.1, high=0.9, detail=0.0)(uv)
        # bimodal: most values close to one of the two levels
        assert ((b < 0.3) | (b > 0.7)).float().mean() > 0.5
        m = Modulated(Stripes(low=0.2, high=0.8), GradientNoise(2, low=0.0, high=1.0), amount=0.5)(uv)
        assert m.max() <= 0.8 + 1e-6 and m.min() >= 0.0
