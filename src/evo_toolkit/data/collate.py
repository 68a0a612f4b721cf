"""Batching of sample dicts (the ``collate_fn`` of every DataLoader in the toolkit).

Rules, per key (every sample must have the same keys: a dataset leaves out what it cannot provide
for *all* its samples, never for some):

* tensors and numpy arrays: stacked into ``(B, ...)`` (all shapes must agree; numpy becomes torch);
* Python ``int``/``bool``/``float`` (``dt_us``, ``timestamp_us``, ``index``, ...): a ``(B,)`` tensor of
  int64 / bool / float64 (int64 keeps absolute µs timestamps exact);
* ``str`` (``sequence``) and anything else (for example :class:`~evo_toolkit.events.Events` windows):
  a list of length ``B``;
* ``None`` is rejected: a missing value must be a missing key.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from evo_toolkit.utils.errors import ShapeError

__all__ = ["collate_samples"]


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_number(v: Any) -> bool:
    return isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating))


def _stack(key: str, values: list[Any]) -> Any:
    first = values[0]
    if isinstance(first, (torch.Tensor, np.ndarray)):
        tensors = []
        for i, v in enumerate(values):
            if not isinstance(v, (torch.Tensor, np.ndarray)):
                raise TypeError(
                    f"collate_samples: sample {i}[{key!r}] is {type(v).__name__}, but sample 0 has a tensor"
                )
            tensors.append(torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v)
        if len({tuple(t.shape) for t in tensors}) > 1:
            raise ShapeError(
                f"collate_samples: key {key!r} has different shapes across samples: "
                f"{[tuple(t.shape) for t in tensors]} (crop to one size first)"
            )
        dtypes = sorted({str(t.dtype) for t in tensors})
        if len(dtypes) > 1:
            raise TypeError(f"collate_samples: key {key!r} has different dtypes across samples: {dtypes}")
        return torch.stack(tensors, dim=0)
    if _is_number(first):
        if all(isinstance(v, (bool, np.bool_)) for v in values):
            return torch.tensor([bool(v) for v in values], dtype=torch.bool)
        if all(_is_int(v) for v in values):
            return torch.tensor([int(v) for v in values], dtype=torch.int64)
        if all(_is_number(v) and not isinstance(v, (bool, np.bool_)) for v in values):
            return torch.tensor([float(v) for v in values], dtype=torch.float64)
        kinds = sorted({type(v).__name__ for v in values})
        raise TypeError(f"collate_samples: key {key!r} mixes types {kinds}")
    return list(values)


def collate_samples(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Batch sample dicts (see the module docstring for the per-type rules).

    Args:
        samples: ``B >= 1`` sample dicts with identical keys.

    Returns:
        A dict with the same keys: ``(B, ...)`` tensors, ``(B,)`` tensors for numbers, lists otherwise.

    Raises:
        ValueError: an empty batch, or samples whose keys differ (the message names the keys).
        ShapeError: a tensor key whose shapes differ across samples.
        TypeError: ``None`` values, non-dict samples, or a key mixing tensors and other types.

    Example:
        >>> b = collate_samples([{"flow": torch.zeros(2, 3, 4), "dt_us": 100, "sequence": "a"},
        ...                      {"flow": torch.ones(2, 3, 4), "dt_us": 100, "sequence": "b"}])
        >>> b["flow"].shape, b["dt_us"].tolist(), b["sequence"]
        (torch.Size([2, 2, 3, 4]), [100, 100], ['a', 'b'])
    """
    if len(samples) == 0:
        raise ValueError("collate_samples: empty batch")
    for i, s in enumerate(samples):
        if not isinstance(s, dict):
            raise TypeError(f"collate_samples: sample {i} is {type(s).__name__}, expected a dict")
    keys = list(samples[0].keys())
    ref = set(keys)
    for i, s in enumerate(samples[1:], start=1):
        if set(s.keys()) != ref:
            missing = sorted(ref - set(s.keys()))
            extra = sorted(set(s.keys()) - ref)
            raise ValueError(
                f"collate_samples: sample {i} has different keys than sample 0 (missing {missing}, "
                f"extra {extra}); a dataset must provide a key for all samples or for none"
            )
    out: dict[str, Any] = {}
    for k in keys:
        values = [s[k] for s in samples]
        nones = [i for i, v in enumerate(values) if v is None]
        if nones:
            raise TypeError(
                f"collate_samples: key {k!r} is None in sample(s) {nones} (leave the key out instead)"
            )
        out[k] = _stack(k, values)
    return out
