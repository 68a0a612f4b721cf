"""EVT 3.0 decoding in one compiled pass (numba); :meth:`Evt3Decoder._decode_numpy` is the reference.

Imported lazily by :class:`~evo_toolkit.formats.cameras.prophesee.Evt3Decoder` (``ImportError``
without numba; ``EVO_TOOLKIT_NUMBA=0`` disables it). Same semantics as the numpy decoder, word for
word: the state vector carries ``[th_seen, th_last, wraps, th_abs, time_low, y, base_x, polarity]``
between blocks (``th_abs = -1``: no time high yet), a time high that drops by more than 2048 steps
is a wrap, events before the first time high are skipped. Compiled once and cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["decode"]


@numba.njit(cache=True, nogil=True)
def _count(words: np.ndarray, th_abs0: int) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """(events, triggers, index of the first undefined word or -1)."""
    has_t = th_abs0 >= 0
    n_ev = 0
    n_tr = 0
    for i in range(words.shape[0]):
        w = np.int64(words[i])
        typ = w >> 12
        if typ == 0x8:
            has_t = True
        elif typ == 0x2:
            if has_t:
                n_ev += 1
        elif typ == 0x4 or typ == 0x5:  # vector of 12 (0x4) or 8 (0x5) pixels: count the set bits
            if has_t:
                m = w & (0xFFF if typ == 0x4 else 0xFF)
                while m:
                    n_ev += m & 1
                    m >>= 1
        elif typ == 0xA:
            if has_t:
                n_tr += 1
        elif typ == 0x0 or typ == 0x3 or typ == 0x6 or typ == 0x7 or typ == 0xE or typ == 0xF:
            pass
        else:
            return n_ev, n_tr, i
    return n_ev, n_tr, -1


@numba.njit(cache=True, nogil=True)
def _fill(words, state, x, y, t, p, tr_t, tr_id, tr_v):  # pragma: no cover - compiled
    th_seen, th_last, wraps, th_abs = state[0], state[1], state[2], state[3]
    tl, cy, base, pol = state[4], state[5], state[6], state[7]
    k = 0
    j = 0
    for word in words:
        w = np.int64(word)
        typ = w >> 12
        if typ == 0x8:
            v = w & 0xFFF
            prev = th_last if th_seen else v
            if prev - v > 2048:
                wraps += 1
            th_last = v
            th_seen = 1
            th_abs = v + wraps * 4096
        elif typ == 0x6:
            tl = w & 0xFFF
        elif typ == 0x0:
            cy = w & 0x7FF
        elif typ == 0x3:
            base = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 0x2:
            if th_abs >= 0:
                x[k] = w & 0x7FF
                y[k] = cy
                t[k] = (th_abs << 12) | tl
                p[k] = 1 if (w >> 11) & 1 else -1
                k += 1
        elif typ == 0x4 or typ == 0x5:
            nb = 12 if typ == 0x4 else 8
            m = w & (0xFFF if typ == 0x4 else 0xFF)
            if th_abs >= 0:
                tt = (th_abs << 12) | tl
                for b in range(nb):
                    if (m >> b) & 1:
                        x[k] = base + b
                        y[k] = cy
                        t[k] = tt
                        p[k] = 1 if pol else -1
                        k += 1
            base += nb
        elif typ == 0xA:
            if th_abs >= 0:
                tr_t[j] = (th_abs << 12) | tl
                tr_id[j] = (w >> 8) & 0xF
                tr_v[j] = w & 1
                j += 1
    state[0], state[1], state[2], state[3] = th_seen, th_last, wraps, th_abs
    state[4], state[5], state[6], state[7] = tl, cy, base, pol


def decode(words: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, ...] | int:
    """Decode uint16 ``words`` from ``state`` (int64 (8,), updated in place).

    Returns:
        ``(x, y, t, p, trigger_t, trigger_id, trigger_value)`` or, for an undefined word type, the
        index of the first such word (the state is then left unchanged).
    """
    n_ev, n_tr, bad = _count(words, int(state[3]))
    if bad >= 0:
        return bad
    x = np.empty(n_ev, np.int32)
    y = np.empty(n_ev, np.int32)
    t = np.empty(n_ev, np.int64)
    p = np.empty(n_ev, np.int8)
    tr_t = np.empty(n_tr, np.int64)
    tr_id = np.empty(n_tr, np.uint8)
    tr_v = np.empty(n_tr, np.uint8)
    _fill(words, state, x, y, t, p, tr_t, tr_id, tr_v)
    return x, y, t, p, tr_t, tr_id, tr_v
