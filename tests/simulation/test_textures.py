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
    TextureAtlas,
    _fbm,
    gradient_noise,
    hash_uniform,
    random_texture,
    texture_albedo,
    texture_parts,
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

    def test_feature_to_dict_order(self) -> None:
        # scene meta.json holds these dicts: "kind" first, then the fields in their declared order
        noise = ["kind", "seed", "scale_m", "octaves", "persistence", "lacunarity", "low", "high"]
        assert list(GradientNoise(3).to_dict()) == noise
        blobs = ["kind", "seed", "scale_m", "threshold", "softness", "low", "high", "detail"]
        assert list(Blobs(3).to_dict()) == blobs
        stripes = {"kind": "stripes", "period_m": 0.3, "angle_rad": 0.0, "low": 0.15, "high": 0.85}
        assert Stripes().to_dict() == stripes
        assert Checkers().to_dict() == {"kind": "checkers", "period_m": 0.4, "low": 0.1, "high": 0.9}

    def test_exception(self) -> None:
        for tex in (GradientNoise(0), Blobs(0), Stripes(), Checkers()):
            with pytest.raises(ShapeError):
                tex(torch.zeros(4, 3))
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


class TestTextureAtlas:
    def test_smoke(self) -> None:
        noises = [GradientNoise(1, scale_m=0.4), None, Blobs(2, scale_m=0.5)]
        rects = torch.tensor([[0.0, 0.0, 2.0, 1.0], [0.0, 0.0, 1.0, 1.0], [-1.0, -0.5, 1.0, 0.5]])
        at = TextureAtlas(noises, rects, torch.tensor([0.01, 0.0, 0.02]))
        assert at.num_texels == TextureAtlas.estimate_texels(noises, rects, torch.tensor([0.01, 0.0, 0.02]))
        assert at.image.shape[:2] == (1, 2) and at.nbytes() > 0
        out = at.sample(torch.tensor([0, 1, 2]), torch.zeros(3, 2), torch.full((3,), 0.05))
        assert out.shape == (3, 2) and torch.isfinite(out).all()
        assert (out[1] == 0).all()  # the constant chart of a pattern-only texture

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="rects"):
            TextureAtlas([None], torch.zeros(2, 4), torch.zeros(2))
        with pytest.raises(ShapeError):
            TextureAtlas([None], torch.zeros(1, 3), torch.zeros(1))
        with pytest.raises(ValueError, match="oversample"):
            TextureAtlas([None], torch.zeros(1, 4), torch.zeros(1), oversample=0.0)

    @pytest.mark.parametrize("kind", KINDS)
    def test_module_parts_equal_call(self, kind: str, rng: torch.Generator) -> None:
        # exact fBm channels -> texture_albedo reproduces each built-in texture
        tex = random_texture(21, kind)  # type: ignore[arg-type]
        noise, row = texture_parts(tex)  # type: ignore[misc]
        uv = torch.rand(400, 2, generator=rng) * 3
        for fp in (None, torch.full((400,), 0.02)):
            ch = torch.zeros(400, 2)
            if noise is not None:
                ch = torch.stack(
                    (
                        _fbm(uv, fp, noise.seed, noise.scale_m, *_octaves(noise)),
                        _fbm(uv, fp, noise.seed + 1, noise.scale_m / 8.0, 2, 0.5, 2.0)
                        if isinstance(noise, Blobs)
                        else torch.zeros(400),
                    ),
                    -1,
                )
            out = texture_albedo(torch.tensor(row).expand(400, 13), uv, fp, ch)
            torch.testing.assert_close(out, tex(uv, fp), atol=2e-6, rtol=0)

    def test_feature_matches_per_point_filter(self, rng: torch.Generator) -> None:
        # documented accuracy: bicubic texels at 4 per finest wavelength, exact octave blend between levels
        for tex in (GradientNoise(5, scale_m=0.6), Blobs(5, scale_m=0.6)):
            at = TextureAtlas([tex], torch.tensor([[0.0, 0.0, 4.0, 3.0]]), torch.tensor([0.0]))
            _, row = texture_parts(tex)  # type: ignore[misc]
            uv = torch.rand(4000, 2, generator=rng) * torch.tensor([4.0, 3.0])
            fp = torch.exp(torch.empty(4000).uniform_(-7.0, -1.0, generator=rng))  # 1 mm .. 0.37 m
            ch = at.sample(torch.zeros(4000, dtype=torch.int64), uv, fp)
            err = (texture_albedo(torch.tensor(row).expand(4000, 13), uv, fp, ch) - tex(uv, fp)).abs()
            assert err.mean() < 0.005 and err.quantile(0.99) < 0.05
            # footprints beyond half the coarsest wavelength: every octave faded, a constant texture
            flat = at.sample(torch.zeros(50, dtype=torch.int64), uv[:50], torch.full((50,), 5.0))
            assert flat.std(0).max() < 1e-6

    def test_feature_budget(self) -> None:
        rects = torch.tensor([[0.0, 0.0, 10.0, 10.0]])
        tex = GradientNoise(3, scale_m=0.2)
        full = TextureAtlas.estimate_texels([tex], rects, torch.zeros(1))
        at = TextureAtlas([tex], rects, torch.zeros(1), max_texels=full // 8)
        assert at.num_texels <= full // 8 and at.growth > 1.0


def _octaves(noise: GradientNoise | Blobs) -> tuple[int, float, float]:
    if isinstance(noise, GradientNoise):
        return noise.octaves, noise.persistence, noise.lacunarity
    return 4, 0.5, 2.0
