from __future__ import annotations

import numpy as np
import pytest

from evo_toolkit.formats.cameras import open_events
from evo_toolkit.formats.cameras.prophesee import DatReader, Evt3Decoder, RawReader
from evo_toolkit.utils.errors import DataFormatError

from .encoders import evt2_words, evt3_words, evt21_legacy, evt21_words, write_dat, write_raw


def _events(n: int, seed: int, h: int = 720, w: int = 1280, span_us: int = 40_000_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span_us, n))
    return rng.integers(0, w, n), rng.integers(0, h, n), t, rng.choice([-1, 1], n)


def _as_arrays(ev):
    return ev.x.numpy(), ev.y.numpy(), ev.t.numpy(), ev.p.numpy()


def _assert_same(ev, x, y, t, p):
    gx, gy, gt, gp = _as_arrays(ev)
    np.testing.assert_array_equal(gt, t)
    np.testing.assert_array_equal(gx, x)
    np.testing.assert_array_equal(gy, y)
    np.testing.assert_array_equal(gp, p)


class TestEvt3:
    def test_feature_spec_words(self, tmp_path):
        words = [
            0x2001,  # EVT_ADDR_X before any time high: skipped (no time base yet)
            0x8FFE,  # TIME_HIGH 0xFFE
            0x6005,  # TIME_LOW 5          -> t = 0xFFE005
            0x0007,  # ADDR_Y 7
            0x2803,  # ADDR_X x=3, ON
            0x300A,  # VECT_BASE_X 10, OFF
            0x4805,  # VECT_12 mask 0b1000_0000_0101 -> x = 10, 12, 21; base -> 22
            0x5F81,  # VECT_8 (bits 11..8 unused) mask 0x81 -> x = 22, 29; base -> 30
            0x5002,  # VECT_8 mask 0x02 -> x = 31
            0x8FFF,  # TIME_HIGH 0xFFF
            0x8000,  # TIME_HIGH 0 after 0xFFF: wrap-around, + 2^24 µs
            0x6001,  # TIME_LOW 1
            0xA101,  # EXT_TRIGGER id 1 value 1
            0xE000,  # OTHERS: ignored
            0x2002,  # ADDR_X x=2, OFF at (2^24 + 1) µs
        ]
        path = write_raw(tmp_path / "spec.raw", np.array(words, "<u2"), "format EVT3;height=8;width=40")
        reader = RawReader(path)
        ev = reader.read()
        t0 = 0xFFE005
        _assert_same(
            ev,
            x=[3, 10, 12, 21, 22, 29, 31, 2],
            y=[7] * 8,
            t=[t0] * 7 + [(1 << 24) + 1],
            p=[1, -1, -1, -1, -1, -1, -1, -1],
        )
        trig = np.concatenate(list(reader.iter_triggers()))
        assert (
            trig["t"].tolist() == [(1 << 24) + 1]
            and trig["id"].tolist() == [1]
            and trig["value"].tolist() == [1]
        )

    def test_feature_state_carries_across_blocks(self):
        x, y, t, p = _events(3000, 1, span_us=60_000_000)
        words = evt3_words(x, y, t, p)
        whole = Evt3Decoder().decode(words)
        for cut in (1, 2, 3, 17, len(words) // 2, len(words) - 1):
            dec = Evt3Decoder()
            a, b = dec.decode(words[:cut]), dec.decode(words[cut:])
            np.testing.assert_array_equal(np.concatenate([a.t, b.t]), whole.t)
            np.testing.assert_array_equal(np.concatenate([a.x, b.x]), whole.x)
        np.testing.assert_array_equal(whole.t, t)

    def test_feature_wraps_read_back_exactly(self, tmp_path):
        x, y, t, p = _events(20_000, 2, span_us=70_000_000)  # four 2^24 µs wraps
        path = write_raw(tmp_path / "r.raw", evt3_words(x, y, t, p), "evt 3.0\ngeometry 1280x720")
        _assert_same(RawReader(path).read(), x, y, t, p)

    def test_feature_faery_writer(self, tmp_path):
        faery = pytest.importorskip("faery")
        x, y, t, p = _events(50_000, 3)
        ev = np.zeros(len(t), faery.EVENTS_DTYPE)
        ev["t"], ev["x"], ev["y"], ev["on"] = t, x, y, p > 0
        for version in ("evt2", "evt3"):
            path = tmp_path / f"{version}.raw"
            with faery.evt.Encoder(path, version, False, (1280, 720), True) as enc:
                enc.write({"events": ev})
            got = RawReader(path).read()
            assert got.height == 720 and got.width == 1280
            order = np.lexsort((x, y, t))
            gx, gy, gt, gp = _as_arrays(got)
            mine = np.lexsort((gx, gy, gt))
            np.testing.assert_array_equal(gt[mine], t[order])
            np.testing.assert_array_equal(gx[mine], x[order])
            np.testing.assert_array_equal(gy[mine], y[order])
            np.testing.assert_array_equal(gp[mine], p[order])

    def test_exception_unknown_word_type(self, tmp_path):
        path = write_raw(
            tmp_path / "bad.raw", np.array([0x8000, 0x9000], "<u2"), "format EVT3;height=4;width=4"
        )
        with pytest.raises(DataFormatError, match=r"word 1 .* type 0x9"):
            RawReader(path).read()

    def test_exception_pixel_outside(self, tmp_path):
        path = write_raw(
            tmp_path / "o.raw", np.array([0x8000, 0x0001, 0x2009], "<u2"), "format EVT3;height=4;width=8"
        )
        with pytest.raises(DataFormatError, match=r"x = 9 outside the sensor.*width = 8"):
            RawReader(path).read()

    def test_exception_time_goes_back(self, tmp_path):
        words = np.array([0x8100, 0x0001, 0x2001, 0x80FF, 0x2002], "<u2")  # high 0x100 -> 0xFF: back 4 ms
        path = write_raw(tmp_path / "b.raw", words, "format EVT3;height=4;width=8")
        with pytest.raises(DataFormatError, match="non-decreasing"):
            RawReader(path).read()


class TestEvt2:
    def test_feature_six_bit_split(self, tmp_path):
        th = 0x8 << 28
        words = [
            (0x1 << 28) | (5 << 22) | (3 << 11) | 2,  # CD before a time high: skipped
            th | 0x0000123,  # time high 0x123 -> t = 0x123 << 6 | low
            (0x0 << 28) | (0x00 << 22) | (1023 << 11) | 700,  # OFF, low 0
            (0x1 << 28) | (0x3F << 22) | (3 << 11) | 2,  # ON, low 63
            (0xA << 28) | (7 << 22) | (4 << 8) | 1,  # trigger id 4 value 1
            th | 0x0FFFFFFF,  # highest time high
            th | 0x0000000,  # wraps: + 2^34 µs
            (0x1 << 28) | (1 << 22) | (0 << 11) | 0,
        ]
        path = write_raw(tmp_path / "e2.raw", np.array(words, "<u4"), "format EVT2;height=720;width=1280")
        reader = RawReader(path)
        _assert_same(
            reader.read(),
            x=[1023, 3, 0],
            y=[700, 2, 0],
            t=[0x123 << 6, (0x123 << 6) | 63, (1 << 34) + 1],
            p=[-1, 1, 1],
        )
        trig = np.concatenate(list(reader.iter_triggers()))
        assert trig["t"].tolist() == [(0x123 << 6) | 7] and trig["id"].tolist() == [4]

    def test_feature_random_read_back(self, tmp_path):
        x, y, t, p = _events(20_000, 4)
        path = write_raw(tmp_path / "r.raw", evt2_words(x, y, t, p), "evt 2.0\ngeometry 1280x720")
        _assert_same(open_events(path).read(), x, y, t, p)


class TestEvt21:
    def test_feature_vector_masks_both_word_orders(self, tmp_path):
        hi_th = np.uint64((0x8 << 28) | 0x10) << np.uint64(32)
        hi_cd = np.uint64((0x1 << 28) | (2 << 22) | (64 << 11) | 5) << np.uint64(32)
        hi_off = np.uint64((0x0 << 28) | (3 << 22) | (96 << 11) | 6) << np.uint64(32)
        words = np.array([hi_th, hi_cd | np.uint64(0x80000005), hi_off | np.uint64(0x2)], np.uint64)
        t0 = 0x10 << 6
        want = dict(x=[64, 66, 95, 97], y=[5, 5, 5, 6], t=[t0 + 2] * 3 + [t0 + 3], p=[1, 1, 1, -1])
        little = write_raw(tmp_path / "l.raw", words.astype("<u8"), "format EVT21;height=8;width=128")
        _assert_same(RawReader(little).read(), **want)
        legacy = write_raw(
            tmp_path / "g.raw", evt21_legacy(words), "format EVT21;height=8;width=128;endianness=legacy"
        )
        _assert_same(RawReader(legacy).read(), **want)

    def test_feature_random_read_back(self, tmp_path):
        x, y, t, p = _events(10_000, 5)
        path = write_raw(tmp_path / "r.raw", evt21_words(x, y, t, p), "evt 2.1\ngeometry 1280x720")
        _assert_same(RawReader(path).read(), x, y, t, p)


class TestRawHeader:
    def test_exception_no_size(self, tmp_path):
        path = write_raw(tmp_path / "n.raw", np.array([0x8000], "<u2"), "evt 3.0")
        with pytest.raises(DataFormatError, match="height and width"):
            _ = RawReader(path).sensor_size
        assert RawReader(path, height=4, width=4).sensor_size == (4, 4)

    def test_exception_size_mismatch(self, tmp_path):
        path = write_raw(tmp_path / "m.raw", np.array([0x8000], "<u2"), "format EVT3;height=4;width=8")
        with pytest.raises(DataFormatError, match="4x8"):
            RawReader(path, height=5, width=8)

    def test_exception_bad_header_fields(self, tmp_path):
        for head, match in (
            ("format HISTO3D;height=4;width=4", "(?i)histo3d"),
            ("evt 3.0\ngeometry 12by4", "geometry"),
            ("format EVT3;height=0;width=4", "format height"),
            ("date 2024", "no encoding"),
        ):
            path = write_raw(tmp_path / "h.raw", np.array([0x8000], "<u2"), head)
            with pytest.raises(DataFormatError, match=match):
                RawReader(path)

    def test_exception_truncated_word(self, tmp_path):
        path = write_raw(tmp_path / "t.raw", b"\x00\x80\x01", "format EVT3;height=4;width=4")
        with pytest.raises(DataFormatError, match="multiple of 2"):
            RawReader(path).read()

    def test_exception_unterminated_header(self, tmp_path):
        path = tmp_path / "u.raw"
        path.write_bytes(b"% " + b"x" * 100)
        with pytest.raises(DataFormatError, match="not terminated"):
            RawReader(path)


class TestDat:
    def test_feature_read_back_versions(self, tmp_path):
        x, y, t, p = _events(5000, 6, h=240, w=304, span_us=3_000_000)
        for version in (1, 2):
            path = write_dat(tmp_path / f"v{version}.dat", x, y, t, p, 240, 304, version=version)
            reader = DatReader(path)
            assert reader.sensor_size == (240, 304)
            _assert_same(reader.read(), x, y, t, p)

    def test_feature_32bit_wrap(self, tmp_path):
        t = np.array([2**32 - 10, 2**32 + 5, 2**32 + 3 * 2**30, 2**33 + 1], np.int64)
        path = write_dat(tmp_path / "w.dat", [1, 2, 3, 0], [0, 0, 1, 3], t, [1, -1, 1, 1], 4, 4)
        _assert_same(DatReader(path).read(), [1, 2, 3, 0], [0, 0, 1, 3], t, [1, -1, 1, 1])

    def test_feature_faery_writer(self, tmp_path):
        faery = pytest.importorskip("faery")
        x, y, t, p = _events(2000, 7, span_us=2_000_000)
        ev = np.zeros(len(t), [("t", "=u8"), ("x", "=u2"), ("y", "=u2"), ("payload", "u1")])
        ev["t"], ev["x"], ev["y"], ev["payload"] = t, x, y, p > 0
        path = tmp_path / "f.dat"
        with faery.dat.Encoder(path, "dat2", "cd", False, (1280, 720)) as enc:
            enc.write(ev)
        _assert_same(open_events(path).read(), x, y, t, p)

    def test_exception(self, tmp_path):
        good = write_dat(tmp_path / "g.dat", [1], [1], [5], [1], 4, 4)
        data = good.read_bytes()
        i = data.index(b"\x0c\x08")
        cases = {
            "type": data[:i] + b"\x0e\x08" + data[i + 2 :],
            "size byte": data[:i] + b"\x0c\x10" + data[i + 2 :],
            "multiple of 8": data[:-3],
            "Version": data.replace(b"Version 2", b"Version 7"),
        }
        for match, blob in cases.items():
            bad = tmp_path / "bad.dat"
            bad.write_bytes(blob)
            with pytest.raises(DataFormatError, match=match):
                DatReader(bad).read()
        with pytest.raises(DataFormatError, match="height and width"):
            _ = DatReader(write_dat(tmp_path / "n.dat", [1], [1], [5], [1], None)).sensor_size


class TestEvt3Kernel:
    """The compiled kernel against the numpy reference, on random streams of every defined word type."""

    def _random_words(self, n: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        types = rng.choice([0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7, 0x8, 0xA, 0xE, 0xF], n)
        return ((types << 12) | rng.integers(0, 4096, n)).astype("<u2")

    def test_module_equals_numpy(self):
        from evo_toolkit.formats.cameras.prophesee import _evt3_kernel

        if _evt3_kernel() is None:
            pytest.skip("numba not available")
        words = self._random_words(20_000, 0)
        for cuts in ([], [1, 2, 5000, 5001, 19_999]):
            bounds = [0, *cuts, len(words)]
            fast, ref = Evt3Decoder(), Evt3Decoder()
            for a, b in zip(bounds[:-1], bounds[1:]):
                c1, c2 = fast.decode(words[a:b]), ref.decode_numpy(words[a:b])
                for f in ("x", "y", "t", "p"):
                    np.testing.assert_array_equal(getattr(c1, f), getattr(c2, f))
                assert (c1.triggers is None) == (c2.triggers is None)
                if c1.triggers is not None:
                    np.testing.assert_array_equal(c1.triggers, c2.triggers)
            assert vars(fast) == vars(ref)

    def test_exception_same_word_named(self):
        words = np.array([0x8000, 0x6001, 0x1234], "<u2")
        for method in ("decode", "decode_numpy"):
            with pytest.raises(DataFormatError, match=r"word 2 .* type 0x1"):
                getattr(Evt3Decoder(), method)(words)
