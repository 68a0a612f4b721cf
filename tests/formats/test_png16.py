from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from evo_toolkit.formats._io import imread_unchanged
from evo_toolkit.formats.png16 import read_png16, write_png16
from evo_toolkit.utils.errors import DataFormatError


def _random_u16(h: int = 5, w: int = 7, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 2**16, size=(h, w, 3), dtype=np.uint16)


class TestPng16:
    def test_smoke(self, tmp_path):
        a = _random_u16()
        for order in ("rgb", "bgr"):
            p = write_png16(tmp_path / f"{order}.png", a, channel_order=order)
            assert p.is_file()
            np.testing.assert_array_equal(read_png16(p, channel_order=order), a)

    def test_cardinality(self, tmp_path):
        a = _random_u16(3, 11)
        out = read_png16(write_png16(tmp_path / "a.png", a))
        assert out.shape == (3, 11, 3) and out.dtype == np.uint16

    def test_feature_all_16_bits_kept(self, tmp_path):
        a = np.zeros((2, 2, 3), np.uint16)
        a[0, 0] = (0, 1, 65535)
        a[1, 1] = (32768, 256, 255)
        np.testing.assert_array_equal(read_png16(write_png16(tmp_path / "a.png", a)), a)

    def test_feature_rgb_is_file_red(self, tmp_path):
        # channel 0 in our RGB order is what OpenCV calls channel 2 (BGR)
        a = np.zeros((2, 3, 3), np.uint16)
        a[..., 0] = 1000
        p = write_png16(tmp_path / "red.png", a)
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        assert raw.dtype == np.uint16
        assert (raw[..., 2] == 1000).all() and (raw[..., :2] == 0).all()
        np.testing.assert_array_equal(read_png16(p, "bgr"), raw)

    def test_feature_torch_input(self, tmp_path):
        a = _random_u16()
        t = torch.from_numpy(a.astype(np.int32)).to(torch.uint16)
        np.testing.assert_array_equal(read_png16(write_png16(tmp_path / "t.png", t)), a)

    def test_exception(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="missing.png"):
            read_png16(tmp_path / "missing.png")
        with pytest.raises(DataFormatError, match="uint16"):
            write_png16(tmp_path / "a.png", np.zeros((2, 2, 3), np.uint8))
        with pytest.raises(DataFormatError, match=r"\(H, W, 3\)"):
            write_png16(tmp_path / "a.png", np.zeros((2, 2), np.uint16))
        with pytest.raises(ValueError, match="channel_order"):
            write_png16(tmp_path / "a.png", _random_u16(), channel_order="rgba")  # type: ignore[arg-type]
        cv2.imwrite(str(tmp_path / "u8.png"), np.zeros((2, 2, 3), np.uint8))
        with pytest.raises(DataFormatError, match="16-bit"):
            read_png16(tmp_path / "u8.png")
        cv2.imwrite(str(tmp_path / "gray16.png"), np.zeros((2, 2), np.uint16))
        with pytest.raises(DataFormatError, match="3 channels"):
            read_png16(tmp_path / "gray16.png")
        (tmp_path / "junk.png").write_bytes(b"not a png")
        with pytest.raises(DataFormatError, match="not a readable image"):
            read_png16(tmp_path / "junk.png")
        (tmp_path / "empty.png").write_bytes(b"")
        with pytest.raises(DataFormatError, match="not a readable image"):
            imread_unchanged(tmp_path / "empty.png")


class TestAtomicWrite:
    def test_replaces_existing(self, tmp_path):
        dst = tmp_path / "a.png"
        write_png16(dst, np.zeros((1, 1, 3), np.uint16))
        write_png16(dst, np.full((1, 1, 3), 7, np.uint16))
        assert read_png16(dst)[0, 0].tolist() == [7, 7, 7]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
