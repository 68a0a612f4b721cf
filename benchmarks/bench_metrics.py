"""Throughput of the metrics against straightforward references, one run, ratios printed.

- ATE (SE(3)/Sim(3)) and RPE (frames, meters, all pairs) on a 10k-pose trajectory: ours vs evo
  (test-only dependency; GPL, used here only as the reference being timed), with the values printed
  side by side so agreement is visible.
- EPE on 480x640 flow batches: ours vs a straightforward numpy per-sample loop.

Usage: ``python benchmarks/bench_metrics.py [--poses 10000] [--batch 8] [--device cpu]``.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from evo_toolkit.metrics.functional import absolute_trajectory_error, end_point_error, relative_pose_error


def _timeit(fn, repeat: int = 3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _trajectory(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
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


def bench_trajectory(n: int) -> None:
    from evo.core import metrics as em
    from evo.core.trajectory import PoseTrajectory3D

    rng = np.random.default_rng(0)
    P, Q = _trajectory(n, rng)
    ts = np.arange(n, dtype=float) * 0.05
    ref = PoseTrajectory3D(poses_se3=list(Q), timestamps=ts)
    est = PoseTrajectory3D(poses_se3=list(P), timestamps=ts)
    Pt, Qt = torch.from_numpy(P), torch.from_numpy(Q)

    def evo_ape(scale: bool):
        e = copy.deepcopy(est)
        e.align(ref, correct_scale=scale)
        m = em.APE(em.PoseRelation.translation_part)
        m.process_data((ref, e))
        return m.get_statistic(em.StatisticsType.rmse)

    def evo_rpe(delta, unit, all_pairs):
        m = em.RPE(em.PoseRelation.translation_part, delta=delta, delta_unit=unit, all_pairs=all_pairs)
        m.process_data((ref, est))
        return m.get_statistic(em.StatisticsType.rmse)

    rows = [
        ("ATE se3", lambda: absolute_trajectory_error(Pt, Qt, "se3"), lambda: evo_ape(False)),
        ("ATE sim3", lambda: absolute_trajectory_error(Pt, Qt, "sim3"), lambda: evo_ape(True)),
        (
            "RPE 1 frame",
            lambda: relative_pose_error(Pt, Qt, 1, "frames")["trans"]["rmse"],
            lambda: evo_rpe(1, em.Unit.frames, False),
        ),
        (
            "RPE 10 frames all",
            lambda: relative_pose_error(Pt, Qt, 10, "frames", all_pairs=True)["trans"]["rmse"],
            lambda: evo_rpe(10, em.Unit.frames, True),
        ),
        (
            "RPE 5 m",
            lambda: relative_pose_error(Pt, Qt, 5.0, "meters")["trans"]["rmse"],
            lambda: evo_rpe(5.0, em.Unit.meters, False),
        ),
        (
            "RPE 5 m all",
            lambda: relative_pose_error(Pt, Qt, 5.0, "meters", all_pairs=True)["trans"]["rmse"],
            lambda: evo_rpe(5.0, em.Unit.meters, True),
        ),
    ]
    print(f"trajectory metrics, N={n} poses (CPU, float64)")
    print(f"{'metric':<20}{'ours [s]':>10}{'evo [s]':>10}{'evo/ours':>10}   {'ours':>14}{'evo':>14}")
    for name, ours, ref_fn in rows:
        t_o, v_o = _timeit(ours)
        t_e, v_e = _timeit(ref_fn, repeat=1)
        print(f"{name:<20}{t_o:>10.4f}{t_e:>10.4f}{t_e / t_o:>10.1f}   {v_o:>14.9f}{v_e:>14.9f}")


def bench_epe(batch: int, device: str) -> None:
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(batch, 2, 480, 640, generator=g)
    gt = torch.randn(batch, 2, 480, 640, generator=g)
    valid = torch.rand(batch, 480, 640, generator=g) > 0.2
    p_np, g_np, v_np = pred.numpy(), gt.numpy(), valid.numpy()

    def numpy_loop():
        total, count = 0.0, 0
        for b in range(batch):
            e = np.sqrt(((p_np[b] - g_np[b]) ** 2).sum(axis=0))
            total += float(e[v_np[b]].sum(dtype=np.float64))
            count += int(v_np[b].sum())
        return total / count

    dev = torch.device(device)
    pd, gd, vd = pred.to(dev), gt.to(dev), valid.to(dev)

    def ours():
        v = end_point_error(pd, gd, vd)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        return float(v)

    ours()  # warm-up
    t_o, v_o = _timeit(ours)
    t_n, v_n = _timeit(numpy_loop)
    print(f"\nEPE, batch {batch}x2x480x640 float32, ours on {device}")
    print(f"ours {t_o:.4f} s   numpy loop {t_n:.4f} s   numpy/ours {t_n / t_o:.1f}x")
    print(f"values: ours {v_o:.6f}   numpy {v_n:.6f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=10_000)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    bench_trajectory(args.poses)
    bench_epe(args.batch, args.device)


if __name__ == "__main__":
    main()
