"""Cross-dataset evaluation: run an evaluation recipe, write the thesis' tables (Markdown + CSV) and plots.

An evaluation recipe (``recipes/eval/*.yaml``) names a protocol (:mod:`evo_toolkit.data.protocols`), a
dataset (``class_path``/``init_args``, optionally one instance per entry of ``sequences``), the methods
to compare and an output folder (see ``recipes/eval/flow_mvsec.yaml`` for a commented example:
``protocol``, ``output_dir``, ``device``, ``sequences`` + ``sequence_arg`` (the init argument that
receives each entry), ``dataset`` (``class_path``/``init_args``) and the list of methods, each with a
``name``, a ``kind`` and a ``checkpoint``). The protocol sets the dataset's event window
(``dt_frames`` or ``window_us``) and frame range
(:meth:`~evo_toolkit.data.protocols.EvalProtocol.dataset_args`), so a recipe cannot disagree with it;
the dataset's ``num_bins`` must be the flow network's (checked).

``kind: flow`` evaluates a flow network (FlowModule checkpoint, official E-RAFT file, or a TartanEVO
checkpoint's flow network; ``flow_net``: its ``class_path``/``init_args`` when not E-RAFT) with the
protocol's pixel mask and crop: AEE and the 1/3/5 px accuracies (Tables 3.2/3.3 of the thesis), DSEC's
1/2/3 px outliers and AE, MVSEC's outlier rule. ``kind: odometry`` runs TartanEVO (``checkpoint: null``
= the shipped small checkpoint) and reports ATE (Sim(3)), the thesis' MPE, the normalised APE and RPE
per trajectory (Tables 3.4-3.8); with ``flow_source: ground_truth`` it feeds the dataset's ground-truth
flow to the pose head instead (``pose_head: auto|stage1|stage2``, auto = the checkpoint's stage-1 head
when it has one). ``kind: frames`` runs the frame-based TartanVO baseline
(:class:`~evo_toolkit.odometry.FrameTartanVO`: RAFT on frames + the same pose head; dataset with
``include_images: true``) under the same protocol. Everything goes under ``output_dir``: ``results.md``,
``results.csv``, ``results.json``, the resolved recipe (``recipe.yaml``), and per-sequence trajectories
and plots for odometry.

Modules: :mod:`~evo_toolkit.evaluation.recipes` (read, check, datasets), :mod:`~.flow`,
:mod:`~.odometry`, :mod:`~.tables`, :mod:`~.run` (:func:`run_evaluation`).
"""

from __future__ import annotations

from evo_toolkit.evaluation.flow import check_num_bins, evaluate_flow, write_dsec_submission
from evo_toolkit.evaluation.odometry import evaluate_odometry, score_odometry, write_odometry_outputs
from evo_toolkit.evaluation.recipes import METHOD_KINDS, apply_overrides, build_datasets, load_recipe
from evo_toolkit.evaluation.run import run_evaluation
from evo_toolkit.evaluation.tables import mean_row, write_tables

__all__ = [
    "METHOD_KINDS",
    "apply_overrides",
    "build_datasets",
    "check_num_bins",
    "evaluate_flow",
    "evaluate_odometry",
    "load_recipe",
    "mean_row",
    "run_evaluation",
    "score_odometry",
    "write_dsec_submission",
    "write_odometry_outputs",
    "write_tables",
]
