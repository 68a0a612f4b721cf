from __future__ import annotations

import builtins

import numpy as np
import pytest

from evo_toolkit.formats.cameras import MissingExtraError, open_events
from evo_toolkit.formats.cameras.aedat4 import Aedat4Reader
from evo_toolkit.utils.errors import DataFormatError

faery = pytest.importorskip("faery")
pytest.importorskip("aedat")


def _write(path, n=20_000, seed=0, compression=("lz4", 1), size=(346, 260)):
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, faery.EVENTS_DTYPE)
    ev["t"] = np.sort(rng.integers(1_700_000_000_000_000, 1_700_000_005_000_000, n))
    ev["x"], ev["y"] = rng.integers(0, size[0], n), rng.integers(0, size[1], n)
    ev["on"] = rng.integers(0, 2, n).astype(bool)
    faery.events_stream_from_array(ev, dimensions=size).to_file(path, compression=compression)
    return ev


@pytest.mark.parametrize("compression", [("lz4", 1), ("zstd", 3), None], ids=["lz4", "zstd", "none"])
@pytest.mark.parametrize("size", [(346, 260), (640, 480)], ids=["davis346", "dvxplorer"])
def test_read_back(tmp_path, compression, size):
    path = tmp_path / "rec.aedat4"
    ev = _write(path, compression=compression, size=size)
    reader = open_events(path)
    assert isinstance(reader, Aedat4Reader) and reader.sensor_size == (size[1], size[0])
    got = reader.read()
    np.testing.assert_array_equal(got.t.numpy(), ev["t"].astype(np.int64))
    np.testing.assert_array_equal(got.x.numpy(), ev["x"])
    np.testing.assert_array_equal(got.y.numpy(), ev["y"])
    np.testing.assert_array_equal(got.p.numpy(), np.where(ev["on"], 1, -1))


def test_exception(tmp_path):
    path = tmp_path / "rec.aedat4"
    _write(path, n=5000)
    data = path.read_bytes()
    bad = tmp_path / "bad.aedat4"
    bad.write_bytes(b"#!AER-DAT3.1\r\n" + data[14:])
    with pytest.raises(DataFormatError, match="AEDAT4 magic"):
        open_events(bad)
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError, match="AEDAT4"):
        open_events(bad).read()


def test_missing_extra_names_it(tmp_path, monkeypatch):
    path = tmp_path / "rec.aedat4"
    _write(path, n=10)
    real_import = builtins.__import__

    def fake(name, *a, **k):
        if name == "aedat":
            raise ImportError("no aedat")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    monkeypatch.delitem(__import__("sys").modules, "aedat", raising=False)
    with pytest.raises(MissingExtraError, match=r"evo_toolkit\[cameras\]"):
        Aedat4Reader(path)


@pytest.mark.parametrize("compression", ["LZ4", "ZSTD", "NONE"])
@pytest.mark.parametrize(("camera", "size"), [("DAVIS346", (346, 260)), ("DVXplorer", (640, 480))])
def test_read_back_dv_processing_writer(tmp_path, compression, camera, size):
    dv = pytest.importorskip("dv_processing")  # iniVation's own writer
    rng = np.random.default_rng(1)
    n = 2000
    t = np.sort(rng.integers(1_700_000_000_000_000, 1_700_000_002_000_000, n))
    x, y, on = rng.integers(0, size[0], n), rng.integers(0, size[1], n), rng.integers(0, 2, n)
    cfg = dv.io.MonoCameraWriter.EventOnlyConfig(
        f"{camera}_test", size, getattr(dv.CompressionType, compression)
    )
    writer = dv.io.MonoCameraWriter(str(tmp_path / "dv.aedat4"), cfg)
    store = dv.EventStore()
    for i in range(n):
        store.push_back(int(t[i]), int(x[i]), int(y[i]), bool(on[i]))
    writer.writeEvents(store)
    del writer  # closes the file
    reader = open_events(tmp_path / "dv.aedat4")
    assert reader.sensor_size == (size[1], size[0])
    got = reader.read()
    np.testing.assert_array_equal(got.t.numpy(), t)
    np.testing.assert_array_equal(got.x.numpy(), x)
    np.testing.assert_array_equal(got.y.numpy(), y)
    np.testing.assert_array_equal(got.p.numpy(), on * 2 - 1)
