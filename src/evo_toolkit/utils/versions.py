"""Version counters of tensors, for caches that must notice in-place changes of weights.

Inference tensors (created under ``torch.inference_mode``, e.g. a model built or loaded there) have no
version counter, and an in-place change made to one inside inference mode leaves no trace. Caches keyed
on versions therefore treat such tensors as unversioned: :func:`tensor_versions` returns ``None`` and the
caller recomputes instead of reusing.

:func:`cached_for` is the one cache built on them: values derived from a module's tensors (transformed,
folded or packed filters), kept beside the module rather than in it, so that they are neither saved
with the module nor copied by ``copy.deepcopy`` (some, oneDNN's packed filters, cannot be).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Hashable, Iterable
from typing import TypeVar

import torch
from torch import nn

__all__ = ["cached_for", "tensor_versions"]

_T = TypeVar("_T")
_KEPT: weakref.WeakKeyDictionary[nn.Module, dict[str, tuple[Hashable, object]]] = weakref.WeakKeyDictionary()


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


def cached_for(
    module: nn.Module,
    name: str,
    tensors: list[torch.Tensor | None],
    extra_key: Hashable,
    make: Callable[[], _T],
) -> _T:
    """``make()``, kept for ``module`` under ``name`` while ``tensors`` and ``extra_key`` are unchanged.

    ``tensors`` are compared by storage and version counter (an in-place change or a new tensor makes
    ``make`` run again); one value is kept per ``(module, name)``, and it goes with the module. If one
    of ``tensors`` is an inference tensor nothing is kept and ``make`` runs at every call. ``make``
    runs without autograd, outside inference mode when its value is kept (so that it can be used
    outside inference mode later).
    """
    versions = tensor_versions(tensors)
    if versions is None:
        with torch.no_grad():
            return make()
    key = (tuple(t.data_ptr() if t is not None else None for t in tensors), versions, extra_key)
    store = _KEPT.setdefault(module, {})
    entry = store.get(name)
    if entry is None or entry[0] != key:
        with torch.inference_mode(False), torch.no_grad():
            entry = (key, make())
        store[name] = entry
    return entry[1]  # type: ignore[return-value]
