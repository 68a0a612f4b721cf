"""Version counters of tensors, for caches that must notice in-place changes of weights.

Inference tensors (created under ``torch.inference_mode``, e.g. a model built or loaded there) have no
version counter, and an in-place change made to one inside inference mode leaves no trace. Caches keyed
on versions therefore treat such tensors as unversioned: :func:`tensor_versions` returns ``None`` and the
caller recomputes instead of reusing.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

__all__ = ["tensor_versions"]


def tensor_versions(tensors: Iterable[torch.Tensor | None]) -> tuple[int | None, ...] | None:
    """``t._version`` of each tensor (``None`` entries stay ``None``); ``None`` if one is an inference tensor.

    Args:
        tensors: the tensors a cached value depends on (parameters, buffers, statistics).

    Returns:
        A tuple to compare with a cached one, or ``None`` when the versions cannot be tracked (then
        nothing keyed on them may be reused).
    """
    out: list[int | None] = []
    for t in tensors:
        if t is None:
            out.append(None)
        elif t.is_inference():
            return None
        else:
            out.append(int(t._version))
    return tuple(out)
