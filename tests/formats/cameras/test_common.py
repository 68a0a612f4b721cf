"""Shared pieces of the camera readers (``formats/cameras/_common.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from evo_toolkit.formats.cameras import _common, open_events
from evo_toolkit.formats.cameras._common import parse_sensor_size
from evo_toolkit.utils.errors import DataFormatError


class TestParseSensorSize:
    def test_feature(self):
        assert parse_sensor_size(" 480", 640, Path("rec.raw")) == (480, 640)
        assert parse_sensor_size("1", "65536", Path("rec.raw")) == (1, 65536)

    @pytest.mark.parametrize(("height", "width", "match"), [
        ("abc", "640", r"rec\.dat: header field Height = 'abc', expected a positive integer"),
        ("480", "0", r"rec\.dat: header field Width = 0, expected 1 \.\.\. 65536 pixels"),
        ("480", "65537", r"header field Width = 65537"),
    ])  # fmt: skip
    def test_exception(self, height, width, match):
        with pytest.raises(DataFormatError, match=match):
            parse_sensor_size(height, width, Path("rec.dat"), ("Height", "Width"))


def test_read_joins_chunks_in_order(tmp_path, monkeypatch):
    """``read`` returns the chunks of ``iter_chunks`` as one stream (several chunks, one, none)."""
    monkeypatch.setattr(_common, "DEFAULT_CHUNK_EVENTS", 3)
    rows = "".join(f"{k * 1e-6:.6f} {k % 4} {k % 3} {k % 2}\n" for k in range(10))
    (tmp_path / "ev.txt").write_text("4 3\n" + rows)
    reader = open_events(tmp_path / "ev.txt")
    chunks = list(reader.iter_chunks(3))
    assert [len(c) for c in chunks] == [3, 3, 3, 1]
    whole = reader.read()
    assert whole.t.tolist() == list(range(10))
    assert whole.x.tolist() == [k % 4 for k in range(10)]
    assert whole.p.tolist() == [1 if k % 2 else -1 for k in range(10)]
    assert (whole.height, whole.width) == (3, 4)
    assert reader.read(2, 3).t.tolist() == [2]
    empty = reader.read(100, 200)
    assert len(empty) == 0 and (empty.height, empty.width) == (3, 4)
