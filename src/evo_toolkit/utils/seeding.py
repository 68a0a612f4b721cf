"""Seeded random generators (CPU generators, so results do not depend on the device)."""

from __future__ import annotations

import torch


def make_generator(seed: int | None) -> torch.Generator:
    """Return a CPU ``torch.Generator`` seeded with ``seed`` (or from entropy when ``None``).

    Random numbers are drawn on the CPU and moved to the target device afterwards, so a seed gives
    the same numbers on CPU and CUDA (kornia's TESTING.md advice).
    """
    gen = torch.Generator(device="cpu")
    if seed is None:
        gen.seed()
    else:
        gen.manual_seed(int(seed))
    return gen
