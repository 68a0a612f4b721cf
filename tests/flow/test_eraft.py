from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from evo_toolkit.flow import ERAFT, build_eraft, forward_interpolate, pad_to_multiple
from evo_toolkit.flow.eraft import FeatureMemo
from evo_toolkit.utils.errors import ShapeError


def _expected_eraft_table(bins: int = 15) -> dict[str, tuple[int, ...]]:
    """The official E-RAFT state_dict (docs/models.md §1), written out key by key."""
    table: dict[str, tuple[int, ...]] = {}

    def conv(key: str, cout: int, cin: int, kh: int, kw: int | None = None) -> None:
        table[f"{key}.weight"] = (cout, cin, kh, kw or kh)
        table[f"{key}.bias"] = (cout,)

    def bn(key: str, c: int) -> None:
        for name in ("weight", "bias", "running_mean", "running_var"):
            table[f"{key}.{name}"] = (c,)
        table[f"{key}.num_batches_tracked"] = ()

    for net, batch in (("fnet", False), ("cnet", True)):
        conv(f"{net}.conv1", 64, bins, 7)
        if batch:
            bn(f"{net}.norm1", 64)
        for layer, cin, cout in ((1, 64, 64), (2, 64, 96), (3, 96, 128)):
            for blk in (0, 1):
                p = f"{net}.layer{layer}.{blk}"
                conv(f"{p}.conv1", cout, cin if blk == 0 else cout, 3)
                conv(f"{p}.conv2", cout, cout, 3)
                if batch:
                    bn(f"{p}.norm1", cout)
                    bn(f"{p}.norm2", cout)
                if blk == 0 and layer > 1:
                    conv(f"{p}.downsample.0", cout, cin, 1)
                    if batch:
                        bn(f"{p}.norm3", cout)
                        bn(f"{p}.downsample.1", cout)
        conv(f"{net}.conv2", 256, 128, 1)
    u = "update_block"
    conv(f"{u}.encoder.convc1", 256, 324, 1)
    conv(f"{u}.encoder.convc2", 192, 256, 3)
    conv(f"{u}.encoder.convf1", 128, 2, 7)
    conv(f"{u}.encoder.convf2", 64, 128, 3)
    conv(f"{u}.encoder.conv", 126, 256, 3)
    for g in "zrq":
        conv(f"{u}.gru.conv{g}1", 128, 384, 1, 5)
        conv(f"{u}.gru.conv{g}2", 128, 384, 5, 1)
    conv(f"{u}.flow_head.conv1", 256, 128, 3)
    conv(f"{u}.flow_head.conv2", 2, 256, 3)
    conv(f"{u}.mask.0", 256, 128, 3)
    conv(f"{u}.mask.2", 576, 256, 1)
    return table


@pytest.fixture(scope="module")
def full_model() -> ERAFT:
    torch.manual_seed(0)
    return ERAFT().eval()


@pytest.fixture(scope="module")
def small_model() -> ERAFT:
    torch.manual_seed(0)
    return ERAFT.small().eval()


def _pair(rng: torch.Generator, b: int = 1, c: int = 15, h: int = 128, w: int = 128):
    return torch.randn(b, c, h, w, generator=rng), torch.randn(b, c, h, w, generator=rng)


class TestOfficialLayout:
    def test_state_dict_table(self, full_model: ERAFT) -> None:
        expected = _expected_eraft_table(15)
        got = {k: tuple(v.shape) for k, v in full_model.state_dict().items()}
        assert len(expected) == 179
        assert set(got) == set(expected), (sorted(set(got) - set(expected)), sorted(set(expected) - set(got)))
        assert got == expected

    def test_parameter_counts(self, full_model: ERAFT) -> None:
        def count(m: torch.nn.Module) -> int:
            return sum(p.numel() for p in m.parameters())

        assert count(full_model.fnet) == 1_104_480
        assert count(full_model.cnet) == 1_107_360
        assert count(full_model.update_block) == 3_120_960
        assert count(full_model) == 5_332_800
        assert sum(b.numel() for b in full_model.buffers()) == 2_895
        assert count(ERAFT(in_channels=5)) == 5_270_080

    def test_norm3_is_downsample_1(self, full_model: ERAFT) -> None:
        blk = full_model.cnet.layer2[0]
        assert blk.norm3 is blk.downsample[1]


class TestERAFT:
    def test_cardinality(self, full_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng, b=2)
        with torch.no_grad():
            low, preds = full_model(v0, v1, iters=2)
        assert low.shape == (2, 2, 16, 16)
        assert len(preds) == 2
        assert all(p.shape == (2, 2, 128, 128) for p in preds)
        assert all(torch.isfinite(p).all() for p in preds)
        # convex upsampling: every full-res value is a convex combination of 8 x low-res neighbours
        assert preds[-1].abs().max() <= 8 * low.abs().max() + 1e-4

    def test_default_iters(self, rng: torch.Generator) -> None:
        model = ERAFT.small(iters=3).eval()
        with torch.no_grad():
            _, preds = model(*_pair(rng))
        assert len(preds) == 3

    def test_padding_top_left(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng, h=120, w=150)  # pads to 128 x 160: 8 rows on top, 10 columns on the left
        p0, (ph, pw) = pad_to_multiple(v0)
        p1, _ = pad_to_multiple(v1)
        assert (ph, pw) == (8, 10) and p0.shape[-2:] == (128, 160)
        assert torch.equal(p0[..., ph:, pw:], v0) and p0[..., :ph, :].abs().sum() == 0
        with torch.no_grad():
            low, preds = small_model(v0, v1, iters=2)
            low_ref, preds_ref = small_model(p0, p1, iters=2)
        assert low.shape == (1, 2, 16, 20)
        assert preds[-1].shape == (1, 2, 120, 150)
        torch.testing.assert_close(preds[-1], preds_ref[-1][..., ph:, pw:])
        torch.testing.assert_close(low, low_ref)

    def test_too_small_raises(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng, h=96, w=128)
        with pytest.raises(ShapeError, match="minimum 128x128"):
            small_model(v0, v1, iters=1)
        v0, v1 = _pair(rng, h=100, w=128)  # pads to 128: allowed
        with torch.no_grad():
            _, preds = small_model(v0, v1, iters=1)
        assert torch.isfinite(preds[-1]).all()

    def test_exception(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng)
        with pytest.raises(ShapeError, match="15 channels"):
            small_model(v0[:, :5], v1[:, :5])
        with pytest.raises(ShapeError, match="same shape"):
            small_model(v0, v1[..., :96])
        with pytest.raises(ShapeError, match="flow_init"):
            small_model(v0, v1, flow_init=torch.zeros(1, 2, 8, 8))
        with pytest.raises(ShapeError):
            small_model(v0[0], v1[0])
        with pytest.raises(TypeError):
            small_model(v0.long(), v1.long())
        with pytest.raises(ValueError, match="preset"):
            ERAFT(preset="tiny")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="iters"):
            small_model(v0, v1, iters=0)
        with pytest.raises(ValueError, match="unknown E-RAFT preset"):
            build_eraft("raft")  # type: ignore[arg-type]

    def test_warm_start_changes_output(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng)
        with torch.no_grad():
            low, preds = small_model(v0, v1, iters=2)
            init = forward_interpolate(low)
            _, warm = small_model(v0, v1, iters=2, flow_init=init)
            _, zero = small_model(v0, v1, iters=2, flow_init=torch.zeros_like(low))
        torch.testing.assert_close(zero[-1], preds[-1])  # zero init == no init
        assert (warm[-1] - preds[-1]).abs().max() > 1e-3

    def test_context_from_newer_grid(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng)
        seen = []
        hook = small_model.cnet.register_forward_hook(lambda m, i, o: seen.append(i[0]))
        try:
            with torch.no_grad():
                small_model(v0, v1, iters=1)
        finally:
            hook.remove()
        assert len(seen) == 1 and torch.equal(seen[0], v1)

    @pytest.mark.parametrize("impl", ["gather", "auto"])
    def test_lookup_impls_agree(self, small_model: ERAFT, rng: torch.Generator, impl: str) -> None:
        # against the reference grid_sample lookup; "auto" is the numba kernel under no_grad
        v0, v1 = _pair(rng)
        grid = ERAFT.small(corr_impl="grid_sample").eval()
        ref = ERAFT.small(corr_impl=impl).eval()
        grid.load_state_dict(small_model.state_dict())
        ref.load_state_dict(small_model.state_dict())
        with torch.no_grad():
            _, a = grid(v0, v1, iters=12, upsample="last")
            _, b = ref(v0, v1, iters=12, upsample="last")
        assert float((a[-1] - b[-1]).abs().max()) <= 1e-4  # px, the inference tolerance

    def test_small_preset_trains(self, rng: torch.Generator) -> None:
        torch.manual_seed(0)
        model = ERAFT.small()
        assert sum(p.numel() for p in model.parameters()) < 1_500_000
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        v0, v1 = _pair(rng, b=2)
        gt = torch.randn(2, 2, 128, 128, generator=rng)
        _, preds = model(v0, v1, iters=4)
        loss = sum(F.l1_loss(p, gt) for p in preds)
        opt.zero_grad()
        loss.backward()
        grads = [p.grad for p in model.parameters() if p.requires_grad]
        assert all(g is not None and torch.isfinite(g).all() for g in grads)
        before = model.update_block.flow_head.conv2.weight.detach().clone()
        opt.step()
        assert not torch.equal(before, model.update_block.flow_head.conv2.weight)

    def test_presets_and_overrides(self) -> None:
        small = build_eraft("eraft-small")
        assert small.preset == "small" and small.corr_radius == 3
        assert {k: v.shape for k, v in small.state_dict().items()} == {
            k: v.shape for k, v in ERAFT(preset="small").state_dict().items()
        }
        custom = ERAFT(preset="small", corr_radius=2, hidden_dim=32)
        assert custom.update_block.encoder.convc1.in_channels == 4 * 25
        assert custom.update_block.gru.convz1.out_channels == 32

    def test_mixed_precision_cpu_bf16(self, rng: torch.Generator) -> None:
        model = ERAFT.small(mixed_precision=True).eval()
        v0, v1 = _pair(rng)
        with torch.no_grad():
            low, preds = model(v0, v1, iters=2)
        assert preds[-1].dtype == torch.float32 and low.dtype == torch.float32
        assert torch.isfinite(preds[-1]).all()

    def test_float64(self, small_model: ERAFT, rng: torch.Generator) -> None:
        model = ERAFT.small().double().eval()
        model.load_state_dict(small_model.state_dict())
        v0, v1 = _pair(rng)
        with torch.no_grad():
            low64, p64 = model(v0.double(), v1.double(), iters=2)
            _, p32 = small_model(v0, v1, iters=2)
        assert p64[-1].dtype == torch.float64 and low64.dtype == torch.float64
        torch.testing.assert_close(p64[-1].float(), p32[-1], atol=1e-3, rtol=1e-3)

    def test_device(self, small_model: ERAFT, device: torch.device, rng: torch.Generator) -> None:
        model = ERAFT.small().to(device).eval()
        v0, v1 = (v.to(device) for v in _pair(rng))
        with torch.no_grad():
            low, preds = model(v0, v1, iters=1)
        assert low.device.type == device.type and preds[-1].device.type == device.type

    def test_jsonargparse_class_path(self) -> None:
        jsonargparse = pytest.importorskip("jsonargparse")
        parser = jsonargparse.ArgumentParser()
        parser.add_argument("--model", type=torch.nn.Module)
        cfg = parser.parse_args(
            ['--model={"class_path": "evo_toolkit.flow.ERAFT", "init_args": {"preset": "small", "iters": 4}}']
        )
        instantiate = getattr(parser, "instantiate", None) or parser.instantiate_classes
        model = instantiate(cfg).model
        assert isinstance(model, ERAFT) and model.preset == "small" and model.iters == 4


class TestInferencePaths:
    """The prepared refinement step, ``upsample="last"`` and the feature memo against the reference."""

    def test_prepared_matches_reference_float64(self, rng: torch.Generator) -> None:
        torch.manual_seed(0)
        ours = ERAFT(preset="standard", corr_levels=2).double().eval()
        ref = ERAFT(preset="standard", corr_levels=2, update_impl="reference").double().eval()
        ref.load_state_dict(ours.state_dict())
        v0, v1 = (v.double() for v in _pair(rng, h=64, w=64))
        with torch.no_grad():
            low_a, a = ours(v0, v1, iters=4)
            low_b, b = ref(v0, v1, iters=4)
        assert len(a) == len(b) == 4
        for x, y in zip(a, b):
            torch.testing.assert_close(x, y, atol=1e-10, rtol=0)
        torch.testing.assert_close(low_a, low_b, atol=1e-10, rtol=0)

    def test_prepared_matches_reference_float32(self, small_model: ERAFT, rng: torch.Generator) -> None:
        """The small preset at CPU inference: the packed channels-last step (flow/packedconv.py)."""
        ref = ERAFT.small(update_impl="reference").eval()
        ref.load_state_dict(small_model.state_dict())
        v0, v1 = _pair(rng)
        with torch.no_grad():
            prepared = small_model.update_block.prepare(torch.zeros(1, 64, 12, 16))
            assert all(p.packed is not None for p in prepared)  # the path under test
            _, a = small_model(v0, v1, iters=12)
            _, b = ref(v0, v1, iters=12)
        assert a[-1].shape == b[-1].shape
        assert float((a[-1] - b[-1]).abs().max()) <= 1e-4

    def test_standard_inference_paths_match_reference_float32(
        self, full_model: ERAFT, rng: torch.Generator
    ) -> None:
        """E-RAFT's widths: the Winograd gates and convolutions and the compiled lookup (CPU inference)
        against the reference step and ``grid_sample``, 12 iterations.
        """
        ref = ERAFT(update_impl="reference", corr_impl="grid_sample").eval()
        ref.load_state_dict(full_model.state_dict())
        full_model.eval()
        v0, v1 = _pair(rng, h=128, w=160)
        with torch.inference_mode():
            prepared = full_model.update_block.prepare(torch.zeros(1, 128, 12, 16))
            assert all(p.line is not None for p in prepared)  # the fast paths are the ones tested
            _, a = full_model(v0, v1, iters=12, upsample="last")
            _, b = ref(v0, v1, iters=12)
        assert float((a[-1] - b[-1]).abs().max()) <= 1e-4  # px, the inference tolerance

    def test_prepared_gradients_match_reference(self, rng: torch.Generator) -> None:
        torch.manual_seed(0)
        ours = ERAFT.small(corr_levels=2).double()
        ref = ERAFT.small(corr_levels=2, update_impl="reference").double()
        ref.load_state_dict(ours.state_dict())
        v0, v1 = (v.double() for v in _pair(rng, h=64, w=64))
        grads = []
        for model in (ours, ref):
            model.zero_grad()
            _, preds = model(v0, v1, iters=3)
            sum(p.square().mean() for p in preds).backward()
            grads.append({k: p.grad.clone() for k, p in model.named_parameters()})
        assert grads[0].keys() == grads[1].keys()
        for k in grads[0]:
            torch.testing.assert_close(grads[0][k], grads[1][k], atol=1e-9, rtol=1e-7, msg=k)

    def test_upsample_last_is_the_final_estimate(self, small_model: ERAFT, rng: torch.Generator) -> None:
        v0, v1 = _pair(rng, h=100, w=120)  # padded: the crop must still apply
        with torch.no_grad():
            low_all, every = small_model(v0, v1, iters=5)
            low_last, last = small_model(v0, v1, iters=5, upsample="last")
        assert len(every) == 5 and len(last) == 1 and last[0].shape == (1, 2, 100, 120)
        assert torch.equal(last[0], every[-1]) and torch.equal(low_last, low_all)

    def test_bad_options_raise(self, small_model: ERAFT, rng: torch.Generator) -> None:
        with pytest.raises(ValueError, match="update_impl"):
            ERAFT.small(update_impl="fast")
        v0, v1 = _pair(rng)
        with pytest.raises(ValueError, match="upsample"):
            small_model(v0, v1, iters=1, upsample="some")

    def test_memo_reuses_features_of_consecutive_windows(
        self, small_model: ERAFT, rng: torch.Generator
    ) -> None:
        grids = [torch.randn(1, 15, 128, 160, generator=rng) for _ in range(4)]
        memo = FeatureMemo()
        calls = []
        hook = small_model.fnet.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
        try:
            with torch.no_grad():
                with_memo = [small_model(a, b, iters=3, memo=memo)[1][-1] for a, b in zip(grids, grids[1:])]
                plain = [small_model(a, b, iters=3)[1][-1] for a, b in zip(grids, grids[1:])]
                fresh = small_model(grids[2], grids[3], iters=3, memo=FeatureMemo())[1][-1]
        finally:
            hook.remove()
        assert memo.hits == 2
        assert calls[:4] == [1, 1, 1, 1]  # first pair: two grids; then one new grid per pair
        for a, b in zip(with_memo, plain):
            assert float((a - b).abs().max()) <= 1e-4
        assert torch.equal(with_memo[-1], fresh)  # what the memo held does not change the result

    def test_memo_is_not_fooled(self, rng: torch.Generator) -> None:
        torch.manual_seed(0)
        model = ERAFT.small().eval()
        a, b, c = (torch.randn(1, 15, 128, 128, generator=rng) for _ in range(3))
        memo = FeatureMemo()
        with torch.no_grad():
            model(a, b, iters=1, memo=memo)
            model(a, c, iters=1, memo=memo)  # voxel_old is not the remembered grid
            assert memo.hits == 0
            model(c, b, iters=1, memo=memo)  # c was remembered: a hit
            assert memo.hits == 1
            model.fnet.conv1.weight.add_(0.01)  # new weights: the remembered features are stale
            model(b, a, iters=1, memo=memo)
            assert memo.hits == 1
            model(a, b, iters=1, memo=memo)
            assert memo.hits == 2
            memo.clear()
            model(b, a, iters=1, memo=memo)
            assert memo.hits == 2
        other = ERAFT.small().eval()  # another network whose weights have the same version counters
        with torch.no_grad():
            other.fnet.conv1.weight.add_(0.01)
            other(a, b, iters=1, memo=memo)  # voxel_old a is the remembered grid, but from `model`
            assert memo.hits == 2
        _, preds = model(a, b, iters=1, memo=memo)  # autograd on: no reuse, gradients flow
        preds[-1].sum().backward()
        assert memo.hits == 2 and model.fnet.conv1.weight.grad is not None


def test_a_model_built_under_inference_mode_runs_its_fast_paths() -> None:
    """Weights that are inference tensors have no version counters: the caches recompute, same flows."""
    from evo_toolkit.flow.eraft import FeatureMemo

    torch.manual_seed(4)
    model = ERAFT(preset="small").eval()
    state = model.state_dict()
    gen = torch.Generator().manual_seed(4)
    grids = [torch.randn(1, 15, 128, 160, generator=gen) for _ in range(3)]
    with torch.inference_mode():
        ref = [model(a, b, iters=3)[1][-1] for a, b in zip(grids, grids[1:])]
        built = ERAFT(preset="small").eval()
        built.load_state_dict(state)
        assert all(p.is_inference() for p in built.parameters())
        memo = FeatureMemo()
        got = [built(a, b, iters=3, memo=memo)[1][-1] for a, b in zip(grids, grids[1:])]
        again = built(grids[0], grids[1], iters=3)[1][-1]
    assert memo.hits == 0  # nothing reused without version counters
    for r, g in zip(ref, got):
        torch.testing.assert_close(g, r, atol=1e-4, rtol=0)
    torch.testing.assert_close(again, ref[0], atol=1e-4, rtol=0)
