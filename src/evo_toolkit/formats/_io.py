"""Private helpers shared by the codecs: array coercion, file checks, OpenCV image I/O.

Atomic writes come from :mod:`evo_toolkit.utils.io` (``write_text_atomic`` is re-exported here for
older imports).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import write_bytes_atomic, write_text_atomic

__all__ = [
    "PathLike",
    "as_numpy",
    "check_array",
    "imread_unchanged",
    "imwrite_png_atomic",
    "require_file",
    "write_text_atomic",
]

PathLike = str | os.PathLike


def as_numpy(a: Any, name: str) -> np.ndarray:
    """Return ``a`` (numpy array, torch tensor or nested sequence) as a numpy array.

    Tensors are detached and copied to the host first (CUDA tensors included), so the result is never a
    view of a tensor that requires grad.
    """
    if isinstance(a, torch.Tensor):
        return a.detach().cpu().numpy()
    try:
        return np.asarray(a)
    except (TypeError, ValueError) as e:  # pragma: no cover - exotic inputs
        raise TypeError(f"{name}: cannot convert {type(a).__name__} to an array ({e})") from e


def require_file(path: PathLike) -> Path:
    """``Path(path)``; raises ``FileNotFoundError`` naming the file if it does not exist."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"file not found: {p}")
    return p


def imread_unchanged(path: PathLike) -> np.ndarray:
    """``cv2.imread(path, IMREAD_UNCHANGED)`` with typed errors (channels in OpenCV's BGR(A) order)."""
    p = require_file(path)
    buf = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise DataFormatError(f"{p}: not a readable image file (empty, truncated or unknown format)")
    return img


def imwrite_png_atomic(path: PathLike, img: np.ndarray) -> Path:
    """Encode ``img`` (OpenCV channel order) as PNG and write it to ``path`` atomically."""
    ok, enc = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:  # pragma: no cover - cv2 fails only on unsupported dtypes, checked by callers
        raise DataFormatError(
            f"{path}: OpenCV could not encode a {img.dtype} array of shape {img.shape} as PNG"
        )
    return write_bytes_atomic(path, enc.tobytes())


def check_array(a: np.ndarray, *, ndim: int, where: str, last: int | None = None) -> None:
    """Raise ``DataFormatError`` unless ``a`` has ``ndim`` dims (and ``a.shape[-1] == last`` if given)."""
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        want = f"{ndim} dims" + (f" with {last} channels" if last is not None else "")
        raise DataFormatError(f"{where}: array of shape {a.shape}, expected {want}")
