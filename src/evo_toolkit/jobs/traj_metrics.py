"""``evo-toolkit traj-metrics REF EST``: ATE / RPE / MPE / normalised APE of two trajectory files, as evo.

The protocol of ``evo_ape`` / ``evo_rpe`` (evo is the reference the tests agree with):

1. Read both files (TUM, KITTI with an optional times file, EuRoC ground-truth CSV; see
   :mod:`evo_toolkit.trajectory.io`). Repeated or decreasing timestamps are repaired with a warning
   (sorted; the first pose of a repeated timestamp is kept), which the report lists.
2. Associate: nearest timestamp within ``max_diff_s`` after adding ``t_offset_s`` to the estimate
   (evo's ``--t_max_diff`` / ``--t_offset``, default 0.01 s / 0 s), starting from the trajectory
   with fewer poses. Two KITTI files without times are associated by index (same length required,
   as evo's ``kitti`` mode).
3. Align the estimate (positions only, Umeyama): ``se3`` (evo ``-a``), ``sim3`` (``-as``), ``none``;
   ``correct_scale`` turns ``se3`` into ``sim3`` and ``none`` into scale-only (evo ``-s``).
4. Metrics on the associated, aligned poses:

   - **APE** translation part (m): per-pose ``|p_est - p_ref|``; its rmse is the ATE.
   - **RPE** translation (m) and rotation angle (deg) over pose pairs ``delta`` frames or metres
     apart (evo's ``--delta --delta_unit f|m``, consecutive pairs or ``all_pairs``).
   - **MPE** (%): the relative position error per pair divided by the reference motion, over pairs
     ``delta`` frames apart (1 frame when the RPE delta is in metres).
   - **normalised APE** (%): ``100 * mean APE / reference path length`` (the "MPE %/m" of event-VO
     tables).

   Each error vector gets evo's statistics: rmse, mean, median, std (population), min, max, sse.

The result is a JSON-ready ``dict``; :func:`format_report` prints it as a table, :func:`plot_report`
draws the trajectories and the errors. Writers are atomic.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from evo_toolkit.metrics.functional.trajectory import (
    absolute_translation_errors,
    error_statistics,
    mean_position_error,
    normalized_ape,
    relative_pose_errors,
)
from evo_toolkit.trajectory.align import AlignmentMode, align_trajectory
from evo_toolkit.trajectory.associate import associate
from evo_toolkit.trajectory.io import TrajectoryFile, TrajectoryFileWarning, read_trajectory
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import PathLike

__all__ = [
    "alignment_mode",
    "format_report",
    "traj_metrics_command",
    "plot_report",
    "run_traj_metrics",
    "trajectory_metrics_report",
]

AlignChoice = Literal["se3", "sim3", "none"]
_ALIGN_TEXT = {
    "none": "none",
    "se3": "SE(3) Umeyama (rotation, translation)",
    "sim3": "Sim(3) Umeyama (rotation, translation, scale)",
    "scale": "scale only (Umeyama scale)",
}


def alignment_mode(align: str, correct_scale: bool = False) -> AlignmentMode:
    """Map the CLI's ``--align`` and ``--correct-scale`` to an alignment mode, as evo's flags combine.

    ``se3`` + scale is ``sim3`` (``evo_ape -as``); ``none`` + scale is ``scale`` (``evo_ape -s``).

    Raises:
        ValueError: for an unknown ``align``.
    """
    if align == "se3":
        return "sim3" if correct_scale else "se3"
    if align == "sim3":
        return "sim3"
    if align == "none":
        return "scale" if correct_scale else "none"
    raise ValueError(f"align must be 'se3', 'sim3' or 'none', got {align!r}")


def _stats(e: torch.Tensor) -> dict[str, float]:
    out: dict[str, Any] = error_statistics(e)
    out["sse"] = float((e.to(torch.float64) ** 2).sum())
    out["num"] = int(e.numel())
    return out


def _file_info(tf: TrajectoryFile) -> dict[str, Any]:
    return {
        "path": str(tf.path),
        "format": tf.format,
        "timed": tf.timed,
        "rows": tf.num_rows,
        "poses": len(tf.trajectory),
        "out_of_order": tf.out_of_order,
        "dropped_duplicates": tf.dropped_duplicates,
    }


def _load(path: PathLike, fmt: str, times: PathLike | None, strict: bool, notes: list[str]) -> TrajectoryFile:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TrajectoryFileWarning)
        tf = read_trajectory(path, fmt, times, strict)
    for w in caught:
        if issubclass(w.category, TrajectoryFileWarning):
            notes.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return tf


def trajectory_metrics_report(
    reference: Trajectory,
    estimate: Trajectory,
    align: AlignChoice = "se3",
    correct_scale: bool = False,
    delta: float = 1,
    delta_unit: str = "frames",
    all_pairs: bool = False,
    pairs_from_reference: bool = False,
    max_diff_s: float = 0.01,
    t_offset_s: float = 0.0,
    by_index: bool = False,
) -> dict[str, Any]:
    """Associate, align and evaluate two trajectories; the report :func:`run_traj_metrics` returns.

    Args:
        reference: ground truth.
        estimate: the estimate.
        align: ``"se3"``, ``"sim3"`` or ``"none"`` (see :func:`alignment_mode`).
        correct_scale: also estimate a scale (evo's ``--correct_scale``).
        delta: RPE pair distance, frames (integer >= 1) or metres (> 0).
        delta_unit: ``"frames"`` or ``"m"`` (``"meters"`` too).
        all_pairs: every pair ``delta`` apart instead of consecutive ones (evo's ``--all_pairs``).
        pairs_from_reference: choose the RPE pairs on the reference (evo's ``--pairs_from_reference``).
        max_diff_s: largest time difference of an associated pair, seconds (>= 0).
        t_offset_s: added to the estimate's timestamps for the association, seconds.
        by_index: associate pose ``k`` with pose ``k`` (equal lengths) instead of by timestamp.

    Returns:
        A JSON-ready dict with ``association``, ``alignment``, ``ape`` (translation stats, m),
        ``rpe`` (``translation`` m and ``rotation`` deg stats, or ``None`` with ``rpe_error`` when no
        pair fits), ``mpe`` and ``normalized_ape`` (percent, or ``None`` with a reason) and the
        per-pose series used by :func:`plot_report` under ``series``.

    Raises:
        ValueError: for a bad option value.
        AssociationError: if no timestamps match.
        DataFormatError: for ``by_index`` with unequal lengths.
        AlignmentError: for a degenerate alignment (fewer than 2 or collinear positions).
    """
    mode = alignment_mode(align, correct_scale)
    unit = {"frames": "frames", "f": "frames", "m": "meters", "meters": "meters"}.get(delta_unit)
    if unit is None:
        raise ValueError(f"delta_unit must be 'frames' or 'm', got {delta_unit!r}")
    if not (math.isfinite(max_diff_s) and max_diff_s >= 0):
        raise ValueError(f"max_diff_s must be a finite number >= 0, got {max_diff_s}")
    if not math.isfinite(t_offset_s):
        raise ValueError(f"t_offset_s must be finite, got {t_offset_s}")
    if by_index:
        if len(reference) != len(estimate):
            raise DataFormatError(
                f"association by index needs equal lengths (KITTI files without times, as evo's kitti "
                f"mode): reference has {len(reference)} poses, estimate {len(estimate)}"
            )
        est_a, ref_a = estimate, reference
    else:
        est_a, ref_a = associate(estimate, reference, round(max_diff_s * 1e6), round(t_offset_s * 1e6))
    est_al, tf = align_trajectory(est_a, ref_a, mode)
    report: dict[str, Any] = {
        "association": {
            "method": "index" if by_index else "timestamp",
            "max_diff_s": None if by_index else float(max_diff_s),
            "t_offset_s": None if by_index else float(t_offset_s),
            "pairs": len(est_a),
        },
        "alignment": {
            "mode": mode,
            "description": _ALIGN_TEXT[mode],
            "rotation": tf.R.cpu().tolist(),
            "translation_m": tf.t.cpu().tolist(),
            "scale": float(tf.s),
        },
    }
    ape = absolute_translation_errors(est_a, ref_a, mode)
    report["ape"] = {"translation_m": _stats(ape)}
    selection = {"all_pairs": all_pairs, "alignment": mode, "pairs_from_reference": pairs_from_reference}
    trans, rot, pairs = relative_pose_errors(est_a, ref_a, delta, unit, **selection)
    rpe: dict[str, Any] = {
        "delta": float(delta) if unit == "meters" else int(delta),
        "delta_unit": "m" if unit == "meters" else "frames",
        "all_pairs": bool(all_pairs),
        "pairs_from": "reference" if pairs_from_reference else "estimate",
        "num_pairs": int(pairs.shape[0]),
    }
    if pairs.shape[0]:
        rpe["translation_m"], rpe["rotation_deg"] = _stats(trans), _stats(rot)
    else:
        rpe["translation_m"] = rpe["rotation_deg"] = None
        rpe["error"] = f"no pose pair {delta} {rpe['delta_unit']} apart: is the trajectory too short?"
    report["rpe"] = rpe
    mpe_delta = int(delta) if unit == "frames" else 1
    try:
        mpe_value: float | None = mean_position_error(est_a, ref_a, mpe_delta, all_pairs, mode)
        mpe_reason = None
    except ValueError as e:
        mpe_value, mpe_reason = None, str(e)
    report["mpe"] = {"percent": mpe_value, "delta_frames": mpe_delta, "error": mpe_reason}
    length = ref_a.path_length_m()
    nape: float | None
    if length <= 0:
        nape, nape_reason = None, "the reference path length is zero"
    elif mode in ("se3", "sim3"):
        nape, nape_reason = normalized_ape(est_a, ref_a, alignment=mode), None  # type: ignore[arg-type]
    else:
        nape, nape_reason = 100.0 * float(ape.mean()) / length, None
    report["normalized_ape"] = {
        "percent": nape,
        "reference_path_length_m": length,
        "alignment": mode,
        "error": nape_reason,
    }
    t0 = int(ref_a.timestamps_us[0])
    t_rel = ((ref_a.timestamps_us - t0).double() / 1e6).tolist() if not by_index else list(range(len(ref_a)))
    report["series"] = {
        "time_s" if not by_index else "index": t_rel,
        "reference_xyz_m": ref_a.positions.cpu().tolist(),
        "estimate_aligned_xyz_m": est_al.positions.cpu().tolist(),
        "ape_translation_m": ape.cpu().tolist(),
        "rpe_pairs": pairs.tolist(),
        "rpe_translation_m": trans.cpu().tolist(),
        "rpe_rotation_deg": rot.cpu().tolist(),
    }
    return report


def run_traj_metrics(
    reference: PathLike,
    estimate: PathLike,
    ref_format: str = "auto",
    est_format: str = "auto",
    ref_times: PathLike | None = None,
    est_times: PathLike | None = None,
    *,
    strict: bool = False,
    plot: PathLike | None = None,
    json_path: PathLike | None = None,
    include_series: bool = False,
    **metric_options: Any,
) -> dict[str, Any]:
    """Read two trajectory files and compute the report of :func:`trajectory_metrics_report`.

    Args:
        reference: ground-truth file.
        estimate: estimate file.
        ref_format: ``"auto" | "tum" | "kitti" | "euroc"`` of ``reference``.
        est_format: the same for ``estimate``.
        ref_times: KITTI ``times.txt`` of a KITTI reference (else KITTI poses are associated by index).
        est_times: the same for the estimate.
        strict: raise on repeated or decreasing timestamps instead of repairing them.
        plot: write a PNG (or any matplotlib format, by suffix) of trajectories and errors here.
        json_path: write the report as JSON here (atomic).
        include_series: keep the per-pose series in the returned dict and the JSON (large files).
        **metric_options: the options of :func:`trajectory_metrics_report` by name: ``align``,
            ``correct_scale``, ``delta``, ``delta_unit``, ``all_pairs``, ``pairs_from_reference``,
            ``max_diff_s``, ``t_offset_s`` (its defaults where left out; ``by_index`` follows from
            the files: KITTI poses without times are associated by index).

    Returns:
        The report, with ``reference`` / ``estimate`` file information and ``warnings`` (the
        repairs made while reading).

    Raises:
        FileNotFoundError: if a file does not exist.
        DataFormatError: for malformed files, or a KITTI file without times against a timed one.
        AssociationError, AlignmentError, ValueError: see :func:`trajectory_metrics_report`.
        TypeError: for an option :func:`trajectory_metrics_report` does not take.
    """
    notes: list[str] = []
    ref = _load(reference, ref_format, ref_times, strict, notes)
    est = _load(estimate, est_format, est_times, strict, notes)
    if ref.timed != est.timed:
        untimed, flag = (ref, "--ref-times") if not ref.timed else (est, "--est-times")
        raise DataFormatError(
            f"{untimed.path}: KITTI poses without timestamps cannot be associated with the timestamps of "
            f"the other file; pass its times.txt ({flag})"
        )
    by_index = not ref.timed
    metrics = trajectory_metrics_report(ref.trajectory, est.trajectory, by_index=by_index, **metric_options)
    report = {"reference": _file_info(ref), "estimate": _file_info(est), **metrics, "warnings": notes}
    if plot is not None:
        report["plot"] = str(plot_report(report, plot))
    series = report.pop("series")
    if include_series:
        report["series"] = series
    if json_path is not None:
        from evo_toolkit.utils.io import write_json_atomic

        report["json"] = str(json_path)
        write_json_atomic(json_path, report)
    return report


# ------------------------------------------------------------------------------------------ output
def _fmt(v: float | None) -> str:
    return f"{v:>11.6g}" if v is not None else f"{'-':>11}"


def format_report(report: dict[str, Any]) -> str:
    """The report as text: inputs, association, alignment, then one table row per metric (evo's stats)."""

    def file_line(key: str) -> str:
        f = report[key]
        extra = []
        if f["out_of_order"]:
            extra.append(f"{f['out_of_order']} out of order, sorted")
        if f["dropped_duplicates"]:
            extra.append(f"{f['dropped_duplicates']} repeated timestamps dropped")
        if not f["timed"]:
            extra.append("no timestamps")
        more = f"; {', '.join(extra)}" if extra else ""
        return f"{key:<11}{f['path']} ({f['format']}, {f['poses']} poses{more})"

    a = report["association"]
    if a["method"] == "index":
        assoc = f"{a['pairs']} pairs by index"
    else:
        assoc = (
            f"{a['pairs']} pairs by timestamp (max diff {a['max_diff_s']:g} s, offset {a['t_offset_s']:g} s)"
        )
    al = report["alignment"]
    scale = f", scale {al['scale']:.6g}" if al["mode"] in ("sim3", "scale") else ""
    lines = [
        file_line("reference"),
        file_line("estimate"),
        f"{'associated':<11}{assoc}",
        f"{'alignment':<11}{al['description']}{scale}",
        "",
    ]
    cols = ("rmse", "mean", "median", "std", "min", "max", "sse")
    head = f"{'metric':<30}{'unit':<6}" + "".join(f"{c:>11}" for c in cols) + f"{'n':>8}"
    lines += [head, "-" * len(head)]

    def row(name: str, unit: str, st: dict[str, float] | None) -> str:
        if st is None:
            return f"{name:<30}{unit:<6}" + "".join(_fmt(None) for _ in cols) + f"{0:>8}"
        return f"{name:<30}{unit:<6}" + "".join(_fmt(st[c]) for c in cols) + f"{st['num']:>8}"

    r = report["rpe"]
    d = f"{r['delta']:g} {r['delta_unit']}" + (", all pairs" if r["all_pairs"] else "")
    lines.append(row("APE translation (ATE)", "m", report["ape"]["translation_m"]))
    lines.append(row(f"RPE translation ({d})", "m", r["translation_m"]))
    lines.append(row(f"RPE rotation ({d})", "deg", r["rotation_deg"]))
    m, n = report["mpe"], report["normalized_ape"]
    lines.append(f"{'MPE (' + str(m['delta_frames']) + ' frames)':<30}{'%':<6}{_fmt(m['percent'])}")
    lines.append(f"{'normalised APE (mean/length)':<30}{'%':<6}{_fmt(n['percent'])}")
    for key, what in (("rpe", "RPE"), ("mpe", "MPE"), ("normalized_ape", "normalised APE")):
        err = report[key].get("error")
        if err:
            lines.append(f"note: {what}: {err}")
    for w in report.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def plot_report(report: dict[str, Any], path: PathLike) -> Path:
    """Draw the associated trajectories (top view) and the APE / RPE series; write ``path`` atomically.

    Needs ``report["series"]`` (as returned by :func:`trajectory_metrics_report`). Uses matplotlib's
    object API with the Agg canvas (no display needed).

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from evo_toolkit.utils.io import save_figure_atomic

    s = report["series"]
    ref = np.asarray(s["reference_xyz_m"], dtype=np.float64).reshape(-1, 3)
    est = np.asarray(s["estimate_aligned_xyz_m"], dtype=np.float64).reshape(-1, 3)
    timed = "time_s" in s
    x = np.asarray(s["time_s"] if timed else s["index"], dtype=np.float64)
    xlabel = "time since the first associated pose [s]" if timed else "pose index"
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    extent = ref.max(axis=0) - ref.min(axis=0) if ref.size else np.zeros(3)
    i, j = sorted(np.argsort(extent)[-2:].tolist())
    names = "xyz"
    ax = axes[0, 0]
    ax.plot(ref[:, i], ref[:, j], "--", color="0.3", lw=1.2, label="reference")
    ax.plot(est[:, i], est[:, j], color="tab:blue", lw=1.2, label=f"estimate ({report['alignment']['mode']})")
    if ref.size:
        ax.plot(ref[0, i], ref[0, j], "ko", ms=4)
    ax.set_xlabel(f"{names[i]} [m]")
    ax.set_ylabel(f"{names[j]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("associated trajectories (top view of the two widest axes)")
    ape = report["ape"]["translation_m"]
    ax = axes[0, 1]
    ax.plot(x, s["ape_translation_m"], color="tab:red", lw=1)
    ax.axhline(ape["rmse"], color="k", lw=0.8, ls=":", label=f"rmse {ape['rmse']:.4g} m")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("APE translation [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("absolute position error")
    pairs = np.asarray(s["rpe_pairs"], dtype=np.int64).reshape(-1, 2)
    xp = x[pairs[:, 0]] if pairs.size else np.zeros(0)
    r = report["rpe"]
    for ax, key, unit, color in (
        (axes[1, 0], "rpe_translation_m", "m", "tab:green"),
        (axes[1, 1], "rpe_rotation_deg", "deg", "tab:purple"),
    ):
        ax.plot(xp, s[key], ".-", color=color, lw=0.8, ms=2)
        ax.set_xlabel(xlabel + " (pair start)")
        ax.set_ylabel(f"RPE {'translation' if unit == 'm' else 'rotation'} [{unit}]")
        ax.set_title(f"relative pose error, delta {r['delta']:g} {r['delta_unit']}")
    return save_figure_atomic(fig, path, dpi=110)


def traj_metrics_command(
    ref: str,
    est: str,
    max_diff: float = 0.01,
    t_offset: float = 0.0,
    json: str | None = None,
    **options: Any,
) -> int:
    """``evo-toolkit traj-metrics``: :func:`run_traj_metrics`, warnings to stderr, the report printed.

    Args:
        ref: the reference file (``reference``).
        est: the estimate file (``estimate``).
        max_diff: ``max_diff_s``, seconds (the command's ``--max-diff``).
        t_offset: ``t_offset_s``, seconds (``--t-offset``).
        json: ``json_path``, the JSON file to write (``--json``).
        **options: the other options of :func:`run_traj_metrics` by name (``ref_format``,
            ``est_times``, ``align``, ``delta``, ``strict``, ``plot``, ...; the command's options).

    Returns:
        The exit status 0.
    """
    import sys

    report = run_traj_metrics(ref, est, max_diff_s=max_diff, t_offset_s=t_offset, json_path=json, **options)
    for w in report["warnings"]:
        print(f"evo-toolkit traj-metrics: warning: {w}", file=sys.stderr)
    print("\n".join(line for line in format_report(report).splitlines() if not line.startswith("warning: ")))
    for key in ("plot", "json"):
        if key in report:
            print(f"wrote {report[key]}")
    return 0
