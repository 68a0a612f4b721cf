from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from evo_toolkit.events import Events
from evo_toolkit.representations import (
    VoxelGrid,
    events_to_voxel_grid,
    events_to_voxel_grid_batch,
    normalize_voxel_grid,
)
from evo_toolkit.representations import voxel as voxel_mod
from evo_toolkit.utils.errors import EventFormatError, ShapeError

from .reference import e2vid_mvsec_voxel, eraft_dsec_voxel, loop_dsec_voxel


def random_events(n, h, w, gen, rectified=True, t_span_us=10_000, lo=-1.5, hi=None, t0_us=0):
    """Sorted random events; rectified coordinates in [lo, hi) (default: a bit beyond the sensor)."""
    t = torch.sort(torch.randint(0, t_span_us, (n,), generator=gen)).values + t0_us
    p = (torch.randint(0, 2, (n,), generator=gen) * 2 - 1).to(torch.int8)
    if rectified:
        hx = w + 1.5 if hi is None else hi
        hy = h + 1.5 if hi is None else hi
        x = lo + (hx - lo) * torch.rand(n, generator=gen)
        y = lo + (hy - lo) * torch.rand(n, generator=gen)
    else:
        x = torch.randint(0, w, (n,), generator=gen, dtype=torch.int16)
        y = torch.randint(0, h, (n,), generator=gen, dtype=torch.int16)
    return Events.from_torch(x, y, t, p, h, w)


def ref(ev, num_bins, normalize=True, mode="dsec"):
    fn = eraft_dsec_voxel if mode == "dsec" else e2vid_mvsec_voxel
    return fn(ev.x, ev.y, ev.t, ev.p, num_bins, ev.height, ev.width, normalize)


class TestVoxelGrid:
    @pytest.mark.parametrize("mode", ["dsec", "mvsec"])
    @pytest.mark.parametrize("normalize", [True, False])
    @pytest.mark.parametrize("rectified", [True, False])
    def test_smoke(self, mode, normalize, rectified, rng):
        ev = random_events(50, 6, 7, rng, rectified=rectified)
        out = events_to_voxel_grid(ev, num_bins=4, normalize=normalize, mode=mode)
        assert out.dtype == torch.float32
        assert torch.isfinite(out).all()
        assert out.abs().sum() > 0

    @pytest.mark.parametrize("num_bins", [1, 3, 15])
    def test_cardinality(self, num_bins, rng):
        ev = random_events(30, 5, 8, rng)
        assert events_to_voxel_grid(ev, num_bins=num_bins).shape == (num_bins, 5, 8)
        off = torch.tensor([0, 10, 10, 30])
        assert events_to_voxel_grid_batch(ev, off, num_bins=num_bins).shape == (3, num_bins, 5, 8)
        assert VoxelGrid(num_bins)([ev, ev[:3]]).shape == (2, num_bins, 5, 8)

    def test_exception(self, rng):
        ev = random_events(20, 4, 4, rng, rectified=False)
        with pytest.raises(ValueError, match="num_bins"):
            events_to_voxel_grid(ev, num_bins=0)
        with pytest.raises(ValueError, match="mode"):
            events_to_voxel_grid(ev, mode="tonic")
        with pytest.raises(ValueError, match="mode"):
            VoxelGrid(mode="bad")
        with pytest.raises(EventFormatError, match="offsets: must start at 0"):
            events_to_voxel_grid_batch(ev, torch.tensor([1, 20]))
        with pytest.raises(EventFormatError, match="end at the number of events 20"):
            events_to_voxel_grid_batch(ev, torch.tensor([0, 19]))
        with pytest.raises(EventFormatError, match="non-decreasing"):
            events_to_voxel_grid_batch(ev, torch.tensor([0, 12, 8, 20]))
        with pytest.raises(EventFormatError, match="int64"):
            events_to_voxel_grid_batch(ev, torch.tensor([0, 20], dtype=torch.int32))
        with pytest.raises(ShapeError, match="offsets"):
            events_to_voxel_grid_batch(ev, torch.tensor([[0, 20]]))
        with pytest.raises(EventFormatError, match="offsets are only accepted"):
            events_to_voxel_grid_batch([ev], torch.tensor([0, 20]))
        with pytest.raises(EventFormatError, match="sensor size"):
            events_to_voxel_grid_batch([ev, Events.empty(5, 4)])
        with pytest.raises(EventFormatError, match="expected an evo_toolkit.events.Events"):
            events_to_voxel_grid({"x": ev.x})
        # streams that skipped validation are still checked here
        bad_x = Events(ev.x + 4, ev.y, ev.t, ev.p, 4, 4, validate=False)
        with pytest.raises(EventFormatError, match=r"events.x\[\d+\] = \d+ outside the sensor"):
            events_to_voxel_grid(bad_x)
        unsorted = Events(ev.x, ev.y, ev.t.flip(0), ev.p, 4, 4, validate=False)
        with pytest.raises(EventFormatError, match="sorted"):
            events_to_voxel_grid(unsorted)
        bad_t = Events(ev.x, ev.y, ev.t.to(torch.int32), ev.p, 4, 4, validate=False)
        with pytest.raises(EventFormatError, match="int64"):
            events_to_voxel_grid(bad_t)
        with pytest.raises(ShapeError):
            normalize_voxel_grid(torch.zeros(3, 4))

    def test_unsorted_across_windows_is_allowed(self, rng):
        a, b = random_events(10, 4, 4, rng, t0_us=5000), random_events(10, 4, 4, rng, t0_us=0)
        cat = Events(torch.cat([a.x, b.x]), torch.cat([a.y, b.y]), torch.cat([a.t, b.t]),
                     torch.cat([a.p, b.p]), 4, 4, validate=False)
        out = events_to_voxel_grid_batch(cat, torch.tensor([0, 10, 20]), num_bins=3)
        torch.testing.assert_close(out, events_to_voxel_grid_batch([a, b], num_bins=3), rtol=0, atol=0)

    # ------------------------------------------------------------------ exact numbers
    def test_feature_hand_computed_integer(self):
        # 3 events, C=3: t_norm = 2 * t / 100 -> 0, 0.5, 2 (first/last event define the span)
        ev = Events.from_numpy(x=[0, 2, 1], y=[0, 1, 0], t=[1000, 1025, 1100], p=[1, -1, 1],
                               height=2, width=3)
        out = events_to_voxel_grid(ev, num_bins=3, normalize=False)
        expected = torch.zeros(3, 2, 3)
        expected[0, 0, 0] = 1.0  # event 0, bin 0
        expected[0, 1, 2] = -0.5  # event 1 split between bins 0 and 1
        expected[1, 1, 2] = -0.5
        expected[2, 0, 1] = 1.0  # event 2 at t_norm = C - 1: bin C dropped
        torch.testing.assert_close(out, expected, rtol=0, atol=0)
        # normalised: non-zeros [1, -0.5, -0.5, 1], mean 0.25, unbiased std sqrt(0.75)
        norm = events_to_voxel_grid(ev, num_bins=3)
        std = math.sqrt(((0.75**2) * 2 + (0.75**2) * 2) / 3)
        exp_norm = torch.where(expected != 0, (expected - 0.25) / std, torch.zeros(()))
        torch.testing.assert_close(norm, exp_norm)
        assert norm[0, 0, 1] == 0  # zeros stay zero

    def test_feature_hand_computed_trilinear(self):
        ev = Events.from_numpy(x=[0.25, 1.0], y=[0.5, 1.0], t=[0, 10], p=[1, -1], height=2, width=2)
        out = events_to_voxel_grid(ev, num_bins=2, normalize=False)
        expected = torch.tensor([[[0.375, 0.125], [0.375, 0.125]], [[0.0, 0.0], [0.0, -1.0]]])
        torch.testing.assert_close(out, expected, rtol=0, atol=0)
        nz = torch.tensor([0.375, 0.125, 0.375, 0.125, -1.0])
        std = math.sqrt(float((nz**2).sum()) / 4)  # mean is exactly 0
        torch.testing.assert_close(events_to_voxel_grid(ev, num_bins=2), torch.where(
            expected != 0, expected / std, torch.zeros(())))

    def test_feature_eraft_truncation_quirk(self):
        # x in (-1, 0): trunc -> 0, pixel 1 gets the negative weight x; x in (-2, -1): pixel 0 gets 1 - 1.5
        ev = Events.from_numpy(x=[-0.5, -1.5], y=[0.0, 1.0], t=[0, 0], p=[1, 1], height=2, width=3)
        out = events_to_voxel_grid(ev, num_bins=1, normalize=False)
        torch.testing.assert_close(out[0], torch.tensor([[0.5, -0.5, 0.0], [-0.5, 0.0, 0.0]]), rtol=0, atol=0)

    def test_feature_single_event_and_degenerate_time(self):
        one = Events.from_numpy(x=[1], y=[1], t=[7], p=[-1], height=3, width=3)
        raw = events_to_voxel_grid(one, num_bins=4, normalize=False)
        assert raw[0, 1, 1] == -1 and raw.abs().sum() == 1  # t_norm = 0 -> bin 0
        # one non-zero voxel: no unbiased std -> only the mean is subtracted -> zero grid (as E-RAFT)
        assert events_to_voxel_grid(one, num_bins=4).abs().sum() == 0
        same_t = Events.from_numpy(x=[0, 1, 2], y=[0, 0, 0], t=[5, 5, 5], p=[1, 1, -1], height=1, width=3)
        raw = events_to_voxel_grid(same_t, num_bins=3, normalize=False)
        torch.testing.assert_close(raw[0, 0], torch.tensor([1.0, 1.0, -1.0]))
        assert raw[1:].abs().sum() == 0
        # equal non-zeros: std 0 -> mean subtracted only
        eq = Events.from_numpy(x=[0, 1], y=[0, 0], t=[0, 0], p=[1, 1], height=1, width=2)
        assert events_to_voxel_grid(eq, num_bins=2).abs().sum() == 0

    def test_feature_empty(self):
        for mode in ("dsec", "mvsec"):
            out = events_to_voxel_grid(Events.empty(3, 4), num_bins=5, mode=mode)
            assert out.shape == (5, 3, 4) and out.abs().sum() == 0
        out = events_to_voxel_grid_batch(Events.empty(3, 4), torch.tensor([0, 0, 0]), num_bins=2)
        assert out.shape == (2, 2, 3, 4) and out.abs().sum() == 0

    def test_feature_outside_dropped_not_wrapped(self):
        ev = Events.from_numpy(x=[3.5, -2.5, 1.0, 40.0], y=[0.0, 1.0, -3.0, 1.0], t=[0, 1, 2, 3],
                               p=[1, 1, 1, 1], height=2, width=3)
        assert events_to_voxel_grid(ev, num_bins=2, normalize=False).abs().sum() == 0
        assert events_to_voxel_grid(ev, num_bins=2, normalize=False, mode="mvsec").abs().sum() == 0

    # ------------------------------------------------------------------ equality with the references
    @pytest.mark.parametrize("rectified", [True, False])
    @pytest.mark.parametrize("normalize", [True, False])
    def test_feature_equals_eraft_reference(self, rectified, normalize, rng):
        for n, (h, w), c in ((500, (9, 13), 15), (2000, (16, 20), 5), (3, (4, 4), 2)):
            ev = random_events(n, h, w, rng, rectified=rectified)
            out = events_to_voxel_grid(ev, num_bins=c, normalize=normalize)
            expected = ref(ev, c, normalize)
            torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
            if not normalize and not rectified:
                # one chunk, CPU, E-RAFT's corner order and product association: every rounding matches
                # (rectified: the CPU kernel adds each voxel's identical terms in event order instead)
                assert torch.equal(out, expected)

    @pytest.mark.parametrize("normalize", [True, False])
    def test_feature_equals_e2vid_reference(self, normalize, rng):
        for n, (h, w), c in ((700, (9, 13), 15), (50, (4, 6), 3)):
            ev = random_events(n, h, w, rng, rectified=False, t_span_us=997)
            out = events_to_voxel_grid(ev, num_bins=c, normalize=normalize, mode="mvsec")
            torch.testing.assert_close(out, ref(ev, c, normalize, "mvsec"), rtol=1e-5, atol=1e-5)

    def test_feature_equals_python_loop(self, rng):
        ev = random_events(60, 5, 6, rng)
        out = events_to_voxel_grid(ev, num_bins=4, normalize=False)
        loop = loop_dsec_voxel(ev.x.double(), ev.y.double(), ev.t, ev.p, 4, 5, 6)
        torch.testing.assert_close(out.double(), loop, rtol=1e-5, atol=1e-5)

    def test_feature_chunking(self, rng, monkeypatch):
        ev = random_events(300, 7, 9, rng)
        full = events_to_voxel_grid_batch(ev, torch.tensor([0, 100, 300]), num_bins=5, normalize=False)
        monkeypatch.setattr(voxel_mod, "CHUNK_EVENTS", 37)
        chunked = events_to_voxel_grid_batch(ev, torch.tensor([0, 100, 300]), num_bins=5, normalize=False)
        torch.testing.assert_close(chunked, full, rtol=1e-6, atol=1e-6)

    # ------------------------------------------------------------------ properties
    @pytest.mark.parametrize("mode", ["dsec", "mvsec"])
    def test_feature_batch_equals_per_window(self, mode, rng):
        windows = [random_events(n, 6, 5, rng, rectified=mode == "dsec") for n in (40, 0, 1, 77)]
        batch = events_to_voxel_grid_batch(windows, num_bins=4, mode=mode)
        for b, ev in enumerate(windows):
            torch.testing.assert_close(batch[b], events_to_voxel_grid(ev, num_bins=4, mode=mode),
                                       rtol=1e-6, atol=1e-6)

    @settings(max_examples=25, deadline=None)
    @given(n=st.integers(1, 60), c=st.integers(1, 6), seed=st.integers(0, 2**31 - 1),
           rectified=st.booleans(), mode=st.sampled_from(["dsec", "mvsec"]))
    def test_feature_mass_is_polarity_sum(self, n, c, seed, rectified, mode):
        gen = torch.Generator().manual_seed(seed)
        # rectified coordinates inside [0, W-1] x [0, H-1], so no corner with weight > 0 leaves the grid
        ev = random_events(n, 5, 7, gen, rectified=rectified, lo=0.0, hi=4.0)
        out = events_to_voxel_grid(ev, num_bins=c, normalize=False, mode=mode)
        assert math.isclose(float(out.sum()), float(ev.p.sum()), abs_tol=1e-4)

    @settings(max_examples=25, deadline=None)
    @given(n=st.integers(1, 60), seed=st.integers(0, 2**31 - 1), shift=st.integers(-10**12, 10**12),
           rectified=st.booleans(), normalize=st.booleans())
    def test_feature_time_shift_invariant(self, n, seed, shift, rectified, normalize):
        gen = torch.Generator().manual_seed(seed)
        ev = random_events(n, 4, 6, gen, rectified=rectified)
        a = events_to_voxel_grid(ev, num_bins=5, normalize=normalize)
        b = events_to_voxel_grid(ev.shift_time(shift), num_bins=5, normalize=normalize)
        torch.testing.assert_close(a, b, rtol=0, atol=0)

    @settings(max_examples=25, deadline=None)
    @given(n=st.integers(1, 60), seed=st.integers(0, 2**31 - 1), rectified=st.booleans(),
           normalize=st.booleans())
    def test_feature_left_right_flip(self, n, seed, rectified, normalize):
        gen = torch.Generator().manual_seed(seed)
        h, w = 4, 6
        ev = random_events(n, h, w, gen, rectified=rectified, lo=0.0, hi=float(w - 1))
        flipped = Events(((w - 1) - ev.x).to(ev.x.dtype), ev.y, ev.t, ev.p, h, w)
        a = events_to_voxel_grid(ev, num_bins=3, normalize=normalize)
        b = events_to_voxel_grid(flipped, num_bins=3, normalize=normalize)
        torch.testing.assert_close(b, a.flip(-1), rtol=1e-4, atol=1e-4)

    # ------------------------------------------------------------------ module, device
    def test_module(self, rng):
        ev = random_events(100, 6, 6, rng)
        m = VoxelGrid(num_bins=5, normalize=False, mode="dsec")
        assert "num_bins=5" in repr(m)
        torch.testing.assert_close(m(ev), events_to_voxel_grid(ev, 5, False), rtol=0, atol=0)
        off = torch.tensor([0, 30, 100])
        torch.testing.assert_close(m(ev, off), events_to_voxel_grid_batch(ev, off, 5, False), rtol=0, atol=0)
        torch.testing.assert_close(m([ev[:30], ev[30:]]), m(ev, off), rtol=0, atol=0)

    @pytest.mark.parametrize("mode", ["dsec", "mvsec"])
    def test_device(self, device, mode, rng):
        windows = [random_events(n, 8, 9, rng, rectified=mode == "dsec") for n in (200, 3, 0)]
        cpu = events_to_voxel_grid_batch(windows, num_bins=5, mode=mode)
        dev = events_to_voxel_grid_batch([ev.to(device) for ev in windows], num_bins=5, mode=mode)
        assert dev.device.type == device.type
        torch.testing.assert_close(dev.cpu(), cpu, rtol=1e-5, atol=1e-5)
        ref_dev = ref(windows[0].to(device), 5, True, mode)
        torch.testing.assert_close(dev[0], ref_dev, rtol=1e-5, atol=1e-5)

    def test_normalize_voxel_grid(self, rng):
        ev = random_events(80, 5, 5, rng)
        raw = events_to_voxel_grid_batch([ev, ev[:10]], num_bins=3, normalize=False)
        before = raw.clone()
        norm = normalize_voxel_grid(raw)
        torch.testing.assert_close(raw, before, rtol=0, atol=0)  # caller's tensor untouched
        torch.testing.assert_close(norm, events_to_voxel_grid_batch([ev, ev[:10]], num_bins=3))
        nz = norm[0][norm[0] != 0]
        assert abs(float(nz.mean())) < 1e-5 and abs(float(nz.std()) - 1) < 1e-5
        torch.testing.assert_close(normalize_voxel_grid(raw.transpose(-1, -2)),
                                   norm.transpose(-1, -2))
