"""Camera-file decoding throughput (million events/s): our readers vs the libraries, on the same files.

One run per candidate (after one warm-up), same file, same machine; the ratio printed is
candidate / ours (> 1: the candidate is faster). Every candidate's output is checked against ours
(event count and timestamp sum). Candidates that are not installed are skipped.

* Prophesee EVT 3.0 / EVT 2.0 RAW and DAT: ``evo_toolkit`` (numpy) vs ``faery`` (Rust, LGPL-3.0:
  not a dependency, hence our own decoder) and ``evlib`` (Rust, MIT, pulls polars/pyarrow).
* AEDAT4: ``aedat`` (Rust, MIT; what :mod:`evo_toolkit.formats.cameras.aedat4` uses) vs ``faery``
  and ``dv-processing`` (iniVation, Apache-2.0).
* ROS 2 bag (MCAP) of ``dvs_msgs/EventArray``: our numpy parse of the serialised array vs
  ``rosbags``' own deserialiser (one Python object per event).

    python benchmarks/bench_camera_readers.py                 # 2 M events
    python benchmarks/bench_camera_readers.py --events 10000000 --json out.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from evo_toolkit.formats.cameras import open_events


def _load_encoders():
    """The tests' spec encoders (tests/formats/cameras/encoders.py), loaded from their file."""
    path = Path(__file__).resolve().parents[1] / "tests" / "formats" / "cameras" / "encoders.py"
    spec = importlib.util.spec_from_file_location("camera_encoders", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


enc = _load_encoders()
evt2_words, evt3_words, write_dat, write_raw = enc.evt2_words, enc.evt3_words, enc.write_dat, enc.write_raw

H, W = 720, 1280


def _have(name: str) -> bool:
    return importlib.util.find_spec(name) is not None


def _time(fn: Callable[[], tuple[int, int]]) -> tuple[float, int, int]:
    fn()
    t0 = time.perf_counter()
    n, tsum = fn()
    return time.perf_counter() - t0, n, tsum


def ours(path: Path) -> Callable[[], tuple[int, int]]:
    def run() -> tuple[int, int]:
        n = s = 0
        for ev in open_events(path).iter_chunks(1_000_000):
            n += len(ev)
            s += int(ev.t.sum())
        return n, s

    return run


def faery_raw(path: Path, kind: str) -> Callable[[], tuple[int, int]]:
    import faery

    def run() -> tuple[int, int]:
        n = s = 0
        if kind == "dat":
            with faery.dat.Decoder(path, None, None) as d:
                for ev in d:
                    n, s = n + len(ev), s + int(ev["t"].astype(np.int64).sum())
        elif kind == "aedat4":
            with faery.aedat.Decoder(path) as d:
                for track, ev in d:
                    if track.data_type == "events":
                        n, s = n + len(ev), s + int(ev["t"].astype(np.int64).sum())
        else:
            with faery.evt.Decoder(path, None, None) as d:
                for packet in d:
                    if "events" in packet:
                        ev = packet["events"]
                        n, s = n + len(ev), s + int(ev["t"].astype(np.int64).sum())
        return n, s

    return run


def evlib_raw(path: Path) -> Callable[[], tuple[int, int]]:
    import evlib

    def run() -> tuple[int, int]:
        df = evlib.load_events(str(path)).collect()
        t = df["t"].dt.total_microseconds().to_numpy() if df["t"].dtype != int else df["t"].to_numpy()
        return len(df), int(np.asarray(t, np.int64).sum())

    return run


def aedat_lib(path: Path) -> Callable[[], tuple[int, int]]:
    import aedat

    def run() -> tuple[int, int]:
        n = s = 0
        for packet in aedat.Decoder(str(path)):
            if "events" in packet:
                ev = packet["events"]
                n, s = n + len(ev), s + int(ev["t"].astype(np.int64).sum())
        return n, s

    return run


def dv_processing(path: Path) -> Callable[[], tuple[int, int]]:
    import dv_processing as dv

    def run() -> tuple[int, int]:
        rec = dv.io.MonoCameraRecording(str(path))
        n = s = 0
        while rec.isRunning():
            batch = rec.getNextEventBatch()
            if batch is not None and batch.size():
                arr = batch.numpy()
                n, s = n + len(arr), s + int(arr["timestamp"].astype(np.int64).sum())
        return n, s

    return run


def rosbags_deserialise(path: Path) -> Callable[[], tuple[int, int]]:
    from rosbags.highlevel import AnyReader

    from evo_toolkit.formats.cameras.rosbag import event_typestore

    store = event_typestore()

    def run() -> tuple[int, int]:
        n = s = 0
        with AnyReader([path], default_typestore=store) as reader:
            for conn, _, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                n += len(msg.events)
                s += sum(e.ts.sec * 1_000_000 + e.ts.nanosec // 1000 for e in msg.events)
        return n, s

    return run


def _files(d: Path, n: int) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.integers(0, 3, n)) + 1_000
    x, y, p = rng.integers(0, W, n), rng.integers(0, H, n), rng.choice([-1, 1], n)
    files = {
        "EVT 3.0": write_raw(
            d / "r3.raw", evt3_words(x, y, t, p), f"evt 3.0\nformat EVT3;height={H};width={W}"
        ),
        "EVT 2.0": write_raw(
            d / "r2.raw", evt2_words(x, y, t, p), f"evt 2.0\nformat EVT2;height={H};width={W}"
        ),
        "DAT": write_dat(d / "d.dat", x, y, t, p, H, W),
    }
    if _have("faery"):
        import faery

        ev = np.zeros(n, faery.EVENTS_DTYPE)
        ev["t"], ev["x"], ev["y"], ev["on"] = t + 1_700_000_000_000_000, x, y, p > 0
        faery.events_stream_from_array(ev, dimensions=(W, H)).to_file(d / "a.aedat4", compression=("lz4", 1))
        files["AEDAT4 (lz4)"] = d / "a.aedat4"
    if _have("rosbags"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        from evo_toolkit.formats.cameras.rosbag import event_typestore

        store = event_typestore()
        Ev, Arr = store.types["dvs_msgs/msg/Event"], store.types["dvs_msgs/msg/EventArray"]
        T, Hd = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
        m = min(n, 200_000)  # building the messages is Python-object heavy
        with Writer(d / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conn = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=store)
            for k, i0 in enumerate(range(0, m, 5_000)):
                events = [
                    Ev(
                        x=int(x[i]),
                        y=int(y[i]),
                        ts=T(sec=int(t[i] // 10**6), nanosec=int(t[i] % 10**6) * 1000),
                        polarity=bool(p[i] > 0),
                    )
                    for i in range(i0, min(m, i0 + 5_000))
                ]
                msg = Arr(
                    header=Hd(stamp=T(sec=k, nanosec=0), frame_id="cam"), height=H, width=W, events=events
                )
                w.write(conn, k + 1, store.serialize_cdr(msg, "dvs_msgs/msg/EventArray"))
        files["ROS 2 MCAP dvs_msgs"] = d / "bag"
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=int, default=2_000_000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = _files(Path(tmp), args.events)
        for name, path in files.items():
            cands: dict[str, Callable[[], tuple[int, int]]] = {}
            if name.startswith(("EVT", "DAT")):
                if _have("faery"):
                    cands["faery"] = faery_raw(path, "dat" if name == "DAT" else "raw")
                if _have("evlib"):
                    cands["evlib"] = evlib_raw(path)
            elif name.startswith("AEDAT4"):
                cands["aedat (library alone)"] = aedat_lib(path)
                if _have("faery"):
                    cands["faery"] = faery_raw(path, "aedat4")
                if _have("dv_processing"):
                    cands["dv-processing"] = dv_processing(path)
            else:
                cands["rosbags deserialise"] = rosbags_deserialise(path)
            our_name = "evo_toolkit (aedat)" if name.startswith("AEDAT4") else "evo_toolkit"
            base_s, n, tsum = _time(ours(path))
            print(f"{name}: {n:,} events, {our_name}: {n / base_s / 1e6:.1f} M ev/s ({base_s:.3f} s)")
            row = {"file": name, "events": n, "ours_s": base_s, "candidates": {}}
            for cname, fn in cands.items():
                try:
                    s, cn, ct = _time(fn)
                except Exception as e:  # noqa: BLE001 - a candidate that cannot read the file is reported
                    print(f"    {cname:20s} failed: {type(e).__name__}: {e}")
                    continue
                agree = "same events" if (cn, ct) == (n, tsum) else f"DIFFERENT ({cn:,} events)"
                print(f"    {cname:20s} {cn / s / 1e6:7.1f} M ev/s  ratio {base_s / s:5.2f}  ({agree})")
                row["candidates"][cname] = {"seconds": s, "ratio_vs_ours": base_s / s, "agree": agree}
            rows.append(row)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
