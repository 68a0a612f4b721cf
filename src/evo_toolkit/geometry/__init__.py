"""Geometry: frame conventions (NED <-> camera), pinhole cameras, SE(3) helpers, flow from depth + pose."""

from __future__ import annotations

from evo_toolkit.geometry.frames import NED_FROM_CAM, cam_to_ned, ned_to_cam

__all__ = ["NED_FROM_CAM", "cam_to_ned", "ned_to_cam"]
