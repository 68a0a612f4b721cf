"""16-bit, 3-channel PNG files (DSEC flow, TartanAir-v2 flow), read and written with all 16 bits.

OpenCV is used with ``IMREAD_UNCHANGED``, which keeps 16 bits but hands channels over in **BGR**
order. Our API speaks **RGB** by default (``channel_order="rgb"``): the array's channel 0 is the
file's red channel, as imageio/FreeImage (which the DSEC tools use) return it. ``channel_order="bgr"``
passes OpenCV's order through untouched, which is what TartanAir-v2's own tools read and write.
Pillow cannot read 16-bit RGB PNGs, so it is not used. Writes are atomic (temporary file + rename).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np

from evo_toolkit.formats._io import PathLike, as_numpy, imread_unchanged, imwrite_png_atomic
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["read_png16", "write_png16"]

ChannelOrder = Literal["rgb", "bgr"]


def read_png16(path: PathLike, channel_order: ChannelOrder = "rgb") -> np.ndarray:
    """Read a 16-bit 3-channel PNG.

    Args:
        path: the ``.png`` file.
        channel_order: ``"rgb"`` (channel 0 = the file's red channel) or ``"bgr"`` (OpenCV's order).

    Returns:
        ``(H, W, 3)`` uint16 array in the requested channel order.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        DataFormatError: if the file is not a readable PNG, not 16-bit or not 3-channel.

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "a.png")
        >>> a = np.zeros((2, 3, 3), np.uint16); a[..., 0] = 65535  # red
        >>> _ = write_png16(p, a)
        >>> read_png16(p)[0, 0].tolist(), read_png16(p, "bgr")[0, 0].tolist()
        ([65535, 0, 0], [0, 0, 65535])
    """
    if channel_order not in ("rgb", "bgr"):
        raise ValueError(f"channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
    img = imread_unchanged(path)
    if img.dtype != np.uint16:
        raise DataFormatError(f"{path}: PNG has dtype {img.dtype}, expected 16-bit (uint16)")
    if img.ndim != 3 or img.shape[2] != 3:
        raise DataFormatError(f"{path}: PNG has shape {img.shape}, expected (H, W, 3) (3 channels)")
    return np.ascontiguousarray(img[..., ::-1]) if channel_order == "rgb" else img


def write_png16(path: PathLike, image: Any, channel_order: ChannelOrder = "rgb") -> Path:
    """Write a ``(H, W, 3)`` uint16 array as a 16-bit PNG, atomically.

    Args:
        path: destination ``.png``; parent folders are created.
        image: ``(H, W, 3)`` uint16 array (numpy or torch) in ``channel_order``.
        channel_order: ``"rgb"`` or ``"bgr"`` (see the module docstring).

    Returns:
        The path written.

    Raises:
        DataFormatError: if ``image`` is not ``(H, W, 3)`` uint16.
    """
    if channel_order not in ("rgb", "bgr"):
        raise ValueError(f"channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
    a = as_numpy(image, "image")
    if a.dtype != np.uint16:
        raise DataFormatError(f"{path}: image has dtype {a.dtype}, expected uint16")
    if a.ndim != 3 or a.shape[2] != 3:
        raise DataFormatError(f"{path}: image has shape {a.shape}, expected (H, W, 3)")
    return imwrite_png_atomic(path, a[..., ::-1] if channel_order == "rgb" else a)
