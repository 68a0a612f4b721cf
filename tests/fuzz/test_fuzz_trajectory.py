"""Fuzz: trajectory files (TUM, KITTI + times, EuRoC CSV) through ``read_trajectory`` and its readers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import strategies as st

from evo_toolkit.trajectory import Trajectory, write_kitti, write_tum
from evo_toolkit.trajectory.io import read_kitti, read_trajectory

from .harness import fuzz_tests, mutate_bytes, mutate_text, run_case

_N = 6
_POSES = torch.eye(4, dtype=torch.float64).repeat(_N, 1, 1)
_POSES[:, 0, 3] = torch.arange(_N, dtype=torch.float64)
_TRAJ = Trajectory(1_403_636_579_758_555 + 50_000 * torch.arange(_N), _POSES)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    d = tmp_path_factory.mktemp("seeds")
    tum = write_tum(d / "t.txt", _TRAJ).read_text()
    kitti = write_kitti(d / "k.txt", _TRAJ).read_text()
    euroc = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
    euroc += "q_RS_z []\n"
    euroc += "".join(
        f"{1_403_636_579_758_555_392 + k * 5_000_000},{k},0,0,1,0,0,0,0.1,0.2\n" for k in range(_N)
    )
    times = "".join(f"{0.1 * k:.6e}\n" for k in range(_N))
    return {"tum": tum, "kitti": kitti, "euroc": euroc, "times": times}


def _check(tf) -> None:
    t = tf.trajectory
    assert isinstance(t, Trajectory) and len(t) >= 1
    ts = t.timestamps_us
    assert bool((ts[1:] > ts[:-1]).all())
    assert bool(torch.isfinite(t.poses).all())


def _quiet(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # repairs warn; their counts are checked in tests/trajectory
        return fn()


def _read(path, fmt):
    return _quiet(lambda: read_trajectory(path, fmt))


def _body(seeds, tmp_path_factory, kind, binary, fmt, data) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_traj"
    d.mkdir(exist_ok=True)
    f = d / f"{kind}.txt"
    seed = seeds[kind]
    if binary:
        f.write_bytes(data.draw(mutate_bytes(seed.encode())))
    else:
        f.write_bytes(data.draw(mutate_text(seed)).encode("utf-8", "surrogatepass"))
    if kind == "times":
        k = d / "poses.txt"
        k.write_text(seeds["kitti"])
        out = run_case("trajectory: KITTI times", lambda: _quiet(lambda: read_kitti(k, f)), f)
        if out is not None:
            assert bool((out.timestamps_us[1:] > out.timestamps_us[:-1]).all())
        return
    out = run_case(f"trajectory: {kind} file", lambda: _read(f, fmt), f)
    if out is not None:
        _check(out)


test_trajectory_files, test_trajectory_files_slow = fuzz_tests(
    300,
    3000,
    kind=st.sampled_from(["tum", "kitti", "euroc", "times"]),
    binary=st.sampled_from([False, False, False, True]),  # 1 in 4: byte-level mutation
    fmt=st.sampled_from(["auto", "tum", "kitti", "euroc"]),
    data=st.data(),
)(_body)


def _rows_body(tmp_path_factory, rows, sep) -> None:
    """Generated rows: 8 fields of anything number-like (NaN, inf, huge, denormal, non-unit quaternions)."""
    d = tmp_path_factory.getbasetemp() / "fuzz_traj_rows"
    d.mkdir(exist_ok=True)
    f = d / "gen.txt"
    f.write_text("".join(sep.join(r) + "\n" for r in rows))
    out = run_case("trajectory: generated TUM rows", lambda: _read(f, "tum"), f)
    if out is not None:
        _check(out)
        q_ok = out.trajectory.rotations
        np.testing.assert_allclose(
            (q_ok.transpose(1, 2) @ q_ok).numpy(), np.broadcast_to(np.eye(3), q_ok.shape), atol=1e-9
        )


_num = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(["0", "1", "0.5", "0.70710678", "-0.70710678", "1e-320", "1e19", "nan", ""]),
)
test_generated_rows, test_generated_rows_slow = fuzz_tests(
    200,
    2000,
    rows=st.lists(st.lists(_num, min_size=7, max_size=9), min_size=0, max_size=6),
    sep=st.sampled_from([" ", ",", "\t", "  "]),
)(_rows_body)
