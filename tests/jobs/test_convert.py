from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from evo_toolkit.cli import main
from evo_toolkit.events.h5 import EventReader, read_events
from evo_toolkit.jobs.convert import _temporaries, convert_events, remove_stale_temporaries
from evo_toolkit.utils.errors import DataFormatError
from formats.cameras.encoders import evt3_words, write_raw  # tests/ is on sys.path (conftest)

H, W = 480, 640


def _recording(path: Path, n: int, seed: int = 0, t0: int = 123_456) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(0, 3, n))
    x, y, p = rng.integers(0, W, n), rng.integers(0, H, n), rng.choice([-1, 1], n)
    write_raw(path, evt3_words(x, y, t, p), f"format EVT3;height={H};width={W}")
    return x, y, t, p


def _no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if ".tmp" in p.name or p.name.endswith(".lock")]


def test_round_trip_and_window(tmp_path):
    x, y, t, p = _recording(tmp_path / "rec.raw", 30_000)
    out = tmp_path / "events.h5"
    info = convert_events(tmp_path / "rec.raw", out, chunk_events=7_000, progress=False)
    assert info["num_events"] == len(t) and info["t_offset_us"] == t[0]
    ev = read_events(out)
    assert (ev.height, ev.width) == (H, W)
    np.testing.assert_array_equal(ev.t.numpy(), t)
    np.testing.assert_array_equal(ev.x.numpy(), x)
    np.testing.assert_array_equal(ev.p.numpy(), p)
    t0, t1 = int(t[1000]), int(t[20_000])
    assert main(["convert", str(tmp_path / "rec.raw"), str(out), "--t-start", str(t0), "--t-end", str(t1),
                 "--overwrite"]) == 0  # fmt: skip
    ev = read_events(out)
    keep = (t >= t0) & (t < t1)
    np.testing.assert_array_equal(ev.t.numpy(), t[keep])
    assert EventReader(out).t_offset_us == t[keep][0]
    assert _no_temporaries(tmp_path)


def test_exception_leaves_nothing(tmp_path, capsys):
    _recording(tmp_path / "rec.raw", 1000)
    data = (tmp_path / "rec.raw").read_bytes()
    (tmp_path / "bad.raw").write_bytes(data[:-600] + b"\x00\x90" + data[-598:])  # an undefined word type
    out = tmp_path / "events.h5"
    with pytest.raises(DataFormatError, match="type 0x9"):
        convert_events(tmp_path / "bad.raw", out, chunk_events=100, progress=False)
    assert not out.exists() and _no_temporaries(tmp_path)
    (tmp_path / "e.txt").write_text("0.1 1 1 1\n")
    assert main(["convert", str(tmp_path / "e.txt"), str(out)]) == 2
    assert "--height/--width" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "e.txt"), str(out), "--height", "4", "--width", "4"]) == 0
    with pytest.raises(FileExistsError):
        convert_events(tmp_path / "e.txt", out, 4, 4, progress=False)


_SLOW_CONVERT = textwrap.dedent(
    """
    import sys, time
    from evo_toolkit.events import h5
    append = h5.EventWriter.append
    def slow(self, ev):
        append(self, ev)
        time.sleep(0.05)
    h5.EventWriter.append = slow
    from evo_toolkit.jobs.convert import convert_events
    convert_events(sys.argv[1], sys.argv[2], chunk_events=1_000, progress=False)
    """
)


def test_rerun_removes_a_dead_runs_temporary_file(tmp_path):
    # what kill -9 leaves (the slow test below really kills a conversion): a hidden temporary file of
    # the writer and the lock file, no output
    x, y, t, p = _recording(tmp_path / "rec.raw", 5_000)
    out = tmp_path / "events.h5"
    (tmp_path / ".events.h5.0badc0de.tmp.h5").write_bytes(b"\x89HDF half written")
    (tmp_path / ".events.h5.lock").touch()
    convert_events(tmp_path / "rec.raw", out, progress=False)
    assert _no_temporaries(tmp_path)
    np.testing.assert_array_equal(read_events(out).t.numpy(), t)


@pytest.mark.slow
def test_kill_9_then_rerun(tmp_path):
    x, y, t, p = _recording(tmp_path / "rec.raw", 60_000, seed=1)
    out = tmp_path / "events.h5"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_CONVERT, str(tmp_path / "rec.raw"), str(out)], env=env
    )
    deadline = time.time() + 120
    while time.time() < deadline and not _temporaries(out) and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(0.3)  # some chunks written (each append sleeps 50 ms: 60 appends in all)
    assert proc.poll() is None, "the conversion ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and _temporaries(out)  # killed half-way: nothing under the output's name
    convert_events(tmp_path / "rec.raw", out, chunk_events=50_000, progress=False)
    assert _no_temporaries(tmp_path)  # the dead run's temporary file is gone
    ev = read_events(out)
    np.testing.assert_array_equal(ev.t.numpy(), t)
    np.testing.assert_array_equal(ev.x.numpy(), x)
    assert remove_stale_temporaries(out) == []


_MEASURE = textwrap.dedent(
    """
    import os, sys, threading, time
    from evo_toolkit.jobs.convert import convert_events
    from evo_toolkit.formats.cameras import open_events
    PAGE = os.sysconf("SC_PAGE_SIZE")
    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * PAGE
    next(open_events(sys.argv[1]).iter_chunks(1000))  # imports (numba kernel too) before the baseline
    before, peak, done = rss(), [0], threading.Event()
    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], rss())
            time.sleep(0.005)
    th = threading.Thread(target=sample)
    th.start()
    info = convert_events(sys.argv[1], sys.argv[2], progress=False)
    done.set()
    th.join()
    print(info["num_events"], (max(peak[0], rss()) - before) / 2**20)
    """
)
#: Peak resident-memory growth allowed for a conversion (MiB), whatever the recording's length.
MEMORY_BOUND_MIB = 200


def _peak_growth(tmp_path: Path, n: int) -> float:
    _recording(tmp_path / "rec.raw", n, seed=2)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(tmp_path / "rec.raw"), str(tmp_path / "o.h5")],
        env=env, capture_output=True, text=True, check=True, timeout=600,
    )  # fmt: skip
    count, growth = res.stdout.split()
    assert int(count) == n
    return float(growth)


def _traced_peak(tmp_path: Path, n: int) -> int:
    import tracemalloc

    _recording(tmp_path / f"rec{n}.raw", n, seed=3)
    tracemalloc.start()
    try:
        convert_events(tmp_path / f"rec{n}.raw", tmp_path / f"o{n}.h5", chunk_events=100_000, progress=False)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_does_not_grow_with_length(tmp_path):
    # numpy's allocations are traced: streaming keeps the peak flat when the recording is 5x longer
    small, large = _traced_peak(tmp_path, 200_000), _traced_peak(tmp_path, 1_000_000)
    assert large < 1.3 * small + 4 * 2**20, (small, large)


@pytest.mark.slow
def test_memory_bounded_10m(tmp_path):
    # 10 M events are ~170 MB as arrays (x, y int32, t int64, p int8): loading the recording would not fit
    assert _peak_growth(tmp_path, 10_000_000) < MEMORY_BOUND_MIB
