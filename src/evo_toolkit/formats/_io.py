"""Private helpers shared by the codecs: array coercion, file checks, OpenCV image I/O, lazy HDF5 readers.

Atomic writes come from :mod:`evo_toolkit.utils.io` (``write_text_atomic`` is re-exported here for
older imports).
"""

from __future__ import annotations

import os
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
import torch

from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import write_bytes_atomic, write_text_atomic

__all__ = [
    "H5_DAMAGE_ERRORS",
    "LazyH5File",
    "PathLike",
    "as_numpy",
    "check_array",
    "h5_damage",
    "imread_unchanged",
    "imwrite_png_atomic",
    "load_npy",
    "load_npz",
    "open_h5",
    "read_h5",
    "require_file",
    "search_sorted_column",
    "write_text_atomic",
]

PathLike = str | os.PathLike


def as_numpy(a: Any, name: str) -> np.ndarray:
    """Return ``a`` (numpy array, torch tensor or nested sequence) as a numpy array.

    Tensors are detached and copied to the host first (CUDA tensors included), so the result is never a
    view of a tensor that requires grad.
    """
    if isinstance(a, torch.Tensor):
        return a.detach().cpu().numpy()
    try:
        return np.asarray(a)
    except (TypeError, ValueError) as e:  # pragma: no cover - exotic inputs
        raise TypeError(f"{name}: cannot convert {type(a).__name__} to an array ({e})") from e


def require_file(path: PathLike) -> Path:
    """``Path(path)``; raises ``FileNotFoundError`` naming the file if it does not exist."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"file not found: {p}")
    return p


def imread_unchanged(path: PathLike) -> np.ndarray:
    """``cv2.imread(path, IMREAD_UNCHANGED)`` with typed errors (channels in OpenCV's BGR(A) order)."""
    p = require_file(path)
    buf = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise DataFormatError(f"{p}: not a readable image file (empty, truncated or unknown format)")
    return img


def imwrite_png_atomic(path: PathLike, img: np.ndarray) -> Path:
    """Encode ``img`` (OpenCV channel order) as PNG and write it to ``path`` atomically."""
    ok, enc = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:  # pragma: no cover - cv2 fails only on unsupported dtypes, checked by callers
        raise DataFormatError(
            f"{path}: OpenCV could not encode a {img.dtype} array of shape {img.shape} as PNG"
        )
    return write_bytes_atomic(path, enc.tobytes())


def check_array(a: np.ndarray, *, ndim: int, where: str, last: int | None = None) -> None:
    """Raise ``DataFormatError`` unless ``a`` has ``ndim`` dims (and ``a.shape[-1] == last`` if given)."""
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        want = f"{ndim} dims" + (f" with {last} channels" if last is not None else "")
        raise DataFormatError(f"{where}: array of shape {a.shape}, expected {want}")


#: What ``np.load(..., allow_pickle=False)`` raises on a damaged ``.npy``/``.npz`` (the header is parsed
#: with ``ast.literal_eval``, members are zip entries, compressed with zlib).
NPY_DAMAGE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, OSError, EOFError, SyntaxError, tokenize.TokenError, zipfile.BadZipFile, zlib.error,
    NotImplementedError, RecursionError, MemoryError,
)  # fmt: skip


def load_npy(path: PathLike) -> np.ndarray:
    """``np.load`` of a ``.npy`` array (no pickles); damaged files and ``.npz`` raise DataFormatError."""
    p = require_file(path)
    try:
        a = np.load(p, allow_pickle=False)
    except NPY_DAMAGE_ERRORS as e:
        raise DataFormatError(f"{p}: not a readable numpy .npy array ({type(e).__name__}: {e})") from e
    if not isinstance(a, np.ndarray):
        a.close()
        raise DataFormatError(f"{p}: an .npz archive, expected a numpy .npy array")
    return a


def load_npz(path: PathLike, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of an ``.npz`` archive (no pickles), each checked to be an array.

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: a damaged archive, not an ``.npz``, a missing key or a member that is not an array.
    """
    p = require_file(path)
    try:
        z = np.load(p, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise DataFormatError(f"{p}: not an .npz archive (expected keys {list(keys)})")
        with z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise DataFormatError(f"{p}: missing key(s) {missing} (have {sorted(z.files)})")
            out = {k: z[k] for k in keys}
    except NPY_DAMAGE_ERRORS as e:
        raise DataFormatError(f"{p}: not a readable .npz file ({type(e).__name__}: {e})") from e
    for k, v in out.items():
        if not isinstance(v, np.ndarray):
            raise DataFormatError(f"{p}: member {k!r} is not a numpy array")
    return out


def open_h5(path: PathLike) -> h5py.File:
    """Open an HDF5 file read-only; ``FileNotFoundError`` / ``DataFormatError`` naming the file."""
    p = require_file(path)
    try:
        return h5py.File(p, "r")
    except (OSError, RuntimeError, ValueError) as e:
        raise DataFormatError(f"{p}: not a readable HDF5 file ({e})") from e


#: What h5py raises on a damaged file (truncated, overwritten B-trees or headers): ``OSError`` for
#: data reads, ``RuntimeError`` for link lookups (``"key" in f``), ``KeyError`` for object headers.
H5_DAMAGE_ERRORS: tuple[type[BaseException], ...] = (OSError, RuntimeError, KeyError)


@contextmanager
def h5_damage(path: PathLike, what: str = "") -> Iterator[None]:
    """Turn h5py's errors on a damaged file inside the block into a :class:`DataFormatError` naming it.

    Only for blocks that look keys up with ``in`` first: a ``KeyError`` there comes from a damaged
    object header, not from a missing key.
    """
    try:
        yield
    except H5_DAMAGE_ERRORS as e:
        where = f" ({what})" if what else ""
        raise DataFormatError(f"{path}: damaged HDF5 file, cannot be read{where}: {e}") from e


@contextmanager
def read_h5(path: PathLike) -> Iterator[h5py.File]:
    """``with open_h5(path) as f`` whose h5py errors on a damaged file become a :class:`DataFormatError`."""
    with open_h5(path) as f, h5_damage(path):
        yield f


class LazyH5File:
    """Base of the windowed HDF5 readers (DSEC-layout events, MVSEC ``*_data.hdf5``).

    The file is opened read-only on first use (:meth:`_h5`), once per process, and the handle is dropped
    when the reader is pickled, so a reader built in the main process is safe inside DataLoader workers
    (fork or spawn). :meth:`close`, a ``with`` block or garbage collection close it; the next use opens
    it again. Subclasses validate the layout in :meth:`_on_open`.

    Args:
        path: the HDF5 file.
        missing: wording of the ``FileNotFoundError`` (``"<missing>: <path>"``).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: on first use, if it is not a readable HDF5 file (or :meth:`_on_open` rejects it).
    """

    def __init__(self, path: PathLike, missing: str = "file not found") -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{missing}: {self.path}")
        self._file: h5py.File | None = None

    def _on_open(self, f: h5py.File) -> None:
        """Check the layout of a freshly opened file (raise ``DataFormatError``); default: nothing."""

    def _h5(self) -> h5py.File:
        """The open handle (opened, and checked by :meth:`_on_open`, on first use)."""
        if self._file is None:
            f = open_h5(self.path)
            try:
                with h5_damage(self.path):
                    self._on_open(f)
            except BaseException:
                f.close()
                raise
            self._file = f
        return self._file

    def _read_rows(self, key: str, sel: Any) -> np.ndarray:
        """``file[key][sel]``; h5py's errors on a damaged file become a :class:`DataFormatError`."""
        with h5_damage(self.path, f"{key}[{sel}]"):
            return np.asarray(self._h5()[key][sel])

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_file"] = None
        return state

    def close(self) -> None:
        """Close the HDF5 handle (reopened on next use)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def search_sorted_column(
    read: Callable[[int, int], np.ndarray], lo: int, hi: int, value: int, block: int = 4096
) -> int:
    """Index of the first row in ``[lo, hi)`` of a sorted on-disk column whose value is ``>= value``.

    Bisects on single rows until at most ``block`` rows remain, then reads those rows at once, so a
    search over ``N`` rows reads about ``log2(N / block) + block`` values instead of the column.

    Args:
        read: ``read(i0, i1)`` returns rows ``[i0, i1)`` of the column as int64 (e.g. µs).
        lo: first row that may hold the answer.
        hi: one past the last row that may hold it.
        value: the value searched for.
        block: rows read at once at the end.

    Returns:
        The index in ``[lo, hi]`` (``hi`` when every row is smaller).

    Example:
        >>> col = np.array([0, 5, 5, 9, 12])
        >>> search_sorted_column(lambda a, b: col[a:b], 0, 5, 5, block=1)
        1
    """
    while hi - lo > block:
        mid = (lo + hi) // 2
        if int(read(mid, mid + 1)[0]) < value:
            lo = mid + 1
        else:
            hi = mid
    return lo + int(np.searchsorted(read(lo, hi), value, side="left"))
