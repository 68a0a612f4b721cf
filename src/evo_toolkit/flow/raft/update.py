"""RAFT update operator: motion encoder, separable ConvGRU, flow head and upsampling-mask head.

Names and default widths follow ``BasicUpdateBlock`` of RAFT (Teed & Deng, ECCV 2020) as used unchanged by
E-RAFT, so the official state_dict loads with ``strict=True``; the widths are arguments so that the
``eraft-small`` preset can be narrower.

Two ways to run a refinement step, with the same weights and the same maths:

* :meth:`UpdateBlock.forward` is the reference formulation: every GRU gate convolves
  ``cat(h, context, motion)``.
* :meth:`UpdateBlock.prepare` + :meth:`UpdateBlock.step` split each gate convolution by input
  channels. The context features do not change during the refinement loop, so their share of every gate
  (with the biases) is convolved once per forward instead of once per iteration. The z and r gates of a
  pass share one convolution of ``h``, and the mask head can be skipped on steps whose upsampled flow
  nobody reads. E-RAFT's loop uses this path. It saves about a third of the update block's
  multiply-adds. The results differ from the reference only by float summation order (about 1e-6
  relative per step).

  At CPU inference (float32, no gradient, numba available) the step's wide convolutions also take
  Winograd algorithms (:mod:`~evo_toolkit.flow.fastconv`): F(2x2, 3x3) for the motion encoder's
  and the heads' 3x3 layers, F(4, 5) for the GRU's 1x5 / 5x1 gates, where the hidden state's and the
  input's share of a gate add up before the output transform. Same weights, float rounding apart
  (~2e-6 relative per convolution); measured on a 2-core CPU, E-RAFT at 480x640 ran 1.1-1.3x faster
  than with the direct convolutions.

  Where the GRU is too narrow for those gates (``eraft-small``, or without numba), :meth:`prepare`
  packs its filters for oneDNN instead (:mod:`~evo_toolkit.flow.packedconv`) and the whole step runs
  on channels-last maps, every layer with packed filters: on 16x20 maps oneDNN otherwise spends much
  of each call reordering filters and layouts (``eraft-small``'s pair forward ~1.2x faster).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import fastconv, packedconv
from evo_toolkit.utils.versions import cached_for


class MotionEncoder(nn.Module):
    """Encode correlation features and the current flow (RAFT ``BasicMotionEncoder``).

    Args:
        corr_channels: correlation feature channels, ``levels * (2r+1)**2`` (324 in E-RAFT).
        dims: ``(convc1, convc2, convf1, convf2, out)`` widths; ``out`` includes the 2 flow channels that
            are appended to the output. RAFT: ``(256, 192, 128, 64, 128)``.

    Shape:
        - flow: :math:`(B, 2, H, W)`, corr: :math:`(B, C_{corr}, H, W)`
        - Output: :math:`(B, out, H, W)`
    """

    def __init__(self, corr_channels: int = 324, dims: Sequence[int] = (256, 192, 128, 64, 128)) -> None:
        super().__init__()
        c1, c2, f1, f2, out = (int(d) for d in dims)
        if out <= 2:
            raise ValueError(f"motion encoder output width must exceed 2 (flow is appended), got {out}")
        self.out_channels = out
        self.convc1 = nn.Conv2d(corr_channels, c1, 1, padding=0)
        self.convc2 = nn.Conv2d(c1, c2, 3, padding=1)
        self.convf1 = nn.Conv2d(2, f1, 7, padding=3)
        self.convf2 = nn.Conv2d(f1, f2, 3, padding=1)
        self.conv = nn.Conv2d(c2 + f2, out - 2, 3, padding=1)

    def forward(self, flow: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
        """Return motion features ``cat(conv(cat(corr_feat, flow_feat)), flow)``."""
        cor = F.relu(self.convc2(F.relu(self.convc1(corr))))
        flo = F.relu(self.convf2(F.relu(self.convf1(flow))))
        out = F.relu(self.conv(torch.cat([cor, flo], dim=1)))
        return torch.cat([out, flow], dim=1)

    def step(self, flow: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` with each convolution by :func:`~evo_toolkit.flow.fastconv.conv2d`.

        At CPU inference the wide 3x3 layers then run as Winograd convolutions; otherwise (autograd,
        CUDA, ...) this is :meth:`forward`. Same shapes; outputs equal to float rounding.
        """
        cor = fastconv.conv2d(self.convc2, fastconv.conv2d(self.convc1, corr, relu=True), relu=True)
        flo = fastconv.conv2d(self.convf2, fastconv.conv2d(self.convf1, flow, relu=True), relu=True)
        out = fastconv.conv2d(self.conv, torch.cat([cor, flo], dim=1), relu=True)
        return torch.cat([out, flow], dim=1)


class SepConvGRU(nn.Module):
    """GRU with a horizontal (1x5) then a vertical (5x1) pass (RAFT ``SepConvGRU``).

    Args:
        hidden_dim: hidden state channels.
        input_dim: input channels (context + motion features).

    Shape:
        - h: :math:`(B, hidden, H, W)`, x: :math:`(B, input, H, W)`
        - Output: :math:`(B, hidden, H, W)`
    """

    def __init__(self, hidden_dim: int = 128, input_dim: int = 256) -> None:
        super().__init__()
        c = hidden_dim + input_dim
        self.convz1 = nn.Conv2d(c, hidden_dim, (1, 5), padding=(0, 2))
        self.convr1 = nn.Conv2d(c, hidden_dim, (1, 5), padding=(0, 2))
        self.convq1 = nn.Conv2d(c, hidden_dim, (1, 5), padding=(0, 2))
        self.convz2 = nn.Conv2d(c, hidden_dim, (5, 1), padding=(2, 0))
        self.convr2 = nn.Conv2d(c, hidden_dim, (5, 1), padding=(2, 0))
        self.convq2 = nn.Conv2d(c, hidden_dim, (5, 1), padding=(2, 0))

    @staticmethod
    def _step(h: torch.Tensor, x: torch.Tensor, cz: nn.Conv2d, cr: nn.Conv2d, cq: nn.Conv2d) -> torch.Tensor:
        hx = torch.cat([h, x], dim=1)
        z = torch.sigmoid(cz(hx))
        r = torch.sigmoid(cr(hx))
        q = torch.tanh(cq(torch.cat([r * h, x], dim=1)))
        return (1 - z) * h + z * q

    def forward(self, h: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Update hidden state ``h`` with input ``x``."""
        h = self._step(h, x, self.convz1, self.convr1, self.convq1)
        return self._step(h, x, self.convz2, self.convr2, self.convq2)

    def prepare(self, context: torch.Tensor) -> tuple[PreparedPass, PreparedPass]:
        """Split the gate weights by input and convolve the constant leading input channels once.

        Args:
            context: (B, C_ctx, H, W), the first ``C_ctx`` channels of every later input ``x``
                (E-RAFT: the context features, constant over the refinement loop).

        Returns:
            One :class:`PreparedPass` per pass (horizontal, vertical) for :meth:`step`.
        """
        hid = self.convz1.out_channels
        ctx = context.shape[1]
        if not 0 < ctx < self.convz1.in_channels - hid:
            raise ValueError(
                f"context has {ctx} channels; expected between 1 and {self.convz1.in_channels - hid - 1} "
                "(the GRU input minus at least one varying channel)"
            )
        passes = []
        wide = (self.convz1.in_channels - ctx) * 2 * hid >= fastconv.LINE_MIN_CHANNEL_PRODUCT
        fast = (
            wide
            and not any(torch.is_grad_enabled() and p.requires_grad for p in self.parameters())
            and fastconv.line_inference(context)  # last: it loads the kernels
        )
        packed = None if fast else self._packed_gates(context)
        for i, (cz, cr, cq) in enumerate(self._gate_convs()):
            w = torch.cat([cz.weight, cr.weight, cq.weight], dim=0)  # (3 hid, hid + in, kh, kw)
            bias = torch.cat([cz.bias, cr.bias, cq.bias], dim=0)
            pad = cz.padding
            axis = fastconv.line_axis(cz.kernel_size, pad) if fast else None
            context_gates = fastconv.direct_conv2d(context, w[:, hid : hid + ctx], bias, pad)  # type: ignore[arg-type]
            line = None
            if axis is not None:  # Winograd weights, hidden-state channels first, then the varying input
                w_varying = torch.cat([w[:, :hid], w[:, hid + ctx :]], dim=1)  # (3 hid, hid + C_rest, kh, kw)
                line = LineGates(
                    zr=fastconv.line_weight(w_varying[: 2 * hid]),
                    q2=fastconv.line_weight(w_varying[2 * hid :] * 2.0),
                    axis=axis,
                    context_q2=context_gates[:, 2 * hid :] * 2.0,
                )
            packed_pass = None
            if packed is not None:
                packed_pass = PackedPass(
                    zr=packed[i][0],
                    q2=packed[i][1],
                    context_zr=packedconv.channels_last(context_gates[:, : 2 * hid]),
                    context_q2=packedconv.channels_last(context_gates[:, 2 * hid :] * 2.0),
                )
            passes.append(
                PreparedPass(
                    context_gates=context_gates,
                    w_input=w[:, hid + ctx :].contiguous(),
                    w_hidden_zr=w[: 2 * hid, :hid].contiguous(),
                    w_hidden_q=w[2 * hid :, :hid].contiguous(),
                    padding=pad,  # type: ignore[arg-type]
                    line=line,
                    packed=packed_pass,
                )
            )
        return passes[0], passes[1]

    def _gate_convs(self) -> tuple[tuple[nn.Conv2d, nn.Conv2d, nn.Conv2d], ...]:
        """The (z, r, q) gate layers of the horizontal and the vertical pass."""
        return (self.convz1, self.convr1, self.convq1), (self.convz2, self.convr2, self.convq2)

    def _packed_gates(self, context: torch.Tensor) -> list[tuple[packedconv.PackedConv, ...]] | None:
        """Per pass, the z/r filters and the doubled q filters over ``cat(h, x_rest)`` for :meth:`prepare`.

        Packed for channels-last maps of ``context``'s size (:mod:`~evo_toolkit.flow.packedconv`) and
        kept until a weight changes; ``None`` where that path does not apply.
        """
        params = [t for c in self.children() for t in (c.weight, c.bias)]
        b, ctx, h, w = context.shape
        if not packedconv.usable(context, *params):
            return None
        hid = self.convz1.out_channels
        shape = (b, self.convz1.in_channels - ctx, h, w)

        def make() -> list[tuple[packedconv.PackedConv, ...]]:
            out = []
            for cz, cr, cq in self._gate_convs():
                wt = torch.cat([cz.weight, cr.weight, cq.weight], dim=0).detach()
                varying = torch.cat([wt[:, :hid], wt[:, hid + ctx :]], dim=1)  # (3 hid, hid + C_rest, kh, kw)
                zr = packedconv.pack(varying[: 2 * hid], None, cz.padding, shape)  # type: ignore[arg-type]
                q2 = packedconv.pack(varying[2 * hid :] * 2.0, None, cz.padding, shape)  # type: ignore[arg-type]
                out.append((zr, q2))
            return out

        return cached_for(self, "packed gates", params, (b, ctx, h, w), make)

    @staticmethod
    def step(
        h: torch.Tensor, x_rest: torch.Tensor, prepared: tuple[PreparedPass, PreparedPass]
    ) -> torch.Tensor:
        """Update ``h`` given the varying input channels (the same maths as :meth:`forward`).

        Args:
            h: (B, hidden, H, W) hidden state.
            x_rest: (B, C_in - C_ctx, H, W), the input channels after the prepared context.
            prepared: :meth:`prepare` of the context.

        Returns:
            (B, hidden, H, W) new hidden state.
        """
        hid = h.shape[1]
        for p in prepared:
            if p.line is not None and fastconv.line_inference(h, x_rest):
                h = SepConvGRU._line_pass(h, x_rest, p, p.line)
                continue
            if p.packed is not None and packedconv.usable(x_rest):
                h = SepConvGRU._packed_pass(h, x_rest, p.packed)
                continue
            conv = fastconv.direct_conv2d
            gates = conv(x_rest, p.w_input, None, p.padding) + p.context_gates
            zr = torch.sigmoid(conv(h, p.w_hidden_zr, None, p.padding) + gates[:, : 2 * hid])
            z, r = zr.split(hid, dim=1)
            q = torch.tanh(conv(r * h, p.w_hidden_q, None, p.padding) + gates[:, 2 * hid :])
            h = (1 - z) * h + z * q
        return h

    @staticmethod
    def _line_pass(h: torch.Tensor, x_rest: torch.Tensor, p: PreparedPass, line: LineGates) -> torch.Tensor:
        """One GRU pass with F(4, 5) gate convolutions (:mod:`~evo_toolkit.flow.fastconv`).

        The hidden state's and the input's share of a gate add up in the Winograd domain, so each gate is
        one batched GEMM over ``hidden + C_rest`` channels; the input's tiles serve both gates. ``tanh`` and
        the update as in :meth:`_packed_pass`.
        """
        hid = h.shape[1]
        tiles = fastconv.line_planes(hid + x_rest.shape[1], h.shape, line.axis, workspace="gru tiles")
        fastconv.line_tiles(h, line.axis, tiles[:, :hid])
        fastconv.line_tiles(x_rest, line.axis, tiles[:, hid:])
        products = fastconv.plane_matmul(line.zr, tiles)
        zr = torch.sigmoid(fastconv.line_untile(products, p.context_gates[:, : 2 * hid], line.axis))
        z, r = zr.split(hid, dim=1)
        fastconv.line_tiles(r * h, line.axis, tiles[:, :hid])
        products = fastconv.plane_matmul(line.q2, tiles)
        s = fastconv.line_untile(products, line.context_q2, line.axis).sigmoid_()
        return torch.lerp(h, s.mul_(2.0).sub_(1.0), z)

    @staticmethod
    def _packed_pass(h: torch.Tensor, x_rest: torch.Tensor, gates: PackedPass) -> torch.Tensor:
        """One GRU pass on channels-last maps with packed filters (:mod:`~evo_toolkit.flow.packedconv`).

        Each gate is one convolution of ``cat(h, x_rest)`` (``cat(r * h, x_rest)`` for q) that adds the
        context's share as it writes. ``tanh(a)`` is computed as ``2 sigmoid(2a) - 1`` from doubled q
        filters and context (exact scalings; torch's float32 ``tanh`` ran 3-9x slower than its
        ``sigmoid`` on a 2-core AMD EPYC; the two differ by ~1e-7 absolute), the update as
        ``lerp(h, q, z) = (1 - z) h + z q``.
        """
        hid = h.shape[1]
        h, x_rest = packedconv.channels_last(h), packedconv.channels_last(x_rest)
        zr = packedconv.run(torch.cat([h, x_rest], dim=1), gates.zr, add=gates.context_zr).sigmoid_()
        z, r = zr.split(hid, dim=1)
        s = packedconv.run(torch.cat([r * h, x_rest], dim=1), gates.q2, add=gates.context_q2).sigmoid_()
        return torch.lerp(h, s.mul_(2.0).sub_(1.0), z)


class PackedPass(NamedTuple):
    """One GRU pass prepared for channels-last maps (see :meth:`SepConvGRU.prepare`).

    Attributes:
        zr: packed (2 hidden, hidden + C_rest) z and r filters over ``cat(h, x_rest)``.
        q2: packed (hidden, hidden + C_rest) q filters over ``cat(r * h, x_rest)``, doubled.
        context_zr: (B, 2 hidden, H, W) channels-last z and r pre-activations of the context (biases
            included).
        context_q2: (B, hidden, H, W) channels-last q pre-activation of the context, doubled.
    """

    zr: packedconv.PackedConv
    q2: packedconv.PackedConv
    context_zr: torch.Tensor
    context_q2: torch.Tensor


class LineGates(NamedTuple):
    """F(4, 5) weights of one GRU pass (see :meth:`SepConvGRU.prepare`), from :func:`fastconv.line_weight`.

    Attributes:
        zr: (8, 2 hidden, hidden + C_rest) z and r gate weights over ``cat(h, x_rest)``.
        q2: (8, hidden, hidden + C_rest) q gate weights over ``cat(r * h, x_rest)``, doubled (``tanh`` is
            computed from ``sigmoid``, see :meth:`SepConvGRU._packed_pass`).
        axis: 3 for the horizontal (1x5) pass, 2 for the vertical (5x1) one.
        context_q2: (B, hidden, H, W) the q pre-activation of the context (bias included), doubled.
    """

    zr: torch.Tensor
    q2: torch.Tensor
    axis: int
    context_q2: torch.Tensor


class PreparedPass(NamedTuple):
    """One GRU pass with its gate convolutions split by input (see :meth:`SepConvGRU.prepare`).

    Attributes:
        context_gates: (B, 3 hidden, H, W) z, r, q pre-activations of the constant context, biases
            included.
        w_input: (3 hidden, C_rest, kh, kw) gate weights of the varying input channels.
        w_hidden_zr: (2 hidden, hidden, kh, kw) z and r weights of the hidden state.
        w_hidden_q: (hidden, hidden, kh, kw) q weights of the reset hidden state ``r * h``.
        padding: the pass's convolution padding (rows, cols).
        line: F(4, 5) Winograd weights for CPU inference, ``None`` where that path does not apply
            (autograd, CUDA, other dtypes, no numba).
        packed: the pass prepared for channels-last maps with packed filters, for CPU inference where
            ``line`` does not apply (e.g. ``eraft-small``'s narrow GRU); then :meth:`UpdateBlock.step`
            runs the whole step on channels-last maps. ``None`` elsewhere.
    """

    context_gates: torch.Tensor
    w_input: torch.Tensor
    w_hidden_zr: torch.Tensor
    w_hidden_q: torch.Tensor
    padding: tuple[int, int]
    line: LineGates | None = None
    packed: PackedPass | None = None


class FlowHead(nn.Module):
    """Two 3x3 convs predicting the flow update (RAFT ``FlowHead``).

    Shape:
        - Input: :math:`(B, C_{in}, H, W)`
        - Output: :math:`(B, 2, H, W)`
    """

    def __init__(self, input_dim: int = 128, hidden_dim: int = 256) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(input_dim, hidden_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden_dim, 2, 3, padding=1)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predict Δflow."""
        return self.conv2(self.relu(self.conv1(x)))

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` with each convolution by :func:`~evo_toolkit.flow.fastconv.conv2d`."""
        return fastconv.conv2d(self.conv2, fastconv.conv2d(self.conv1, x, relu=True))


class UpdateBlock(nn.Module):
    """One refinement step: motion features -> GRU -> Δflow and upsampling mask (RAFT ``BasicUpdateBlock``).

    Args:
        corr_channels: correlation feature channels (324 for 4 levels, radius 4).
        hidden_dim: GRU hidden channels (128).
        context_dim: context feature channels fed to the GRU (128).
        motion_dims: see :class:`MotionEncoder`.
        head_dim: hidden width of the flow head and of the mask head (256).
        upsample_factor: convex upsampling factor; the mask has ``9 * factor**2`` channels (576).

    Shape:
        - net: :math:`(B, hidden, H, W)`, inp: :math:`(B, context, H, W)`, corr: :math:`(B, C_{corr}, H, W)`,
          flow: :math:`(B, 2, H, W)`
        - Output: net :math:`(B, hidden, H, W)`, mask :math:`(B, 9 f^2, H, W)`, Δflow :math:`(B, 2, H, W)`
    """

    def __init__(
        self,
        corr_channels: int = 324,
        hidden_dim: int = 128,
        context_dim: int = 128,
        motion_dims: Sequence[int] = (256, 192, 128, 64, 128),
        head_dim: int = 256,
        upsample_factor: int = 8,
    ) -> None:
        super().__init__()
        self.encoder = MotionEncoder(corr_channels, motion_dims)
        self.gru = SepConvGRU(hidden_dim=hidden_dim, input_dim=context_dim + self.encoder.out_channels)
        self.flow_head = FlowHead(hidden_dim, hidden_dim=head_dim)
        self.mask = nn.Sequential(
            nn.Conv2d(hidden_dim, head_dim, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(head_dim, upsample_factor * upsample_factor * 9, 1, padding=0),
        )

    def forward(
        self, net: torch.Tensor, inp: torch.Tensor, corr: torch.Tensor, flow: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return ``(net, mask, delta_flow)``; the mask is scaled by 0.25 as in RAFT (gradient balance)."""
        motion = self.encoder(flow, corr)
        net = self.gru(net, torch.cat([inp, motion], dim=1))
        delta_flow = self.flow_head(net)
        mask = 0.25 * self.mask(net)
        return net, mask, delta_flow

    def prepare(self, inp: torch.Tensor) -> tuple[PreparedPass, PreparedPass]:
        """Convolve the context's share of the GRU gates once (see :meth:`SepConvGRU.prepare`).

        Args:
            inp: (B, context, H, W) context features, constant over the refinement loop.

        Returns:
            The prepared GRU passes for :meth:`step`.
        """
        return self.gru.prepare(inp)

    def step(
        self,
        net: torch.Tensor,
        prepared: tuple[PreparedPass, PreparedPass],
        corr: torch.Tensor,
        flow: torch.Tensor,
        with_mask: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """:meth:`forward` with the context prepared by :meth:`prepare`; same outputs to float rounding.

        Args:
            net: (B, hidden, H, W) GRU state.
            prepared: :meth:`prepare` of this forward's context features.
            corr: (B, C_corr, H, W) correlation features.
            flow: (B, 2, H, W) current flow.
            with_mask: compute the upsampling mask (``False``: returned as ``None``, the mask head is
                skipped).

        Returns:
            ``(net, mask or None, delta_flow)`` as :meth:`forward`.
        """
        packed = all(p.packed is not None for p in prepared)
        if packed:  # the whole step on channels-last maps (the convolutions then take packed filters)
            net, corr, flow = (packedconv.channels_last(t) for t in (net, corr, flow))
        motion = self.encoder.step(flow, corr)
        net = self.gru.step(net, motion, prepared)
        delta_flow = self.flow_head.step(net)
        mask = None
        if with_mask:
            mask = 0.25 * fastconv.conv2d(self.mask[2], fastconv.conv2d(self.mask[0], net, relu=True))
        if packed:
            delta_flow = delta_flow.contiguous()
            mask = None if mask is None else mask.contiguous()
        return net, mask, delta_flow
