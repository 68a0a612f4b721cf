"""``evo-toolkit convert``: a camera recording -> a DSEC-layout ``events.h5``, streamed and atomic.

The input is read chunk by chunk (:func:`evo_toolkit.formats.cameras.open_events`) and appended to
:class:`~evo_toolkit.events.h5.EventWriter`, so memory stays bounded by a few chunks whatever the
recording's length. The writer fills ``<OUT>.tmp-<pid>`` and renames it to ``OUT`` only when every
event is written: a conversion killed half-way (even by ``kill -9``) never leaves a file under the
output's name, and the next run deletes the temporary files that dead conversions left and starts
again from the beginning.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Literal

__all__ = ["convert_events", "remove_stale_temporaries"]


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - another user's live process
        return True
    return True


def remove_stale_temporaries(out: str | os.PathLike) -> list[Path]:
    """Delete ``<out>.tmp-<pid>`` files whose writing process is gone; returns what was deleted."""
    out = Path(out)
    removed = []
    pattern = re.compile(re.escape(out.name) + r"\.tmp-(\d+)$")
    if not out.parent.is_dir():
        return removed
    for p in out.parent.iterdir():
        m = pattern.fullmatch(p.name)
        if m and not _pid_alive(int(m.group(1))):
            p.unlink(missing_ok=True)
            removed.append(p)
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
    """
    from tqdm.auto import tqdm

    from evo_toolkit.events.h5 import EventWriter
    from evo_toolkit.formats.cameras import open_events

    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite (--overwrite) to replace it")
    if t_start_us is not None and t_end_us is not None and t_end_us <= t_start_us:
        raise ValueError(f"t_end_us = {t_end_us} must be greater than t_start_us = {t_start_us}")
    remove_stale_temporaries(out)
    reader = open_events(src, height, width, **options)
    h, w = reader.sensor_size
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
