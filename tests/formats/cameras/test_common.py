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


class _ListReader(_common.CameraReader):
    """A reader of a Python list of ``(t, x, y, p)`` rows, stating ``size`` in its "header"."""

    format_name = "list"

    def _read_header(self, size: tuple[int, int] | None = (2, 3)) -> tuple[int, int] | None:
        self.opened_with = size
        return size

    def _iter_raw(self):
        import numpy as np

        rows = np.array([(1, 0, 0, 1), (2, 2, 1, -1)], np.int64)
        yield _common.EventChunk(rows[:, 1], rows[:, 2], rows[:, 0], rows[:, 3].astype(np.int8))


class TestCameraReader:
    def test_feature_header_gives_the_size(self, tmp_path):
        path = tmp_path / "rows"
        path.write_text("")
        reader = _ListReader(path)
        assert reader.opened_with == (2, 3) and reader.sensor_size == (2, 3)
        assert reader.read().t.tolist() == [1, 2]
        assert _ListReader(path, 2, 3).sensor_size == (2, 3)  # given and stated: checked
        assert _ListReader(path, 5, 7, size=None).sensor_size == (5, 7)  # not stated: the given one

    def test_exception(self, tmp_path):
        path = tmp_path / "rows"
        path.write_text("")
        with pytest.raises(DataFormatError, match="the file says the sensor is 2x3"):
            _ListReader(path, 4, 4)
        with pytest.raises(DataFormatError, match=r"does not state the sensor size; pass height and width"):
            _ = _ListReader(path, size=None).sensor_size
        with pytest.raises(
            TypeError, match=r"_ListReader: unknown option\(s\) \['topic'\]; .* takes \['size'\]"
        ):
            _ListReader(path, topic="/events")
        with pytest.raises(ValueError, match="both height and width"):
            _ListReader(path, height=2)
        with pytest.raises(FileNotFoundError):
            _ListReader(tmp_path / "missing")

    def test_open_events_passes_the_options(self, tmp_path):
        (tmp_path / "ev.txt").write_text("0.5 1 2 1\n")
        reader = open_events(tmp_path / "ev.txt", 3, 4, time_unit="ms")
        assert reader.read().t.tolist() == [500]
        with pytest.raises(TypeError, match=r"TextReader: unknown option\(s\) \['topic'\]"):
            open_events(tmp_path / "ev.txt", 3, 4, topic="/events")
        with pytest.raises(DataFormatError, match="or a 'width height' first line"):
            _ = open_events(tmp_path / "ev.txt").sensor_size
