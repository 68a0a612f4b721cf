from __future__ import annotations

import math
import multiprocessing as mp
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from evo_toolkit.events import Events
from evo_toolkit.events.h5 import EventReader, EventWriter, read_events, write_events
from evo_toolkit.utils import DataFormatError, EventFormatError

BIG_OFFSET = 49_599_300_523  # > 2**32: uint32 + offset overflows under NumPy 2 unless cast first


def random_events(n: int = 20_000, duration_us: int = 3_000_000, t0: int = 0, seed: int = 0) -> Events:
    g = np.random.default_rng(seed)
    t = np.sort(g.integers(0, duration_us, n)) + t0
    return Events.from_numpy(g.integers(0, 640, n), g.integers(0, 480, n), t, g.choice([-1, 1], n), 480, 640)


def dsec_slicer_window(path: Path, t_start_us: int, t_end_us: int) -> dict[str, np.ndarray] | None:
    """The DSEC project's EventSlicer algorithm, re-expressed for the test (int64 cast added for NumPy 2)."""
    with h5py.File(path, "r") as f:
        t_offset = int(f["t_offset"][()]) if "t_offset" in f else 0
        ms_to_idx = np.asarray(f["ms_to_idx"], dtype="int64")
        t0, t1 = t_start_us - t_offset, t_end_us - t_offset
        ms0, ms1 = math.floor(t0 / 1000), math.ceil(t1 / 1000)
        if ms1 >= ms_to_idx.size:
            return None
        i0, i1 = ms_to_idx[ms0], ms_to_idx[ms1]
        t_win = np.asarray(f["events/t"][i0:i1])
        lo = np.searchsorted(t_win, t0, side="left")
        hi = np.searchsorted(t_win, t1, side="left")
        out = {k: np.asarray(f[f"events/{k}"][i0 + lo : i0 + hi]) for k in ("x", "y", "p")}
        out["t"] = t_win[lo:hi].astype("int64") + t_offset
        return out


def dsec_like_file(path: Path, ev: Events, t_offset: int) -> None:
    """Write a file the way DSEC files are laid out (written independently of our writer)."""
    a = ev.to_numpy()
    t_rel = (a["t"] - t_offset).astype(np.uint32)
    ms = np.searchsorted(t_rel, np.arange(int(t_rel[-1]) // 1000 + 1) * 1000, side="left").astype(np.uint64)
    comp = hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
    with h5py.File(path, "w") as f:
        f.create_dataset("events/x", data=a["x"].astype(np.uint16), **comp)
        f.create_dataset("events/y", data=a["y"].astype(np.uint16), **comp)
        f.create_dataset("events/p", data=(a["p"] > 0).astype(np.uint8), **comp)
        f.create_dataset("events/t", data=t_rel, **comp)
        f.create_dataset("ms_to_idx", data=ms, **comp)
        f.create_dataset("t_offset", data=np.int64(t_offset))


def assert_same(a: Events, b: Events) -> None:
    assert len(a) == len(b)
    for k in ("x", "y", "t", "p"):
        assert torch.equal(getattr(a, k).to(torch.int64), getattr(b, k).to(torch.int64)), k


@pytest.mark.parametrize("compression", ["blosc-zstd", None])
@pytest.mark.parametrize("t_offset", [0, BIG_OFFSET])
def test_round_trip(tmp_path: Path, compression: str | None, t_offset: int) -> None:
    ev = random_events(t0=t_offset)
    path = write_events(
        tmp_path / "events.h5", ev, t_offset_us=t_offset, compression=compression, chunk_events=1000
    )
    assert_same(read_events(path), ev)
    with h5py.File(path, "r") as f:
        assert f["events/t"].dtype == np.uint32 and f["events/x"].dtype == np.uint16
        assert f["events/p"].dtype == np.uint8 and f["ms_to_idx"].dtype == np.uint64
        assert int(f["t_offset"][()]) == t_offset
        t_rel = f["events/t"][()].astype(np.int64)
        ms = f["ms_to_idx"][()].astype(np.int64)
        assert ms.size == t_rel[-1] // 1000 + 1
        for m in (0, 1, 17, ms.size - 1):  # DSEC's definition of ms_to_idx
            assert t_rel[ms[m]] >= m * 1000
            assert ms[m] == 0 or t_rel[ms[m] - 1] < m * 1000
        if compression is None:
            assert f["events/t"].compression is None


def test_uncompressed_readable_without_plugin(tmp_path: Path) -> None:
    path = write_events(tmp_path / "e.h5", random_events(500), compression=None)
    with h5py.File(path, "r") as f:  # plain h5py, no filter needed
        assert f["events/x"].shape == (500,) and not f["events/x"]._filters


@pytest.mark.parametrize(
    ("t0", "t1"),
    [(1_000_000, 1_100_000), (1_234_567, 1_235_001), (999, 1001), (0, 1), (2_999_000, 3_000_000), (5, 5)],
)
def test_windows_match_dsec_slicer(tmp_path: Path, t0: int, t1: int) -> None:
    ev = random_events(t0=BIG_OFFSET)
    path = write_events(tmp_path / "e.h5", ev, t_offset_us=BIG_OFFSET)
    ours = EventReader(path).window(BIG_OFFSET + t0, BIG_OFFSET + t1)
    theirs = dsec_slicer_window(path, BIG_OFFSET + t0, BIG_OFFSET + t1)
    expected = ev.slice_time(BIG_OFFSET + t0, BIG_OFFSET + t1)
    assert_same(ours, expected)
    if theirs is not None:
        assert np.array_equal(theirs["t"], expected.t.numpy())
        assert np.array_equal(theirs["x"].astype(np.int64), expected.x.numpy())
        assert np.array_equal(theirs["p"].astype(np.int64) * 2 - 1, expected.p.numpy())


def test_reads_dsec_layout_file(tmp_path: Path) -> None:
    ev = random_events(t0=BIG_OFFSET, seed=3)
    dsec_like_file(tmp_path / "dsec.h5", ev, BIG_OFFSET)
    r = EventReader(tmp_path / "dsec.h5")
    assert r.sensor_size == (480, 640) and r.t_offset_us == BIG_OFFSET
    assert_same(r.read_all(), ev)
    w0, w1 = BIG_OFFSET + 700_123, BIG_OFFSET + 1_900_456
    assert_same(r.window(w0, w1), ev.slice_time(w0, w1))
    assert_same(read_events(tmp_path / "dsec.h5", w0, w1), ev.slice_time(w0, w1))


def test_empty_and_beyond_end(tmp_path: Path) -> None:
    ev = random_events(1000, duration_us=100_000, t0=5000)
    path = write_events(tmp_path / "e.h5", ev)
    r = EventReader(path)
    assert len(r.window(0, 4000)) == 0  # before the first event
    assert len(r.window(10_000_000, 20_000_000)) == 0  # beyond the end
    assert len(r.window(50_000, 50_000)) == 0
    empty = write_events(tmp_path / "empty.h5", Events.empty(480, 640))
    assert len(read_events(empty)) == 0


def test_streaming_iterators(tmp_path: Path) -> None:
    ev = random_events(5000, duration_us=1_000_000)
    path = write_events(tmp_path / "e.h5", ev, chunk_events=512)
    r = EventReader(path)
    wins = list(r.iter_windows(50_000))
    assert sum(len(w) for _, _, w in wins) == len(ev)
    assert_same(Events.concat([c for c in r.iter_chunks(777)]), ev)


def test_rectified_coordinates(tmp_path: Path) -> None:
    g = np.random.default_rng(0)
    ev = Events.from_numpy(
        g.uniform(-1, 640, 300).astype(np.float32),
        g.uniform(0, 480, 300).astype(np.float32),
        np.sort(g.integers(0, 10_000, 300)),
        g.choice([-1, 1], 300),
        480,
        640,
    )
    back = read_events(write_events(tmp_path / "r.h5", ev))
    assert back.is_rectified and torch.equal(back.x, ev.x) and torch.equal(back.t, ev.t)


def test_writer_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "events.h5"
    with pytest.raises(RuntimeError, match="boom"):
        with EventWriter(path, 480, 640) as w:
            w.append(random_events(100))
            raise RuntimeError("boom")
    assert not path.exists() and not list(tmp_path.iterdir())
    # an existing good file survives a failed rewrite
    write_events(path, random_events(100))
    with pytest.raises(RuntimeError):
        with EventWriter(path, 480, 640) as w:
            raise RuntimeError("crash")
    assert len(read_events(path)) == 100


def test_writer_appends_chunks(tmp_path: Path) -> None:
    ev = random_events(3000)
    with EventWriter(tmp_path / "e.h5", 480, 640, t_offset_us=0, chunk_events=256) as w:
        for i in range(0, 3000, 700):
            w.append(ev[i : i + 700])
    assert_same(read_events(tmp_path / "e.h5"), ev)


def test_writer_exceptions(tmp_path: Path) -> None:
    ev = random_events(100, t0=0)
    with pytest.raises(EventFormatError, match="before t_offset_us"):
        write_events(tmp_path / "a.h5", ev, t_offset_us=10**9)
    late = random_events(10, t0=2**33)
    with pytest.raises(EventFormatError, match="exceeds uint32"):
        write_events(tmp_path / "b.h5", late)
    with EventWriter(tmp_path / "c.h5", 480, 640) as w:
        w.append(ev[50:])
        with pytest.raises(EventFormatError, match="before the previous chunk"):
            w.append(ev[:50])
    assert not (tmp_path / "a.h5").exists() and not (tmp_path / "b.h5").exists()


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing.h5"):
        EventReader(tmp_path / "missing.h5")
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(DataFormatError, match="bad.h5: not a readable HDF5"):
        len(EventReader(bad))
    nog = tmp_path / "nogroup.h5"
    with h5py.File(nog, "w") as f:
        f.create_dataset("events/x", data=np.zeros(3, np.uint16))
    with pytest.raises(DataFormatError, match=r"missing dataset\(s\) \['events/y', 'events/p', 'events/t'\]"):
        read_events(nog)
    trunc = tmp_path / "trunc.h5"
    write_events(trunc, random_events(2000), compression=None)
    data = trunc.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError, match="trunc.h5"):
        read_events(trunc)
    ft = tmp_path / "float_t.h5"
    with h5py.File(ft, "w") as f:
        for k in ("x", "y", "p"):
            f.create_dataset(f"events/{k}", data=np.zeros(2, np.uint16))
        f.create_dataset("events/t", data=np.zeros(2, np.float64))
    with pytest.raises(DataFormatError, match="events/t has dtype float64"):
        read_events(ft)
    unsorted = tmp_path / "unsorted.h5"
    with h5py.File(unsorted, "w") as f:
        for k in ("x", "y", "p"):
            f.create_dataset(f"events/{k}", data=np.zeros(3, np.uint16))
        f.create_dataset("events/t", data=np.array([5, 3, 9], np.uint32))
    with pytest.raises(DataFormatError, match="timestamps must be sorted"):
        read_events(unsorted)


class _WindowDataset(Dataset):
    def __init__(self, path: Path) -> None:
        self.reader = EventReader(path)  # lazily opened: safe to pickle into workers

    def __len__(self) -> int:
        return 8

    def __getitem__(self, i: int) -> int:
        return len(self.reader.window(i * 100_000, (i + 1) * 100_000))


def test_dataloader_spawn_workers(tmp_path: Path) -> None:
    ev = random_events(4000, duration_us=800_000)
    path = write_events(tmp_path / "e.h5", ev)
    ds = _WindowDataset(path)
    len(ds.reader)  # opened in the parent: the handle must not travel to the workers
    loader = DataLoader(ds, batch_size=None, num_workers=2, multiprocessing_context=mp.get_context("spawn"))
    counts = list(loader)
    expected = [len(ev.slice_time(i * 100_000, (i + 1) * 100_000)) for i in range(8)]
    assert [int(c) for c in counts] == expected
