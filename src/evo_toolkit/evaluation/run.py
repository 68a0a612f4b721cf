"""``run_evaluation``: an evaluation recipe end to end (datasets, every method, tables)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import yaml

from evo_toolkit.data.protocols import get_protocol
from evo_toolkit.evaluation.flow import check_num_bins, evaluate_flow, write_dsec_submission
from evo_toolkit.evaluation.odometry import evaluate_odometry, score_odometry
from evo_toolkit.evaluation.recipes import build_datasets, load_recipe
from evo_toolkit.evaluation.tables import write_tables
from evo_toolkit.utils.io import write_text_atomic

__all__ = ["run_evaluation"]


def _method_dir(out_dir: Path, name: str) -> Path:
    return out_dir / name.replace(" ", "_").replace("/", "_")


def run_evaluation(
    recipe_path: str | os.PathLike, overrides: Sequence[str] = (), progress: bool = True
) -> dict[str, dict[str, dict[str, float]]]:
    """Run an evaluation recipe end to end (see the module docstring); returns ``{method: table}``."""
    recipe = load_recipe(recipe_path, overrides)
    protocol = get_protocol(recipe["protocol"])
    out_dir = Path(recipe["output_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "recipe.yaml", yaml.safe_dump(recipe, sort_keys=False))
    datasets = build_datasets(recipe)
    device = recipe.get("device", "cpu")
    results: dict[str, dict[str, dict[str, float]]] = {}
    for m in recipe["methods"]:
        if m["kind"] == "flow":
            if protocol.task != "flow":
                raise ValueError(f"method {m['name']!r}: kind 'flow' under odometry protocol {protocol.name}")
            from evo_toolkit.odometry.checkpoints import load_flow_network

            net = load_flow_network(m.get("checkpoint"), m.get("flow_net"))
            check_num_bins(datasets, net, f"method {m['name']!r}")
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
