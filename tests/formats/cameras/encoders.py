"""Test-side encoders written from the published format layouts (vectorised numpy).

They build camera files byte by byte so the readers are checked against the specs, not against
themselves: every word is assembled here from its bit fields.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _interleave(flags: list[np.ndarray], words: list[np.ndarray], dtype: str) -> np.ndarray:
    """Per event, emit ``words[k][i]`` where ``flags[k][i]`` (in the order of ``flags``)."""
    n = flags[0].shape[0]
    counts = np.sum(np.stack(flags), axis=0)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.zeros(int(counts.sum()), dtype)
    pos = start.copy()
    for f, w in zip(flags, words):
        out[pos[f]] = w[f]
        pos = pos + f
    assert (pos == start + counts).all() and n == counts.shape[0]
    return out


def _changed(v: np.ndarray) -> np.ndarray:
    c = np.ones(v.shape[0], bool)
    c[1:] = v[1:] != v[:-1]
    return c


def evt3_words(x, y, t, p) -> np.ndarray:
    """EVT 3.0: TIME_HIGH / TIME_LOW / ADDR_Y when they change, then one EVT_ADDR_X per event."""
    x, y, t, p = (np.asarray(a, np.int64) for a in (x, y, t, p))
    high, low = (t >> 12) & 0xFFF, t & 0xFFF
    always = np.ones(t.shape[0], bool)
    return _interleave(
        [_changed(t >> 12), _changed(t), _changed(y) | _changed(t), always],
        [0x8000 | high, 0x6000 | low, 0x0000 | y, 0x2000 | ((p > 0) << 11) | x],
        "<u2",
    )


def evt2_words(x, y, t, p) -> np.ndarray:
    """EVT 2.0: EVT_TIME_HIGH (t >> 6) when it changes, then CD_ON / CD_OFF with the 6 low bits."""
    x, y, t, p = (np.asarray(a, np.int64) for a in (x, y, t, p))
    th = (t >> 6) & 0x0FFFFFFF
    cd = ((p > 0).astype(np.int64) << 28) | ((t & 0x3F) << 22) | (x << 11) | y
    return _interleave([_changed(t >> 6), np.ones(t.shape[0], bool)], [(0x8 << 28) | th, cd], "<u4")


def evt21_words(x, y, t, p) -> np.ndarray:
    """EVT 2.1 (little-endian 64-bit words): one vector word per event, mask bit 0 set."""
    x, y, t, p = (np.asarray(a, np.int64) for a in (x, y, t, p))
    th = ((0x8 << 28) | ((t >> 6) & 0x0FFFFFFF)).astype(np.uint64) << np.uint64(32)
    cd_hi = ((p > 0).astype(np.int64) << 28) | ((t & 0x3F) << 22) | (x << 11) | y
    cd = (cd_hi.astype(np.uint64) << np.uint64(32)) | np.uint64(1)
    return _interleave([_changed(t >> 6), np.ones(t.shape[0], bool)], [th, cd], "<u8")


def evt21_legacy(words: np.ndarray) -> bytes:
    """The IMX636 order of 64-bit words: the high 32 bits first."""
    w = np.asarray(words, np.uint64)
    halves = np.stack([(w >> np.uint64(32)).astype("<u4"), (w & np.uint64(0xFFFFFFFF)).astype("<u4")], 1)
    return halves.tobytes()


def write_raw(path: Path, words: np.ndarray | bytes, header: str) -> Path:
    """A RAW file: ``header`` lines (each given without the leading ``% ``), ``% end``, the words."""
    text = "".join(f"% {line}\n" for line in header.splitlines() if line) + "% end\n"
    data = words if isinstance(words, bytes) else np.asarray(words).tobytes()
    path.write_bytes(text.encode() + data)
    return path


def write_dat(
    path: Path, x, y, t, p, height: int | None = 480, width: int | None = 640, version: int = 2
) -> Path:
    """A DAT file (CD events, 8-byte records)."""
    x, y = (np.asarray(a, np.uint32) for a in (x, y))
    p = (np.asarray(p) > 0).astype(np.uint32)
    if version == 1:
        data = x | (y << np.uint32(9)) | ((p > 0).astype(np.uint32) << np.uint32(17))
    else:
        data = x | (y << np.uint32(14)) | ((p > 0).astype(np.uint32) << np.uint32(28))
    rec = np.stack([np.asarray(t, np.uint64).astype(np.uint32), data], 1).astype("<u4")
    head = "% Data file containing CD events\n" + f"% Version {version}\n"
    if height is not None:
        head += f"% Width {width}\n% Height {height}\n"
    path.write_bytes(head.encode() + bytes([0x0C, 8]) + rec.tobytes())
    return path


def libcaer_cmp_words(x, y, t_offset_us, p) -> np.ndarray:
    """event_camera_codecs ``libcaer_cmp``: TIME_HIGH/TIME_LOW/ADDR_X when they change, ADDR_Y per event."""
    x, y, t, p = (np.asarray(a, np.int64) for a in (x, y, t_offset_us, p))
    always = np.ones(t.shape[0], bool)
    return _interleave(
        [_changed(t >> 12), _changed(t), _changed(x) | _changed(t), always],
        [
            (0 << 12) | ((t >> 12) & 0xFFF),
            (1 << 12) | (t & 0xFFF),
            (2 << 12) | x,
            (3 << 12) | ((p > 0) << 11) | y,
        ],
        "<u2",
    )


def libcaer_records(x, y, t_us, p) -> np.ndarray:
    """event_camera_codecs ``libcaer``: ``uint32 data (x << 17 | y << 2 | p << 1 | valid), int32 µs``."""
    x, y = (np.asarray(a, np.uint32) for a in (x, y))
    p = (np.asarray(p) > 0).astype(np.uint32)
    data = (
        (x << np.uint32(17))
        | (y << np.uint32(2))
        | ((p > 0).astype(np.uint32) << np.uint32(1))
        | np.uint32(1)
    )
    return np.stack([data, np.asarray(t_us, np.int64).astype(np.uint32)], 1).astype("<u4")


def mono_words(x, y, t_offset, p) -> np.ndarray:
    """event_camera_codecs ``mono``: ``p << 63 | y << 48 | x << 32 | t`` (t in the time-base unit)."""
    x, y, t = (np.asarray(a, np.uint64) for a in (x, y, t_offset))
    pol = (np.asarray(p) > 0).astype(np.uint64)
    return ((pol << np.uint64(63)) | (y << np.uint64(48)) | (x << np.uint64(32)) | t).astype("<u8")
