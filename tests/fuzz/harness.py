"""What every fuzz case checks, and the mutations the fuzz tests share.

:func:`run_case` calls a reader on one (usually broken) input and accepts exactly two outcomes:

- a read that returns (the test then checks the result is valid: sorted times, pixels in range, ...);
- a *named* error: an :class:`~evo_toolkit.utils.errors.EvoToolkitError` (or ``FileNotFoundError``)
  whose message names the file.

Anything else fails the test with its traceback: a ``KeyError``/``IndexError``/``OSError``/
``ValueError``/``OverflowError`` leaking from h5py, numpy or the standard library, an error that does
not say which file, or a case running longer than :data:`CASE_TIMEOUT_S` (a hang).
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from hypothesis import strategies as st

from evo_toolkit.utils.errors import EvoToolkitError

from .counter import count_case

__all__ = [
    "CASE_TIMEOUT_S",
    "fuzz_tests",
    "NAMED_ERRORS",
    "mutate_bytes",
    "mutate_text",
    "run_case",
    "no_new_files",
]

#: A single case longer than this is a hang (every fuzz input is a few kB).
CASE_TIMEOUT_S = 20.0
#: The errors a reader may raise on a bad file.
NAMED_ERRORS: tuple[type[BaseException], ...] = (EvoToolkitError, FileNotFoundError)

T = TypeVar("T")


class CaseTimeout(Exception):
    """A fuzz case ran past :data:`CASE_TIMEOUT_S`."""


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    if not hasattr(signal, "setitimer"):  # pragma: no cover - not POSIX
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise CaseTimeout(f"fuzz case ran longer than {seconds} s (a hang?)")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_case(reader: str, fn: Callable[[], T], path: str | os.PathLike | None = None) -> T | None:
    """Count one case of ``reader``, run ``fn`` and return its result, or ``None`` after a named error.

    Args:
        reader: the counter's name of the reader.
        fn: the read (no arguments).
        path: the input file; a named error must mention its name.

    Raises:
        AssertionError: if the error does not name ``path``.
        Exception: any error that is not in :data:`NAMED_ERRORS` (the bug the fuzzer found).
    """
    count_case(reader)
    try:
        with _time_limit(CASE_TIMEOUT_S):
            return fn()
    except NAMED_ERRORS as e:
        if path is not None:
            assert Path(path).name in str(e), f"{type(e).__name__} does not name the file {path}: {e}"
        return None


@contextlib.contextmanager
def no_new_files(folder: str | os.PathLike, allowed: set[str] = frozenset()) -> Iterator[None]:  # type: ignore[assignment]
    """Fail if the block leaves files in ``folder`` that were not there before (partial outputs)."""
    before = set(os.listdir(folder))
    yield
    new = set(os.listdir(folder)) - before - set(allowed)
    assert not new, f"left behind in {folder}: {sorted(new)}"


# ------------------------------------------------------------------------------------ mutations
_SPECIAL_TOKENS = [
    "", "nan", "NaN", "-nan", "inf", "-inf", "1e400", "-1e400", "1e308", "0", "-0", "-1",
    "18446744073709551616", "9223372036854775808", "-9223372036854775809", "4294967296",
    "1e-400", "0x10", "1_000", "1.5.5", "abc", "#", ",", "\x00", "\ufeff", "é", "   ", "\t",
    "99999999999999999999999999999999999999", "1e19", "3.14159", "true", "null", "[", "]", "{", "}",
    ":", "- ", "!!python/object", "&a", "*a",
]  # fmt: skip


@st.composite
def mutate_text(draw: st.DrawFn, text: str, max_ops: int = 4) -> str:
    """A few token/line-level edits of ``text``: replace a token (special values), drop / repeat / swap
    lines, truncate, append garbage, a huge line."""
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, max_ops))):
        op = draw(st.sampled_from(["token", "token", "token", "drop", "dup", "swap", "trunc", "garbage",
                                   "huge", "blank"]))  # fmt: skip
        if not lines:
            lines = [""]
        k = draw(st.integers(0, len(lines) - 1))
        if op == "token":
            toks = lines[k].replace(",", " , ").split(" ")
            j = draw(st.integers(0, max(0, len(toks) - 1)))
            new = draw(st.sampled_from(_SPECIAL_TOKENS) | st.text(max_size=8))
            toks[j] = new
            lines[k] = " ".join(toks).replace(" , ", ",")
            if not lines[k].endswith("\n"):
                lines[k] += "\n"
        elif op == "drop":
            del lines[k]
        elif op == "dup":
            lines.insert(k, lines[k])
        elif op == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], lines[k]
        elif op == "trunc":
            s = "".join(lines)
            cut = draw(st.integers(0, len(s)))
            lines = s[:cut].splitlines(keepends=True)
        elif op == "garbage":
            lines.insert(k, draw(st.text(max_size=40)) + "\n")
        elif op == "huge":
            lines.insert(k, draw(st.sampled_from(["#", "", "1 ", "x"])) * 50_000 + "\n")
        elif op == "blank":
            lines.insert(k, "\n")
    return "".join(lines)


@st.composite
def mutate_bytes(draw: st.DrawFn, data: bytes, max_ops: int = 3) -> bytes:
    """A few byte-level edits of ``data``: truncate, overwrite a span, insert, zero a span."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, max_ops))):
        op = draw(st.sampled_from(["trunc", "trunc", "flip", "overwrite", "insert", "zero"]))
        n = len(b)
        k = draw(st.integers(0, max(0, n - 1)))
        if op == "trunc":
            b = b[: draw(st.integers(0, n))]
        elif op == "flip" and n:
            b[k] ^= 1 << draw(st.integers(0, 7))
        elif op == "overwrite":
            junk = draw(st.binary(min_size=1, max_size=16))
            b[k : k + len(junk)] = junk
        elif op == "insert":
            b[k:k] = draw(st.binary(min_size=1, max_size=16))
        elif op == "zero" and n:
            m = draw(st.integers(1, 64))
            b[k : k + m] = bytes(len(b[k : k + m]))
    return bytes(b)


# ------------------------------------------------------------------------------------ settings
def fuzz_tests(n: int, n_slow: int, **strategies: Any) -> Callable[[Callable[..., Any]], tuple[Any, Any]]:
    """Turn a case body into two hypothesis tests: ``n`` examples (default run) and ``n_slow`` (``slow``).

    Deterministic (``derandomize``, no example database), no deadline. Use as::

        test_x, test_x_slow = fuzz_tests(200, 2000, text=mutate_text(SEED))(_body)
    """
    from hypothesis import HealthCheck, given, settings

    base = settings(
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )

    def deco(body: Callable[..., Any]) -> tuple[Any, Any]:
        import pytest

        fast = settings(base, max_examples=n)(given(**strategies)(body))
        slow = pytest.mark.slow(settings(base, max_examples=n_slow)(given(**strategies)(body)))
        return fast, slow

    return deco
