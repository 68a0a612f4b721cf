"""Atomic writes (``evo_toolkit.utils.io``): round trips per format, and crash safety.

Crash safety means: an exception raised in the middle of a write leaves the previous content of the
destination untouched and no temporary file in the folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest
import torch
from matplotlib.figure import Figure

from evo_toolkit.utils import io as aio


class Boom(RuntimeError):
    pass


def _only(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ------------------------------------------------------------------------------------------ round trips
def test_bytes_text_json_round_trip(tmp_path: Path) -> None:
    assert aio.write_bytes_atomic(tmp_path / "a.bin", b"\x00\x01") == tmp_path / "a.bin"
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    aio.write_text_atomic(tmp_path / "b.txt", "héllo\n")
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "héllo\n"
    obj = {"b": [1, 2.5, None], "a": "x"}
    aio.write_json_atomic(tmp_path / "c.json", obj, sort_keys=True)
    text = (tmp_path / "c.json").read_text()
    assert json.loads(text) == obj and text.index('"a"') < text.index('"b"') and text.endswith("\n")
    assert _only(tmp_path) == ["a.bin", "b.txt", "c.json"]


@pytest.mark.parametrize("compressed", [True, False])
def test_npz_round_trip(tmp_path: Path, compressed: bool) -> None:
    arrays = {"x": np.arange(10, dtype=np.int64), "y": np.eye(3, dtype=np.float32)}
    p = aio.save_npz_atomic(tmp_path / "a.npz", arrays, compressed=compressed)
    with np.load(p) as z:
        assert set(z.files) == {"x", "y"}
        np.testing.assert_array_equal(z["x"], arrays["x"])
        np.testing.assert_array_equal(z["y"], arrays["y"])
    # the name is used as given (np.savez would append ".npz")
    aio.save_npz_atomic(tmp_path / "noext", arrays)
    assert (tmp_path / "noext").is_file() and not (tmp_path / "noext.npz").exists()


def test_torch_round_trip(tmp_path: Path) -> None:
    obj = {"w": torch.randn(3, 4, dtype=torch.float64), "n": 7}
    p = aio.torch_save_atomic(obj, tmp_path / "m.pt")
    back = torch.load(p, map_location="cpu", weights_only=True)
    assert back["n"] == 7 and torch.equal(back["w"], obj["w"])


def test_h5_round_trip(tmp_path: Path) -> None:
    with aio.atomic_h5(tmp_path / "a.h5") as f:
        f.create_dataset("x", data=np.arange(5, dtype=np.uint16))
        f.attrs["height"] = 4
        assert not (tmp_path / "a.h5").exists()  # nothing under the real name before the end
    with h5py.File(tmp_path / "a.h5", "r") as f:
        assert f["x"][()].tolist() == [0, 1, 2, 3, 4] and int(f.attrs["height"]) == 4
    assert _only(tmp_path) == ["a.h5"]


def test_figure_round_trip(tmp_path: Path) -> None:
    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    p = aio.save_figure_atomic(fig, tmp_path / "f.png", dpi=50)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    aio.save_figure_atomic(fig, tmp_path / "f.svg")
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:500]


def test_atomic_open_binary_and_mode_check(tmp_path: Path) -> None:
    with aio.atomic_open(tmp_path / "a.bin", "wb") as fh:
        fh.write(b"xyz")
    assert (tmp_path / "a.bin").read_bytes() == b"xyz"
    with pytest.raises(ValueError, match="mode"):
        with aio.atomic_open(tmp_path / "b.bin", "a"):  # type: ignore[arg-type]
            pass
    assert _only(tmp_path) == ["a.bin"]


def test_parent_folders_created_and_mode_follows_umask(tmp_path: Path) -> None:
    p = aio.write_text_atomic(tmp_path / "x" / "y" / "z.txt", "1")
    assert p.read_text() == "1"
    umask = os.umask(0)
    os.umask(umask)
    assert (p.stat().st_mode & 0o777) == (0o666 & ~umask)  # not mkstemp's 0o600


# ------------------------------------------------------------------------------------- crash safety
def _crash_writers(tmp: Path):
    """Each writer starts writing ``tmp / name`` and raises half-way."""

    def text() -> None:
        with aio.atomic_open(tmp / "f.txt") as fh:
            fh.write("new")
            raise Boom

    def binary() -> None:
        with aio.atomic_open(tmp / "f.txt", "wb") as fh:
            fh.write(b"new")
            raise Boom

    def path() -> None:
        with aio.atomic_path(tmp / "f.txt") as t:
            t.write_text("new")
            raise Boom

    def h5() -> None:
        with aio.atomic_h5(tmp / "f.txt") as f:
            f.create_dataset("x", data=np.arange(3))
            raise Boom

    class Unpicklable:
        def __reduce__(self):
            raise Boom

    def torch_obj() -> None:
        aio.torch_save_atomic({"a": torch.zeros(100), "b": Unpicklable()}, tmp / "f.txt")

    def figure() -> None:
        fig = Figure()
        fig.add_subplot().plot([0, 1])
        aio.save_figure_atomic(fig, tmp / "f.txt", format="no-such-format")

    def npz() -> None:
        aio.save_npz_atomic(tmp / "f.txt", {"a": np.zeros(3), "b": Unpicklable()})

    return {
        "text": text,
        "binary": binary,
        "path": path,
        "h5": h5,
        "torch": torch_obj,
        "figure": figure,
        "npz": npz,
    }


@pytest.mark.parametrize("kind", ["text", "binary", "path", "h5", "torch", "figure", "npz"])
def test_exception_mid_write_keeps_old_file_and_leaves_no_temp(tmp_path: Path, kind: str) -> None:
    (tmp_path / "f.txt").write_text("old")
    with pytest.raises(Exception):  # noqa: B017 - Boom, or the library's own error (figure format)
        _crash_writers(tmp_path)[kind]()
    assert (tmp_path / "f.txt").read_text() == "old"
    assert _only(tmp_path) == ["f.txt"]


def test_exception_before_first_write_creates_nothing(tmp_path: Path) -> None:
    with pytest.raises(TypeError):
        aio.write_json_atomic(tmp_path / "a.json", {"x": object()})
    with pytest.raises(Boom):
        with aio.atomic_open(tmp_path / "b.txt"):
            raise Boom
    assert _only(tmp_path) == []


def test_atomic_path_explicit_commit_abort(tmp_path: Path) -> None:
    a = aio.AtomicPath(tmp_path / "f.dat")
    assert a.tmp.parent == tmp_path and a.tmp.name.startswith(".f.dat.") and a.tmp.suffix == ".dat"
    a.tmp.write_bytes(b"1")
    assert not (tmp_path / "f.dat").exists()
    assert a.commit() == tmp_path / "f.dat"
    with pytest.raises(RuntimeError, match="already committed"):
        a.commit()
    b = aio.AtomicPath(tmp_path / "f.dat")
    b.tmp.write_bytes(b"2")
    b.abort()
    b.abort()  # idempotent
    assert (tmp_path / "f.dat").read_bytes() == b"1" and _only(tmp_path) == ["f.dat"]


def test_two_writers_of_one_destination_do_not_collide(tmp_path: Path) -> None:
    a, b = aio.AtomicPath(tmp_path / "f"), aio.AtomicPath(tmp_path / "f")
    assert a.tmp != b.tmp
    a.tmp.write_text("a")
    b.tmp.write_text("b")
    a.commit()
    b.commit()
    assert (tmp_path / "f").read_text() == "b" and _only(tmp_path) == ["f"]


# ------------------------------------------------------------------------------------------- folders
def test_replace_dir(tmp_path: Path) -> None:
    src = tmp_path / ".seq.partial"
    src.mkdir()
    (src / "a.txt").write_text("new")
    assert aio.replace_dir(src, tmp_path / "seq") == tmp_path / "seq"
    assert (tmp_path / "seq" / "a.txt").read_text() == "new" and not src.exists()
    # replacing an existing folder: only the new content remains, nothing left aside
    src.mkdir()
    (src / "b.txt").write_text("newer")
    aio.replace_dir(src, tmp_path / "seq")
    assert _only(tmp_path / "seq") == ["b.txt"] and _only(tmp_path) == ["seq"]
    with pytest.raises(FileNotFoundError, match="missing"):
        aio.replace_dir(tmp_path / "missing", tmp_path / "seq")
