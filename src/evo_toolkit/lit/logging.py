"""Logger-agnostic image logging (wandb, TensorBoard, CSV / any logger with a ``log_dir``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

__all__ = ["log_images"]


def _to_hwc_uint8(img: torch.Tensor) -> np.ndarray:
    a = img.detach().cpu()
    if a.dtype != torch.uint8:
        a = a.float().clamp(0, 1).mul(255).round().to(torch.uint8)
    if a.ndim == 3 and a.shape[0] in (1, 3):
        a = a.permute(1, 2, 0)
    return a.numpy()


def log_images(logger, key: str, images: Sequence[torch.Tensor], step: int) -> list[Path]:
    """Log RGB images with whatever logger the Trainer has.

    Args:
        logger: a Lightning logger (``WandbLogger``: ``log_image``; ``TensorBoardLogger``:
            ``add_image``; any other logger with a ``log_dir`` or ``save_dir``: PNG files under
            ``<log_dir>/images/``). ``None`` logs nothing.
        key: name, e.g. ``"val/flow_gt_vs_pred"`` (``/`` becomes a sub-folder for files).
        images: ``(3, H, W)`` uint8 or float [0, 1] tensors.
        step: global step (part of the file names).

    Returns:
        The PNG files written (empty for wandb / TensorBoard).
    """
    if logger is None or not images:
        return []
    arrays = [_to_hwc_uint8(im) for im in images]
    name = type(logger).__name__
    if name == "WandbLogger":
        logger.log_image(key=key, images=arrays, step=step)
        return []
    if name == "TensorBoardLogger":
        for i, a in enumerate(arrays):
            logger.experiment.add_image(f"{key}/{i}", a, global_step=step, dataformats="HWC")
        return []
    base = getattr(logger, "log_dir", None) or getattr(logger, "save_dir", None)
    if base is None:
        return []
    import cv2

    out_dir = Path(base) / "images" / key
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for i, a in enumerate(arrays):
        path = out_dir / f"step{step:07d}_{i}.png"
        tmp = path.with_name(f".{path.name}.tmp.png")
        cv2.imwrite(str(tmp), np.ascontiguousarray(a[..., ::-1]))
        os.replace(tmp, path)
        written.append(path)
    return written
