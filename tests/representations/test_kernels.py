"""The numba CPU kernels against the torch path (the reference).

Bit for bit, except rectified ``dsec`` voxel grids (trilinear): there the kernel sums each voxel's
float32 terms in event order instead of corner by corner, so the values agree to float rounding
(``<= 1e-6`` of the grid's largest magnitude) and the non-zero voxels are the same.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import time

import pytest
import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import (
    _kernels,
    _normstats,
    events_to_histogram_batch,
    events_to_time_surface_batch,
)
from evo_toolkit.representations import histogram as hist_mod
from evo_toolkit.representations import time_surface as ts_mod
from evo_toolkit.representations import voxel as voxel_mod
from evo_toolkit.representations._batch import flatten_windows

from .test_voxel import random_events

pytestmark = pytest.mark.skipif(not _kernels.available(), reason="numba not installed")


@pytest.fixture
def threads():
    """Restore torch's thread count after a test that changes it."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _assert_same(ours, ref, trilinear):
    if not trilinear:
        assert torch.equal(ours, ref)  # same additions in the same order: identical floats
        return
    assert torch.equal(ours != 0, ref != 0)
    if ref.numel():
        assert float((ours - ref).abs().max()) <= 1e-6 * float(ref.abs().max())


def _both(fb, num_bins, normalize, mode):
    return (
        voxel_mod._voxel_from_flat_numba(fb, num_bins, normalize, mode),
        voxel_mod._voxel_from_flat_torch(fb, num_bins, normalize, mode),
    )


@pytest.mark.parametrize("mode", ["dsec", "mvsec"])
@pytest.mark.parametrize("rectified", [False, True])
@pytest.mark.parametrize("normalize", [False, True])
def test_voxel_equals_torch_path(mode, rectified, normalize, rng):
    for n, (h, w), c in ((3000, (17, 23), 15), (700, (5, 9), 1), (1, (4, 4), 3), (0, (3, 5), 4)):
        ev = random_events(n, h, w, rng, rectified=rectified)
        ours, ref = _both(flatten_windows(ev), c, normalize, mode)
        _assert_same(ours, ref, rectified and mode == "dsec")


@pytest.mark.parametrize("mode", ["dsec", "mvsec"])
@pytest.mark.parametrize("rectified", [False, True])
def test_voxel_csr_batch_equals_torch_path(mode, rectified, rng):
    ev = random_events(2500, 11, 13, rng, rectified=rectified)
    off = torch.tensor([0, 0, 400, 401, 401, 1800, 2500])  # empty, single-event and long windows
    for normalize in (False, True):
        ours, ref = _both(flatten_windows(ev, off), 5, normalize, mode)
        _assert_same(ours, ref, rectified and mode == "dsec")


@pytest.mark.parametrize("rectified", [False, True])
def test_voxel_multi_chunk_and_unsorted(rectified, rng, monkeypatch):
    ev = random_events(1000, 9, 7, rng, rectified=rectified)
    off = torch.tensor([0, 300, 1000])
    monkeypatch.setattr(voxel_mod, "CHUNK_EVENTS", 128)  # several chunks: the chunk order is kept
    ours, ref = _both(flatten_windows(ev, off), 4, True, "dsec")
    _assert_same(ours, ref, rectified)
    # unsorted times (checks disabled): the serial corner-major fallback, still the torch path's order
    monkeypatch.setenv("EVO_TOOLKIT_DISABLE_CHECKS", "1")
    perm = torch.randperm(len(ev), generator=rng)
    shuffled = Events(ev.x[perm], ev.y[perm], ev.t[perm], ev.p[perm], ev.height, ev.width, validate=False)
    for mode in ("dsec", "mvsec"):
        ours, ref = _both(flatten_windows(shuffled, off), 4, False, mode)
        assert torch.equal(ours, ref)


def test_voxel_threads_do_not_change_the_result(rng, threads, monkeypatch):
    # >= 2 * 65536 events so that two threads are used
    ev = random_events(140_000, 24, 32, rng, rectified=False)
    evr = random_events(140_000, 24, 32, rng, rectified=True)
    off = torch.tensor([0, 70_000, 140_000])
    out = {}
    for nt in (1, 2):
        torch.set_num_threads(nt)
        out[nt] = [
            voxel_mod._voxel_from_flat_numba(flatten_windows(e, o), 6, True, m)
            for e in (ev, evr)
            for o in (None, off)
            for m in ("dsec", "mvsec")
        ]
        out[nt] += [events_to_histogram_batch(e, off) for e in (ev, evr)]
        out[nt] += [events_to_time_surface_batch(e, off, tau_us=3000.0) for e in (ev, evr)]
        # the histogram / time-surface kernels go parallel from 4M events per thread: call them directly
        fb = flatten_windows(ev, off)
        monkeypatch.setattr(_kernels, "_threads", lambda n, per_thread=0, nt=nt: nt)
        out[nt] += [
            _kernels.pixel_scatter(fb.x, fb.y, fb.t, fb.p, fb.offsets, 24, 32, latest=lat)
            for lat in (False, True)
        ]
        monkeypatch.undo()
    for a, b in zip(out[1], out[2]):
        assert torch.equal(a, b)
    torch.set_num_threads(1)
    fb = flatten_windows(ev, off)
    assert torch.equal(out[1][2], voxel_mod._voxel_from_flat_torch(fb, 6, True, "dsec"))


@pytest.mark.parametrize("rectified", [False, True])
def test_histogram_and_time_surface_equal_torch_path(rectified, rng):
    ev = random_events(3000, 10, 12, rng, rectified=rectified)
    for off in (None, torch.tensor([0, 0, 1000, 1001, 3000])):
        fb = flatten_windows(ev, off)
        assert torch.equal(hist_mod._histogram_from_flat(fb), hist_mod._histogram_from_flat_torch(fb))
        assert torch.equal(ts_mod._latest_times(fb), ts_mod._latest_times_torch(fb))


@pytest.mark.parametrize("threads", [1, 2])
def test_time_surface_decay_equals_the_torch_path(rng, monkeypatch, threads):
    """The one-pass decay kernel against the torch path's float32 steps: within exp's last bits, unseen
    pixels exactly 0, per-window reference times; the same values for any thread count."""
    ev = random_events(5000, 40, 48, rng)
    off = torch.tensor([0, 0, 2000, 2001, 5000])
    refs = torch.tensor([10, int(ev.t[1999]) + 7, int(ev.t[2000]), int(ev.t[-1]) + 50_000])
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    monkeypatch.setattr(_kernels, "_threads", lambda n, per_thread=0: threads)  # small maps: force the split
    try:
        ours = ts_mod.events_to_time_surface_batch(ev, off, tau_us=3000.0, t_ref_us=refs)
    finally:
        torch.set_num_threads(before)
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    ref = ts_mod.events_to_time_surface_batch(ev, off, tau_us=3000.0, t_ref_us=refs)
    assert ours.dtype == torch.float32 and ours.shape == (4, 2, 40, 48)
    assert torch.equal(ours == 0, ref == 0) and float(ours[0].abs().sum()) == 0.0
    torch.testing.assert_close(ours, ref, rtol=3e-7, atol=0)


@pytest.mark.parametrize("rectified", [False, True])
def test_env_switch_selects_the_torch_path(rectified, rng, monkeypatch):
    ev = random_events(500, 6, 8, rng, rectified=rectified)
    with_numba = voxel_mod.events_to_voxel_grid(ev, 5)
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    assert not _kernels.available()
    _assert_same(voxel_mod.events_to_voxel_grid(ev, 5), with_numba, rectified)


def test_normalize_voxel_grid_kernel_equals_torch(rng):
    grids = torch.randn(3, 4, 5, 6, generator=rng)
    grids[grids.abs() < 0.7] = 0
    grids[1] = 0  # empty grid
    grids[2] = 0
    grids[2, 0, 0, 0] = 2.5  # a single non-zero voxel
    ours = _kernels.normalize_(grids.clone())
    ref = voxel_mod._normalize_torch_(grids.clone())
    assert torch.equal(ours, ref)


@pytest.mark.parametrize("length", [5, 21, 4099])
def test_normalisation_statistics_follow_the_documented_order(rng, length):
    # 21 voxels per slab: two full rounds of the 8 lanes and a tail of 5 (slabs start unaligned);
    # 5: only a tail; 4099: many rounds of the kernel's 8-wide vector loop
    slabs = torch.randn(4, length, generator=rng) * 1e3
    slabs[slabs.abs() < 300] = 0
    slabs[3] = 0  # an empty slab
    counts, sums, squares = _normstats.slab_sums_torch(slabs)
    for r in range(slabs.shape[0]):
        lane_s, lane_q = [0.0] * 8, [0.0] * 8
        for i, v in enumerate(slabs[r].double().tolist()):  # Python floats: float64, in index order
            lane_s[i % 8] += v
            lane_q[i % 8] += v * v
        s = q = 0.0
        for j in range(8):
            s += lane_s[j]
            q += lane_q[j]
        assert (sums[r].item(), squares[r].item(), int(counts[r])) == (s, q, int((slabs[r] != 0).sum()))
    impl = _kernels._impl()
    for parallel in (False, True):
        k_counts, k_sums, k_squares = impl.slab_stats(slabs.numpy().reshape(-1), length, parallel)
        assert torch.equal(torch.from_numpy(k_counts), counts)
        assert torch.equal(torch.from_numpy(k_sums), sums)
        assert torch.equal(torch.from_numpy(k_squares), squares)
    mean, std = _normstats.finish(counts, sums, squares, 2, torch.float32)  # two grids of two slabs
    flat = slabs.view(2, -1).double()
    for g in range(2):
        nz = flat[g][flat[g] != 0]
        torch.testing.assert_close(mean[g, 0], nz.mean().float(), rtol=1e-7, atol=0)
        torch.testing.assert_close(std[g, 0], nz.std().float(), rtol=1e-7, atol=0)


@pytest.mark.parametrize("rectified", [False, True])
def test_input_checks_find_the_same_events_as_the_torch_checks(rectified, rng):
    from evo_toolkit.representations._batch import FlatBatch, _first_invalid_torch

    ev = random_events(400, 9, 11, rng, rectified=rectified)
    off = torch.tensor([0, 150, 150, 400])
    cases = {"clean": {}, "x": {"x": (37, 11)}, "y": {"y": (5, -1)}, "xy": {"x": (90, -3), "y": (12, 9)}}
    for name, bad in cases.items():
        x, y, t = ev.x.clone(), ev.y.clone(), ev.t.clone()
        for field, (i, v) in bad.items():
            (x if field == "x" else y)[i] = v
        t[150] = t[149] - 5  # a decrease across a window boundary: allowed
        if name != "clean":
            t[300] = t[299] - 1  # a decrease inside the last window
        fb = FlatBatch(x, y, t, ev.p, off, [150, 0, 250], ev.height, ev.width)
        got = dict(zip(("x", "y", "t"), _kernels.first_invalid(x, y, t, off, ev.height, ev.width)))
        assert got == _first_invalid_torch(fb)
        expected_t = 300 if name != "clean" else -1
        assert got["t"] == expected_t
        if not rectified:
            assert got["x"] == bad.get("x", (-1,))[0] and got["y"] == bad.get("y", (-1,))[0]


@pytest.mark.parametrize("mode", ["dsec", "mvsec"])
def test_rectified_coordinates_at_and_beyond_the_sensor_edges(mode):
    # every corner case of the truncation and the bounds: (-2, -1.5), (-1, 0), -0.0, W - 0.01, W, W + 1, ...
    h, w = 7, 9
    xs = [-2.5, -2.0, -1.99, -1.5, -1.2, -1.0, -0.5, -0.0, 0.0, 0.3, w - 1.0, w - 0.5, w - 0.01, w, w + 0.5,
          w + 0.99, w + 1.0, w + 2.0]
    ys = [-2.5, -2.0, -1.99, -1.6, -1.0, -0.3, 0.0, 2.5, h - 1.0, h - 0.5, h, h + 0.7, h + 1.0, h + 3.0]
    pairs = [(a, b) for a in xs for b in ys]
    n = len(pairs)
    x = torch.tensor([a for a, _ in pairs], dtype=torch.float32)
    y = torch.tensor([b for _, b in pairs], dtype=torch.float32)
    p = (torch.arange(n) % 2 * 2 - 1).to(torch.int8)
    ev = Events.from_torch(x, y, torch.arange(n, dtype=torch.int64) * 7, p, h, w)
    for normalize in (False, True):
        ours, ref = _both(flatten_windows(ev), 4, normalize, mode)
        _assert_same(ours, ref, mode == "dsec")


def test_input_checks_across_thread_blocks(threads):
    from evo_toolkit.representations._batch import FlatBatch, _first_invalid_torch

    n, block = 200_000, 1 << 16  # four blocks of the parallel check
    t = torch.arange(n, dtype=torch.int64)
    x = torch.zeros(n, dtype=torch.int64)
    y = torch.zeros(n, dtype=torch.int64)
    off = torch.tensor([0, block, n])  # the second window starts at a block boundary
    t[block:] -= 10  # a decrease across that window boundary: allowed
    t[2 * block] = t[2 * block - 1] - 1  # a decrease at the next block boundary, inside the window
    x[150_000] = 2**32 + 1  # int64 beyond int32: must not wrap into the sensor
    y[3] = -1
    fb = FlatBatch(x, y, t, torch.ones(n, dtype=torch.int8), off, [block, n - block], 4, 5)
    for nt in (1, 2):
        torch.set_num_threads(nt)
        got = dict(zip(("x", "y", "t"), _kernels.first_invalid(x, y, t, off, 4, 5)))
        assert got == _first_invalid_torch(fb) == {"x": 150_000, "y": 3, "t": 2 * block}


def _grid_in_child(ev, queue):  # noqa: ANN001
    """Runs in a forked child: the voxel grid with the parent's (two) threads, as a numpy array.

    No torch op with a parallel region here: torch's own OpenMP pool does not survive a fork either.
    """
    queue.put(voxel_mod._voxel_from_flat_numba(flatten_windows(ev), 6, True, "dsec").numpy())


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_kernels_work_in_a_process_forked_after_the_pool_started(rng, threads):
    import numpy as np

    torch.set_num_threads(2)
    ev = random_events(140_000, 24, 32, rng, rectified=False)  # >= 2 * 65536 events: two threads
    parent = voxel_mod._voxel_from_flat_numba(flatten_windows(ev), 6, True, "dsec").numpy()  # starts the pool
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_grid_in_child, args=(ev, queue))
    child.start()
    got = None
    deadline = time.monotonic() + 120
    try:  # without the guard, GNU OpenMP in the forked child aborts it (or hangs)
        while got is None and time.monotonic() < deadline and (child.is_alive() or not queue.empty()):
            try:
                got = queue.get(timeout=0.5)
            except queue_module.Empty:
                pass
    finally:
        child.join(10)
        if child.is_alive():
            child.kill()
    assert got is not None, f"the forked child gave no grid (exit code {child.exitcode})"
    assert child.exitcode == 0
    assert np.array_equal(got, parent)
