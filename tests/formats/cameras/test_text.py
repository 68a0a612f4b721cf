from __future__ import annotations

import numpy as np
import pytest

from evo_toolkit.formats.cameras import open_events
from evo_toolkit.formats.cameras.text import TextReader
from evo_toolkit.utils.errors import DataFormatError


def test_rpg_events_txt(tmp_path):
    rng = np.random.default_rng(0)
    n = 1000
    t = np.sort(rng.integers(0, 5_000_000, n)) + 1_468_940_000_000_000
    x, y, p = rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n)
    lines = ["240 180"] + [f"{ti // 10**6}.{ti % 10**6:06d} {a} {b} {c}" for ti, a, b, c in zip(t, x, y, p)]
    path = tmp_path / "events.txt"
    path.write_text("\n".join(lines) + "\n")
    reader = open_events(path)
    assert reader.sensor_size == (180, 240)
    ev = reader.read()
    np.testing.assert_array_equal(ev.t.numpy(), t)
    np.testing.assert_array_equal(ev.x.numpy(), x)
    np.testing.assert_array_equal(ev.p.numpy(), p * 2 - 1)


def test_csv_with_header_any_order(tmp_path):
    path = tmp_path / "ev.csv"
    path.write_text("# exported\ntimestamp,polarity,x,y\n10,1,3,2\n20,-1,0,1\n20,0,5,0\n")
    ev = TextReader(path, height=3, width=6).read()
    assert ev.t.tolist() == [10, 20, 20] and ev.x.tolist() == [3, 0, 5] and ev.p.tolist() == [1, -1, -1]
    assert TextReader(path, height=3, width=6, time_unit="ms").read().t.tolist() == [10_000, 20_000, 20_000]


def test_chunks_and_time_window(tmp_path, monkeypatch):
    import evo_toolkit.formats.cameras.text as text

    monkeypatch.setattr(text, "LINES_PER_CHUNK", 7)
    path = tmp_path / "e.txt"
    path.write_text("".join(f"{i} {i % 4} 0 1\n" for i in range(50)))
    reader = TextReader(path, height=1, width=4)
    assert [len(c) for c in reader.iter_chunks(chunk_events=5)][:3] == [5, 2, 5]
    assert reader.read(t_start_us=10, t_end_us=20).t.tolist() == list(range(10, 20))


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("0.1 1 1 1\n0.05 1 1 1\n", "non-decreasing"),
        ("0.1 1 1 2\n", "expected 0/1"),
        ("0.1 1.5 1 1\n", "integer pixel"),
        ("0.1 1 1\n", "columns|four numbers"),
        ("0.1 nan 1 1\n", "finite"),
        ("0.1 9 1 1\n", "outside the sensor"),
        ("a,b,c,d\n1,2,3,4\n", "header row"),
        ("0.1 1 x 1\n", "header row|four numbers"),
    ],
)
def test_exception(tmp_path, body, match):
    path = tmp_path / "bad.txt"
    path.write_text(body)
    with pytest.raises(DataFormatError, match=match):
        TextReader(path, height=4, width=4).read()


def test_exception_no_size(tmp_path):
    path = tmp_path / "e.txt"
    path.write_text("0.1 1 1 1\n")
    with pytest.raises(DataFormatError, match="--height/--width"):
        _ = open_events(path).sensor_size


def test_size_line_then_csv(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("8 4\n0.5,1,2,1\n0.75,3,0,0\n")
    ev = open_events(path).read()
    assert (ev.height, ev.width) == (4, 8) and ev.t.tolist() == [500_000, 750_000] and ev.x.tolist() == [1, 3]
