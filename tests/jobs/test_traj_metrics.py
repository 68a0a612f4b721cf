"""``traj-metrics``: the same files through evo (its readers, ``sync``, ``main_ape.ape``, ``main_rpe.rpe``)
and through our job must give the same statistics; the CLI end to end on tiny files."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.main_ape import ape as evo_ape
from evo.main_rpe import rpe as evo_rpe
from evo.tools import file_interface
from kornia.geometry.conversions import rotation_matrix_to_quaternion

from evo_toolkit.jobs.traj_metrics import run_traj_metrics
from evo_toolkit.trajectory import Trajectory, write_kitti, write_tum
from evo_toolkit.utils.errors import DataFormatError
from helpers_cli import run_cli
from trajectory.helpers import noisy_copy, random_poses, sim3_copy

STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")
TOL = 1e-9  # absolute; the brief asks for 1e-6 or better

T0_US = 1_403_636_579_758_555  # an epoch time in µs (EuRoC MH_01 style)


def _write_tum_lines(path, traj: Trajectory, duplicate_every: int = 0) -> None:
    """TUM file evo can read: '#' comments, single spaces; optionally identical copies of some rows."""
    lines = ["# reference trajectory", "# timestamp tx ty tz qx qy qz qw"]
    tmp = path.with_suffix(".tmp.txt")
    write_tum(tmp, traj)
    rows = [r for r in tmp.read_text().splitlines() if not r.startswith("#")]
    tmp.unlink()
    for k, r in enumerate(rows):
        lines.append(r)
        if duplicate_every and k % duplicate_every == 3:
            lines.append(r)  # the same pose written twice (a logger hiccup)
    path.write_text("\n".join(lines) + "\n")


def _write_euroc(path, traj: Trajectory) -> None:
    q = rotation_matrix_to_quaternion(traj.rotations.contiguous())
    lines = [
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
        "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
        "b_a_RS_S_z [m s^-2]"
    ]
    for k, t in enumerate(traj.timestamps_us.tolist()):
        vals = [
            *traj.positions[k].tolist(),
            *q[k].tolist(),
            0.1,
            0.2,
            0.3,
            1e-3,
            -1e-3,
            2e-3,
            0.01,
            0.02,
            -0.03,
        ]
        lines.append(f"{t * 1000}," + ",".join(f"{v:.17g}" for v in vals))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Reference at 20 Hz (with repeated rows), estimate at 10 Hz with a jitter and a scale, as TUM,
    KITTI (same length, no times) and EuRoC reference; written once per module."""
    d = tmp_path_factory.mktemp("traj_metrics")
    rng = np.random.default_rng(7)
    n = 160
    Q = random_poses(rng, n, step_m=0.12, rot_deg=4.0)
    ref = Trajectory(T0_US + 50_000 * np.arange(n, dtype=np.int64), Q)
    P, _ = sim3_copy(rng, noisy_copy(rng, Q, sigma_t=0.03, sigma_r_deg=0.7), scale=0.8)
    keep = np.arange(2, n - 3, 2)  # every other pose, not the first two or the last three
    jitter = rng.integers(-3_000, 3_000, size=keep.size)  # |jitter| < 3 ms << the 10 ms max diff
    est = Trajectory(ref.timestamps_us.numpy()[keep] + jitter, P[keep])
    out = {
        "ref_tum": d / "ref.txt",
        "est_tum": d / "est.txt",
        "ref_kitti": d / "ref_kitti.txt",
        "est_kitti": d / "est_kitti.txt",
        "ref_euroc": d / "data.csv",
    }
    _write_tum_lines(out["ref_tum"], ref, duplicate_every=25)
    _write_tum_lines(out["est_tum"], est)
    write_kitti(out["ref_kitti"], Q)
    write_kitti(out["est_kitti"], P)
    _write_euroc(out["ref_euroc"], ref)
    return out


def _evo(ref, est, align, correct_scale, delta, unit, all_pairs=False, max_diff=0.01, offset=0.0, timed=True):
    """The numbers of ``evo_ape`` / ``evo_rpe`` (their library functions, as the CLIs call them)."""
    if timed:
        ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff, offset_2=offset)
    a = align != "none"
    cs = correct_scale or align == "sim3"
    r_ape = evo_ape(
        copy.deepcopy(ref),
        copy.deepcopy(est),
        evo_metrics.PoseRelation.translation_part,
        align=a,
        correct_scale=cs,
    )
    evo_unit = evo_metrics.Unit.frames if unit == "frames" else evo_metrics.Unit.meters
    out = {"ape": r_ape.stats, "pairs": ref.num_poses}
    for rel, key in (
        (evo_metrics.PoseRelation.translation_part, "rpe_t"),
        (evo_metrics.PoseRelation.rotation_angle_deg, "rpe_r"),
    ):
        r = evo_rpe(
            copy.deepcopy(ref),
            copy.deepcopy(est),
            rel,
            delta=delta,
            delta_unit=evo_unit,
            all_pairs=all_pairs,
            align=a,
            correct_scale=cs,
        )
        out[key] = r.stats
    return out


def _max_diff(ours: dict, theirs: dict) -> float:
    assert ours["association"]["pairs"] == theirs["pairs"]
    worst = 0.0
    for key, mine in (
        ("ape", ours["ape"]["translation_m"]),
        ("rpe_t", ours["rpe"]["translation_m"]),
        ("rpe_r", ours["rpe"]["rotation_deg"]),
    ):
        for s in STATS:
            ref_v = float(theirs[key][s])
            # sse grows with N: compare it relative to its size
            scale = max(1.0, abs(ref_v)) if s == "sse" else 1.0
            worst = max(worst, abs(mine[s] - ref_v) / scale)
    return worst


CASES = [
    ("se3", False, 1, "frames", False),
    ("sim3", False, 1, "frames", False),
    ("none", False, 5, "frames", False),
    ("none", True, 3, "frames", True),  # scale only (evo_ape -s)
    ("se3", True, 0.5, "m", False),  # se3 + correct scale = sim3 (evo -as)
    ("se3", False, 1.0, "m", True),
]


@pytest.mark.parametrize(("align", "cs", "delta", "unit", "all_pairs"), CASES)
def test_tum_agrees_with_evo(files, align, cs, delta, unit, all_pairs):
    with pytest.warns(UserWarning, match=r"dropped 7 pose\(s\) whose timestamp repeats"):
        ours = _run(files["ref_tum"], files["est_tum"], align, cs, delta, unit, all_pairs)
    ref = file_interface.read_tum_trajectory_file(str(files["ref_tum"]))
    est = file_interface.read_tum_trajectory_file(str(files["est_tum"]))
    theirs = _evo(ref, est, align, cs, delta, unit, all_pairs)
    assert ours["reference"]["dropped_duplicates"] == 7
    assert ours["association"]["pairs"] == 78
    assert _max_diff(ours, theirs) <= TOL


def _run(ref, est, align, cs, delta, unit, all_pairs, **kw):
    import warnings

    r = run_traj_metrics(
        ref, est, align=align, correct_scale=cs, delta=delta, delta_unit=unit, all_pairs=all_pairs, **kw
    )
    for w in r["warnings"]:
        warnings.warn(w, UserWarning, stacklevel=2)
    return r


@pytest.mark.parametrize(("align", "cs", "delta", "unit", "all_pairs"), CASES)
def test_kitti_agrees_with_evo(files, align, cs, delta, unit, all_pairs):
    ours = _run(files["ref_kitti"], files["est_kitti"], align, cs, delta, unit, all_pairs)
    ref = file_interface.read_kitti_poses_file(str(files["ref_kitti"]))
    est = file_interface.read_kitti_poses_file(str(files["est_kitti"]))
    theirs = _evo(ref, est, align, cs, delta, unit, all_pairs, timed=False)
    assert ours["association"] == {"method": "index", "max_diff_s": None, "t_offset_s": None, "pairs": 160}
    assert _max_diff(ours, theirs) <= TOL


@pytest.mark.parametrize(("align", "cs", "delta", "unit", "all_pairs"), CASES[:2] + CASES[4:5])
def test_euroc_agrees_with_evo(files, align, cs, delta, unit, all_pairs):
    # evo_ape euroc: EuRoC ground truth against a TUM estimate (here shifted by 0.25 s, undone by offset)
    shifted = files["est_tum"].with_name("est_shifted.txt")
    rows = []
    for line in files["est_tum"].read_text().splitlines():
        if line.startswith("#"):
            rows.append(line)
            continue
        f = line.split(" ")
        t_us = int(f[0].replace(".", "")) - 250_000
        rows.append(" ".join([f"{t_us // 1_000_000}.{t_us % 1_000_000:06d}", *f[1:]]))
    shifted.write_text("\n".join(rows) + "\n")
    ours = _run(files["ref_euroc"], shifted, align, cs, delta, unit, all_pairs, t_offset_s=0.25)
    ref = file_interface.read_euroc_csv_trajectory(str(files["ref_euroc"]))
    est = file_interface.read_tum_trajectory_file(str(shifted))
    theirs = _evo(ref, est, align, cs, delta, unit, all_pairs, offset=0.25)
    assert ours["reference"]["format"] == "euroc" and ours["association"]["pairs"] == 78
    assert _max_diff(ours, theirs) <= TOL


def test_messy_file_same_numbers(files, tmp_path):
    """Blank lines, runs of spaces and tabs, indented comments, CRLF: evo's reader refuses them, ours
    gives the numbers of the clean file."""
    text = files["ref_tum"].read_text().splitlines()
    messy = []
    for k, line in enumerate(text):
        messy.append(("   " + line.replace(" ", "  \t")) if not line.startswith("#") else line)
        if k % 10 == 0:
            messy += ["", "   # an indented comment"]
    f = tmp_path / "messy.txt"
    f.write_bytes(("\r\n".join(messy) + "\r\n").encode())
    clean = run_traj_metrics(files["ref_tum"], files["est_tum"])
    dirty = run_traj_metrics(f, files["est_tum"])
    assert dirty["ape"] == clean["ape"] and dirty["rpe"] == clean["rpe"]


def test_mixed_timed_untimed_is_an_error(files):
    with pytest.raises(
        DataFormatError, match=r"ref_kitti.txt: KITTI poses without timestamps.* \(--ref-times\)"
    ):
        run_traj_metrics(files["ref_kitti"], files["est_tum"])


def test_kitti_length_mismatch(files, tmp_path):
    short = tmp_path / "short.txt"
    short.write_text("\n".join(files["est_kitti"].read_text().splitlines()[:100]) + "\n")
    with pytest.raises(DataFormatError, match="equal lengths .* 160 poses, estimate 100"):
        run_traj_metrics(files["ref_kitti"], short)


# ------------------------------------------------------------------------------------------- CLI
def test_cli_end_to_end(files, tmp_path):
    out_json, out_png = tmp_path / "m.json", tmp_path / "m.png"
    code, out, err = run_cli(
        [
            "traj-metrics",
            str(files["ref_tum"]),
            str(files["est_tum"]),
            "--align",
            "se3",
            "--correct-scale",
            "--delta",
            "2",
            "--delta-unit",
            "frames",
            "--max-diff",
            "0.01",
            "--json",
            str(out_json),
            "--plot",
            str(out_png),
        ]
    )
    assert code == 0, err
    for word in (
        "APE translation (ATE)",
        "RPE translation (2 frames)",
        "RPE rotation",
        "MPE",
        "normalised APE",
        "rmse",
        "sse",
        "Sim(3) Umeyama",
        "78 pairs by timestamp",
    ):
        assert word in out
    assert "dropped 7 pose(s)" in err  # the repair is reported on stderr
    rep = json.loads(out_json.read_text())
    assert rep["alignment"]["mode"] == "sim3" and rep["rpe"]["delta"] == 2
    ref = file_interface.read_tum_trajectory_file(str(files["ref_tum"]))
    est = file_interface.read_tum_trajectory_file(str(files["est_tum"]))
    theirs = _evo(ref, est, "se3", True, 2, "frames")
    assert _max_diff(rep, theirs) <= TOL
    assert f"{rep['ape']['translation_m']['rmse']:.6g}" in out
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writers left nothing behind


def test_cli_bad_file_is_a_named_error(tmp_path, files):
    bad = tmp_path / "bad.txt"
    bad.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n")
    code, out, err = run_cli(["traj-metrics", str(files["ref_tum"]), str(bad)])
    assert code != 0
    assert "bad.txt:2: field 4 (tz) 'zero' is not a number" in err
    assert "Traceback" not in err


def test_cli_kitti_with_times(files, tmp_path):
    times = tmp_path / "times.txt"
    times.write_text("".join(f"{0.05 * k:.6e}\n" for k in range(160)))
    code, out, err = run_cli(
        [
            "traj-metrics",
            str(files["ref_kitti"]),
            str(files["est_kitti"]),
            "--ref-times",
            str(times),
            "--est-times",
            str(times),
            "--align",
            "sim3",
            "--delta",
            "1",
            "--delta-unit",
            "m",
        ]
    )
    assert code == 0, err
    assert "160 pairs by timestamp" in out and "RPE translation (1 m)" in out
