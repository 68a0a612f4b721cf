"""Named runtime shape checks, in the spirit of kornia's ``KORNIA_CHECK_SHAPE``.

``check_shape(x, "B C H W")`` checks the number of dimensions and any literal sizes in the pattern
(``"B 2 H W"``); ``*`` matches any number of leading or trailing dimensions. Checks can be switched
off with the environment variable ``EVO_TOOLKIT_DISABLE_CHECKS=1`` (for example inside compiled
training loops); they never run ``bool(tensor)`` on data.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import torch

from evo_toolkit.utils.errors import ShapeError


def checks_enabled() -> bool:
    """Return ``False`` when ``EVO_TOOLKIT_DISABLE_CHECKS`` is set to a true value."""
    return os.environ.get("EVO_TOOLKIT_DISABLE_CHECKS", "0").lower() not in ("1", "true", "yes")


def check_shape(x: torch.Tensor | object, pattern: str | Sequence[str], name: str = "input") -> None:
    """Check that ``x`` has the symbolic shape ``pattern``.

    Args:
        x: a tensor or array with a ``shape`` attribute.
        pattern: space-separated dimension names, e.g. ``"B C H W"`` or ``"B 2 H W"`` or ``"* 4 4"``.
            Names match any size, integers must match exactly, ``*`` (only first or last) matches zero
            or more dimensions.
        name: the argument name used in the error message.

    Raises:
        ShapeError: if the shape does not match.

    Example:
        >>> check_shape(torch.zeros(2, 3, 4, 5), "B C H W")
        >>> check_shape(torch.zeros(2, 4, 4), "* 4 4")
    """
    if not checks_enabled():
        return
    dims = pattern.split() if isinstance(pattern, str) else list(pattern)
    shape = tuple(getattr(x, "shape", ()))
    if not hasattr(x, "shape"):
        raise ShapeError(
            f"{name}: expected an array/tensor of shape ({' '.join(dims)}), got {type(x).__name__}"
        )
    lead = dims[0] == "*"
    trail = dims[-1] == "*" and len(dims) > 1
    fixed = dims[1 if lead else 0 : len(dims) - (1 if trail else 0)]
    if (lead or trail) and len(shape) < len(fixed) or not (lead or trail) and len(shape) != len(fixed):
        raise ShapeError(f"{name}: expected shape ({' '.join(dims)}), got {tuple(shape)}")
    offset = len(shape) - len(fixed) if lead else 0
    for i, d in enumerate(fixed):
        if d.isdigit() and shape[offset + i] != int(d):
            raise ShapeError(
                f"{name}: expected shape ({' '.join(dims)}), got {tuple(shape)} "
                f"(dim {offset + i} must be {d})"
            )

