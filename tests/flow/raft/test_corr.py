from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from evo_toolkit.flow.raft import corr as corr_mod
from evo_toolkit.flow.raft.corr import (
    CorrBlock,
    all_pairs_correlation,
    bilinear_sampler,
    build_corr_pyramid,
    coords_grid,
    corr_lookup,
)
from evo_toolkit.utils.errors import ShapeError


@pytest.fixture
def threads():
    """Restore torch's thread count after a test that changes it."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _random_pyramid(rng: torch.Generator, dtype=torch.float32, b=1, d=8, h=8, w=10, levels=2):
    f1 = torch.randn(b, d, h, w, generator=rng, dtype=dtype)
    f2 = torch.randn(b, d, h, w, generator=rng, dtype=dtype)
    return f1, f2, build_corr_pyramid(f1, f2, levels)


class TestCoordsGrid:
    def test_feature(self) -> None:
        g = coords_grid(2, 3, 4)
        assert g.shape == (2, 2, 3, 4)
        assert torch.equal(g[0, 0, 1], torch.arange(4.0))  # channel 0 = x
        assert torch.equal(g[1, 1, :, 2], torch.arange(3.0))  # channel 1 = y


class TestCorrelation:
    def test_all_pairs_matches_einsum(self, rng: torch.Generator) -> None:
        f1, f2, _ = _random_pyramid(rng, b=2)
        corr = all_pairs_correlation(f1, f2)
        ref = torch.einsum("bdyx,bdvu->byxvu", f1, f2) / 8**0.5
        torch.testing.assert_close(corr.view(2, 8, 10, 8, 10), ref)

    def test_pyramid_shapes(self, rng: torch.Generator) -> None:
        f1 = torch.randn(1, 4, 16, 20, generator=rng)
        pyr = build_corr_pyramid(f1, f1, 4)
        assert [tuple(p.shape) for p in pyr] == [
            (320, 1, 16, 20),
            (320, 1, 8, 10),
            (320, 1, 4, 5),
            (320, 1, 2, 2),
        ]

    def test_pyramid_too_small(self, rng: torch.Generator) -> None:
        f1 = torch.randn(1, 4, 12, 16, generator=rng)
        with pytest.raises(ShapeError, match="too small"):
            build_corr_pyramid(f1, f1, 4)
        with pytest.raises(ShapeError):
            all_pairs_correlation(f1, f1[..., :8])
        with pytest.raises(ShapeError, match="2x2"):
            bilinear_sampler(torch.zeros(1, 1, 1, 5), torch.zeros(1, 1, 1, 2))


class TestCorrLookup:
    @pytest.mark.parametrize("impl", ["gather", "grid_sample", "auto"])
    def test_window_order(self, impl: str) -> None:
        # one query pixel, map value = x + 100 y: channel i*(2r+1)+j must hold (x+i-r) + 100 (y+j-r)
        h, w, r = 12, 12, 2
        ys, xs = torch.meshgrid(
            torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
        )
        pyramid = [(xs + 100 * ys).view(1, 1, h, w)]
        coords = torch.tensor([5.25, 6.5]).view(1, 2, 1, 1)
        with torch.no_grad():  # "auto" takes the numba kernel only when no gradient is needed
            out = corr_lookup(pyramid, coords, radius=r, impl=impl).view(5, 5)
        for i in range(5):
            for j in range(5):
                expected = (5.25 + i - r) + 100 * (6.5 + j - r)
                assert abs(out[i, j].item() - expected) < 1e-3

    def test_impls_agree(self, rng: torch.Generator) -> None:
        _, _, pyr = _random_pyramid(rng, levels=2)
        base = coords_grid(1, 8, 10)
        coords = base + 5 * torch.randn(1, 2, 8, 10, generator=rng)  # includes out-of-map positions
        coords[0, :, 0, 0] = torch.tensor([-30.0, 40.0])  # far outside: all zeros
        a = corr_lookup(pyr, coords, radius=3, impl="gather")
        b = corr_lookup(pyr, coords, radius=3, impl="grid_sample")
        assert a.shape == (1, 2 * 49, 8, 10)
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
        assert a[0, :, 0, 0].abs().max() == 0

    @pytest.mark.parametrize(
        ("b", "h", "w", "levels", "radius"), [(1, 8, 10, 2, 3), (2, 16, 20, 4, 4), (3, 9, 7, 1, 0)]
    )
    def test_kernel_agrees_with_grid_sample(self, rng: torch.Generator, b, h, w, levels, radius) -> None:
        if corr_mod._lookup_kernel() is None:
            pytest.skip("numba not available")
        _, _, pyr = _random_pyramid(rng, b=b, h=h, w=w, levels=levels)
        coords = coords_grid(b, h, w) + 5 * torch.randn(b, 2, h, w, generator=rng)
        edge = torch.tensor(
            [[-30.0, 40.0], [-radius - 1.99, 0.5], [w + radius + 0.9, h - 0.01], [w - 1.0, -radius - 1.0],
             [float("nan"), 2.0], [3.0, float("inf")]]
        )  # far off, just reaching the map from each side, exactly integer, not finite
        coords[0, :, 0, : len(edge)] = edge.T[:, : min(len(edge), w)]
        with torch.inference_mode():
            ours = corr_lookup(pyr, coords, radius=radius, impl="auto")
            ref = corr_lookup(pyr, coords, radius=radius, impl="grid_sample")
        assert ours.shape == ref.shape == (b, levels * (2 * radius + 1) ** 2, h, w)
        assert torch.equal(torch.isnan(ours), torch.isnan(ref))  # NaN where grid_sample gives NaN
        finite = ~torch.isnan(ref)
        torch.testing.assert_close(ours[finite], ref[finite], atol=1e-5, rtol=1e-5)

    def test_kernel_threads_do_not_change_the_result(self, rng: torch.Generator, threads) -> None:
        if corr_mod._lookup_kernel() is None:
            pytest.skip("numba not available")
        _, _, pyr = _random_pyramid(rng, b=2, h=24, w=32, levels=3)  # 1536 queries: six blocks of 256
        coords = coords_grid(2, 24, 32) + 3 * torch.randn(2, 2, 24, 32, generator=rng)
        out = []
        for nt in (1, 2):
            torch.set_num_threads(nt)
            with torch.inference_mode():
                out.append(corr_lookup(pyr, coords, radius=4, impl="auto"))
        assert torch.equal(out[0], out[1])

    def test_auto_keeps_autograd_on_the_torch_path(self, rng: torch.Generator) -> None:
        corr = torch.randn(80, 1, 8, 10, generator=rng, requires_grad=True)
        coords = coords_grid(1, 8, 10) + 0.3
        out = corr_lookup([corr], coords, radius=1, impl="auto")
        assert out.requires_grad  # grid_sample was used, so gradients reach the volume
        out.sum().backward()
        assert corr.grad is not None and corr.grad.abs().sum() > 0

    def test_env_switch_selects_the_torch_path(self, rng: torch.Generator, monkeypatch) -> None:
        _, _, pyr = _random_pyramid(rng, levels=2)
        coords = coords_grid(1, 8, 10) + 0.25
        monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
        called = []
        monkeypatch.setattr(corr_mod, "_lookup_numba", lambda *a: called.append(1))
        with torch.inference_mode():
            out = corr_lookup(pyr, coords, radius=2, impl="auto")
        assert not called
        torch.testing.assert_close(out, corr_lookup(pyr, coords, radius=2, impl="grid_sample"))

    def test_integer_coords_are_exact_samples(self, rng: torch.Generator) -> None:
        _, _, pyr = _random_pyramid(rng, levels=1)
        coords = coords_grid(1, 8, 10)
        out = corr_lookup(pyr, coords, radius=0)
        # radius 0 at its own pixel = the correlation of every pixel with itself position
        diag = pyr[0].view(80, 80).diagonal().view(1, 1, 8, 10)
        torch.testing.assert_close(out, diag)

    def test_exception(self, rng: torch.Generator) -> None:
        _, _, pyr = _random_pyramid(rng)
        with pytest.raises(ShapeError, match="B\\*H\\*W"):
            corr_lookup(pyr, torch.zeros(1, 2, 4, 4))
        with pytest.raises(ValueError, match="impl"):
            corr_lookup(pyr, coords_grid(1, 8, 10), impl="cuda")  # type: ignore[arg-type]

    def test_corr_block(self, rng: torch.Generator) -> None:
        f1, f2, pyr = _random_pyramid(rng, levels=2)
        block = CorrBlock(f1, f2, num_levels=2, radius=1)
        coords = coords_grid(1, 8, 10)
        torch.testing.assert_close(block(coords), corr_lookup(pyr, coords, radius=1))

    @pytest.mark.grad
    @pytest.mark.parametrize("impl", ["gather", "grid_sample"])
    def test_gradcheck(self, impl: str, rng: torch.Generator) -> None:
        corr = torch.randn(6, 1, 4, 5, generator=rng, dtype=torch.float64, requires_grad=True)
        # fractional coordinates away from integers (the bilinear kink), some outside the map
        coords = (
            torch.rand(1, 2, 2, 3, generator=rng, dtype=torch.float64) * 0.8
            + 0.1
            + torch.tensor([[-1.0, 0.0, 3.0]], dtype=torch.float64)
        ).requires_grad_(True)

        def fn(c: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
            return corr_lookup([c, torch.nn.functional.avg_pool2d(c, 2)], xy, radius=1, impl=impl)  # type: ignore[arg-type]

        assert torch.autograd.gradcheck(fn, (corr, coords), fast_mode=True)


@pytest.mark.parametrize("shape", [(6, 1, 15, 20), (3, 1, 5, 7), (2, 1, 2, 3)])
def test_pyramid_average_equals_avg_pool(shape) -> None:
    """Without autograd the 2x2 average is two strided adds: the pooling's values to float rounding."""
    from evo_toolkit.flow.raft.corr import _average_2x2

    x = torch.randn(*shape, generator=torch.Generator().manual_seed(shape[-1]))
    with torch.no_grad():
        fast = _average_2x2(x)
    ref = F.avg_pool2d(x, 2, stride=2)
    assert fast.shape == ref.shape and fast.is_contiguous()
    torch.testing.assert_close(fast, ref, rtol=0, atol=1e-6)
    xg = x.clone().requires_grad_()
    assert torch.equal(_average_2x2(xg), ref)  # autograd: the pooling itself
