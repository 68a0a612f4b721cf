"""Metrics: ours against evo (trajectories, 100k poses) and a numpy loop (EPE), one run, ratios.

Trajectory cases (``--poses`` poses, CPU float64; evo is a test-only dependency, GPL, used here only
as the reference being timed): ATE SE(3) / Sim(3), RPE (frames, metres, consecutive and all pairs),
the seed's MPE (evo's RPE errors divided by the reference motions), the normalised APE (evo's APE
mean over its path length) and the goal row "ATE Sim(3) + RPE 1 frame". Our RPE computes the
translation *and* rotation statistics; evo is timed for the translation part only. evo's all-pairs
search by path length is O(N^2), so that case runs on ``--poses-quadratic`` poses. Every row checks
that the values agree (``|diff|``, goal <= 1e-9). evo's ``align`` works in place: each timed evo
call gets a fresh copy made outside the timing.

    python benchmarks/bench_metrics.py [--poses 100000] [--device cpu]
"""

from __future__ import annotations

import argparse
import copy
import gc
import os
import sys

import numpy as np
import torch
from scipy.spatial.transform import Rotation

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import interleaved_best, machine, print_rows, row, write_json  # noqa: E402

from evo_toolkit.metrics.functional import (  # noqa: E402
    absolute_trajectory_error,
    end_point_error,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
)


def make_trajectory(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random walk ``Q`` (reference) and a noisy, 0.7-scaled copy ``P`` (estimate), ``(n, 4, 4)``."""
    rot = Rotation.from_rotvec(np.deg2rad(2.0) * rng.normal(size=(n, 3))).as_matrix()
    step = 0.1 * (np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=(n, 3)))
    Q = np.zeros((n, 4, 4))
    T = np.eye(4)
    for k in range(n):
        Q[k] = T
        S = np.eye(4)
        S[:3, :3], S[:3, 3] = rot[k], step[k]
        T = T @ S
    P = Q.copy()
    P[:, :3, 3] = 0.7 * (P[:, :3, 3] + 0.05 * rng.normal(size=(n, 3)))
    return P, Q


class _Evo:
    """evo's metrics on one trajectory pair (fresh copies for the in-place alignment)."""

    def __init__(self, P: np.ndarray, Q: np.ndarray, copies: int) -> None:
        from evo.core import metrics as em
        from evo.core.trajectory import PoseTrajectory3D

        self.em = em
        ts = np.arange(len(P), dtype=float) * 0.05
        self.ref = PoseTrajectory3D(poses_se3=list(Q), timestamps=ts)
        self.est = PoseTrajectory3D(poses_se3=list(P), timestamps=ts)
        self.pool = [copy.deepcopy(self.est) for _ in range(copies)]
        # millions of small arrays: keep the garbage collector from scanning them inside timed calls
        gc.collect()
        gc.freeze()

    def _fresh(self):  # noqa: ANN202
        return self.pool.pop() if self.pool else copy.deepcopy(self.est)

    def ape(self, scale: bool, stat: str = "rmse") -> float:
        em = self.em
        e = self._fresh()
        e.align(self.ref, correct_scale=scale)
        m = em.APE(em.PoseRelation.translation_part)
        m.process_data((self.ref, e))
        return float(m.get_statistic(em.StatisticsType(stat)))

    def rpe(self, delta: float, unit: str, all_pairs: bool) -> float:
        em = self.em
        u = em.Unit.frames if unit == "frames" else em.Unit.meters
        m = em.RPE(em.PoseRelation.translation_part, delta=delta, delta_unit=u, all_pairs=all_pairs)
        m.process_data((self.ref, self.est))
        return float(m.get_statistic(em.StatisticsType.rmse))

    def mpe(self, delta: int, all_pairs: bool) -> float:
        em = self.em
        m = em.RPE(
            em.PoseRelation.translation_part, delta=delta, delta_unit=em.Unit.frames, all_pairs=all_pairs
        )
        m.process_data((self.ref, self.est))
        i, j = _frame_pairs(len(self.ref.poses_se3), delta, all_pairs)
        pos = self.ref.positions_xyz
        motion = np.linalg.norm(pos[j] - pos[i], axis=1)
        keep = motion >= 1e-6
        return 100.0 * float(np.mean(m.error[keep] / motion[keep]))

    def normalized_ape(self) -> float:
        return 100.0 * self.ape(True, "mean") / self.ref.path_length


def _frame_pairs(n: int, delta: int, all_pairs: bool) -> tuple[np.ndarray, np.ndarray]:
    ids = np.arange(n - delta) if all_pairs else np.arange(0, n, delta)
    return (ids, ids + delta) if all_pairs else (ids[:-1], ids[1:])


def trajectory_rows(n: int, n_quadratic: int, repeats: int) -> list[dict]:
    rng = np.random.default_rng(0)
    P, Q = make_trajectory(n, rng)
    Pt, Qt = torch.from_numpy(P), torch.from_numpy(Q)
    evo = _Evo(P, Q, copies=8 * (repeats + 1))
    cases = [
        ("ATE SE(3)", lambda: absolute_trajectory_error(Pt, Qt, "se3"), lambda: evo.ape(False), None),
        ("ATE Sim(3)", lambda: absolute_trajectory_error(Pt, Qt, "sim3"), lambda: evo.ape(True), None),
        (
            "RPE 1 frame",
            lambda: relative_pose_error(Pt, Qt, 1, "frames")["trans"]["rmse"],
            lambda: evo.rpe(1, "frames", False),
            None,
        ),
        (
            "RPE 10 frames all pairs",
            lambda: relative_pose_error(Pt, Qt, 10, "frames", True)["trans"]["rmse"],
            lambda: evo.rpe(10, "frames", True),
            None,
        ),
        (
            "RPE 5 m",
            lambda: relative_pose_error(Pt, Qt, 5.0, "meters")["trans"]["rmse"],
            lambda: evo.rpe(5.0, "meters", False),
            None,
        ),
        (
            "MPE 10 frames all pairs",
            lambda: mean_position_error(Pt, Qt, 10, all_pairs=True),
            lambda: evo.mpe(10, True),
            None,
        ),
        ("normalised APE Sim(3)", lambda: normalized_ape(Pt, Qt, "sim3"), evo.normalized_ape, None),
        (
            "ATE Sim(3) + RPE 1 frame",
            lambda: (
                absolute_trajectory_error(Pt, Qt, "sim3") + relative_pose_error(Pt, Qt, 1)["trans"]["rmse"]
            ),
            lambda: evo.ape(True) + evo.rpe(1, "frames", False),
            50.0,
        ),
    ]
    rows = []
    for name, ours, ref, goal in cases:
        cpu: dict[str, float] = {}
        best = interleaved_best(
            {"ours": ours, "evo": ref}, repeats, torch.device("cpu"), inner={"ours": 5}, cpu=cpu
        )
        diff = abs(ours() - ref())
        rows.append(
            row(
                "metrics",
                f"{name}, {n // 1000}k poses",
                "ours",
                "evo",
                best["ours"],
                best["evo"],
                goal=goal if goal is not None else 50.0,
                note=f"|diff| {diff:.1e}",
                abs_diff=diff,
                cpu_ours_s=cpu["ours"],
                cpu_ref_s=cpu["evo"],
            )
        )
    # evo's all-pairs search by path length is quadratic: a smaller trajectory
    Ps, Qs = make_trajectory(n_quadratic, np.random.default_rng(1))
    evo_s = _Evo(Ps, Qs, copies=0)
    Pst, Qst = torch.from_numpy(Ps), torch.from_numpy(Qs)

    def ours_s() -> float:
        return relative_pose_error(Pst, Qst, 5.0, "meters", True)["trans"]["rmse"]

    cpu = {}
    best = interleaved_best(
        {"ours": ours_s, "evo": lambda: evo_s.rpe(5.0, "meters", True)},
        repeats,
        torch.device("cpu"),
        inner={"ours": 5},
        cpu=cpu,
    )
    diff = abs(ours_s() - evo_s.rpe(5.0, "meters", True))
    rows.append(
        row(
            "metrics",
            f"RPE 5 m all pairs, {n_quadratic // 1000}k poses",
            "ours",
            "evo",
            best["ours"],
            best["evo"],
            goal=50.0,
            note=f"|diff| {diff:.1e} (evo's pair search is O(N^2))",
            abs_diff=diff,
            cpu_ours_s=cpu["ours"],
            cpu_ref_s=cpu["evo"],
        )
    )
    return rows


def epe_row(batch: int, device: torch.device, repeats: int) -> dict:
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(batch, 2, 480, 640, generator=g)
    gt = torch.randn(batch, 2, 480, 640, generator=g)
    valid = torch.rand(batch, 480, 640, generator=g) > 0.2
    p_np, g_np, v_np = pred.numpy(), gt.numpy(), valid.numpy()

    def numpy_loop() -> float:
        total, count = 0.0, 0
        for b in range(batch):
            e = np.sqrt(((p_np[b] - g_np[b]) ** 2).sum(axis=0))
            total += float(e[v_np[b]].sum(dtype=np.float64))
            count += int(v_np[b].sum())
        return total / count

    pd, gd, vd = pred.to(device), gt.to(device), valid.to(device)

    def ours() -> float:
        return float(end_point_error(pd, gd, vd))

    cpu: dict[str, float] = {}
    best = interleaved_best({"ours": ours, "numpy": numpy_loop}, repeats, device, cpu=cpu)
    return row(
        "metrics",
        f"EPE {batch}x2x480x640",
        "ours",
        "numpy loop",
        best["ours"],
        best["numpy"],
        note=f"|diff| {abs(ours() - numpy_loop()):.1e}",
        cpu_ours_s=cpu["ours"],
        cpu_ref_s=cpu["numpy"],
    )


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--poses-quadratic", type=int, default=10_000, help="poses of the RPE m all-pairs case")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved best-of repeats")
    ap.add_argument("--batch", type=int, default=4, help="EPE batch")
    ap.add_argument("--device", default="cpu", help="cpu | cuda (the trajectory metrics run on CPU, as evo)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    info = machine(device)
    rows = trajectory_rows(args.poses, args.poses_quadratic, args.repeats)
    rows.append(epe_row(args.batch, device, args.repeats))
    print_rows(rows)
    result = {"machine": info, "rows": rows}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
