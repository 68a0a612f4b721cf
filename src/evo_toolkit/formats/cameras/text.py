"""Events as text: the RPG Event Camera Dataset's ``events.txt`` and CSV files.

* ``events.txt`` (RPG, ECD): one event per line, ``t x y p`` separated by spaces, ``t`` in seconds
  (a decimal number), ``p`` in {0, 1}; the optional first line ``width height`` gives the sensor
  size. Lines starting with ``#`` are comments.
* CSV: comma-separated, optionally a header row naming the columns (``t``/``ts``/``timestamp``/
  ``time``, ``x``, ``y``, ``p``/``pol``/``polarity``/``on``, any order); without one the columns
  are ``t, x, y, p``.

Time unit: ``time_unit="auto"`` reads a ``t`` column written with a decimal point or an exponent
as seconds and integer ``t`` as microseconds; ``"s"``, ``"ms"``, ``"us"`` or ``"ns"`` say it
explicitly. Seconds are rounded to the nearest µs. Polarity 0 or -1 is OFF (-1), 1 is ON (+1).
"""

from __future__ import annotations

import io
import itertools
import re
from collections.abc import Iterator
from typing import Literal

import numpy as np

from evo_toolkit.formats.cameras._common import CameraReader, EventChunk, parse_sensor_size
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["TextReader"]

TimeUnit = Literal["auto", "s", "ms", "us", "ns"]
_UNIT_SCALE = {"s": 1e6, "ms": 1e3, "us": 1.0, "ns": 1e-3}
_ALIASES = {
    "t": "t", "ts": "t", "timestamp": "t", "time": "t", "t_us": "t", "t_s": "t", "t_ns": "t",
    "x": "x", "y": "y",
    "p": "p", "pol": "p", "polarity": "p", "on": "p",
}  # fmt: skip
LINES_PER_CHUNK = 500_000


class TextReader(CameraReader):
    r"""A text (``events.txt``) or CSV event file, streamed in blocks of lines.

    Args:
        path: the file.
        height, width: sensor size when the file has no ``width height`` first line.
        time_unit: unit of the ``t`` column (see the module docstring).
        delimiter: ``None``: a comma if the first data line has one, else whitespace.

    Raises:
        DataFormatError: a line that does not hold four numbers, non-integer pixels, polarity
            outside {-1, 0, 1}, non-finite times (the message names the line).

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "events.txt")
        >>> _ = open(p, "w").write("240 180\n0.000001 10 20 1\n0.0000025 11 20 0\n")
        >>> ev = TextReader(p).read()
        >>> ev.t.tolist(), ev.p.tolist(), (ev.height, ev.width)
        ([1, 2], [1, -1], (180, 240))
    """

    format_name = "text events"
    size_hint = "--height/--width, or a 'width height' first line"

    def _read_header(
        self, time_unit: TimeUnit = "auto", delimiter: str | None = None
    ) -> tuple[int, int] | None:
        """Find the column order, the size line and the time unit in the first lines (see the class)."""
        if time_unit not in ("auto", *_UNIT_SCALE):
            raise ValueError(f"time_unit must be one of auto, s, ms, us, ns; got {time_unit!r}")
        self.time_unit = time_unit
        self.delimiter = delimiter
        self.columns = ["t", "x", "y", "p"]
        self._skip = 0  # lines before the data
        size = None
        first_data: str | None = None
        with open(self.path, "rb") as f:
            for raw in itertools.islice(f, 10_000):
                try:
                    line = raw.decode("utf-8").strip()
                except UnicodeDecodeError:
                    raise DataFormatError(
                        f"{self.path}: line {self._skip + 1} is not UTF-8 text; expected 't x y p' lines"
                    ) from None
                if not line or line.startswith("#"):
                    self._skip += 1
                    continue
                fields = self._split(line)
                if re.search(r"[A-Za-z_]", line) and not _looks_numeric(fields):
                    names = [_ALIASES.get(f.strip().lower()) for f in fields]
                    if sorted(n for n in names if n) != ["p", "t", "x", "y"] or len(fields) != 4:
                        raise DataFormatError(
                            f"{self.path}: header row {line!r}: expected the four columns t, x, y, p "
                            "(aliases ts/timestamp/time, pol/polarity/on)"
                        )
                    self.columns = [n for n in names if n]
                    self._skip += 1
                    continue
                if len(fields) == 2 and size is None and all(f.isdigit() for f in fields):
                    names = ("height (first line)", "width (first line)")
                    size = parse_sensor_size(fields[1], fields[0], self.path, names)
                    self._skip += 1
                    continue
                first_data = line
                if self.delimiter is None:  # decided by the first data line (not a size line)
                    self.delimiter = "," if "," in line else " "
                break
        self._seconds = False
        if first_data is not None and self.time_unit == "auto":
            t_text = self._split(first_data)[self.columns.index("t")]
            self._seconds = bool(re.search(r"[.eE]", t_text))
        return size

    def _split(self, line: str) -> list[str]:
        comma = "," in line if self.delimiter is None else self.delimiter == ","
        return [f for f in (line.split(",") if comma else line.split()) if f != ""]

    def _scale(self) -> float:
        if self.time_unit == "auto":
            return 1e6 if self._seconds else 1.0
        return _UNIT_SCALE[self.time_unit]

    def _iter_raw(self) -> Iterator[EventChunk]:
        scale = self._scale()
        order = [self.columns.index(k) for k in ("t", "x", "y", "p")]
        delim = "," if self.delimiter == "," else None
        with open(self.path, "rb") as f:
            for _ in range(self._skip):
                f.readline()
            line_no = self._skip
            while True:
                block = list(itertools.islice(f, LINES_PER_CHUNK))
                if not block:
                    return
                first = line_no + 1
                line_no += len(block)
                try:
                    text = b"".join(block).decode("utf-8")
                    arr = np.loadtxt(
                        io.StringIO(text), delimiter=delim, comments="#", dtype=np.float64, ndmin=2
                    )
                except (ValueError, UnicodeDecodeError) as e:
                    raise DataFormatError(
                        f"{self.path}: lines {first}-{line_no}: not four numbers per line ({e}); "
                        "expected 't x y p'"
                    ) from None
                if arr.size == 0:
                    continue
                if arr.shape[1] != 4:
                    raise DataFormatError(
                        f"{self.path}: lines {first}-{line_no}: {arr.shape[1]} columns, expected 4 (t x y p)"
                    )
                t, x, y, p = (arr[:, k] for k in order)
                for name, v in (("t", t), ("x", x), ("y", y), ("p", p)):
                    bad = ~np.isfinite(v)
                    if bad.any():
                        raise DataFormatError(
                            f"{self.path}: event {int(np.argmax(bad))} of lines {first}-{line_no}: {name} = "
                            f"{v[np.argmax(bad)]}, expected a finite number"
                        )
                for name, v in (("x", x), ("y", y)):
                    bad = v != np.round(v)
                    if bad.any():
                        raise DataFormatError(
                            f"{self.path}: lines {first}-{line_no}: {name} = {v[np.argmax(bad)]}, "
                            "expected an integer pixel coordinate"
                        )
                bad = ~np.isin(p, (-1.0, 0.0, 1.0))
                if bad.any():
                    raise DataFormatError(
                        f"{self.path}: lines {first}-{line_no}: p = {p[np.argmax(bad)]}, "
                        "expected 0/1 or -1/+1"
                    )
                t_us = np.rint(t * scale)
                if np.abs(t_us).max() >= 2.0**62:
                    raise DataFormatError(
                        f"{self.path}: lines {first}-{line_no}: t = {t[np.argmax(np.abs(t_us))]} out of the "
                        "int64 µs range (wrong time_unit?)"
                    )
                yield EventChunk(
                    x=x.astype(np.int64),
                    y=y.astype(np.int64),
                    t=t_us.astype(np.int64),
                    p=np.where(p > 0, 1, -1).astype(np.int8),
                )


def _looks_numeric(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True
