"""Shared check for packages that re-export their modules' ``__all__`` lists."""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType


def assert_reexports_modules(package: ModuleType, modules: Sequence[ModuleType]) -> None:
    """``package`` offers every name of every module's ``__all__`` (the same objects), and only those."""
    for module in modules:
        for name in module.__all__:
            assert getattr(package, name) is getattr(module, name), f"{module.__name__}.{name}"
    assert sorted(package.__all__) == sorted({n for m in modules for n in m.__all__})
    assert len(set(package.__all__)) == len(package.__all__)
