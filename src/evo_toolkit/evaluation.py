"""Cross-dataset evaluation: run an evaluation recipe, write the thesis' tables (Markdown + CSV) and plots.

An evaluation recipe (``recipes/eval/*.yaml``) names a protocol (:mod:`evo_toolkit.data.protocols`), a
dataset (``class_path``/``init_args``, optionally one instance per entry of ``sequences``), the methods
to compare and an output folder (see ``recipes/eval/flow_mvsec.yaml`` for a commented example:
``protocol``, ``output_dir``, ``device``, ``sequences`` + ``sequence_arg`` (the init argument that
receives each entry), ``dataset`` (``class_path``/``init_args``) and the list of methods, each with a
``name``, a ``kind`` and a ``checkpoint``).

``kind: flow`` evaluates a flow backbone (FlowModule checkpoint, official E-RAFT file, or a TartanEVO
checkpoint's flow network) with the protocol's pixel mask and crop: AEE and the 1/3/5 px accuracies
(Tables 3.2/3.3 of the thesis), DSEC's 1/2/3 px outliers and AE, MVSEC's outlier rule. ``kind:
odometry`` runs TartanEVO (``checkpoint: null`` = the shipped small checkpoint) and reports ATE
(Sim(3)), the thesis' MPE, the normalised APE and RPE per trajectory (Tables 3.4-3.8); with
``flow_source: ground_truth`` it feeds the dataset's ground-truth flow to the pose head instead
(``pose_head: auto|stage1|stage2``, auto = the checkpoint's stage-1 head when it has one). ``kind:
frames`` runs the frame-based TartanVO baseline (:class:`~evo_toolkit.odometry.FrameTartanVO`: RAFT on
frames + the same pose head; dataset with ``include_images: true``) under the same protocol. Everything goes
under ``output_dir``: ``results.md``, ``results.csv``, ``results.json``, the resolved recipe
(``recipe.yaml``), and per-sequence trajectories and plots for odometry.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import yaml
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.protocols import EvalProtocol, get_protocol
from evo_toolkit.odometry import FLOW_SOURCES, POSE_HEAD_CHOICES, OdometryResult

__all__ = [
    "apply_overrides",
    "evaluate_flow",
    "evaluate_odometry",
    "load_flow_backbone",
    "load_recipe",
    "run_evaluation",
    "score_odometry",
    "write_dsec_submission",
    "write_odometry_outputs",
    "write_tables",
]


#: Method kinds of an evaluation recipe.
METHOD_KINDS = ("flow", "odometry", "frames")


# ----------------------------------------------------------------------------------------- recipes
def apply_overrides(recipe: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of ``recipe`` with ``key.sub=value`` overrides applied (values parsed as YAML).

    A numeric part indexes a list, so ``methods.0.checkpoint=/ckpt/x.pt`` sets the first method's
    checkpoint (``methods=[...]`` still replaces the whole list).

    Raises:
        ValueError: for an override without ``=``, or a list index that is out of range or follows
            a value that is not a list.
    """
    out = copy.deepcopy(recipe)
    for item in overrides:
        if "=" not in item:
            raise ValueError(
                f"override {item!r}: expected KEY=VALUE (e.g. dataset.init_args.root=/data/mvsec)"
            )
        key, text = item.split("=", 1)
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ValueError(f"override {item!r}: the value is not valid YAML ({e})") from e
        parts = key.strip().split(".")
        node: Any = out
        for depth, p in enumerate(parts):
            last = depth == len(parts) - 1
            if isinstance(node, list):
                if not p.lstrip("-").isdigit() or not -len(node) <= int(p) < len(node):
                    raise ValueError(
                        f"override {item!r}: {'.'.join(parts[:depth]) or 'recipe'} is a list of "
                        f"{len(node)}; {p!r} is not an index into it"
                    )
                if last:
                    node[int(p)] = value
                    break
                if not isinstance(node[int(p)], (dict, list)):
                    node[int(p)] = {}
                node = node[int(p)]
                continue
            if last:
                node[p] = value
                break
            if not isinstance(node.get(p), (dict, list)):
                node[p] = {}
            node = node[p]
    return out


def load_recipe(path: str | os.PathLike, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Read an evaluation recipe and check its fields.

    Raises:
        FileNotFoundError: missing file.
        ValueError: a missing or malformed field (named in the message).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"evaluation recipe not found: {p}")
    try:
        recipe = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as e:
        raise ValueError(f"{p}: not valid YAML ({e})") from e
    if not isinstance(recipe, dict):
        raise ValueError(f"{p}: expected a mapping at the top level")
    recipe = apply_overrides(recipe, overrides)
    for key in ("protocol", "dataset", "methods", "output_dir"):
        if key not in recipe:
            raise ValueError(f"{p}: missing field {key!r}")
    try:
        get_protocol(recipe["protocol"])  # raises with the registered names
    except ValueError as e:
        raise ValueError(f"{p}: field 'protocol': {e}") from e
    ds = recipe["dataset"]
    if not isinstance(ds, dict) or "class_path" not in ds:
        raise ValueError(f"{p}: field 'dataset' needs class_path (and init_args)")
    methods = recipe["methods"]
    if not isinstance(methods, list) or not methods:
        raise ValueError(f"{p}: field 'methods' must be a non-empty list")
    for i, m in enumerate(methods):
        if not isinstance(m, dict) or m.get("kind") not in METHOD_KINDS or "name" not in m:
            raise ValueError(f"{p}: methods[{i}] needs a name and a kind in {METHOD_KINDS}, got {m!r}")
        if m.get("flow_source", "network") not in FLOW_SOURCES:
            raise ValueError(
                f"{p}: methods[{i}].flow_source must be one of {FLOW_SOURCES}, got {m['flow_source']!r}"
            )
        if m.get("pose_head", "auto") not in POSE_HEAD_CHOICES:
            raise ValueError(
                f"{p}: methods[{i}].pose_head must be one of {POSE_HEAD_CHOICES}, got {m['pose_head']!r}"
            )
        if m["kind"] != "odometry" and ("flow_source" in m or "pose_head" in m):
            raise ValueError(f"{p}: methods[{i}]: flow_source / pose_head apply to kind 'odometry' only")
    return recipe


def _build_datasets(recipe: dict[str, Any]) -> list[Dataset]:
    from lightning.pytorch.cli import instantiate_class

    ds = recipe["dataset"]
    init = dict(ds.get("init_args") or {})
    seqs = recipe.get("sequences")
    if not seqs:
        return [instantiate_class((), {"class_path": ds["class_path"], "init_args": init})]
    arg = recipe.get("sequence_arg", "sequences")
    out = []
    for s in seqs:
        value = [s] if arg == "sequences" else s
        out.append(instantiate_class((), {"class_path": ds["class_path"], "init_args": {**init, arg: value}}))
    return out


# ------------------------------------------------------------------------------------------- flow
def load_flow_backbone(
    path: str | os.PathLike | None, backbone: dict[str, Any] | None = None
) -> torch.nn.Module:
    """A flow backbone from a checkpoint.

    Args:
        path: FlowModule Lightning checkpoint (``backbone.*``), official E-RAFT file (``{"model": ...}``),
            PoseModule/TartanEVO checkpoint (``flow_net.*``) or a :func:`~evo_toolkit.odometry.save_tartanevo`
            file. ``None``: the flow network of the shipped TartanEVO checkpoint.
        backbone: ``class_path``/``init_args`` of the network (default: the E-RAFT preset recognised
            from the weight shapes).
    """
    from evo_toolkit.odometry.checkpoints import load_flow_network

    return load_flow_network(path, backbone)


def _center_crop(x: torch.Tensor, crop: tuple[int, int] | None) -> torch.Tensor:
    if crop is None:
        return x
    h, w = x.shape[-2:]
    ch, cw = crop
    if ch > h or cw > w:
        raise ValueError(f"protocol crop {crop} is larger than the data ({h}, {w})")
    top, left = (h - ch) // 2, (w - cw) // 2
    return x[..., top : top + ch, left : left + cw]


@torch.no_grad()
def write_dsec_submission(
    backbone: torch.nn.Module,
    datasets: Sequence[Dataset],
    out_dir: Path,
    device: torch.device | str = "cpu",
    iters: int | None = None,
    progress: bool = True,
) -> int:
    """Predict every DSEC-Flow test sample and write the benchmark's submission PNGs.

    Files go to ``out_dir/<sequence>/<file_index:06d>.png``
    (:func:`evo_toolkit.formats.dsec.write_submission`); zip ``out_dir`` for the server.
    Returns the number of files written.
    """
    from evo_toolkit.flow.predict import predict_flow
    from evo_toolkit.formats.dsec import write_submission

    device = torch.device(device)
    backbone = backbone.to(device).eval()
    count = 0
    for ds in datasets:
        loader = DataLoader(ds, batch_size=1, shuffle=False, collate_fn=collate_samples)
        for batch in tqdm(loader, desc="DSEC submission", disable=not progress, leave=False):
            if "file_index" not in batch:
                raise KeyError(f"{type(ds).__name__}: test samples need 'file_index' (DSECFlow split='test')")
            batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
            flow = predict_flow(backbone, batch, iters=iters)[0][-1][0].float().cpu()
            write_submission(out_dir, batch["sequence"][0], int(batch["file_index"][0]), flow)
            count += 1
    return count


@torch.no_grad()
def evaluate_flow(
    backbone: torch.nn.Module,
    datasets: Sequence[Dataset],
    protocol: EvalProtocol,
    device: torch.device | str = "cpu",
    batch_size: int = 1,
    iters: int | None = None,
    progress: bool = True,
) -> dict[str, dict[str, float]]:
    """Flow metrics per sequence under ``protocol`` (and ``"mean"``: the mean over sequences).

    Per-sequence numbers pool the evaluated pixels (DSEC's definition: AEE over all valid pixels),
    except for MVSEC protocols, whose AEE and outlier % are per-sample means averaged over samples
    (EV-FlowNet's convention). Keys: ``epe``, ``acc_1px``/``acc_3px``/``acc_5px`` (fraction < n px,
    the thesis' columns), ``npe1``/``npe2``/``npe3`` (% > n px, DSEC's), ``ae_deg``, ``outlier_pct``
    (MVSEC rule: > 3 px and > 5 % of the GT magnitude), ``num_samples``.
    """
    from evo_toolkit.flow.predict import predict_flow
    from evo_toolkit.metrics import (
        AngularError,
        EndPointError,
        FlowOutlierPercentage,
        MVSECOutlier,
        NPixelAccuracy,
    )
    from evo_toolkit.metrics.functional import mvsec_valid_mask

    device = torch.device(device)
    backbone = backbone.to(device).eval()
    reduction = "samples" if protocol.dataset == "mvsec" else "pixels"

    def metric_set() -> dict[str, Any]:
        return {
            "epe": EndPointError(reduction=reduction),
            "ae_deg": AngularError(reduction=reduction),
            "outlier_pct": MVSECOutlier(reduction=reduction),
            "acc": NPixelAccuracy((1, 3, 5), reduction=reduction),
            "npe": FlowOutlierPercentage((1, 2, 3), reduction=reduction),
        }

    per_sequence: dict[str, dict[str, Any]] = {}
    counts: dict[str, int] = defaultdict(int)
    for ds in datasets:
        loader = DataLoader(ds, batch_size=batch_size, shuffle=False, collate_fn=collate_samples)
        for batch in tqdm(loader, desc=f"flow {protocol.name}", disable=not progress, leave=False):
            if "flow" not in batch:
                raise KeyError(f"{type(ds).__name__}: samples have no ground-truth flow (test split?)")
            batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
            pred = predict_flow(backbone, batch, iters=iters)[0][-1].float()
            gt = batch["flow"].float()
            valid = batch["flow_valid"].bool()
            if protocol.mask == "events":
                if "event_mask" not in batch:
                    raise KeyError(
                        f"protocol {protocol.name} counts pixels with events: samples need event_mask"
                    )
                valid = valid & batch["event_mask"].bool()
                if protocol.dataset == "mvsec":  # EV-FlowNet also drops zero ground truth
                    valid = mvsec_valid_mask(gt, valid, batch["event_mask"].bool())
            elif protocol.mask == "all":
                valid = torch.ones_like(valid)
            pred, gt, valid = (_center_crop(t, protocol.crop) for t in (pred, gt, valid))
            names = list(batch["sequence"]) if "sequence" in batch else ["all"] * pred.shape[0]
            for name in dict.fromkeys(names):
                rows = [b for b, n in enumerate(names) if n == name and bool(valid[b].any())]
                if not rows:
                    continue
                metrics = per_sequence.setdefault(name, metric_set())
                for m in metrics.values():
                    m.update(pred[rows], gt[rows], valid[rows])
                counts[name] += len(rows)
    if not per_sequence:
        raise ValueError(f"evaluate_flow: no sample with evaluated pixels under protocol {protocol.name}")
    table: dict[str, dict[str, float]] = {}
    for name in sorted(per_sequence):
        row: dict[str, float] = {}
        for key, m in per_sequence[name].items():
            value = m.compute()
            values = value if isinstance(value, dict) else {key: value}
            row.update({k: float(v) for k, v in values.items()})
        row["num_samples"] = counts[name]
        table[name] = row
    table["mean"] = _mean_row(table)
    return table


def _mean_row(table: dict[str, dict[str, float]]) -> dict[str, float]:
    rows = list(table.values())
    keys = [k for k in rows[0] if k not in ("num_samples", "path_length_m")]
    mean = {k: sum(r[k] for r in rows) / len(rows) for k in keys}
    if "num_samples" in rows[0]:
        mean["num_samples"] = sum(r["num_samples"] for r in rows)
    return mean


# --------------------------------------------------------------------------------------- odometry
def evaluate_odometry(
    checkpoint: str | os.PathLike | None,
    datasets: Sequence[Dataset],
    protocol: EvalProtocol,
    output_dir: Path,
    device: torch.device | str = "cpu",
    progress: bool = True,
    mpe_delta: int = 1,
    flow_source: str = "network",
    pose_head: str = "auto",
) -> dict[str, dict[str, float]]:
    """TartanEVO trajectory metrics per sequence under ``protocol``; writes TUM files and plots.

    ``flow_source="ground_truth"`` feeds the datasets' ground-truth flow to the pose head (with
    ``pose_head="auto"``: the checkpoint's stage-1 head when it has one); metrics.json records both.
    """
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo_for

    path = checkpoint if checkpoint is not None else default_checkpoint()
    model, _, head = load_tartanevo_for(path, flow_source, pose_head)  # type: ignore[arg-type]
    return score_odometry(
        model, datasets, protocol, output_dir, device, progress, mpe_delta, flow_source, head
    )


def score_odometry(
    model: torch.nn.Module,
    datasets: Sequence[Dataset],
    protocol: EvalProtocol,
    output_dir: Path,
    device: torch.device | str = "cpu",
    progress: bool = True,
    mpe_delta: int = 1,
    flow_source: str = "network",
    pose_head: str | None = None,
) -> dict[str, dict[str, float]]:
    """Run an odometry network (TartanEVO or the frame baseline) over every sequence; metrics + outputs.

    ``flow_source`` as in :func:`~evo_toolkit.odometry.run_odometry`; ``pose_head`` (which head the
    model holds) is only recorded in metrics.json.

    Returns:
        ``{sequence: metrics, ..., "mean": metrics}``; TUM files, plots and ``metrics.json`` go to
        ``output_dir``.
    """
    from evo_toolkit.metrics.comparison import trajectory_metrics
    from evo_toolkit.odometry import run_odometry

    if protocol.task != "odometry":
        raise ValueError(f"protocol {protocol.name} is a {protocol.task} protocol, not odometry")
    model.to(torch.device(device))
    groups: dict[str, list[dict]] = defaultdict(list)
    for ds in datasets:
        for i in range(len(ds)):
            s = ds[i]
            groups[str(s.get("sequence", type(ds).__name__))].append(s)
    results, table = [], {}
    for name, samples in groups.items():
        res = run_odometry(
            model,
            samples,
            scale_from_gt=protocol.scale_from_gt,
            progress=progress,
            flow_source=flow_source,  # type: ignore[arg-type]
        )
        if res.reference is None:
            raise KeyError(f"sequence {name}: no ground-truth poses, so no trajectory metrics")
        results.append(res)
        table[name] = trajectory_metrics(res, mpe_delta=mpe_delta)
    doc: dict[str, Any] = {"protocol": protocol.to_dict(), "flow_source": flow_source, "sequences": table}
    if pose_head is not None:
        doc["pose_head"] = pose_head
    write_odometry_outputs(results, doc, output_dir)
    table = dict(sorted(table.items()))
    table["mean"] = _mean_row(table)
    return table


def write_odometry_outputs(
    results: Sequence[OdometryResult], metrics: dict[str, Any], out_dir: Path
) -> None:
    """Write each run's TUM trajectories (estimate, reference) and plot, and ``metrics.json``."""
    from evo_toolkit.trajectory.io import write_tum
    from evo_toolkit.viz import plot_trajectories

    out_dir.mkdir(parents=True, exist_ok=True)
    for r in results:
        write_tum(out_dir / f"{r.sequence}_estimate.tum", r.estimate)
        if r.reference is not None:
            write_tum(out_dir / f"{r.sequence}_reference.tum", r.reference)
        plot_trajectories(
            r.estimate.positions.numpy(),
            r.reference.positions.numpy() if r.reference is not None else None,
            labels=("TartanEVO" if r.flow_source == "network" else "pose head on GT flow", "ground truth"),
            path=out_dir / f"{r.sequence}_trajectory.png",
        )
    _atomic_text(out_dir / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True))


def _method_dir(out_dir: Path, name: str) -> Path:
    return out_dir / name.replace(" ", "_").replace("/", "_")


# ----------------------------------------------------------------------------------------- output
def write_tables(
    results: dict[str, dict[str, dict[str, float]]], protocol: EvalProtocol, out_dir: Path
) -> None:
    """Write ``results.md`` (one table per method), ``results.csv`` (long format) and ``results.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [f"# Evaluation: protocol `{protocol.name}`", "", protocol.notes, ""]
    rows_csv = []
    for method, table in results.items():
        cols = list(next(iter(table.values())).keys())
        md += [f"## {method}", "", "| sequence | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for seq, row in table.items():
            cells = [f"{row[c]:.4f}" if c in row else "" for c in cols]
            label = f"**{seq}**" if seq == "mean" else seq
            md.append(f"| {label} | " + " | ".join(cells) + " |")
            rows_csv += [
                {"method": method, "sequence": seq, "metric": c, "value": row[c]} for c in cols if c in row
            ]
        md.append("")
    _atomic_text(out_dir / "results.md", "\n".join(md) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["method", "sequence", "metric", "value"])
    w.writeheader()
    w.writerows(rows_csv)
    _atomic_text(out_dir / "results.csv", buf.getvalue())
    _atomic_text(
        out_dir / "results.json", json.dumps({"protocol": protocol.to_dict(), "results": results}, indent=2)
    )


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def run_evaluation(
    recipe_path: str | os.PathLike, overrides: Sequence[str] = (), progress: bool = True
) -> dict[str, dict[str, dict[str, float]]]:
    """Run an evaluation recipe end to end (see the module docstring); returns ``{method: table}``."""
    recipe = load_recipe(recipe_path, overrides)
    protocol = get_protocol(recipe["protocol"])
    out_dir = Path(recipe["output_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    _atomic_text(out_dir / "recipe.yaml", yaml.safe_dump(recipe, sort_keys=False))
    datasets = _build_datasets(recipe)
    device = recipe.get("device", "cpu")
    results: dict[str, dict[str, dict[str, float]]] = {}
    for m in recipe["methods"]:
        if m["kind"] == "flow":
            if protocol.task != "flow":
                raise ValueError(f"method {m['name']!r}: kind 'flow' under odometry protocol {protocol.name}")
            net = load_flow_backbone(m.get("checkpoint"), m.get("backbone"))
            if recipe.get("submission"):
                sub = _method_dir(out_dir / "submission", m["name"])
                n = write_dsec_submission(
                    net, datasets, sub, device=device, iters=m.get("iters"), progress=progress
                )
                print(f"{m['name']}: {n} submission files in {sub} (test GT is withheld: zip and upload)")
                continue
            results[m["name"]] = evaluate_flow(
                net,
                datasets,
                protocol,
                device=device,
                batch_size=int(recipe.get("batch_size", 1)),
                iters=m.get("iters"),
                progress=progress,
            )
        elif m["kind"] == "frames":
            # The frame baseline (FrameRAFT + TartanVO head), scored like kind 'odometry'. The dataset
            # must give frames (include_images: true); checkpoint = a save_frame_tartanvo file.
            from evo_toolkit.odometry import load_frame_tartanvo

            if protocol.task != "odometry":
                raise ValueError(
                    f"method {m['name']!r}: kind 'frames' under {protocol.task} protocol {protocol.name}"
                )
            if not m.get("checkpoint"):
                raise ValueError(
                    f"method {m['name']!r}: kind 'frames' needs a checkpoint "
                    "(a save_frame_tartanvo file; there is no shipped frame model)"
                )
            frame_model, _ = load_frame_tartanvo(m["checkpoint"])
            results[m["name"]] = score_odometry(
                frame_model,
                datasets,
                protocol,
                _method_dir(out_dir, m["name"]),
                device=device,
                progress=progress,
                mpe_delta=int(recipe.get("mpe_delta", 1)),
            )
        else:
            sub = _method_dir(out_dir, m["name"])
            results[m["name"]] = evaluate_odometry(
                m.get("checkpoint"),
                datasets,
                protocol,
                sub,
                device=device,
                progress=progress,
                mpe_delta=int(recipe.get("mpe_delta", 1)),
                flow_source=m.get("flow_source", "network"),
                pose_head=m.get("pose_head", "auto"),
            )
    if results:
        write_tables(results, protocol, out_dir)
    return results
