"""The Winograd inference convolutions agree with the direct ones and fall back where they do not apply."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import fastconv
from evo_toolkit.flow.raft import UpdateBlock
from evo_toolkit.utils import numba_pool

pytest.importorskip("numba")


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max()) / max(float(b.abs().max()), 1e-30)


def _conv(c_in: int, c_out: int, kernel: tuple[int, int], bias: bool = True, seed: int = 0) -> nn.Conv2d:
    torch.manual_seed(seed)
    return nn.Conv2d(c_in, c_out, kernel, padding=(kernel[0] // 2, kernel[1] // 2), bias=bias).eval()


@pytest.mark.parametrize(
    ("b", "h", "w"), [(1, 32, 40), (2, 7, 9), (1, 2, 3), (1, 3, 2), (3, 5, 5), (1, 16, 20)]
)
@pytest.mark.parametrize("relu", [False, True])
def test_winograd_3x3_matches_the_direct_convolution(b: int, h: int, w: int, relu: bool) -> None:
    conv = _conv(128, 160, (3, 3))
    x = torch.randn(b, 128, h, w, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        assert fastconv._winograd_applies(conv, x)
        ours = fastconv.conv2d(conv, x, relu=relu)
        ref = conv(x)
        ref = F.relu(ref) if relu else ref
    assert ours.shape == ref.shape and ours.is_contiguous()
    assert _rel_err(ours, ref) < 2e-5


def test_winograd_3x3_without_bias_and_the_cache_follows_the_weight() -> None:
    conv = _conv(128, 128, (3, 3), bias=False)
    x = torch.randn(1, 128, 6, 8, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        assert _rel_err(fastconv.conv2d(conv, x), conv(x)) < 2e-5
        conv.weight.mul_(-2.0)  # an in-place update: the cached transform must not be reused
        assert _rel_err(fastconv.conv2d(conv, x), conv(x)) < 2e-5
        conv.load_state_dict({"weight": torch.randn_like(conv.weight)})
        assert _rel_err(fastconv.conv2d(conv, x), conv(x)) < 2e-5
    assert list(conv.state_dict()) == ["weight"]  # the cache is no parameter or buffer


@pytest.mark.parametrize(
    ("k", "kernel", "h", "w"), [(2, (3, 3), 32, 40), (1, (3, 3), 2, 1), (2, (7, 7), 16, 20)]
)
def test_few_outputs_path_matches_the_direct_convolution(
    k: int, kernel: tuple[int, int], h: int, w: int
) -> None:
    conv = _conv(256, k, kernel)
    x = torch.randn(2, 256, h, w, generator=torch.Generator().manual_seed(3))
    with torch.inference_mode():
        ours = fastconv._few_outputs(conv, x)
        ref = conv(x)
    assert _rel_err(ours, ref) < 2e-5


def test_conv2d_falls_back_under_autograd_and_off_switch(monkeypatch: pytest.MonkeyPatch) -> None:
    conv = _conv(128, 128, (3, 3))
    x = torch.randn(1, 128, 8, 8, generator=torch.Generator().manual_seed(4), requires_grad=True)
    out = fastconv.conv2d(conv, x, relu=True)
    assert torch.equal(out, F.relu(conv(x)))  # the layer's own forward, bit for bit
    out.sum().backward()
    assert x.grad is not None and conv.weight.grad is not None
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")  # no Winograd: the direct (oneDNN) convolution
    with torch.inference_mode():
        direct = fastconv.direct_conv2d(x.detach(), conv.weight, conv.bias, (1, 1))
        assert torch.equal(fastconv.conv2d(conv, x.detach()), direct)
        assert _rel_err(direct, conv(x.detach())) < 1e-5


def test_direct_conv2d_matches_f_conv2d_and_keeps_autograd() -> None:
    gen = torch.Generator().manual_seed(12)
    x = torch.randn(1, 64, 16, 20, generator=gen)
    w = torch.randn(32, 64, 1, 5, generator=gen, requires_grad=True)
    with torch.no_grad():
        assert _rel_err(fastconv.direct_conv2d(x, w, None, (0, 2)), F.conv2d(x, w, padding=(0, 2))) < 1e-5
    out = fastconv.direct_conv2d(x, w, None, (0, 2))  # a gradient is needed: F.conv2d itself
    assert torch.equal(out, F.conv2d(x, w, padding=(0, 2)))
    out.sum().backward()
    assert w.grad is not None


def test_conv2d_leaves_other_layers_to_their_forward() -> None:
    x = torch.randn(1, 128, 8, 8, generator=torch.Generator().manual_seed(5))
    strided = nn.Conv2d(128, 128, 3, stride=2, padding=1)
    dilated = nn.Conv2d(128, 128, 3, padding=2, dilation=2)
    double = _conv(128, 128, (3, 3)).double()
    with torch.inference_mode():
        assert torch.equal(fastconv.conv2d(strided, x), strided(x))
        assert torch.equal(fastconv.conv2d(dilated, x), dilated(x))
        assert torch.equal(fastconv.conv2d(double, x.double()), double(x.double()))


def test_winograd_weight_checks_its_input() -> None:
    with pytest.raises(ValueError, match=r"\(K, C, 3, 3\)"):
        fastconv.winograd_weight(torch.zeros(4, 4, 5, 5))
    with pytest.raises(ValueError, match=r"\(K, C, 1, 5\)"):
        fastconv.line_weight(torch.zeros(4, 4, 3, 3))


def test_line_matrices_compute_the_correlation_exactly() -> None:
    at, g, bt = fastconv.line_matrices()
    gen = torch.Generator().manual_seed(6)
    d = torch.randn(8, generator=gen, dtype=torch.float64)
    taps = torch.randn(5, generator=gen, dtype=torch.float64)
    y = at @ ((g @ taps) * (bt @ d))
    ref = torch.stack([(taps * d[i : i + 5]).sum() for i in range(4)])
    torch.testing.assert_close(y, ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("axis", [2, 3])
def test_line_kernels_apply_the_documented_matrices(axis: int) -> None:
    """The written-out sums of the numba kernels are ``B^T`` and ``A^T`` of :func:`line_matrices`."""
    at, _, bt = fastconv.line_matrices()

    def along(t: torch.Tensor) -> torch.Tensor:  # (B, C, L) -> a (B, C, H, W) with the line on ``axis``
        return t.unsqueeze(2) if axis == 3 else t.unsqueeze(3)

    # channel c holds an impulse at sample c of a line of 8: tile 0 reads samples -2..5, tile 1 2..9
    x = along(torch.eye(8).unsqueeze(0)).contiguous()
    tiles = fastconv.line_tiles(x, axis, fastconv.line_planes(8, x.shape, axis))
    for c in range(8):
        if c <= 5:
            torch.testing.assert_close(tiles[:, c, 0].double(), bt[:, c + 2], atol=1e-6, rtol=0)
        if c >= 2:
            torch.testing.assert_close(tiles[:, c, 1].double(), bt[:, c - 2], atol=1e-6, rtol=0)
    # one tile of 4 outputs per channel t, fed the unit product vector e_t
    shape = along(torch.zeros(1, 8, 4)).shape
    products = fastconv.line_planes(8, shape, axis)
    products.copy_(torch.eye(8).unsqueeze(-1))
    out = fastconv.line_untile(products, torch.zeros(shape), axis)
    got = out[0, :, 0, :] if axis == 3 else out[0, :, :, 0]
    torch.testing.assert_close(got.double(), at.T, atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    ("b", "h", "w", "kernel"),
    [
        (1, 32, 40, (1, 5)),
        (1, 32, 40, (5, 1)),
        (2, 7, 9, (1, 5)),
        (2, 9, 7, (5, 1)),
        (1, 2, 3, (5, 1)),
        (1, 3, 2, (1, 5)),
    ],
)
def test_line_convolution_matches_the_direct_one(b: int, h: int, w: int, kernel: tuple[int, int]) -> None:
    gen = torch.Generator().manual_seed(7)
    x = torch.randn(b, 96, h, w, generator=gen)
    weight = torch.randn(64, 96, *kernel, generator=gen) * 0.05
    add = torch.randn(b, 2 * 64, h, w, generator=gen)[:, 32:96]  # a non-contiguous channel slice for b > 1
    pad = (kernel[0] // 2, kernel[1] // 2)
    axis = fastconv.line_axis(kernel, pad)
    assert axis == (3 if kernel == (1, 5) else 2)
    with torch.inference_mode():
        assert fastconv.line_inference(x)
        tiles = fastconv.line_tiles(x, axis, fastconv.line_planes(96, x.shape, axis))
        products = fastconv.plane_matmul(fastconv.line_weight(weight), tiles)
        ours = fastconv.line_untile(products, add, axis)
        ref = F.conv2d(x, weight, padding=pad) + add
    assert _rel_err(ours, ref) < 2e-5


def test_line_functions_check_shapes() -> None:
    x = torch.zeros(1, 4, 6, 8)
    with pytest.raises(ValueError, match=r"out must be \(8, 4, >= 12\)"):
        fastconv.line_tiles(x, 3, torch.zeros(8, 4, 10))
    with pytest.raises(ValueError, match=r"products must be \(8, 2, >= 12\)"):
        fastconv.line_untile(torch.zeros(8, 2, 11), torch.zeros(1, 2, 6, 8), 3)
    assert fastconv.line_axis((3, 3), (1, 1)) is None
    with pytest.raises(ValueError, match="axis must be 2"):
        fastconv.line_tile_count(x.shape, 1)
    assert not fastconv.line_inference(x.double())


def test_transforms_do_not_depend_on_the_thread_count() -> None:
    conv = _conv(128, 128, (3, 3))
    x = torch.randn(1, 128, 12, 10, generator=torch.Generator().manual_seed(8))
    kernel = fastconv._kernel_module()
    before = torch.get_num_threads()
    outs = []
    try:
        for nt in (1, 2):
            torch.set_num_threads(nt)
            with torch.inference_mode():
                tiles = fastconv.line_tiles(x, 3, fastconv.line_planes(128, x.shape, 3))
                outs.append((tiles.clone(), fastconv._winograd(kernel, conv, x, False)))
    finally:
        torch.set_num_threads(before)
    assert torch.equal(outs[0][0], outs[1][0])
    assert _rel_err(outs[0][1], outs[1][1]) < 1e-6  # the GEMM may block differently per thread count


@pytest.mark.parametrize("hw", [(8, 10), (5, 7)])
def test_update_step_with_winograd_matches_the_reference_forward(hw: tuple[int, int]) -> None:
    """E-RAFT's widths (the fast paths apply) in float32: step == forward to float rounding."""
    torch.manual_seed(0)
    block = UpdateBlock().eval()
    gen = torch.Generator().manual_seed(9)
    h, w = hw
    net, inp = torch.randn(1, 128, h, w, generator=gen), torch.randn(1, 128, h, w, generator=gen).relu()
    corr, flow = torch.randn(1, 324, h, w, generator=gen), torch.randn(1, 2, h, w, generator=gen)
    with torch.inference_mode():
        prepared = block.prepare(inp)
        assert all(p.line is not None for p in prepared)
        ours = block.step(net, prepared, corr, flow)
        ref = block(net, inp, corr, flow)
    for a, b in zip(ours, ref):
        assert _rel_err(a, b) < 1e-4


def test_prepare_has_no_winograd_weights_under_autograd_or_when_narrow() -> None:
    torch.manual_seed(0)
    block = UpdateBlock()
    inp = torch.randn(1, 128, 4, 4)
    assert all(p.line is None for p in block.prepare(inp))  # gradients needed
    narrow = UpdateBlock(hidden_dim=64, context_dim=64, motion_dims=(96, 64, 64, 32, 64), head_dim=128).eval()
    with torch.inference_mode():
        assert all(p.line is None for p in narrow.prepare(torch.randn(1, 64, 4, 4)))
        assert all(p.line is not None for p in block.prepare(inp))
    assert numba_pool.enabled()


def _upsample_then_conv(conv: nn.Conv2d, x: torch.Tensor, relu: bool) -> torch.Tensor:
    out = conv(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))
    return F.relu(out) if relu else out


@pytest.mark.parametrize(
    ("c", "k", "b", "h", "w"),
    [(5, 3, 2, 4, 6), (5, 3, 1, 1, 1), (5, 3, 1, 1, 3), (6, 4, 2, 3, 2), (7, 2, 1, 5, 7), (128, 64, 1, 6, 5)],
)
@pytest.mark.parametrize("relu", [False, True])
def test_upsample_conv_matches_upsampling_then_convolving(
    c: int, k: int, b: int, h: int, w: int, relu: bool
) -> None:
    """Direct phase filters (narrow layers) and F(2x2, 3x3) phases (the last case), borders included."""
    conv = _conv(c, k, (3, 3))
    x = torch.randn(b, c, h, w, generator=torch.Generator().manual_seed(10))
    with torch.inference_mode():
        ours = fastconv.upsample_conv2d(conv, x, relu=relu)
        ref = _upsample_then_conv(conv, x, relu)
    assert ours.shape == ref.shape == (b, k, 2 * h, 2 * w)
    assert _rel_err(ours, ref) < 2e-5


def test_upsample_conv_without_bias_and_its_fallbacks() -> None:
    conv = _conv(8, 4, (3, 3), bias=False)
    x = torch.randn(1, 8, 5, 6, generator=torch.Generator().manual_seed(11))
    with torch.no_grad():
        assert _rel_err(fastconv.upsample_conv2d(conv, x), _upsample_then_conv(conv, x, False)) < 2e-5
    x.requires_grad_(True)
    out = fastconv.upsample_conv2d(conv, x, relu=True)  # autograd: the reference ops, bit for bit
    assert torch.equal(out, _upsample_then_conv(conv, x, True))
    out.sum().backward()
    assert x.grad is not None
    five = nn.Conv2d(8, 4, 5, padding=2)
    with torch.inference_mode():
        assert torch.equal(
            fastconv.upsample_conv2d(five, x.detach()), _upsample_then_conv(five, x.detach(), False)
        )
    with pytest.raises(ValueError, match=r"\(K, C, 3, 3\)"):
        fastconv.phase_weight(torch.zeros(2, 2, 5, 5))


def test_autocast_keeps_the_reference_layers() -> None:
    """Under CPU autocast the step runs the layers' own (bfloat16) forwards, as the reference does."""
    torch.manual_seed(0)
    block = UpdateBlock().eval()
    gen = torch.Generator().manual_seed(13)
    net, inp = torch.randn(1, 128, 6, 8, generator=gen), torch.randn(1, 128, 6, 8, generator=gen).relu()
    corr, flow = torch.randn(1, 324, 6, 8, generator=gen), torch.randn(1, 2, 6, 8, generator=gen)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        prepared = block.prepare(inp)
        assert all(p.line is None for p in prepared)
        ours = block.step(net, prepared, corr, flow)
        ref = block(net, inp, corr, flow)
        conv = _conv(128, 128, (3, 3))
        assert fastconv.conv2d(conv, net).dtype == torch.bfloat16
    for a, b in zip(ours, ref):
        assert a.dtype == b.dtype
        assert _rel_err(a.float(), b.float()) < 5e-2


@pytest.mark.parametrize("shape", [(16, 24, 40, 301), (8, 5, 3, 7), (2, 1, 1, 1)])
def test_plane_matmul_equals_bmm(shape) -> None:
    p, k, c, t = shape
    gen = torch.Generator().manual_seed(p + t)
    u, v = torch.randn(p, k, c, generator=gen), torch.randn(p, c, t, generator=gen)
    with torch.inference_mode():
        got = fastconv.plane_matmul(u, v)
    assert got.shape == (p, k, t) and got.is_contiguous()
    torch.testing.assert_close(got, torch.bmm(u, v), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(
        fastconv.plane_matmul(u.double(), v.double()), torch.bmm(u.double(), v.double())
    )


def test_planes_have_an_odd_zero_padded_row_and_workspaces_are_kept() -> None:
    fastconv.clear_workspace()
    a = fastconv._planes(4, 10, planes=3)
    assert a.shape == (3, 4, 11) and a.is_contiguous() and bool((a[:, :, 10] == 0).all())
    assert fastconv._planes(4, 9, planes=3).shape == (3, 4, 9)
    w1 = fastconv._planes(4, 10, planes=3, workspace="t")
    w1[:, :, :10] = 1.0
    w2 = fastconv._planes(4, 10, planes=3, workspace="t")
    assert w2.data_ptr() == w1.data_ptr() and bool((w2[:, :, 10] == 0).all())
    assert fastconv._planes(4, 10, planes=3, workspace="u").data_ptr() != w1.data_ptr()
    for i in range(fastconv.WORKSPACE_BUFFERS):  # the least recently used buffers are dropped
        fastconv._planes(2, 2 * i + 1, planes=1, workspace="fill")
    assert fastconv._planes(4, 10, planes=3, workspace="t").data_ptr() != w1.data_ptr()
    fastconv.clear_workspace()


@pytest.mark.parametrize("stride", [1, 2])
@pytest.mark.parametrize("channels_last", [False, True])
def test_layer_conv2d_equals_the_layer_and_keeps_the_layout(stride, channels_last) -> None:
    gen = torch.Generator().manual_seed(stride)
    conv = nn.Conv2d(16, 24, 3, stride=stride, padding=1).eval()
    x = torch.randn(1, 16, 9, 14, generator=gen)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        got = fastconv.layer_conv2d(conv, x, conv.weight, conv.bias)
        ref = conv(x)
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-5)
    assert got.is_contiguous(memory_format=torch.channels_last) == channels_last
    reflect = nn.Conv2d(
        16, 8, 3, padding=1, padding_mode="reflect"
    )  # other geometries: the layer's own maths
    torch.testing.assert_close(fastconv.layer_conv2d(reflect, x, reflect.weight, reflect.bias), reflect(x))
    y = fastconv.layer_conv2d(conv, x.requires_grad_(), conv.weight, conv.bias)  # autograd: F.conv2d
    y.sum().backward()
    assert x.grad is not None and conv.weight.grad is not None


def test_upsample_conv_with_large_phase_filters_upsamples_first(monkeypatch) -> None:
    """Over PHASE_MAX_WEIGHT_BYTES of phase filters (EV-FlowNet's first decoder): upsample, then convolve."""
    conv = _conv(128, 64, (3, 3))
    x = torch.randn(1, 128, 6, 5, generator=torch.Generator().manual_seed(12))
    with torch.inference_mode():
        phases = fastconv.upsample_conv2d(conv, x)
        monkeypatch.setattr(fastconv, "PHASE_MAX_WEIGHT_BYTES", 36 * 128 * 64 * 4 - 1)
        monkeypatch.setattr(fastconv, "phase_weight", lambda w: pytest.fail("phase filters computed"))
        upsampled = fastconv.upsample_conv2d(conv, x)
        ref = _upsample_then_conv(conv, x, False)
    assert _rel_err(upsampled, ref) < 2e-6 and _rel_err(phases, ref) < 2e-5


def test_kept_buffers_serve_inference_mode_and_no_grad_alike() -> None:
    """A buffer kept under ``torch.inference_mode`` is reused under ``torch.no_grad`` (and back)."""
    fastconv.clear_workspace()
    conv = _conv(128, 128, (3, 3))
    x = torch.randn(1, 128, 12, 10, generator=torch.Generator().manual_seed(13))
    kernel = fastconv._kernel_module()
    with torch.inference_mode():
        a = fastconv._winograd(kernel, conv, x, False)
    with torch.no_grad():
        b = fastconv._winograd(kernel, conv, x, False)
    with torch.inference_mode():
        c = fastconv._winograd(kernel, conv, x, False)
    ref = F.conv2d(x, conv.weight, conv.bias, padding=1).detach()
    assert torch.equal(a, b) and torch.equal(b, c)
    assert _rel_err(b, ref) < 2e-5
    fastconv.clear_workspace()
