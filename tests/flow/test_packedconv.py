"""oneDNN convolutions with pre-packed filters on channels-last maps (flow/packedconv.py)."""

from __future__ import annotations

import copy
import io

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import fastconv, packedconv

pytestmark = pytest.mark.skipif(
    not packedconv.available(), reason="torch without oneDNN's pointwise convolution"
)


def _cl(x: torch.Tensor) -> torch.Tensor:
    return x.contiguous(memory_format=torch.channels_last)


@pytest.mark.parametrize(
    ("kernel", "stride", "bias"),
    [((1, 1), (1, 1), True), ((3, 3), (1, 1), True), ((1, 5), (1, 1), False), ((5, 1), (1, 1), True),
     ((7, 7), (2, 2), True), ((3, 3), (2, 2), False)],
)  # fmt: skip
@pytest.mark.parametrize("relu", [False, True])
def test_run_matches_conv2d(kernel: tuple[int, int], stride: tuple[int, int], bias: bool, relu: bool) -> None:
    gen = torch.Generator().manual_seed(sum(kernel) + stride[0])
    x = _cl(torch.randn(2, 6, 9, 11, generator=gen))
    w = torch.randn(5, 6, *kernel, generator=gen)
    b = torch.randn(5, generator=gen) if bias else None
    pad = (kernel[0] // 2, kernel[1] // 2)
    want = F.conv2d(x, w, b, stride=stride, padding=pad)
    packed = packedconv.pack(w, b, pad, tuple(x.shape), stride)
    with torch.inference_mode():
        got = packedconv.run(x, packed, relu=relu)
        other = torch.randn(want.shape, generator=gen)
        added = packedconv.run(x, packed, relu=relu, add=other)  # NCHW ``add``: made channels-last
    assert got.shape == want.shape and got.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(got, want.relu() if relu else want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(added, (want + other).relu() if relu else want + other, rtol=1e-5, atol=1e-5)


def test_shapes_are_checked() -> None:
    w = torch.randn(4, 3, 3, 3)
    with pytest.raises(ValueError, match="same C"):
        packedconv.pack(w, None, (1, 1), (1, 5, 8, 8))
    packed = packedconv.pack(w, None, (1, 1), (1, 3, 8, 8))
    with pytest.raises(ValueError, match=r"packed for \(1, 3, 8, 8\)"):
        packedconv.run(_cl(torch.randn(1, 3, 8, 9)), packed)


def test_applies_only_to_channels_last_float32_inference() -> None:
    conv = nn.Conv2d(4, 4, 3, padding=1)
    x = torch.randn(1, 4, 6, 7)
    with torch.no_grad():
        assert packedconv.applies(_cl(x), conv.weight)
        assert not packedconv.applies(x, conv.weight)  # NCHW
        assert not packedconv.applies(_cl(x.double()))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert not packedconv.applies(_cl(x), conv.weight)
    assert not packedconv.applies(_cl(x), conv.weight)  # the weight needs a gradient
    assert packedconv.applies(_cl(x), conv.weight.detach())


def test_cached_packs_again_when_the_weight_or_the_shape_changes() -> None:
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 3, 3, padding=1)
    x = _cl(torch.randn(1, 4, 6, 7))
    with torch.no_grad():
        first = packedconv.cached(conv, x)
        assert packedconv.cached(conv, x) is first
        conv.weight.mul_(2.0)  # in place: the version counter moves
        second = packedconv.cached(conv, x)
        assert second is not first
        torch.testing.assert_close(packedconv.run(x, second), conv(x), rtol=1e-5, atol=1e-5)
        wider = _cl(torch.randn(1, 4, 6, 9))
        assert packedconv.cached(conv, wider).input_shape == (1, 4, 6, 9)


def test_inference_tensor_weights_are_packed_at_every_call() -> None:
    with torch.inference_mode():
        conv = nn.Conv2d(4, 3, 3, padding=1)  # its parameters are inference tensors
        x = _cl(torch.randn(1, 4, 5, 5))
        a, b = packedconv.cached(conv, x), packedconv.cached(conv, x)
        assert a is not b
        torch.testing.assert_close(packedconv.run(x, a), conv(x), rtol=1e-5, atol=1e-5)


def test_fastconv_takes_the_packed_path_for_channels_last_inputs() -> None:
    torch.manual_seed(0)
    conv = nn.Conv2d(64, 128, 3, padding=1)
    x = _cl(torch.randn(1, 64, 16, 20))
    with torch.inference_mode():
        got = fastconv.conv2d(conv, x, relu=True)
        want = conv(x).relu()
    assert got.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_a_module_copies_and_saves_after_packed_inference() -> None:
    """The packed (opaque oneDNN) filters are kept beside the module, so copies and pickles still work."""
    conv = nn.Conv2d(4, 3, 3, padding=1)
    with torch.no_grad():
        fastconv.conv2d(conv, _cl(torch.randn(1, 4, 5, 5)))
    clone = copy.deepcopy(conv)
    torch.save(conv, io.BytesIO())
    assert torch.equal(clone.weight, conv.weight)
