"""The case counter itself: counts add up in-process (the summary hook prints them)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from .counter import CASES, count_case, counted


def test_count_case_adds() -> None:
    before = CASES["counter self-test"]
    count_case("counter self-test", 3)
    assert CASES["counter self-test"] == before + 3


def test_counted_decorator_counts_every_call() -> None:
    name = "counter self-test (decorator)"
    before = CASES[name]

    @settings(max_examples=5, deadline=None, derandomize=True, database=None)
    @given(x=st.integers())
    @counted(name)
    def body(x: int) -> None:
        assert isinstance(x, int)

    body()
    assert CASES[name] >= before + 5
