"""``evo-toolkit export``: a stage-2 PoseModule checkpoint (or TartanEVO file) -> a TartanEVO file."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["export_command"]


def export_command(
    checkpoint: str, output: str, half: bool = False, metadata: str | None = None, stage1: str | None = None
) -> Path:
    """Write ``checkpoint``'s TartanEVO as :func:`~evo_toolkit.odometry.save_tartanevo` file ``output``.

    Args:
        checkpoint: a stage-2 PoseModule ``.ckpt`` (``flow_net.*`` + ``pose_head.*``) or a TartanEVO
            file (re-exported, e.g. to float16; a stage-1 head in it is kept).
        output: the file to write (atomic).
        half: store float16 weights (half the size).
        metadata: a JSON file merged into the stored metadata.
        stage1: a stage-1 PoseModule ``.ckpt`` whose pose head (trained on ground-truth flow) is stored
            too, for ``evo-toolkit odometry --flow-source ground_truth``.

    Returns:
        The written file.
    """
    from evo_toolkit.odometry import load_pose_head, load_tartanevo, save_tartanevo

    model, meta = load_tartanevo(checkpoint)
    heads = meta.pop("pose_heads", [])
    if stage1:
        stage1_head = load_pose_head(stage1)
    elif "stage1" in heads:  # re-exporting a file that carries one: keep it
        stage1_head = load_tartanevo(checkpoint, pose_head="stage1")[0].pose_head
    else:
        stage1_head = None
    if metadata:
        meta = {**meta, **json.loads(Path(metadata).read_text())}
    meta["source_checkpoint"] = Path(checkpoint).name
    if stage1:
        meta["stage1_checkpoint"] = Path(stage1).name
    out = save_tartanevo(model, output, metadata=meta, half=half, stage1_head=stage1_head)
    n = sum(p.numel() for p in model.parameters())
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, {n:,} parameters"
        + (" + a stage-1 pose head" if stage1_head is not None else "")
        + f", {'float16' if half else 'float32'} weights)"
    )
    return out
