r"""The files event cameras write, read into :class:`~evo_toolkit.events.Events` (pure codecs).

One entry point, :func:`open_events`, picks the reader from the file's magic bytes and suffix:

========================  ==========================================  ===========================
format                    files                                       decoded by
========================  ==========================================  ===========================
Prophesee RAW             ``.raw`` (EVT 2.0, EVT 2.1, EVT 3.0)        this package (numpy)
Prophesee DAT             ``.dat`` (CD / 2D events, versions 1 and 2)  this package (numpy)
iniVation AEDAT 4.0       ``.aedat4`` (DVXplorer, DAVIS346...)         ``aedat`` (extra)
ROS 1 bag                 ``.bag``                                    ``rosbags`` (extra) + numpy
ROS 2 bag                 folder with ``metadata.yaml``, ``.db3``,     ``rosbags`` (extra) + numpy
                          ``.mcap``
text                      ``.txt`` (RPG ``t x y p``, seconds), ``.csv``  numpy
DSEC-layout HDF5          ``.h5`` / ``.hdf5``                          :mod:`evo_toolkit.events.h5`
========================  ==========================================  ===========================

ROS messages: ``dvs_msgs/EventArray``, ``prophesee_event_msgs/EventArray``,
``event_camera_msgs/EventPacket`` (encodings ``evt3``, ``libcaer_cmp``, ``libcaer``, ``mono``,
``trigger``). The optional extra is ``pip install evo_toolkit[cameras]``; a reader whose library
is missing raises :class:`MissingExtraError` naming it. Every malformed file ends in a
:class:`~evo_toolkit.utils.errors.DataFormatError` naming the file, the field and what was
expected. ``docs/camera_formats.md`` describes the formats.

Example:
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "events.txt")
    >>> _ = open(p, "w").write("4 3\n0.5 1 2 1\n0.75 3 0 0\n")
    >>> reader = open_events(p)
    >>> reader.format_name, reader.sensor_size, reader.read().t.tolist()
    ('text events', (3, 4), [500000, 750000])
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from evo_toolkit.events.types import Events
from evo_toolkit.formats.cameras._common import CameraReader, EventChunk, MissingExtraError
from evo_toolkit.utils.errors import DataFormatError

__all__ = [
    "CameraReader",
    "EventChunk",
    "MissingExtraError",
    "H5Reader",
    "open_events",
    "detect_format",
    "is_camera_file",
    "CAMERA_SUFFIXES",
    "FORMATS",
]

#: File suffixes recognised as camera recordings (a ROS 2 bag is a folder with ``metadata.yaml``).
CAMERA_SUFFIXES = (".raw", ".dat", ".aedat4", ".bag", ".db3", ".mcap", ".txt", ".csv")
#: Format keys of :func:`detect_format`.
FORMATS = ("raw", "dat", "aedat4", "rosbag", "text", "h5")
#: format key -> (module, class) of its reader, imported when a file of that format is opened (the
#: readers of the optional extras import their libraries only then); ``"h5"`` is :class:`H5Reader`.
_READERS = {
    "raw": ("evo_toolkit.formats.cameras.prophesee", "RawReader"),
    "dat": ("evo_toolkit.formats.cameras.prophesee", "DatReader"),
    "aedat4": ("evo_toolkit.formats.cameras.aedat4", "Aedat4Reader"),
    "rosbag": ("evo_toolkit.formats.cameras.rosbag", "RosbagReader"),
    "text": ("evo_toolkit.formats.cameras.text", "TextReader"),
}

_MAGIC = {
    b"#!AER-DAT4.0": "aedat4",
    b"#ROSBAG V2.0": "rosbag",
    b"\x89MCAP": "rosbag",
    b"SQLite format 3\x00": "rosbag",
    b"\x89HDF\r\n\x1a\n": "h5",
}


def detect_format(path: str | os.PathLike) -> str:
    """The format key (one of :data:`FORMATS`) of a recording, from its magic bytes and suffix.

    Raises:
        FileNotFoundError: nothing at ``path``.
        DataFormatError: an unrecognised file.
    """
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(p.glob("*.db3")) or any(p.glob("*.mcap")):
            return "rosbag"
        raise DataFormatError(f"{p}: a folder, but not a ROS 2 bag (no metadata.yaml, .db3 or .mcap)")
    if not p.is_file():
        raise FileNotFoundError(f"event file not found: {p}")
    with open(p, "rb") as f:
        head = f.read(4096)
    for magic, fmt in _MAGIC.items():
        if head.startswith(magic):
            return fmt
    suffix = p.suffix.lower()
    if head.startswith(b"%"):
        if suffix == ".dat" or b"data file containing" in head.lower():
            return "dat"
        return "raw"
    if suffix in (".raw", ".dat"):
        raise DataFormatError(
            f"{p}: a {suffix} file without the Prophesee '% ...' header (starts with {head[:16]!r})"
        )
    if suffix in (".txt", ".csv"):
        return "text"
    if suffix == ".aedat4":
        raise DataFormatError(
            f"{p}: starts with {head[:16]!r}, expected the AEDAT4 magic b'#!AER-DAT4.0\\r\\n'"
        )
    if suffix in (".bag", ".db3", ".mcap"):
        raise DataFormatError(f"{p}: starts with {head[:16]!r}, not a ROS bag ({suffix}) header")
    if suffix in (".h5", ".hdf5"):
        raise DataFormatError(f"{p}: starts with {head[:8]!r}, not an HDF5 file")
    raise DataFormatError(
        f"{p}: unknown event file format (suffix {suffix or 'none'!r}); expected one of "
        f"{', '.join(CAMERA_SUFFIXES)}, a ROS 2 bag folder or a DSEC-layout .h5"
    )


def is_camera_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like a camera recording (by suffix, or a ROS 2 bag folder); no decoding."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file() and any(p.glob("*.db3")) | any(p.glob("*.mcap"))
    return p.suffix.lower() in CAMERA_SUFFIXES


class H5Reader(CameraReader):
    """A DSEC-layout ``events.h5`` behind the same interface (so every reader streams alike)."""

    format_name = "DSEC-layout HDF5"

    def _read_header(self) -> tuple[int, int] | None:
        """Open the file's index (:class:`~evo_toolkit.events.h5.EventReader`); its sensor size."""
        from evo_toolkit.events.h5 import EventReader

        self._reader = EventReader(self.path, sensor_size=self._user_size)
        return self._reader.sensor_size

    def iter_chunks(
        self, chunk_events: int = 1_000_000, t_start_us: int | None = None, t_end_us: int | None = None
    ) -> Iterator[Events]:
        """Stream the file (see :meth:`CameraReader.iter_chunks`)."""
        r = self._reader
        if len(r) == 0:
            return
        i0, i1 = r.index_range(
            r.t_start_us if t_start_us is None else int(t_start_us),
            r.t_end_us + 1 if t_end_us is None else int(t_end_us),
        )
        for j in range(i0, i1, chunk_events):
            yield r.read_range(j, min(i1, j + chunk_events))


def open_events(
    path: str | os.PathLike,
    height: int | None = None,
    width: int | None = None,
    format: str | None = None,
    **options: Any,
) -> CameraReader:
    """Open an event recording of any supported format (see the module docstring) for streaming.

    Args:
        path: the file (or ROS 2 bag folder).
        height: sensor height, required (with ``width``) when the file does not state it (text files without
            a size line, RAW files without geometry) and checked against it otherwise.
        width: sensor width (see ``height``).
        format: one of :data:`FORMATS` to skip detection.
        **options: passed to the reader: ``encoding`` (RAW), ``time_unit`` / ``delimiter`` (text),
            ``topic`` (ROS bags), ``stream_id`` (AEDAT4).

    Returns:
        A :class:`CameraReader`: ``sensor_size``, ``iter_chunks(chunk_events, t_start_us,
        t_end_us)``, ``read(...)``.

    Raises:
        FileNotFoundError, DataFormatError, MissingExtraError.
    """
    fmt = format or detect_format(path)
    if fmt == "h5":
        return H5Reader(path, height, width, **options)
    if fmt not in _READERS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    module, name = _READERS[fmt]
    reader: type[CameraReader] = getattr(importlib.import_module(module), name)
    return reader(path, height, width, **options)
