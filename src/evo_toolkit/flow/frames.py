"""FrameRAFT: RAFT on grayscale (or RGB) frames, the frame-based baseline of the thesis' comparison.

Teed & Deng, "RAFT: Recurrent All-Pairs Field Transforms for Optical Flow", ECCV 2020. E-RAFT is RAFT
with voxel grids as inputs, so :class:`FrameRAFT` *is* our :class:`~evo_toolkit.flow.ERAFT` (same
encoders, correlation pyramid, update block and convex upsampling; same state_dict names) with RAFT's
two input conventions restored:

* **Input normalisation**: RAFT maps 8-bit images to ``2 * (I / 255) - 1``; our frames are ``[0, 1]``
  floats (the datasets' ``image_t0`` / ``image_t1``), so the network sees ``2 * I - 1``.
* **Context from the first image** (RAFT: ``cnet(image1)``; E-RAFT uses the newer grid):
  ``context_from="old"``.

With ``in_channels=3`` and ``preset="standard"`` the state_dict has exactly the keys and shapes of
RAFT's full model, so the authors' checkpoints (``raft-things.pth``, ``raft-sintel.pth``, ...; saved
from ``DataParallel``, hence a ``module.`` prefix, stripped here) load with ``strict=True`` through
:func:`load_official_raft`. Grayscale ``(B, 1, H, W)`` input to a 3-channel model is repeated over the
channels, as RAFT's data loader does for grayscale images. RAFT-small (``--small``) is a different
architecture and is not provided; our ``preset="small"`` is E-RAFT's narrower variant (no official
weights).

Differences from the authors' code:

* Padding happens inside the model: top and left, by edge replication, to a multiple of 32 (RAFT's
  ``InputPadder`` replicates edges too, but centred and to a multiple of 8; top/left is kept so that
  ``flow_low`` lives on the same padded grid as E-RAFT's warm-start state). Inputs whose size is a
  multiple of 32 are not padded, and there the outputs are RAFT's.
* Everything else is inherited from :class:`~evo_toolkit.flow.ERAFT` (see its notes: stateless
  padding, a clear error for inputs too small for the correlation pyramid, float64 support, autocast on
  any device).
"""

from __future__ import annotations

import os
from typing import Any, Literal

import torch
import torch.nn.functional as F

from evo_toolkit.flow.eraft import ERAFT, PAD_MULTIPLE
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = ["FrameRAFT", "load_official_raft"]


class FrameRAFT(ERAFT):
    """RAFT optical flow between two frames, built on our E-RAFT implementation.

    Args:
        in_channels: 1 (grayscale frames, the thesis' baseline on the simulated/MVSEC frames) or 3
            (RGB; RAFT's official weights).
        context_from: ``"old"`` (RAFT: context from ``image_t0``, default) or ``"new"`` (E-RAFT's choice,
            for ablations).
        **kwargs: the other :class:`~evo_toolkit.flow.ERAFT` arguments, same names and defaults
            (``iters`` (RAFT: 12 at test time), ``preset``, the widths, ``mixed_precision``,
            ``warm_start``, ``corr_impl``, ``update_impl``).

    Shape:
        - image_t0: :math:`(B, C, H, W)` float in ``[0, 1]``, the frame at ``t0``; ``C`` =
          ``in_channels``, or 1 for a 3-channel model (repeated)
        - image_t1: :math:`(B, C, H, W)`, the frame at ``t1``
        - flow_init: :math:`(B, 2, H_p/8, W_p/8)` in 1/8-resolution pixels (``H_p``, ``W_p`` padded)
        - Output: ``(flow_low, predictions)``: ``flow_low`` :math:`(B, 2, H_p/8, W_p/8)` (1/8-resolution
          pixels, padded grid) and a list of ``iters`` flows :math:`(B, 2, H, W)` in pixels, forward
          ``t0 -> t1``, channel 0 = x; the last is the estimate.

    Example:
        >>> net = FrameRAFT(preset="small", corr_levels=2, iters=2).eval()
        >>> frames = torch.rand(2, 1, 1, 32, 48)  # two grayscale frames, 32 x 48 (padded to 32 x 64)
        >>> with torch.no_grad():
        ...     low, preds = net(*frames)
        >>> [tuple(low.shape), len(preds), tuple(preds[-1].shape)]
        [(1, 2, 4, 8), 2, (1, 2, 32, 48)]
    """

    def __init__(
        self, in_channels: Literal[1, 3] = 1, context_from: Literal["new", "old"] = "old", **kwargs: Any
    ) -> None:
        if in_channels not in (1, 3):
            raise ValueError(f"FrameRAFT: in_channels must be 1 (grayscale) or 3 (RGB), got {in_channels!r}")
        super().__init__(in_channels=in_channels, context_from=context_from, **kwargs)

    def _prepare(self, image: torch.Tensor, name: str) -> torch.Tensor:
        check_shape(image, "B C H W", name)
        if not image.is_floating_point():
            raise TypeError(f"{name}: expected a floating-point image in [0, 1], got {image.dtype}")
        c = image.shape[1]
        if c != self.in_channels:
            if c == 1 and self.in_channels == 3:
                image = image.expand(-1, 3, -1, -1)
            else:
                raise ShapeError(
                    f"{name}: expected {self.in_channels} channel(s)"
                    f"{' (or 1, repeated)' if self.in_channels == 3 else ''}, got {c}"
                )
        return 2.0 * image - 1.0

    def forward(  # type: ignore[override]
        self, image_t0: torch.Tensor, image_t1: torch.Tensor, **options: Any
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Estimate the forward flow from ``image_t0`` to ``image_t1``.

        Args:
            image_t0: (B, C, H, W) frame at t0, values in [0, 1].
            image_t1: (B, C, H, W) frame at t1, values in [0, 1].
            **options: :meth:`ERAFT.forward`'s ``iters``, ``flow_init`` (the warm start, on the padded
                1/8 grid), ``upsample`` and ``memo`` (a :class:`~evo_toolkit.flow.eraft.FeatureMemo`
                for consecutive frames of a sequence).

        Returns:
            ``(flow_low, predictions)``, see the class ``Shape`` section.

        Raises:
            ShapeError: mismatched shapes, a wrong channel count, a bad ``flow_init`` or an input
                too small for the correlation pyramid.
            TypeError: non-floating-point images.
        """
        x0 = self._prepare(image_t0, "image_t0")
        x1 = self._prepare(image_t1, "image_t1")
        if x0.shape != x1.shape:
            raise ShapeError(
                f"image_t0 {tuple(image_t0.shape)} and image_t1 {tuple(image_t1.shape)} must have one shape"
            )
        h, w = x0.shape[-2:]
        pad_h, pad_w = (-h) % PAD_MULTIPLE, (-w) % PAD_MULTIPLE
        if pad_h or pad_w:
            x0 = F.pad(x0, (pad_w, 0, pad_h, 0), mode="replicate")
            x1 = F.pad(x1, (pad_w, 0, pad_h, 0), mode="replicate")
        flow_low, preds = super().forward(x0, x1, **options)
        if pad_h or pad_w:
            preds = [p[..., pad_h:, pad_w:] for p in preds]
        return flow_low, preds


def load_official_raft(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> FrameRAFT:
    """Build RAFT's full network as a 3-channel :class:`FrameRAFT` and load an authors' file strictly.

    See :func:`evo_toolkit.odometry.checkpoints.load_official_raft` (where every checkpoint is read).
    """
    from evo_toolkit.odometry import checkpoints

    return checkpoints.load_official_raft(path, map_location, **kwargs)
