"""Grasp reachability ground truth of the evaluation: collision-free IK of each grasp's end-effector pose with the
whole robot in the scene, by the core's :mod:`reachgrasp.grasping.verify` (the same checks the ``reachgrasp``
planner verifies its grasps with), plus :func:`grasp_from_palm` for hand-made grasps."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from reachgrasp.grasping.verify import VERIFY_SETTINGS, GraspIK, verify_grasps
from reachgrasp.kinematics.ik import IKSettings

__all__ = ["GroundTruthIK", "grasp_ik", "grasp_from_palm", "GROUND_TRUTH_SETTINGS"]

GroundTruthIK = GraspIK
"""One grasp's ground truth: the core's :class:`~reachgrasp.grasping.verify.GraspIK`."""
GROUND_TRUTH_SETTINGS = VERIFY_SETTINGS
"""IK effort of the ground truth: the planner's verification effort, so the two agree grasp by grasp."""


def grasp_ik(scene: Any, grasps: Sequence[Any], settings: IKSettings | None = None,
             seed_home: bool = True) -> list[GroundTruthIK]:  # fmt: skip
    """Collision-free IK ground truth for each grasp of ``scene``: the core's
    :func:`reachgrasp.grasping.verify.verify_grasps` at :data:`GROUND_TRUTH_SETTINGS`."""
    return verify_grasps(scene, grasps, settings or GROUND_TRUTH_SETTINGS, seed_home)


def grasp_from_palm(robot: Any, T_base_palm: Any, dofs: Sequence[float], pregrasp_dofs: Sequence[float] | None = None,
                    T_base_object: Any | None = None, hand: Any | None = None, energy: float = 0.0) -> Any:
    """A :class:`reachgrasp.grasping.planner.Grasp` from a palm pose (``T_base_palm`` 4x4) and closed hand DOFs, for tests and
    hand-made evaluations: ``ee_pose = T_base_palm @ inv(T_ee_palm)``; ``pose_in_object`` from ``T_base_object``
    (identity if None); ``pregrasp_dofs`` default to the closed DOFs; quality unknown (no force closure claimed)."""
    from reachgrasp.models import Grasp, Pose
    from reachgrasp.rotations import invert_transform

    T_bp = np.asarray(T_base_palm, dtype=np.float64)
    T_bo = np.eye(4) if T_base_object is None else np.asarray(T_base_object, dtype=np.float64)
    d = [float(v) for v in np.asarray(dofs, dtype=np.float64).reshape(-1)]
    joint_values: dict[str, float] = {}
    if hand is None:
        from reachgrasp.grasping.hand import Hand

        hand = Hand.load(robot, with_contacts=False)
    q = hand.joint_values(np.asarray(d))[0]
    joint_values = {j: float(v) for j, v in zip(hand.joint_names, q)}
    T_be = T_bp @ invert_transform(robot.T_ee_palm)
    return Grasp(
        rank=0,
        energy=float(energy),
        pose_in_object=Pose.from_matrix(invert_transform(T_bo) @ T_bp),
        pose_in_base=Pose.from_matrix(T_bp),
        ee_pose=Pose.from_matrix(T_be),
        pregrasp_pose=Pose.from_matrix(T_bp),
        pregrasp_ee_pose=Pose.from_matrix(T_be),
        approach_direction=tuple(float(v) for v in T_bp[:3, :3] @ hand.T_palm_approach[:3, 2]),
        dofs=d,
        joint_values=joint_values,
        amplitudes=[float(v) for v in hand.amplitudes_from_dofs(np.asarray(d))[0]],
        pregrasp_dofs=[float(v) for v in (d if pregrasp_dofs is None else np.asarray(pregrasp_dofs).reshape(-1))],
        virtual_force_closure=False,
        force_closure=False,
        epsilon=None,
        volume=None,
        R=None,
        reachable=None,
        reachability_test=None,
        n_contacts=0,
    )
