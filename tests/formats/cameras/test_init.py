from __future__ import annotations

import numpy as np
import pytest

from evo_toolkit.events.h5 import write_events
from evo_toolkit.events.types import Events
from evo_toolkit.formats.cameras import detect_format, is_camera_file, open_events
from evo_toolkit.utils.errors import DataFormatError

from .encoders import evt3_words, write_dat, write_raw


def test_detect_by_magic_and_suffix(tmp_path):
    raw = write_raw(tmp_path / "a.bin", evt3_words([1], [1], [5], [1]), "evt 3.0")
    assert detect_format(raw) == "raw"
    assert detect_format(write_dat(tmp_path / "d.dat", [1], [1], [5], [1])) == "dat"
    (tmp_path / "e.txt").write_text("0.1 1 1 1\n")
    assert detect_format(tmp_path / "e.txt") == "text"
    (tmp_path / "x.aedat4").write_bytes(b"#!AER-DAT4.0\r\n")
    assert detect_format(tmp_path / "x.aedat4") == "aedat4"
    (tmp_path / "b.bag").write_bytes(b"#ROSBAG V2.0\n")
    assert detect_format(tmp_path / "b.bag") == "rosbag"
    assert is_camera_file(tmp_path / "b.bag") and not is_camera_file(tmp_path / "b.h5")


@pytest.mark.parametrize(("name", "blob", "match"), [
    ("a.raw", b"\x00\x01", "without the Prophesee"),
    ("a.aedat4", b"nope", "AEDAT4 magic"),
    ("a.mcap", b"nope", "not a ROS bag"),
    ("a.xyz", b"nope", "unknown event file format"),
])  # fmt: skip
def test_exception(tmp_path, name, blob, match):
    (tmp_path / name).write_bytes(blob)
    with pytest.raises(DataFormatError, match=match):
        open_events(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        open_events(tmp_path / "missing.raw")


def test_h5_behind_the_same_interface(tmp_path):
    ev = Events.from_numpy([1, 2, 3], [0, 1, 1], [10, 2000, 3000], [1, -1, 1], height=2, width=4)
    path = write_events(tmp_path / "events.h5", ev)
    reader = open_events(path)
    assert reader.sensor_size == (2, 4)
    assert [c.t.tolist() for c in reader.iter_chunks(2)] == [[10, 2000], [3000]]
    assert reader.read(t_start_us=1000).t.tolist() == [2000, 3000]
    np.testing.assert_array_equal(reader.read().x.numpy(), [1, 2, 3])
