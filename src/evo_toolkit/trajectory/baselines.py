"""Odometry baselines that need no learning: zero motion and constant velocity.

The demo and the evaluation tables set TartanEVO beside them on the same sequences: a learned model
that does not clearly beat both has learned nothing about motion.
"""

from __future__ import annotations

from evo_toolkit.trajectory.integrate import integrate, relative_motions
from evo_toolkit.trajectory.trajectory import Trajectory

__all__ = ["constant_velocity_trajectory", "zero_motion_trajectory"]


def zero_motion_trajectory(reference: Trajectory) -> Trajectory:
    """The camera never moves: every pose equals the reference's first pose (same timestamps).

    Args:
        reference: the ground truth, ``N >= 1`` poses.

    Returns:
        A new :class:`Trajectory` of ``N`` identical poses.
    """
    return Trajectory(
        reference.timestamps_us.clone(), reference.poses[:1].expand(len(reference), 4, 4).clone()
    )


def constant_velocity_trajectory(reference: Trajectory) -> Trajectory:
    """The first ground-truth step, repeated: ``T_world_k = T_world_0 @ M^k`` with ``M = inv(T_0) @ T_1``.

    The motion per frame (translation and rotation, in the camera frame) is the one of the first
    reference step, so the baseline knows the true speed and turn rate at the start and nothing after.

    Args:
        reference: the ground truth, ``N >= 2`` poses.

    Returns:
        A new :class:`Trajectory` at the reference's timestamps.

    Raises:
        ValueError: for fewer than 2 reference poses.
    """
    if len(reference) < 2:
        raise ValueError(f"constant_velocity_trajectory: needs >= 2 reference poses, got {len(reference)}")
    first_step = relative_motions(reference[:2])[0]
    steps = first_step.expand(len(reference) - 1, 4, 4).clone()
    return integrate(steps, reference.poses[0], timestamps_us=reference.timestamps_us.clone())
