"""Per-reader case counter of the fuzz suite, printed in pytest's terminal summary.

Usage inside a fuzz test (every hypothesis example calls it once)::

    from .counter import count_case

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(data=st.binary())
    def test_reader_never_leaks(tmp_path_factory, data):
        count_case("events h5")
        ...

or decorate the test body (the decorator goes *below* ``@given``)::

    @given(...)
    @counted("events h5")
    def test_x(...): ...

The counts are kept per process. Under pytest-xdist each worker hands its counts to the controller
(``workeroutput``), which merges them, so the summary of ``pytest -n 2`` shows the totals. The hooks
below are imported by ``tests/conftest.py`` (the controller never loads ``tests/fuzz/conftest.py``).
"""

from __future__ import annotations

import functools
from collections import Counter
from collections.abc import Callable
from typing import Any, TypeVar

import pytest

__all__ = ["CASES", "count_case", "counted"]

#: Cases tried so far in this process, by reader name.
CASES: Counter[str] = Counter()

_KEY = "fuzz_cases"
F = TypeVar("F", bound=Callable[..., Any])


def count_case(reader: str, n: int = 1) -> None:
    """Count ``n`` fuzz cases fed to ``reader`` (a short human name, e.g. ``"events h5"``)."""
    CASES[reader] += int(n)


def counted(reader: str) -> Callable[[F], F]:
    """Decorator form of :func:`count_case`: one case per call of the decorated function."""

    def deco(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            count_case(reader)
            return fn(*args, **kwargs)

        return wrapper  # type: ignore[return-value]

    return deco


# ------------------------------------------------------------------------------------- pytest hooks
def pytest_sessionfinish(session: pytest.Session) -> None:
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:  # an xdist worker: hand the counts to the controller
        workeroutput[_KEY] = dict(CASES)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: Any, error: Any) -> None:
    counts = getattr(node, "workeroutput", {}).get(_KEY)
    if counts:
        CASES.update(counts)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not CASES or hasattr(terminalreporter.config, "workeroutput"):
        return
    terminalreporter.section("fuzz cases tried per reader")
    width = max(len(k) for k in CASES)
    for name in sorted(CASES):
        terminalreporter.write_line(f"{name:<{width}}  {CASES[name]:>7d}")
    terminalreporter.write_line(f"{'total':<{width}}  {sum(CASES.values()):>7d}")
