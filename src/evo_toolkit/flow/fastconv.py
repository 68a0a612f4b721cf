"""Inference convolutions of the refinement step with fewer multiply-adds (CPU, no autograd).

The refinement loop runs the same few convolutions ``iters`` times on small 1/8-resolution maps, and on
a CPU those convolutions are most of E-RAFT's forward. Two Winograd minimal-filtering algorithms
(Lavin & Gray, CVPR 2016) cut their multiplications; the tile transforms are numba kernels
(:mod:`._winograd_numba`) and the sums over input channels batched GEMMs (:func:`plane_matmul`: oneDNN
where torch has it, else ``torch.bmm``).

* :func:`conv2d` runs a ``nn.Conv2d`` like its own forward, but where it pays:

  - **3x3, stride 1, padding 1, wide** (input x output channels at least
    :data:`WINOGRAD_MIN_CHANNEL_PRODUCT`): F(2x2, 3x3), 16 instead of 36 multiplications per 2x2 output
    block and channel pair. Only up to :data:`WINOGRAD_MAX_INPUT_BYTES` of input (E-RAFT's 1/8 maps up
    to 240x320 images): on larger maps it measured no faster than oneDNN.
  - **few outputs** (at most :data:`FEW_OUTPUTS` channels, E-RAFT's flow head ``256 -> 2``) on inputs of
    at least :data:`FEW_OUTPUTS_MIN_INPUT` values: one 1x1 GEMM to ``kh * kw * K`` channels, then the
    shifted sums; the direct convolution runs such a layer far below its usual throughput.

  A **channels-last** input takes none of these: it runs on oneDNN with filters packed once
  (:mod:`~evo_toolkit.flow.packedconv`), and the output is channels-last.

* The ``line_*`` functions run F(4, 5) along one image axis, 8 instead of 20 multiplications per 4
  outputs and channel pair, for the separable GRU's 1x5 and 5x1 gates
  (:meth:`~evo_toolkit.flow.raft.update.SepConvGRU.step`), which add the hidden state's and the input's
  share of a gate in the Winograd domain.

Outputs differ from the direct convolutions by float rounding (measured 1-3e-6 relative, the same as
the direct convolution's own error against float64). The thresholds were measured on 2-core AMD EPYC
machines, one with AVX2 only and one with AVX-512 (torch 2.13, oneDNN 3.12): below them the GEMMs are
too small to gain, above them the tile buffers no longer stay in the caches.

Any call that needs a gradient, runs on CUDA or in another dtype, under ``torch.jit`` tracing /
scripting, ``torch.compile`` or CPU autocast, without numba or with ``EVO_TOOLKIT_NUMBA=0``, is the
layer's own forward. The transformed 3x3 weights are kept beside the module (not in its ``state_dict``)
and recomputed when the weight changes (in-place updates bump its version).
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable
from types import ModuleType

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import packedconv
from evo_toolkit.utils import numba_pool
from evo_toolkit.utils.versions import cached_for

__all__ = [
    "FEW_OUTPUTS",
    "FEW_OUTPUTS_MIN_INPUT",
    "LINE_MIN_CHANNEL_PRODUCT",
    "LINE_POINTS",
    "LINE_TAPS",
    "PHASE_MAX_INPUT_BYTES",
    "PHASE_MAX_WEIGHT_BYTES",
    "WINOGRAD_MAX_INPUT_BYTES",
    "WINOGRAD_MIN_CHANNEL_PRODUCT",
    "clear_workspace",
    "conv2d",
    "line_axis",
    "line_inference",
    "line_matrices",
    "line_planes",
    "line_tile_count",
    "line_tiles",
    "line_untile",
    "line_weight",
    "plane_matmul",
    "winograd_weight",
]

WINOGRAD_MIN_CHANNEL_PRODUCT = 128 * 128
"""Layers with fewer input x output channels keep the direct convolution: their GEMMs are too small to
gain (measured on 2 cores at 16x20 to 32x40: 128 -> 128 1.36x, 96 -> 96 1.00x, 64 -> 128 0.92-1.07x)."""

WINOGRAD_MAX_INPUT_BYTES = 2 << 20
"""Largest float32 input (per call) the F(2x2, 3x3) and F(4, 5) paths take for a plain layer.

Measured inside E-RAFT at 480x640 on a 2-core AVX-512 CPU, interleaved with the direct convolutions:
with the F(2x2, 3x3) path also on its 60x80 maps (256 -> 192, 4.9 MB of input) the forward took
1749 ms, with this limit 1682 ms, with no Winograd layer 1655 ms; at 32x40 (1.3 MB) it gains."""

PHASE_MAX_INPUT_BYTES = 8 << 20
"""Largest padded float32 input of the F(2x2, 3x3) path of :func:`upsample_conv2d`, whose four phase
filters share one input transform (EV-FlowNet at 256x320: 103 ms with this limit, 112 ms with the
plain layers' limit or without Winograd; its last decoder, 10.6 MB, keeps oneDNN)."""

PHASE_MAX_WEIGHT_BYTES = 32 << 20
"""Largest float32 filter bank (four phases, Winograd or direct) :func:`upsample_conv2d` convolves with.

oneDNN reorders the filters of every call into a fresh buffer, and glibc serves blocks over 32 MB
(its largest mmap threshold) as new pages each time, which fault in one by one: EV-FlowNet's first
decoder (1024 -> 256 channels at 16x20) took 45-50 ms with 67 MB of phase filters, 19-27 ms as
upsampling followed by the layer's own 9 MB filters. Larger phase filters take that second way."""

FEW_OUTPUTS = 4
"""Layers with at most this many output channels take the 1x1-GEMM-and-shift path ..."""

FEW_OUTPUTS_MIN_INPUT = 1 << 16
"""... on inputs of at least this many values (smaller ones gain nothing: 128 x 16 x 20)."""

LINE_MIN_CHANNEL_PRODUCT = 2 * 128 * 128
"""GRU passes whose z/r gate has fewer (hidden + input) x 2 hidden channels keep the direct convolutions
(``eraft-small``'s 128 x 128 gained in isolation but not inside the refinement loop)."""

# G of F(2x2, 3x3): U = G g G^T maps a 3x3 filter to its 4x4 Winograd-domain form.
_G = ((1.0, 0.0, 0.0), (0.5, 0.5, 0.5), (0.5, -0.5, 0.5), (0.0, 0.0, 1.0))


def _kernel_module() -> ModuleType | None:
    """The numba transforms (imported on first use); ``None`` without numba or with EVO_TOOLKIT_NUMBA=0."""
    return numba_pool.kernel_module("evo_toolkit.flow._winograd_numba") if numba_pool.enabled() else None


def winograd_weight(weight: torch.Tensor) -> torch.Tensor:
    """Transform 3x3 filters to the Winograd domain: ``U = G g G^T``.

    Args:
        weight: (K, C, 3, 3) filters.

    Returns:
        (16, K, C) float32, entry ``4 a + b`` of the 4x4 transformed filter first. Computed in float64.
    """
    if weight.dim() != 4 or tuple(weight.shape[2:]) != (3, 3):
        raise ValueError(f"winograd_weight expects (K, C, 3, 3) filters, got {tuple(weight.shape)}")
    g = torch.tensor(_G, dtype=torch.float64, device=weight.device)
    u = torch.einsum("ai,kcij,bj->abkc", g, weight.detach().to(torch.float64), g)
    return u.reshape(16, weight.shape[0], weight.shape[1]).to(torch.float32).contiguous()


def _cached(conv: nn.Conv2d, name: str, make: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """``make(conv.weight)``, kept for the module under ``name`` until the weight changes.

    (:func:`~evo_toolkit.utils.versions.cached_for`; a weight that is an inference tensor has no
    version counter: then ``make`` runs at every call.)
    """
    w = conv.weight
    return cached_for(conv, name, [w], (w.device, tuple(w.shape)), lambda: make(w.detach()))


def _cached_winograd_weight(conv: nn.Conv2d) -> torch.Tensor:
    """:func:`winograd_weight` of ``conv.weight``, kept for the module until the weight changes."""
    return _cached(conv, "winograd", winograd_weight)


def _eager_float32() -> bool:
    """Not under ``torch.jit`` tracing / scripting, ``torch.compile`` or CPU autocast.

    The kernels are no torch ops, and under autocast the reference layers run in a lower precision.
    """
    if torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling():
        return False
    return not torch.is_autocast_enabled("cpu")


def _plain_inference(conv: nn.Conv2d, x: torch.Tensor) -> bool:
    """Whether ``conv`` on ``x`` is a float32 CPU call that needs no gradient (and :func:`_eager_float32`)."""
    if not _eager_float32():
        return False
    if x.device.type != "cpu" or x.dtype != torch.float32 or conv.weight.dtype != torch.float32:
        return False
    if torch.is_grad_enabled() and (x.requires_grad or any(p.requires_grad for p in conv.parameters())):
        return False
    return conv.weight.device.type == "cpu"


def _direct_geometry(conv: nn.Conv2d) -> bool:
    """Stride 1, dilation 1, one group, zero 'same' padding for an odd kernel."""
    kh, kw = conv.kernel_size
    return (
        conv.stride == (1, 1)
        and conv.dilation == (1, 1)
        and conv.groups == 1
        and conv.padding_mode == "zeros"
        and kh % 2 == 1
        and kw % 2 == 1
        and tuple(conv.padding) == (kh // 2, kw // 2)
    )


def _winograd_applies(conv: nn.Conv2d, x: torch.Tensor) -> bool:
    return (
        tuple(conv.kernel_size) == (3, 3)
        and conv.in_channels * conv.out_channels >= WINOGRAD_MIN_CHANNEL_PRODUCT
        and x.numel() * 4 <= WINOGRAD_MAX_INPUT_BYTES
        and x.shape[-1] >= 2
        and x.shape[-2] >= 2
    )


def conv2d(conv: nn.Conv2d, x: torch.Tensor, relu: bool = False) -> torch.Tensor:
    """``conv(x)`` (then ``relu`` if asked) by the fastest path for this layer and input (see the module doc).

    Args:
        conv: the layer; its parameters are used as they are.
        x: (B, C_in, H, W) input.
        relu: apply a ReLU to the output (fused into the Winograd output transform).

    Returns:
        (B, C_out, H, W) for the fast paths; for any other layer whatever ``conv``'s own forward gives.
    """
    if x.dim() == 4 and _plain_inference(conv, x) and _direct_geometry(conv):
        if packedconv.applies(x, conv.weight, conv.bias):
            return packedconv.run(x, packedconv.cached(conv, x), relu)
        if conv.out_channels <= FEW_OUTPUTS and x[0].numel() >= FEW_OUTPUTS_MIN_INPUT:
            out = _few_outputs(conv, x)
            return F.relu(out) if relu else out
        if _winograd_applies(conv, x):
            kernel = _kernel_module()
            if kernel is not None:
                return _winograd(kernel, conv, x, relu)
        out = direct_conv2d(x, conv.weight, conv.bias, conv.padding)  # type: ignore[arg-type]
        return F.relu(out) if relu else out
    out = conv(x)
    return F.relu(out) if relu else out


def direct_conv2d(
    x: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None,
    padding: tuple[int, int],
    stride: tuple[int, int] = (1, 1),
) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, stride, padding)``, by oneDNN on CPU inference.

    torch sends small single-image convolutions (3x3 and larger kernels on at most 20480 input values,
    e.g. ``eraft-small``'s 64 x 16 x 20 maps) to its generic im2col path, which measured slower
    than oneDNN here (``eraft-small``'s refinement loop 1.1x faster with oneDNN throughout; a 64 -> 64
    3x3 layer at 16x20 in its encoder 0.34 ms instead of ~0.1 ms). A channels-last input stays
    channels-last (so does the output). Where oneDNN is unavailable, or for a call that needs a
    gradient, is traced or is not a float32 CPU call, this is ``F.conv2d``.

    Args:
        x: (B, C, H, W) input.
        weight: (K, C, kh, kw) filters.
        bias: (K,) or ``None``.
        padding: zero padding (rows, cols).
        stride: (rows, cols).

    Returns:
        (B, K, (H + 2 ph - kh) // sh + 1, (W + 2 pw - kw) // sw + 1).
    """
    plain = (
        x.device.type == "cpu"
        and x.dtype == torch.float32
        and weight.dtype == torch.float32
        and x.dim() == 4
        and torch.backends.mkldnn.is_available()
        and _eager_float32()
        and not (torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad or _grad(bias)))
    )
    if not plain:
        return F.conv2d(x, weight, bias, stride=stride, padding=padding)
    if not x.is_contiguous(memory_format=torch.channels_last):
        x = x.contiguous()
    return torch.mkldnn_convolution(
        x, weight.detach().contiguous(), None if bias is None else bias.detach(), list(padding),
        list(stride), [1, 1], 1,
    )  # fmt: skip


def layer_conv2d(
    conv: nn.Conv2d, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
) -> torch.Tensor:
    """``conv``'s convolution of ``x`` with the given ``weight`` / ``bias`` (e.g. batch-norm folded ones).

    Zero-padded, undilated, ungrouped layers go through :func:`direct_conv2d`; others through ``F.conv2d``
    with the layer's geometry.
    """
    if conv.padding_mode != "zeros":
        return conv._conv_forward(x, weight, bias)
    if conv.dilation == (1, 1) and conv.groups == 1 and x.dim() == 4 and isinstance(conv.padding, tuple):
        return direct_conv2d(x, weight, bias, conv.padding, conv.stride)  # type: ignore[arg-type]
    return F.conv2d(x, weight, bias, conv.stride, conv.padding, conv.dilation, conv.groups)


def _grad(t: torch.Tensor | None) -> bool:
    return t is not None and t.requires_grad


def _winograd(kernel: ModuleType, conv: nn.Conv2d, x: torch.Tensor, relu: bool) -> torch.Tensor:
    """F(2x2, 3x3) of a 3x3 / stride 1 / padding 1 layer: (B, C, H, W) -> (B, K, H, W) float32."""
    _, _, h, w = x.shape
    th, tw = (h + 1) // 2, (w + 1) // 2
    xp = F.pad(x.detach(), (1, 2 * tw + 1 - w, 1, 2 * th + 1 - h))
    return _winograd_valid(kernel, _cached_winograd_weight(conv), conv.bias, xp, h, w, relu)


def _winograd_valid(
    kernel: ModuleType,
    u: torch.Tensor,
    bias: torch.Tensor | None,
    xp: torch.Tensor,
    h: int,
    w: int,
    relu: bool,
) -> torch.Tensor:
    """The 'valid' 3x3 convolution of the padded ``xp`` by F(2x2, 3x3): the (B, K, h, w) float32 output.

    ``u``: (16, K, C) Winograd weights; ``xp``: (B, C, 2 ceil(h/2) + 2, 2 ceil(w/2) + 2), whose rows and
    columns past ``h + 2`` / ``w + 2`` feed only outputs that are not written.

    The whole map is transformed at once. Bands of tile rows (each band transformed, multiplied and
    transformed back before the next, so that its tiles stay in the caches) were 1.7x faster for one
    256 -> 192 layer at 60x80 in isolation but 5-10% slower inside E-RAFT's refinement loop at
    480x640, so they are not used.
    """
    b, c = xp.shape[:2]
    th, tw = (h + 1) // 2, (w + 1) // 2
    k = u.shape[1]
    v = _planes(c, b * th * tw, workspace="winograd input")
    y = torch.empty(b, k, h, w, dtype=torch.float32)
    bias = bias.detach() if bias is not None else torch.zeros(k)
    nt = numba_pool.torch_threads()
    with numba_pool.parallel_region(min(nt, b * c)) as parallel:
        transform = kernel.input_tiles_parallel if parallel else kernel.input_tiles_serial
        transform(xp.detach().contiguous().numpy(), v.numpy())
    products = plane_matmul(u, v)
    with numba_pool.parallel_region(min(nt, b * k)) as parallel:
        transform = kernel.output_tiles_parallel if parallel else kernel.output_tiles_serial
        transform(products.numpy(), bias.contiguous().numpy(), bool(relu), y.numpy())
    return y


def _planes(rows: int, cols: int, planes: int = 16, workspace: str | None = None) -> torch.Tensor:
    """A contiguous (planes, rows, cols') float32 buffer, ``cols' = cols`` rounded up to an odd count.

    Its first ``cols`` columns are uninitialised (or what the workspace's last user left), the padding
    column (if any) is zero. The transforms write all planes at once; with plane strides that are
    multiples of 4 KiB (e.g. 256 channels x 300 tiles) those streams fall into the same L1 cache sets
    and evict each other (measured 8x slower for the input transform). An odd row length spreads the 16
    planes over at least 4 offsets modulo 4 KiB for up to 256 rows, and keeps the buffer one contiguous
    matrix stack for :func:`plane_matmul`.

    With ``workspace`` the buffer is this thread's kept buffer of that name and shape (see
    :func:`_workspace`); the caller must write its first ``cols`` columns before reading them and must
    not write the padding column.
    """
    padded = cols | 1
    shape = (planes, rows, padded)
    if workspace is None:
        out, fresh = torch.empty(shape, dtype=torch.float32), True
    else:
        out, fresh = _workspace(workspace, shape)
    if fresh and padded != cols:
        out[:, :, cols:] = 0.0
    return out


#: buffers each thread keeps for the transforms (least recently used dropped first)
WORKSPACE_BUFFERS = 8
_WORKSPACE = threading.local()


def _workspace(name: str, shape: tuple[int, ...]) -> tuple[torch.Tensor, bool]:
    """This thread's kept float32 buffer ``name`` of ``shape``, and whether it was just allocated.

    The transforms' tile buffers are large (16 planes of every channel's tiles: 5 MB for 256 channels
    at 32x40) and needed again at every refinement iteration. Allocated afresh, a buffer often comes
    back from the C allocator as new pages that fault in on first write (glibc returns large freed
    blocks to the system); measured on 2 cores, the grouped GEMM over a fresh 5 MB tile buffer took
    5.4 ms, over a kept one 2.4 ms. Kept buffers avoid the faults at the price of holding up to
    :data:`WORKSPACE_BUFFERS` buffers per thread (:func:`clear_workspace` frees them).
    """
    cache = getattr(_WORKSPACE, "buffers", None)
    if cache is None:
        cache = _WORKSPACE.buffers = OrderedDict()
    key = (name, shape)
    buf = cache.pop(key, None)
    fresh = buf is None
    if buf is None:
        buf = torch.empty(shape, dtype=torch.float32)
    cache[key] = buf
    while len(cache) > WORKSPACE_BUFFERS:
        cache.popitem(last=False)
    return buf, fresh


def clear_workspace() -> None:
    """Free the tile buffers the calling thread keeps (see :func:`_workspace`)."""
    _WORKSPACE.buffers = OrderedDict()


def plane_matmul(weight: torch.Tensor, planes: torch.Tensor) -> torch.Tensor:
    """Per-plane products ``weight[i] @ planes[i]``: (P, K, C) x (P, C, T) -> contiguous (P, K, T) float32.

    The sums over input channels of the Winograd algorithms. On CPU float32 with oneDNN this is one
    grouped 1x1 convolution (``P`` groups over a (1, P C, 1, T) map): for E-RAFT's Winograd GEMMs on a
    2-core AMD EPYC with AVX-512 it ran at 100-180 GMAC/s, ``torch.bmm`` (MKL) at 50-70. Elsewhere
    ``torch.bmm``.

    Args:
        weight: (P, K, C), contiguous.
        planes: (P, C, T), contiguous.
    """
    p, k, c = weight.shape
    t = planes.shape[-1]
    if (
        planes.device.type == "cpu"
        and planes.dtype == torch.float32
        and weight.dtype == torch.float32
        and torch.backends.mkldnn.is_available()
        and planes.is_contiguous()
        and weight.is_contiguous()
    ):
        out = torch.mkldnn_convolution(
            planes.view(1, p * c, 1, t), weight.view(p * k, c, 1, 1), None, [0, 0], [1, 1], [1, 1], p
        )
        return out.view(p, k, t)
    return torch.bmm(weight, planes)


def _few_outputs(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """A layer with few outputs as one 1x1 GEMM to ``kh * kw * K`` channels and the shifted sums.

    ``x``: (B, C, H, W) -> (B, K, H, W). Tap ``(dy, dx)`` of output pixel ``(i, j)`` reads input
    ``(i + dy - ph, j + dx - pw)``; taps that fall outside the map read zero padding and are left out.
    """
    b, c, h, w = x.shape
    k = conv.out_channels
    kh, kw = conv.kernel_size
    ph, pw = kh // 2, kw // 2
    taps = conv.weight.detach().permute(2, 3, 0, 1).reshape(kh * kw * k, c)  # (tap, out) rows
    per_tap = torch.matmul(taps, x.detach().reshape(b, c, h * w)).view(b, kh, kw, k, h, w)
    if conv.bias is not None:
        out = conv.bias.detach().view(1, k, 1, 1).expand(b, k, h, w).clone()
    else:
        out = x.new_zeros(b, k, h, w)
    for dy in range(kh):
        oy0, oy1 = max(0, ph - dy), min(h, h + ph - dy)  # output rows whose tap dy is on the map
        for dx in range(kw):
            ox0, ox1 = max(0, pw - dx), min(w, w + pw - dx)
            if oy0 >= oy1 or ox0 >= ox1:
                continue
            iy0, ix0 = oy0 + dy - ph, ox0 + dx - pw
            out[:, :, oy0:oy1, ox0:ox1] += per_tap[
                :, dy, dx, :, iy0 : iy0 + (oy1 - oy0), ix0 : ix0 + (ox1 - ox0)
            ]
    return out


# --- F(4, 5) along one axis: the separable GRU's 1x5 and 5x1 gates --------------------------------------

LINE_POINTS = (0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5)
"""Finite interpolation points of the F(4, 5) line transforms (the eighth point is infinity)."""

LINE_TAPS = 5
"""Kernel length of the line transforms."""


@functools.cache
def line_matrices() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The F(4, 5) matrices ``(A^T, G, B^T)``: (4, 8), (8, 5), (8, 8) float64.

    Toom-Cook construction: ``A^T[i, j] = a_j^i`` and ``G[j, k] = a_j^k / prod_{l != j} (a_j - a_l)`` for the
    finite points ``a_j`` (:data:`LINE_POINTS`), with the point at infinity as the last column / row.
    ``B^T`` solves ``sum_j A^T[i, j] G[j, k] B^T[j, s] = [s == i + k]`` for every output ``i``, tap ``k``
    and sample ``s`` (the system is consistent: residual ~1e-14), so that
    ``y = A^T ((G g) * (B^T d))`` is the cross-correlation ``y_i = sum_k g_k d_{i+k}`` of an 8-sample
    tile ``d``. :mod:`._winograd_numba` applies the same ``B^T`` and ``A^T`` as written-out sums.
    """
    a = torch.tensor(LINE_POINTS, dtype=torch.float64)
    n, m, r = len(LINE_POINTS) + 1, len(LINE_POINTS) + 2 - LINE_TAPS, LINE_TAPS
    at = torch.zeros(m, n, dtype=torch.float64)
    g = torch.zeros(n, r, dtype=torch.float64)
    for j in range(n - 1):
        at[:, j] = a[j] ** torch.arange(m, dtype=torch.float64)
        scale = torch.prod(torch.stack([a[j] - a[q] for q in range(n - 1) if q != j]))
        g[j] = a[j] ** torch.arange(r, dtype=torch.float64) / scale
    at[m - 1, n - 1] = 1.0
    g[n - 1, r - 1] = 1.0
    # unknown B^T[j, s]: coefficient of (i, k, s) is A^T[i, j] G[j, k]
    coef = torch.einsum("ij,jk->ikj", at, g)  # (m, r, n)
    system = torch.zeros(m, r, n, n, n, dtype=torch.float64)  # (i, k, s) x (j, s')
    for s in range(n):
        system[:, :, s, :, s] = coef
    target = torch.zeros(m, r, n, dtype=torch.float64)
    for i in range(m):
        for k in range(r):
            target[i, k, i + k] = 1.0
    sol = torch.linalg.lstsq(system.reshape(-1, n * n), target.reshape(-1, 1)).solution
    return at, g, sol.reshape(n, n)


def line_weight(weight: torch.Tensor) -> torch.Tensor:
    """Transform 1x5 or 5x1 filters to the F(4, 5) domain: ``U = G g``.

    Args:
        weight: (K, C, 1, 5) or (K, C, 5, 1) filters.

    Returns:
        (8, K, C) float32, computed in float64.
    """
    if weight.dim() != 4 or tuple(weight.shape[2:]) not in ((1, LINE_TAPS), (LINE_TAPS, 1)):
        raise ValueError(
            f"line_weight expects (K, C, 1, 5) or (K, C, 5, 1) filters, got {tuple(weight.shape)}"
        )
    _, g, _ = line_matrices()
    taps = weight.detach().to(torch.float64).reshape(weight.shape[0], weight.shape[1], LINE_TAPS)
    return torch.einsum("tk,ock->toc", g.to(weight.device), taps).to(torch.float32).contiguous()


def line_axis(conv_kernel: tuple[int, int], padding: tuple[int, int]) -> int | None:
    """The axis (2: H, 3: W) of a :data:`LINE_TAPS`-tap kernel with 'same' padding, else ``None``."""
    if tuple(conv_kernel) == (1, LINE_TAPS) and tuple(padding) == (0, LINE_TAPS // 2):
        return 3
    if tuple(conv_kernel) == (LINE_TAPS, 1) and tuple(padding) == (LINE_TAPS // 2, 0):
        return 2
    return None


def line_inference(*tensors: torch.Tensor) -> bool:
    """Whether the line transforms may run on ``tensors``.

    That is: CPU float32 (B, C, H, W) tensors that need no gradient, each within
    :data:`WINOGRAD_MAX_INPUT_BYTES`, not under tracing / compiling / CPU autocast, and numba available.
    """
    if not _eager_float32():
        return False
    for t in tensors:
        if t.dim() != 4 or t.device.type != "cpu" or t.dtype != torch.float32:
            return False
        if (torch.is_grad_enabled() and t.requires_grad) or t.numel() * 4 > WINOGRAD_MAX_INPUT_BYTES:
            return False
    return _kernel_module() is not None


def line_tile_count(shape: torch.Size | tuple[int, ...], axis: int) -> int:
    """Tiles ``P`` of a (B, C, H, W) input: ``B H ceil(W/4)`` along W (3), ``B ceil(H/4) W`` along H (2)."""
    if axis not in (2, 3):
        raise ValueError(f"axis must be 2 (H) or 3 (W), got {axis}")
    b, _, h, w = shape
    return b * h * ((w + 3) // 4) if axis == 3 else b * ((h + 3) // 4) * w


def line_planes(
    channels: int, shape: torch.Size | tuple[int, ...], axis: int, workspace: str | None = None
) -> torch.Tensor:
    """An (8, channels, P') float32 buffer for :func:`line_tiles`, ``P' >= P`` tiles (see :func:`_planes`).

    With ``workspace``: this thread's kept buffer of that name (contents as its last user left them).
    """
    return _planes(channels, line_tile_count(shape, axis), planes=8, workspace=workspace)


def line_tiles(x: torch.Tensor, axis: int, out: torch.Tensor) -> torch.Tensor:
    """Write ``B^T`` of every 8-sample tile of ``x`` along ``axis`` into ``out``.

    Args:
        x: (B, C, H, W) float32 on the CPU; zero 'same' padding of 2 outside the image.
        axis: 2 (tiles along H) or 3 (along W).
        out: (8, C, P') float32 with ``P' >= P = line_tile_count(x.shape, axis)`` (e.g. a channel slice of
            :func:`line_planes`); tile order image, row, tile column (W) or image, tile row, column (H).
            Columns past ``P`` are left as they are.

    Returns:
        ``out``.
    """
    kernel = _kernel_module()
    if kernel is None:
        raise RuntimeError("line_tiles needs numba (and EVO_TOOLKIT_NUMBA not 0)")
    b, c = x.shape[:2]
    tiles = line_tile_count(x.shape, axis)
    if out.dim() != 3 or tuple(out.shape[:2]) != (8, c) or out.shape[2] < tiles:
        raise ValueError(f"out must be (8, {c}, >= {tiles}), got {tuple(out.shape)}")
    src = x.detach().contiguous().numpy()
    name = "line_input_w" if axis == 3 else "line_input_h"
    with numba_pool.parallel_region(min(numba_pool.torch_threads(), b * c)) as parallel:
        getattr(kernel, f"{name}_{'parallel' if parallel else 'serial'}")(src, out.numpy())
    return out


def line_untile(products: torch.Tensor, add: torch.Tensor, axis: int) -> torch.Tensor:
    """``A^T`` of every tile of the Winograd-domain ``products``, plus ``add``: the convolution output.

    Args:
        products: (8, K, P') float32, ``U @ V`` summed over input channels, ``P' >= P`` (the columns
            past ``P = line_tile_count(add.shape, axis)`` are not read).
        add: (B, K, H, W) float32 added to the output (e.g. biases or precomputed gate terms).
        axis: the tiles' axis, as for :func:`line_tiles`.

    Returns:
        (B, K, H, W) float32.
    """
    kernel = _kernel_module()
    if kernel is None:
        raise RuntimeError("line_untile needs numba (and EVO_TOOLKIT_NUMBA not 0)")
    b, k = add.shape[:2]
    tiles = line_tile_count(add.shape, axis)
    if products.dim() != 3 or tuple(products.shape[:2]) != (8, k) or products.shape[2] < tiles:
        raise ValueError(f"products must be (8, {k}, >= {tiles}), got {tuple(products.shape)}")
    y = torch.empty(add.shape, dtype=torch.float32)
    name = "line_output_w" if axis == 3 else "line_output_h"
    with numba_pool.parallel_region(min(numba_pool.torch_threads(), b * k)) as parallel:
        getattr(kernel, f"{name}_{'parallel' if parallel else 'serial'}")(
            products.detach().numpy(), add.detach().numpy(), y.numpy()
        )
    return y


# --- bilinear x2 upsampling followed by a 3x3 convolution (EV-FlowNet's decoders) -------------------------

# Output row 2i + p of "bilinear x2 (align_corners=False), then a 3x3 tap column (w0, w1, w2)" reads the
# input rows i - 1, i, i + 1 (replicated at the border) with these weights: _PHASE[p][tap, w_index].
_PHASE = (
    ((0.75, 0.25, 0.0), (0.25, 0.75, 0.75), (0.0, 0.0, 0.25)),
    ((0.25, 0.0, 0.0), (0.75, 0.75, 0.25), (0.0, 0.25, 0.75)),
)


def phase_weight(weight: torch.Tensor) -> torch.Tensor:
    """The four 3x3 phase filters of "bilinear x2 upsampling, then ``weight``" on the low-resolution input.

    Args:
        weight: (K, C, 3, 3) filters of the convolution after the upsampling.

    Returns:
        (4 K, C, 3, 3) float32, output channel ``4 k + 2 py + px`` holding filter ``k`` of the output
        phase ``(py, px)`` (the order :func:`torch.nn.functional.pixel_shuffle` interleaves). Computed
        in float64.
    """
    if weight.dim() != 4 or tuple(weight.shape[2:]) != (3, 3):
        raise ValueError(f"phase_weight expects (K, C, 3, 3) filters, got {tuple(weight.shape)}")
    m = torch.tensor(_PHASE, dtype=torch.float64, device=weight.device)  # (2, tap, w)
    k, c = weight.shape[:2]
    phases = torch.einsum("pai,kcij,qbj->kpqcab", m, weight.detach().to(torch.float64), m)
    return phases.reshape(4 * k, c, 3, 3).to(torch.float32).contiguous()


def upsample_conv2d(conv: nn.Conv2d, x: torch.Tensor, relu: bool = False) -> torch.Tensor:
    """``conv(F.interpolate(x, scale_factor=2, mode="bilinear"))`` (then ``relu``) without the upsampled map.

    Each of the four output phases is a 3x3 convolution of the low-resolution input, replicated by one
    pixel at its border (:func:`phase_weight`): one convolution with ``4 K`` outputs (F(2x2, 3x3) where
    it pays, as in :func:`conv2d`), interleaved by a pixel shuffle. Where the convolution's zero padding
    meets the upsampled map's border, the phase filters read one upsampled line that is not there; its
    share is computed from the border lines and subtracted (four 1-D convolutions). Same maths as the
    reference to float rounding; it needs neither the 4x larger upsampled map nor its interpolation.

    Args:
        conv: a 3x3, stride 1, padding 1 layer (other layers and any call that needs a gradient, runs on
            CUDA or in another dtype take the reference path).
        x: (B, C, H, W) low-resolution input.
        relu: apply a ReLU to the output.

    Returns:
        (B, K, 2H, 2W).
    """
    plain = (
        x.dim() == 4 and _plain_inference(conv, x) and _direct_geometry(conv) and conv.kernel_size == (3, 3)
    )
    if not plain:
        out = conv(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))
        return F.relu(out) if relu else out
    if 36 * conv.out_channels * conv.in_channels * 4 > PHASE_MAX_WEIGHT_BYTES:
        # channels-last for the upsampling: torch's NCHW kernel took 5.5 ms (isolated; ~20 ms inside
        # EV-FlowNet) for 1024 x 16 x 20, its channels-last one 0.15 ms; the output goes back to NCHW
        up = F.interpolate(
            x.contiguous(memory_format=torch.channels_last),
            scale_factor=2,
            mode="bilinear",
            align_corners=False,
        )
        out = layer_conv2d(conv, up, conv.weight, conv.bias).contiguous()
        return F.relu_(out) if relu else out
    b, c, h, w = x.shape
    x = x.detach()
    k = conv.out_channels
    bias4 = None if conv.bias is None else conv.bias.detach().repeat_interleave(4)
    xr = F.pad(x, (1, 1 + w % 2, 1, 1 + h % 2), mode="replicate")  # even tile counts for F(2x2, 3x3)
    kernel = _kernel_module()
    if (
        kernel is not None
        and c * 4 * k >= WINOGRAD_MIN_CHANNEL_PRODUCT
        and xr.numel() * 4 <= PHASE_MAX_INPUT_BYTES
        and 16 * 4 * k * c * 4 <= PHASE_MAX_WEIGHT_BYTES
    ):
        u = _cached(conv, "phase_winograd", lambda wt: winograd_weight(phase_weight(wt)))
        phases = _winograd_valid(kernel, u, bias4, xr, h, w, relu=False)
    else:
        phases = F.conv2d(xr[:, :, : h + 2, : w + 2], _cached(conv, "phase", phase_weight), bias4)
    y = F.pixel_shuffle(phases, 2)  # (B, K, 2H, 2W)
    _subtract_border_lines(conv, x, y)
    return F.relu(y) if relu else y


def _border_weights(weight: torch.Tensor) -> torch.Tensor:
    """(4, K, 3 C) float32: the top, bottom, left and right tap lines of (K, C, 3, 3) filters, tap-major."""
    lines = (weight[:, :, 0, :], weight[:, :, 2, :], weight[:, :, :, 0], weight[:, :, :, 2])  # (K, C, 3)
    return torch.stack([t.transpose(1, 2).reshape(weight.shape[0], -1) for t in lines]).contiguous()


def _subtract_border_lines(conv: nn.Conv2d, x: torch.Tensor, y: torch.Tensor) -> None:
    """Remove from ``y`` what the phase filters read from the upsampled lines just outside the map.

    The phase filters see the input replicated by one pixel, so the upsampled map seems to extend by one
    line on each side: ``x``'s first / last row (column), upsampled along the other axis, with the corner
    pixels at the ends of the rows. The convolution's zero padding reads zeros there. Each line meets
    one output line through one tap line of the filters: a 1-D convolution, here one GEMM over
    ``(3 taps x C)`` per side.

    Args:
        conv: the 3x3 layer.
        x: (B, C, H, W), its low-resolution input.
        y: (B, K, 2H, 2W), the phase filters' output; updated in place.
    """
    b, c, h, w = x.shape
    taps = _cached(conv, "border_lines", _border_weights)  # (4, K, 3 C)

    def up(line: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        return F.interpolate(line, size=size, mode="bilinear", align_corners=False)

    zero = x.new_zeros(b, c, 1)
    lines = (
        torch.cat([x[:, :, 0, :1], up(x[:, :, :1], (1, 2 * w))[:, :, 0], x[:, :, 0, -1:]], dim=2),  # top
        torch.cat([x[:, :, -1, :1], up(x[:, :, -1:], (1, 2 * w))[:, :, 0], x[:, :, -1, -1:]], dim=2),
        torch.cat([zero, up(x[..., :1], (2 * h, 1))[..., 0], zero], dim=2),  # left; corners: in top/bottom
        torch.cat([zero, up(x[..., -1:], (2 * h, 1))[..., 0], zero], dim=2),
    )  # each (B, C, L + 2)
    for i, line in enumerate(lines):
        n = line.shape[2] - 2
        cols = line.unfold(2, 3, 1).permute(0, 3, 1, 2).reshape(b, 3 * c, n)  # (B, 3 C, L), tap-major
        share = torch.matmul(taps[i], cols)  # (B, K, L)
        if i == 0:
            y[:, :, 0, :] -= share
        elif i == 1:
            y[:, :, -1, :] -= share
        elif i == 2:
            y[:, :, :, 0] -= share
        else:
            y[:, :, :, -1] -= share
