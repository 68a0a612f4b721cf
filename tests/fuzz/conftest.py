"""Fuzz suite (hypothesis): every reader fed with broken files ends in a named error or a correct read.

Count the cases of a test with :func:`fuzz.counter.count_case` (``from .counter import count_case``);
the totals per reader are printed at the end of the session (hooks in ``counter.py``, wired in
``tests/conftest.py`` so that they also run on the xdist controller).
"""

from __future__ import annotations
