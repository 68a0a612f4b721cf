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


def test_kill_9_then_rerun(tmp_path):
    x, y, t, p = _recording(tmp_path / "rec.raw", 100_000, seed=1)
    out = tmp_path / "events.h5"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_CONVERT, str(tmp_path / "rec.raw"), str(out)], env=env
    )
    deadline = time.time() + 120
    while time.time() < deadline and not _temporaries(out) and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(0.5)  # some chunks written (each append sleeps 50 ms: 100 appends in all)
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
    import resource, sys
    from evo_toolkit.jobs.convert import convert_events
    from evo_toolkit.formats.cameras import open_events
    open_events(sys.argv[1])  # imports and page cache warm before the baseline
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    info = convert_events(sys.argv[1], sys.argv[2], progress=False)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(info["num_events"], (after - before) / 1024)  # ru_maxrss is in KiB on Linux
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


def test_memory_bounded_small(tmp_path):
    assert _peak_growth(tmp_path, 300_000) < MEMORY_BOUND_MIB


@pytest.mark.slow
def test_memory_bounded_10m(tmp_path):
    # 10 M events are ~170 MB as arrays: a reader that loaded the recording would exceed the bound
    assert _peak_growth(tmp_path, 10_000_000) < MEMORY_BOUND_MIB
