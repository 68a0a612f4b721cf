"""E-RAFT: RAFT on event voxel grids, official-checkpoint compatible, plus an ``eraft-small`` preset.

Gehrig, Millhäusler, Gehrig & Scaramuzza, "E-RAFT: Dense Optical Flow from Event Cameras", 3DV 2021.

Differences from the authors' code, none of which changes outputs for the official settings:

* Padding is stateless (recomputed per call) instead of a padder frozen at the first call's size, so one
  model instance serves any resolution.
* Inputs whose padded size gives a coarsest correlation level under 2x2 pixels raise
  :class:`~evo_toolkit.utils.errors.ShapeError` (the reference silently returns NaN).
* Float64 inputs run in float64 (the reference forces the correlation to float32); float32 and
  mixed precision behave as the reference.
* Under ``mixed_precision`` the upsampling mask is cast to the flow dtype before the softmax.
* The correlation lookup defaults to ``corr_impl="auto"``: at inference on CPU a numba kernel that
  samples each window separably from one integer patch (~4-6x faster), elsewhere ``"grid_sample"``,
  the reference formulation; ``"gather"`` is the same separable scheme in torch. They agree to float
  rounding (~1e-5 px).
* ``torch.autocast(device_type=<input device>)`` replaces the CUDA-only autocast, so mixed precision also
  runs on CPU (bfloat16).
* The refinement loop convolves the context features' share of the GRU gates once per forward, not once
  per iteration (``update_impl="prepared"``, :meth:`~evo_toolkit.flow.raft.UpdateBlock.prepare`); the
  weights and the maths are the reference's, the results differ by float summation order only (~1e-5 px
  after 12 iterations). ``update_impl="reference"`` runs the reference formulation.
* A :class:`FeatureMemo` passed to ``forward`` reuses the feature map of the previous call's newer grid
  when this call's older grid is the same tensor values (consecutive windows of a sequence), so the
  feature encoder runs once per window instead of twice.
* ``upsample="last"`` (inference) skips the mask head and the convex upsampling of the intermediate
  iterations and returns only the final estimate; the default ``"all"`` returns every iteration, as the
  reference does and as the sequence loss needs.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow.raft.corr import LOOKUP_IMPLS, CorrBlock, LookupImpl, coords_grid
from evo_toolkit.flow.raft.encoders import BasicEncoder
from evo_toolkit.flow.raft.update import UpdateBlock
from evo_toolkit.flow.raft.upsample import convex_upsample
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.utils.versions import tensor_versions

__all__ = ["ERAFT", "ERAFT_PRESETS", "FeatureMemo", "build_eraft", "pad_to_multiple"]

PAD_MULTIPLE = 32
"""E-RAFT pads inputs (top and left) to a multiple of 32 pixels."""

ERAFT_PRESETS: dict[str, dict[str, object]] = {
    # The authors' network (DSEC / MVSEC checkpoints).
    "standard": dict(
        feature_dim=256, context_dim=128, hidden_dim=128, corr_levels=4, corr_radius=4,
        encoder_dims=(64, 96, 128), motion_dims=(256, 192, 128, 64, 128), head_dim=256,
    ),
    # Same architecture at about half width and radius 3: for CPU training and demos. Not RAFT-small
    # (which has different encoders, a plain ConvGRU and bilinear upsampling); no official weights exist.
    "small": dict(
        feature_dim=128, context_dim=64, hidden_dim=64, corr_levels=4, corr_radius=3,
        encoder_dims=(32, 48, 64), motion_dims=(96, 64, 64, 32, 64), head_dim=128,
    ),
}  # fmt: skip


class FeatureMemo:
    """Remembers the feature map of the last newer grid, for consecutive windows of a sequence.

    Pass one memo to successive :meth:`ERAFT.forward` calls over a sequence (window ``k`` as
    ``voxel_new``, then as ``voxel_old`` of the next call). When a call's ``voxel_old`` equals the
    remembered grid exactly (``torch.equal``) and the model and its weights are unchanged, the
    remembered feature map is reused instead of running the feature encoder again. The results do not
    depend on what is remembered, because with a memo the encoder always runs on one grid at a time.
    Without autograd only: under ``torch.is_grad_enabled()`` nothing is remembered or reused.

    Holds one voxel grid and one feature map, (B, C, H_p, W_p) and (B, D, H_p/8, W_p/8).

    Example:
        >>> model, memo = ERAFT.small(iters=2).eval(), FeatureMemo()
        >>> grids = [torch.randn(1, 15, 128, 128) for _ in range(3)]
        >>> with torch.no_grad():
        ...     flows = [model(a, b, memo=memo)[1][-1] for a, b in zip(grids, grids[1:])]
        >>> memo.hits
        1
    """

    def __init__(self) -> None:
        self._encoder: weakref.ref[nn.Module] | None = None
        self._key: tuple | None = None
        self._grid: torch.Tensor | None = None
        self._fmap: torch.Tensor | None = None
        self.hits = 0
        """How many feature maps were reused so far."""

    def _model_key(self, encoder: nn.Module, grid: torch.Tensor) -> tuple:
        """What the remembered features depend on besides the grid.

        That is the encoder (by identity, held weakly), its weights' versions, the dtype, the device
        and the autocast state.
        """
        owner = self._encoder() if self._encoder is not None else None
        if owner is not encoder:
            self._encoder = weakref.ref(encoder)
            self._key = None  # another encoder: nothing remembered applies
        versions = tensor_versions([*encoder.parameters(), *encoder.buffers()])
        if versions is None:  # inference-tensor weights carry no versions: a key that never matches
            versions = object()
        return versions, grid.dtype, grid.device, torch.is_autocast_enabled(grid.device.type)

    def features(self, encoder: nn.Module, grid: torch.Tensor, remember: bool) -> torch.Tensor:
        """``encoder(grid)``, reused if ``grid`` is the remembered one; remember it if ``remember``.

        Args:
            encoder: the feature encoder (:attr:`ERAFT.fnet`).
            grid: (B, C, H_p, W_p) padded input grid.
            remember: keep ``grid`` and its features for the next call.

        Returns:
            (B, D, H_p/8, W_p/8) feature map.
        """
        if torch.is_grad_enabled():
            return encoder(grid)
        key = self._model_key(encoder, grid)
        if (
            self._grid is not None
            and self._key == key
            and self._grid.shape == grid.shape
            and torch.equal(self._grid, grid)
        ):
            self.hits += 1
            return self._fmap  # type: ignore[return-value]
        fmap = encoder(grid)
        if remember:
            self._key, self._grid, self._fmap = key, grid.clone(), fmap
        return fmap

    def clear(self) -> None:
        """Forget the remembered grid (e.g. at a sequence boundary; not needed for correctness)."""
        self._key = self._grid = self._fmap = None


def pad_to_multiple(x: torch.Tensor, multiple: int = PAD_MULTIPLE) -> tuple[torch.Tensor, tuple[int, int]]:
    """Zero-pad the top and left of ``x`` so that H and W become multiples of ``multiple``.

    Args:
        x: (..., H, W) tensor.
        multiple: target multiple (32 for E-RAFT).

    Returns:
        The padded tensor (..., H + pad_h, W + pad_w) and ``(pad_h, pad_w)``. Undo with
        ``y[..., pad_h:, pad_w:]``.
    """
    h, w = x.shape[-2:]
    pad_h = (multiple - h % multiple) % multiple
    pad_w = (multiple - w % multiple) % multiple
    if pad_h == 0 and pad_w == 0:
        return x, (0, 0)
    return F.pad(x, (pad_w, 0, pad_h, 0)), (pad_h, pad_w)


class ERAFT(nn.Module):
    """E-RAFT optical flow between two event voxel grids.

    The feature encoder (instance norm) runs on both grids, the context encoder (batch norm) on the
    *newer* grid; an all-pairs correlation pyramid is sampled around the current estimate and a
    separable ConvGRU refines the 1/8-resolution flow for ``iters`` steps, each step convex-upsampled
    to full resolution. Inputs are zero-padded top/left to a multiple of 32 and outputs cropped back.

    Explicit width arguments override the chosen ``preset``; leaving them ``None`` takes the preset's
    value. With ``preset="standard"`` and no overrides the state_dict is exactly the authors'
    (179 entries, 5,332,800 parameters for 15 bins) and :func:`evo_toolkit.flow.load_official_eraft`
    loads their checkpoints with ``strict=True``.

    Args:
        in_channels: voxel bins of each input grid (15 for DSEC / MVSEC-20 Hz, 5 for MVSEC-45 Hz).
        iters: default number of refinement iterations (12 in the authors' tests).
        preset: ``"standard"`` (official E-RAFT) or ``"small"`` (narrower, CPU-friendly ``eraft-small``).
        feature_dim: feature-encoder output channels (standard 256).
        context_dim: context channels fed to the GRU (standard 128).
        hidden_dim: GRU hidden channels (standard 128).
        corr_levels: correlation pyramid levels (standard 4).
        corr_radius: correlation lookup radius in pixels (standard 4).
        encoder_dims: encoder stage widths (standard (64, 96, 128)).
        motion_dims: motion-encoder widths (standard (256, 192, 128, 64, 128)).
        head_dim: flow/mask head hidden width (standard 256).
        mixed_precision: run the encoders and the update block under ``torch.autocast`` of the input's
            device type (float16 on CUDA, bfloat16 on CPU). The correlation stays in float32.
        warm_start: marks the model as used with warm starts (the sequence runner then feeds
            :func:`~evo_toolkit.flow.raft.forward_interpolate` of the previous low-res flow as
            ``flow_init``). The network is identical either way (as the authors' ``warm_start`` subtype).
        corr_impl: correlation lookup implementation (:func:`~evo_toolkit.flow.raft.corr_lookup`):
            ``"auto"`` (default: on CPU at inference a numba kernel, ~4-6x faster than ``grid_sample``
            and equal to ~2e-5; otherwise ``"grid_sample"``), ``"grid_sample"`` (the reference
            formulation) or ``"gather"``. Same weights, same results to float rounding.
        update_impl: refinement step implementation: ``"prepared"`` (default: the context's share of the
            GRU gates convolved once per forward) or ``"reference"`` (every gate convolves
            ``cat(h, context, motion)`` at every iteration, as the authors' code). Same weights, same
            results to float rounding.
        context_from: which input the context encoder reads: ``"new"`` (E-RAFT, default: the flow
            window's grid) or ``"old"`` (original RAFT: the first image; used by
            :class:`~evo_toolkit.flow.FrameRAFT`). The weights are the same either way.

    Shape:
        - voxel_old: :math:`(B, C, H, W)`, events in [t0 - dt, t0)
        - voxel_new: :math:`(B, C, H, W)`, events in [t0, t1) (context comes from this one by default)
        - flow_init: :math:`(B, 2, H_p/8, W_p/8)` in 1/8-resolution pixels, H_p, W_p the padded size
        - Output: ``flow_low`` :math:`(B, 2, H_p/8, W_p/8)` in 1/8-resolution pixels (padded grid, the
          warm-start state) and ``predictions``, a list of ``iters`` tensors :math:`(B, 2, H, W)` in
          full-resolution pixels, forward flow t0 -> t1, channel 0 = x; the last is the estimate.

    Example:
        >>> model = ERAFT.small(iters=2).eval()
        >>> v0, v1 = torch.randn(1, 15, 128, 128), torch.randn(1, 15, 128, 128)
        >>> with torch.no_grad():
        ...     low, preds = model(v0, v1)
        >>> low.shape, len(preds), preds[-1].shape
        (torch.Size([1, 2, 16, 16]), 2, torch.Size([1, 2, 128, 128]))
    """

    def __init__(
        self,
        in_channels: int = 15,
        iters: int = 12,
        preset: Literal["standard", "small"] = "standard",
        feature_dim: int | None = None,
        context_dim: int | None = None,
        hidden_dim: int | None = None,
        corr_levels: int | None = None,
        corr_radius: int | None = None,
        encoder_dims: Sequence[int] | None = None,
        motion_dims: Sequence[int] | None = None,
        head_dim: int | None = None,
        mixed_precision: bool = False,
        warm_start: bool = False,
        corr_impl: Literal["auto", "grid_sample", "gather"] = "auto",
        context_from: Literal["new", "old"] = "new",
        update_impl: Literal["prepared", "reference"] = "prepared",
    ) -> None:
        super().__init__()
        if preset not in ERAFT_PRESETS:
            raise ValueError(f"preset must be one of {sorted(ERAFT_PRESETS)}, got {preset!r}")
        if corr_impl not in LOOKUP_IMPLS:
            raise ValueError(f"corr_impl must be one of {LOOKUP_IMPLS}, got {corr_impl!r}")
        if context_from not in ("new", "old"):
            raise ValueError(f"context_from must be 'new' or 'old', got {context_from!r}")
        if update_impl not in ("prepared", "reference"):
            raise ValueError(f"update_impl must be 'prepared' or 'reference', got {update_impl!r}")
        cfg = dict(ERAFT_PRESETS[preset])
        overrides = {
            "feature_dim": feature_dim,
            "context_dim": context_dim,
            "hidden_dim": hidden_dim,
            "corr_levels": corr_levels,
            "corr_radius": corr_radius,
            "encoder_dims": encoder_dims,
            "motion_dims": motion_dims,
            "head_dim": head_dim,
        }
        cfg.update({k: v for k, v in overrides.items() if v is not None})
        for name in ("feature_dim", "context_dim", "hidden_dim", "corr_levels", "head_dim"):
            if int(cfg[name]) <= 0:  # type: ignore[call-overload]
                raise ValueError(f"{name} must be positive, got {cfg[name]}")
        if int(cfg["corr_radius"]) < 0:  # type: ignore[call-overload]
            raise ValueError(f"corr_radius must be >= 0, got {cfg['corr_radius']}")
        if in_channels <= 0:
            raise ValueError(f"in_channels must be positive, got {in_channels}")
        if iters < 1:
            raise ValueError(f"iters must be >= 1, got {iters}")
        self.in_channels = int(in_channels)
        self.iters = int(iters)
        self.preset = preset
        self.mixed_precision = bool(mixed_precision)
        self.warm_start = bool(warm_start)
        self.corr_impl: LookupImpl = corr_impl
        self.context_from = context_from
        self.update_impl = update_impl
        self.feature_dim = int(cfg["feature_dim"])  # type: ignore[call-overload]
        self.hidden_dim = int(cfg["hidden_dim"])  # type: ignore[call-overload]
        self.context_dim = int(cfg["context_dim"])  # type: ignore[call-overload]
        self.corr_levels = int(cfg["corr_levels"])  # type: ignore[call-overload]
        self.corr_radius = int(cfg["corr_radius"])  # type: ignore[call-overload]
        enc_dims = tuple(int(d) for d in cfg["encoder_dims"])  # type: ignore[attr-defined]
        mot_dims = tuple(int(d) for d in cfg["motion_dims"])  # type: ignore[attr-defined]
        if len(mot_dims) != 5:
            raise ValueError(f"motion_dims must have 5 widths, got {mot_dims}")

        self.fnet = BasicEncoder(self.in_channels, self.feature_dim, norm_fn="instance", dims=enc_dims)
        self.cnet = BasicEncoder(
            self.in_channels, self.hidden_dim + self.context_dim, norm_fn="batch", dims=enc_dims
        )
        corr_channels = self.corr_levels * (2 * self.corr_radius + 1) ** 2
        self.update_block = UpdateBlock(
            corr_channels=corr_channels,
            hidden_dim=self.hidden_dim,
            context_dim=self.context_dim,
            motion_dims=mot_dims,
            head_dim=int(cfg["head_dim"]),  # type: ignore[call-overload]
            upsample_factor=8,
        )

    @classmethod
    def small(cls, **kwargs: object) -> ERAFT:
        """Build the ``eraft-small`` preset (keyword arguments override, e.g. ``in_channels``, ``iters``)."""
        kwargs.setdefault("preset", "small")
        return cls(**kwargs)  # type: ignore[arg-type]

    @property
    def min_input_size(self) -> int:
        """Smallest padded H and W (pixels) for which the coarsest correlation level is at least 2x2."""
        return 8 * 2**self.corr_levels

    def freeze_bn(self) -> None:
        """Put every BatchNorm layer (context encoder) in eval mode."""
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()

    def _check_inputs(self, voxel_old: torch.Tensor, voxel_new: torch.Tensor) -> None:
        check_shape(voxel_old, "B C H W", "voxel_old")
        check_shape(voxel_new, "B C H W", "voxel_new")
        if voxel_old.shape != voxel_new.shape:
            raise ShapeError(
                f"voxel_old {tuple(voxel_old.shape)} and voxel_new {tuple(voxel_new.shape)} "
                "must have the same shape"
            )
        if voxel_old.shape[1] != self.in_channels:
            raise ShapeError(
                f"voxel_old: expected {self.in_channels} channels (voxel bins), got {voxel_old.shape[1]}"
            )
        if not voxel_old.is_floating_point() or voxel_new.dtype != voxel_old.dtype:
            raise TypeError(
                "voxel grids must be floating point of one dtype, "
                f"got {voxel_old.dtype} and {voxel_new.dtype}"
            )

    def forward(
        self,
        voxel_old: torch.Tensor,
        voxel_new: torch.Tensor,
        iters: int | None = None,
        flow_init: torch.Tensor | None = None,
        upsample: Literal["all", "last"] = "all",
        memo: FeatureMemo | None = None,
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Estimate forward flow from the boundary of the two windows to the end of the newer one.

        Args:
            voxel_old: (B, C, H, W) voxel grid of the window before t0.
            voxel_new: (B, C, H, W) voxel grid of the flow window [t0, t1).
            iters: refinement iterations (default: ``self.iters``).
            flow_init: optional (B, 2, H_p/8, W_p/8) initial low-resolution flow (warm start).
            upsample: ``"all"`` (default) upsamples every iteration, as the reference and the sequence loss
                need. ``"last"`` upsamples only the final estimate, and then ``predictions`` has one entry.
                That is for inference: the mask head then runs once instead of ``iters`` times. The final
                flow is the same either way.
            memo: a :class:`FeatureMemo` shared by consecutive calls of a sequence. It reuses the
                previous call's feature map of ``voxel_new`` when it equals this call's ``voxel_old``.
                It has no effect with autograd enabled.

        Returns:
            ``(flow_low, predictions)``, see the class ``Shape`` section.

        Raises:
            ShapeError: on mismatched shapes, wrong channel count, a ``flow_init`` of the wrong size or
                a padded input smaller than :attr:`min_input_size`.
        """
        self._check_inputs(voxel_old, voxel_new)
        iters = self.iters if iters is None else int(iters)
        if iters < 1:
            raise ValueError(f"iters must be >= 1, got {iters}")
        if upsample not in ("all", "last"):
            raise ValueError(f"upsample must be 'all' or 'last', got {upsample!r}")
        x1, (pad_h, pad_w) = pad_to_multiple(voxel_old.contiguous())
        x2, _ = pad_to_multiple(voxel_new.contiguous())
        b, _, hp, wp = x1.shape
        if min(hp, wp) < self.min_input_size:
            raise ShapeError(
                f"input {tuple(voxel_old.shape[-2:])} pads to {hp}x{wp}, below the minimum "
                f"{self.min_input_size}x{self.min_input_size} for {self.corr_levels} correlation levels "
                "(the coarsest level would be under 2x2 pixels and bilinear sampling would give NaN)"
            )
        h8, w8 = hp // 8, wp // 8
        if flow_init is not None:
            check_shape(flow_init, "B 2 H W", "flow_init")
            if tuple(flow_init.shape) != (b, 2, h8, w8):
                raise ShapeError(
                    f"flow_init: expected shape {(b, 2, h8, w8)} (1/8 of the padded input), "
                    f"got {tuple(flow_init.shape)}"
                )
        work_dtype = torch.promote_types(voxel_old.dtype, torch.float32)
        device_type = x1.device.type
        amp = self.mixed_precision

        with torch.autocast(device_type=device_type, enabled=amp):
            if memo is None and device_type != "cpu":
                fmap1, fmap2 = self.fnet(torch.cat([x1, x2], dim=0)).split([b, b], dim=0)
            elif memo is None:
                # on CPU one grid at a time (instance norm: the same maths): the batched call's activations
                # are twice as large, and fresh allocations of that size cost more page faults than the
                # larger batch saves (measured ~1.2x faster at 480x640)
                fmap1, fmap2 = self.fnet(x1), self.fnet(x2)
            else:
                fmap1 = memo.features(self.fnet, x1, remember=False)
                fmap2 = memo.features(self.fnet, x2, remember=True)
        fmap1, fmap2 = fmap1.to(work_dtype), fmap2.to(work_dtype)
        corr_fn = CorrBlock(fmap1, fmap2, self.corr_levels, self.corr_radius, impl=self.corr_impl)

        with torch.autocast(device_type=device_type, enabled=amp):
            context = self.cnet(x2 if self.context_from == "new" else x1)
            net, inp = torch.split(context, [self.hidden_dim, self.context_dim], dim=1)
            net = torch.tanh(net)
            inp = torch.relu(inp)
            prepared = self.update_block.prepare(inp) if self.update_impl == "prepared" else None

        coords0 = coords_grid(b, h8, w8, device=x1.device, dtype=work_dtype)
        coords1 = coords0 if flow_init is None else coords0 + flow_init.to(work_dtype)

        predictions: list[torch.Tensor] = []
        for i in range(iters):
            coords1 = coords1.detach()
            corr = corr_fn(coords1)
            flow = coords1 - coords0
            with_mask = upsample == "all" or i == iters - 1
            with torch.autocast(device_type=device_type, enabled=amp):
                if prepared is None:
                    net, up_mask, delta_flow = self.update_block(net, inp, corr, flow)
                    up_mask = up_mask if with_mask else None
                else:
                    net, up_mask, delta_flow = self.update_block.step(net, prepared, corr, flow, with_mask)
            coords1 = coords1 + delta_flow.to(work_dtype)
            if up_mask is not None:
                flow_up = convex_upsample(coords1 - coords0, up_mask, factor=8)
                predictions.append(flow_up[..., pad_h:, pad_w:])
        return coords1 - coords0, predictions

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return (
            f"in_channels={self.in_channels}, iters={self.iters}, preset={self.preset!r}, "
            f"corr_levels={self.corr_levels}, corr_radius={self.corr_radius}, "
            f"mixed_precision={self.mixed_precision}, corr_impl={self.corr_impl!r}, "
            f"update_impl={self.update_impl!r}, context_from={self.context_from!r}"
        )


def build_eraft(name: Literal["eraft", "eraft-small"] = "eraft", **kwargs: object) -> ERAFT:
    """Build an E-RAFT by preset name (``"eraft"`` = official network, ``"eraft-small"``).

    Args:
        name: preset name (``docs/models.md`` §1).
        **kwargs: further :class:`ERAFT` constructor arguments.

    Returns:
        A freshly initialised :class:`ERAFT`.
    """
    presets = {"eraft": "standard", "eraft-small": "small"}
    if name not in presets:
        raise ValueError(f"unknown E-RAFT preset {name!r}; expected one of {sorted(presets)}")
    kwargs.setdefault("preset", presets[name])
    return ERAFT(**kwargs)  # type: ignore[arg-type]
