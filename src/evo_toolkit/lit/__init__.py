"""Lightning modules and callbacks: flow training, two-stage pose fine-tuning, odometry evaluation."""

from __future__ import annotations

from evo_toolkit.flow.predict import predict_flow
from evo_toolkit.lit.callbacks import FreezeFlow, freeze_module
from evo_toolkit.lit.flow_module import FlowModule
from evo_toolkit.lit.odometry_module import OdometryModule
from evo_toolkit.lit.pose_module import PoseModule
from evo_toolkit.odometry.checkpoints import load_flow_weights, load_submodule_weights

__all__ = [
    "FlowModule",
    "FreezeFlow",
    "OdometryModule",
    "PoseModule",
    "freeze_module",
    "load_flow_weights",
    "load_submodule_weights",
    "predict_flow",
]
