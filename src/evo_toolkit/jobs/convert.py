"""``evo-toolkit convert``: a camera recording -> a DSEC-layout ``events.h5``, streamed and atomic.

The input is read chunk by chunk (:func:`evo_toolkit.formats.cameras.open_events`) and appended to
:class:`~evo_toolkit.events.h5.EventWriter`, so memory stays bounded by a few chunks whatever the
recording's length. The writer fills a hidden temporary file next to ``OUT`` and renames it only
when every event is written: a conversion killed half-way (even by ``kill -9``) never leaves a file
under the output's name. A conversion holds an advisory lock (``flock`` on ``.<OUT name>.lock``,
released by the kernel when the process dies) while it runs; the next run takes the lock, deletes
the temporary files the dead run left and starts again from the beginning.
"""

from __future__ import annotations

import fcntl
import os
import re
from pathlib import Path
from typing import Any, Literal

__all__ = ["convert_command", "convert_events", "remove_stale_temporaries"]


def _temporaries(out: Path) -> list[Path]:
    """Temporary files of writers of ``out`` (``.<name>.<hex>.tmp<suffix>``, or ``<name>.tmp-<pid>``)."""
    pattern = re.compile(
        rf"(\.{re.escape(out.name)}\.[0-9a-f]+\.tmp{re.escape(out.suffix)}|{re.escape(out.name)}\.tmp-\d+)"
    )
    if not out.parent.is_dir():
        return []
    return [p for p in out.parent.iterdir() if pattern.fullmatch(p.name)]


def _lock(out: Path) -> tuple[int, Path]:
    lock = out.with_name(f".{out.name}.lock")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RuntimeError(f"{out}: another conversion is writing this file (lock {lock} is held)") from None
    return fd, lock


def remove_stale_temporaries(out: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that killed conversions of ``out`` left; returns what was deleted.

    Takes the conversion lock of ``out`` first, so files of a conversion still running are kept
    (``RuntimeError`` then).
    """
    out = Path(out)
    fd, lock = _lock(out)
    try:
        removed = _temporaries(out)
        for p in removed:
            p.unlink(missing_ok=True)
    finally:
        lock.unlink(missing_ok=True)
        os.close(fd)
    return removed


def convert_events(
    src: str | os.PathLike,
    out: str | os.PathLike,
    height: int | None = None,
    width: int | None = None,
    t_start_us: int | None = None,
    t_end_us: int | None = None,
    chunk_events: int = 1_000_000,
    compression: Literal["blosc-zstd"] | None = "blosc-zstd",
    progress: bool = True,
    overwrite: bool = False,
    **options: Any,
) -> dict[str, Any]:
    """Convert a camera recording to a DSEC-layout ``events.h5`` (atomic, bounded memory).

    Args:
        src: the recording (any format :func:`~evo_toolkit.formats.cameras.open_events` reads).
        out: the ``.h5`` to write.
        height: sensor height, when the recording does not state it (with ``width``).
        width: sensor width.
        t_start_us: keep events with ``t >= t_start_us`` (the recording's µs clock); ``None``: all.
        t_end_us: keep events with ``t < t_end_us``; ``None``: all.
        chunk_events: events read and written per step (memory scales with it).
        compression: ``"blosc-zstd"`` (as DSEC) or ``None``.
        progress: show a tqdm bar (events written).
        overwrite: replace an existing ``out`` (default: refuse).
        **options: reader options (``encoding``, ``topic``, ``time_unit``...).

    Returns:
        ``{"output", "format", "num_events", "height", "width", "t_offset_us", "t_start_us",
        "t_end_us"}`` (``t_*`` absolute µs of the first / last event written, ``None`` if none).

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is false.
        DataFormatError: a malformed recording (nothing is written under ``out`` then).
        RuntimeError: another conversion to ``out`` is running.
    """
    from tqdm.auto import tqdm

    from evo_toolkit.events.h5 import EventWriter
    from evo_toolkit.formats.cameras import open_events

    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite (--overwrite) to replace it")
    if t_start_us is not None and t_end_us is not None and t_end_us <= t_start_us:
        raise ValueError(f"t_end_us = {t_end_us} must be greater than t_start_us = {t_start_us}")
    reader = open_events(src, height, width, **options)
    h, w = reader.sensor_size
    lock_fd, lock = _lock(out)
    for stale in _temporaries(out):  # left by a killed conversion (we hold the lock: none is running)
        stale.unlink(missing_ok=True)
    writer: EventWriter | None = None
    first: int | None = None
    last: int | None = None
    bar = tqdm(desc=f"{Path(src).name} -> {out.name}", unit="ev", unit_scale=True, disable=not progress)
    try:
        for ev in reader.iter_chunks(chunk_events, t_start_us, t_end_us):
            if writer is None:
                first = int(ev.t[0])
                writer = EventWriter(out, h, w, t_offset_us=first, compression=compression)
            writer.append(ev)
            last = int(ev.t[-1])
            bar.update(len(ev))
        if writer is None:  # no event in range: an empty, valid file
            writer = EventWriter(out, h, w, t_offset_us=0, compression=compression)
        n = len(writer)
        writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        bar.close()
        lock.unlink(missing_ok=True)
        os.close(lock_fd)
    return {
        "output": str(out),
        "format": reader.format_name,
        "num_events": n,
        "height": h,
        "width": w,
        "t_offset_us": first or 0,
        "t_start_us": first,
        "t_end_us": last,
    }


def convert_command(
    input: str,  # noqa: A002 - the command's positional argument
    output: str,
    height: int | None = None,
    width: int | None = None,
    t_start: int | None = None,
    t_end: int | None = None,
    topic: str | None = None,
    encoding: str | None = None,
    time_unit: str | None = None,
    compression: Literal["blosc-zstd"] | None = "blosc-zstd",
    overwrite: bool = False,
) -> dict[str, Any]:
    """``evo-toolkit convert``: :func:`convert_events` with the command's options, one line printed."""
    given = {"topic": topic, "encoding": encoding, "time_unit": time_unit}
    options = {k: v for k, v in given.items() if v is not None}
    r = convert_events(
        input,
        output,
        height=height,
        width=width,
        t_start_us=t_start,
        t_end_us=t_end,
        compression=compression,
        overwrite=overwrite,
        **options,
    )
    print(
        f"{r['output']}: {r['num_events']:,} events from a {r['format']} file, "
        f"{r['height']}x{r['width']} (height x width), t_offset {r['t_offset_us']} µs"
    )
    return r
