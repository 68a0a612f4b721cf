"""Atomic writes: every file the toolkit writes goes through this module.

A writer never leaves a half-written file under the real name. The data goes to a temporary file in
the destination's folder (same file system, so the final rename is atomic), is flushed to disk with
``fsync``, and only then replaces the destination with :func:`os.replace`. If anything raises on the
way, the temporary file is deleted and an existing destination keeps its old content.

Temporary names are ``.<name>.<random>.tmp<suffix>``: hidden, unique per writer (two processes writing
the same destination do not collide; the last rename wins) and with the destination's suffix kept
(some writers pick the format from it). Files are created with the usual ``0o666 & ~umask`` mode.

The building blocks, from the most general to the most specific:

- :class:`AtomicPath` / :func:`atomic_path`: a temporary path that becomes the destination on
  ``commit()`` / at the end of a ``with`` block (for writers that want a file name, e.g. h5py).
- :func:`atomic_open`: a file object (text or binary).
- :func:`write_bytes_atomic`, :func:`write_text_atomic`, :func:`write_json_atomic`,
  :func:`save_npz_atomic`, :func:`torch_save_atomic`, :func:`save_figure_atomic`: one call per format.
- :func:`atomic_h5`: an ``h5py.File`` opened for writing on the temporary path.
- :func:`replace_dir`: put a finished folder in place of another one.

Example:
    >>> import json, os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> p = write_json_atomic(os.path.join(d, "a.json"), {"x": 1})
    >>> json.loads(p.read_text())
    {'x': 1}
    >>> try:
    ...     with atomic_open(p) as fh:
    ...         _ = fh.write("half")
    ...         raise RuntimeError("crash")
    ... except RuntimeError:
    ...     pass
    >>> json.loads(p.read_text())  # the old content is untouched
    {'x': 1}
    >>> sorted(os.listdir(d))  # and no temporary file is left behind
    ['a.json']
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    import h5py
    from matplotlib.figure import Figure

__all__ = [
    "AtomicPath",
    "atomic_h5",
    "atomic_open",
    "atomic_path",
    "replace_dir",
    "save_figure_atomic",
    "save_npz_atomic",
    "torch_save_atomic",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_text_atomic",
]

PathLike = str | os.PathLike


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    """Make a rename inside ``path`` durable (POSIX; a no-op where folders cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems without directory fsync
        pass
    finally:
        os.close(fd)


class AtomicPath:
    """A temporary file next to ``path`` that replaces ``path`` on :meth:`commit`.

    The temporary file is created (empty) at construction, so its name is reserved. Write it by name
    (:attr:`tmp`), then call :meth:`commit` (fsync + rename) or :meth:`abort` (delete). Used as a
    context manager it commits when the block ends normally and aborts when it raises.

    Args:
        path: the destination; missing parent folders are created.

    Attributes:
        path: the destination.
        tmp: the temporary file (same folder, hidden name, same suffix as ``path``).
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            tmp = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.tmp{self.path.suffix}")
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:  # pragma: no cover - 32 random bits collided
                continue
            os.close(fd)
            break
        self.tmp = tmp
        self._done = False

    def commit(self) -> Path:
        """Flush the temporary file to disk and rename it to :attr:`path`; returns :attr:`path`."""
        if self._done:
            raise RuntimeError(f"{self.path}: this atomic write was already committed or aborted")
        try:
            _fsync_file(self.tmp)
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._done = True
        _fsync_dir(self.path.parent)
        return self.path

    def abort(self) -> None:
        """Delete the temporary file; :attr:`path` keeps whatever it held before. Idempotent."""
        self._done = True
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> AtomicPath:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


@contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path; it replaces ``path`` when the block ends, is deleted if it raises.

    Example:
        >>> import tempfile
        >>> dst = Path(tempfile.mkdtemp()) / "out.bin"
        >>> with atomic_path(dst) as tmp:
        ...     _ = tmp.write_bytes(b"abc")
        >>> dst.read_bytes()
        b'abc'
    """
    with AtomicPath(path) as a:
        yield a.tmp


@contextmanager
def atomic_open(
    path: PathLike, mode: Literal["w", "wb"] = "w", encoding: str | None = "utf-8"
) -> Iterator[IO[Any]]:
    """Open a temporary file for writing; it replaces ``path`` when the block ends without error.

    Args:
        path: destination.
        mode: ``"w"`` (text, ``encoding``) or ``"wb"`` (binary).
        encoding: text encoding (ignored for ``"wb"``).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with AtomicPath(path) as a:
        with open(a.tmp, mode, encoding=None if mode == "wb" else encoding) as fh:
            yield fh


def write_bytes_atomic(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path`` as a :class:`~pathlib.Path`."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text_atomic(path: PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8 by default); returns the path."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def write_json_atomic(path: PathLike, obj: Any, *, indent: int | None = 2, sort_keys: bool = False) -> Path:
    """Write ``obj`` as JSON (with a final newline) to ``path`` atomically; returns the path.

    The object is serialised before the file is touched, so an unserialisable value raises
    ``TypeError`` without creating anything.
    """
    text = json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n"
    return write_text_atomic(path, text)


def save_npz_atomic(path: PathLike, arrays: Mapping[str, Any], *, compressed: bool = True) -> Path:
    """Write ``arrays`` (name -> array) as an ``.npz`` archive to ``path`` atomically.

    Unlike :func:`numpy.savez`, the name is used as given (no ``.npz`` is appended).

    Args:
        path: destination.
        arrays: the archive's members.
        compressed: ``np.savez_compressed`` (default) or ``np.savez``.
    """
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    with atomic_open(path, "wb") as fh:
        save(fh, **dict(arrays))
    return Path(path)


def torch_save_atomic(obj: Any, path: PathLike) -> Path:
    """``torch.save(obj, path)``, atomically (same argument order as ``torch.save``); returns the path."""
    import torch

    with atomic_open(path, "wb") as fh:
        torch.save(obj, fh)
    return Path(path)


def save_figure_atomic(fig: Figure, path: PathLike, **savefig_kwargs: Any) -> Path:
    """``fig.savefig(path, **savefig_kwargs)``, atomically; the format defaults to ``path``'s suffix."""
    savefig_kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, **savefig_kwargs)
    return Path(path)


@contextmanager
def atomic_h5(path: PathLike, **file_kwargs: Any) -> Iterator[h5py.File]:
    """Yield an ``h5py.File`` open for writing on a temporary path; it replaces ``path`` at the end.

    The file is closed before the rename; an exception inside the block closes and deletes it.

    Args:
        path: destination ``.h5`` file.
        **file_kwargs: passed to ``h5py.File`` (e.g. ``libver``).

    Example:
        >>> import tempfile, numpy as np
        >>> dst = Path(tempfile.mkdtemp()) / "a.h5"
        >>> with atomic_h5(dst) as f:
        ...     _ = f.create_dataset("x", data=np.arange(3))
        >>> import h5py
        >>> with h5py.File(dst, "r") as f:
        ...     f["x"][()].tolist()
        [0, 1, 2]
    """
    import h5py

    with AtomicPath(path) as a:
        with h5py.File(a.tmp, "w", **file_kwargs) as f:
            yield f


def replace_dir(src: PathLike, dst: PathLike) -> Path:
    """Move the finished folder ``src`` to ``dst``, replacing a folder already there.

    ``src`` and ``dst`` must be on the same file system. A missing ``dst`` is a single atomic rename.
    An existing ``dst`` is first renamed aside (``.<name>.<random>.old``), then ``src`` takes its
    place and the old folder is deleted, so ``dst`` is never a half-deleted mix of both.

    Returns:
        ``dst`` as a :class:`~pathlib.Path`.
    """
    src_p, dst_p = Path(src), Path(dst)
    if not src_p.is_dir():
        raise FileNotFoundError(f"folder not found: {src_p}")
    dst_p.parent.mkdir(parents=True, exist_ok=True)
    old: Path | None = None
    if dst_p.exists():
        old = dst_p.with_name(f".{dst_p.name}.{secrets.token_hex(4)}.old")
        os.replace(dst_p, old)
    try:
        os.replace(src_p, dst_p)
    except BaseException:
        if old is not None:
            os.replace(old, dst_p)
        raise
    _fsync_dir(dst_p.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return dst_p
