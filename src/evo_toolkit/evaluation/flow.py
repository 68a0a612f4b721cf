"""Flow evaluation: a flow network from any checkpoint, scored under a protocol with the metric classes."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.protocols import EvalProtocol

__all__ = ["check_num_bins", "evaluate_flow", "write_dsec_submission"]


def check_num_bins(datasets: Sequence[Dataset], net: torch.nn.Module, where: str) -> None:
    """Refuse datasets whose voxel grids have another number of bins than the flow network takes.

    Only event-voxel networks are checked (E-RAFT: ``in_channels``); EV-FlowNet reads histograms and
    RAFT frames.

    Raises:
        ValueError: naming the dataset's ``num_bins`` and the network's.
    """
    from evo_toolkit.flow import ERAFT, FrameRAFT

    if not isinstance(net, ERAFT) or isinstance(net, FrameRAFT):
        return
    for ds in datasets:
        bins = getattr(ds, "num_bins", None)
        if bins is not None and int(bins) != int(net.in_channels):
            raise ValueError(
                f"{where}: the dataset makes {bins}-bin voxel grids but the flow network takes "
                f"{net.in_channels} (set dataset.init_args.num_bins={net.in_channels})"
            )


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
            flow = predict_flow(backbone, batch, iters=iters, upsample="last")[0][-1][0].float().cpu()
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
            pred = predict_flow(backbone, batch, iters=iters, upsample="last")[0][-1].float()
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
    from evo_toolkit.evaluation.tables import mean_row

    table["mean"] = mean_row(table)
    return table
