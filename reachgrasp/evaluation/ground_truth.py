"""Grasp reachability ground truth: collision-free IK of each grasp's end-effector pose with the full robot.

For every grasp, :func:`grasp_ik` solves IK for ``grasp.ee_pose`` (``T_base_ee``) with the batched LM solver of
:mod:`reachgrasp.kinematics.ik` (more effort than the offline reachability build: ``IKSettings(restarts=30, max_iter=200)``
by default, and the robot's home configuration tried as a first seed) and accepts a solution only if it is
collision-free in the full collision world (:class:`~reachgrasp.evaluation._robot_world.RobotWorld`):

* self-collision of the robot (SRDF-filtered pairs);
* every moving link (arm and hand) against the robot's static environment (``robot.environment``: floor, cell
  walls) and the scene's obstacles (table, distractors);
* the arm links (every link that is not a hand link) against the target object;
* the hand links are **not** checked against the target object: a closed grasp touches it by construction.

The hand is posed at the grasp's closed DOFs (``grasp.dofs``): the reduced planning model fixes the finger joints
at ``robot.toml`` ``fixed_joints`` (the open hand), so the hand links are re-posed from the
:class:`~reachgrasp.grasping.hand.Hand` model at the grasp's DOFs on the palm's parent joint. The collision checks run
inside the IK's restart loop (the solver's checker is replaced by the scene's), so a solution that collides with
the scene is discarded and the next start is tried: collision-aware restarts, not a post-hoc filter.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.kinematics.ik import IKSettings, IKSolver, Reason
from reachgrasp.evaluation._robot_world import RobotWorld, object_pieces

__all__ = ["GroundTruthIK", "grasp_ik", "grasp_from_palm", "GROUND_TRUTH_SETTINGS"]

GROUND_TRUTH_SETTINGS = IKSettings(restarts=30, max_iter=200)
"""Default IK effort for the ground truth (the offline build uses ``IKSettings()``: 6 restarts, 40 iterations)."""


@dataclass
class GroundTruthIK:
    """IK ground truth of one grasp.

    ``reason``: ``"ok"``, ``"no_ik"`` (no converged solution from any start), ``"out_of_reach"`` (wrist point
    beyond the arm's reach), ``"self_collision"`` or ``"env_collision"`` (IK exists but every converged solution
    collided; ``collisions`` counts the colliding categories seen: ``self``, ``env`` (environment/obstacles),
    ``arm_object``). ``q`` (n_dof,) joint values in config order, None unless ``success``.
    """

    success: bool
    q: NDArray[np.float64] | None
    reason: str
    pos_err: float = float("nan")
    rot_err: float = float("nan")
    collisions: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def _ee_matrix(grasp: Any) -> NDArray[np.float64]:
    p = grasp.ee_pose
    if hasattr(p, "matrix"):
        return p.matrix()
    return np.asarray(p, dtype=np.float64)


def grasp_ik(scene: Any, grasps: Sequence[Any], settings: IKSettings | None = None,
             seed_home: bool = True) -> list[GroundTruthIK]:
    """Collision-free IK ground truth for each grasp of ``scene`` (see the module docstring).

    ``grasps``: :class:`reachgrasp.grasping.planner.Grasp` objects (uses ``ee_pose`` and ``dofs``). ``settings``: IK effort
    (default :data:`GROUND_TRUTH_SETTINGS`). Deterministic for given settings (``settings.seed``).
    """
    robot = scene.robot
    s = settings or GROUND_TRUTH_SETTINGS
    solver = IKSolver(robot, s)
    obj = object_pieces(scene)
    worlds: dict[tuple, RobotWorld] = {}
    out: list[GroundTruthIK] = []
    for g in grasps:
        t0 = time.perf_counter()
        dofs = np.asarray(g.dofs, dtype=np.float64).reshape(-1)
        key = tuple(np.round(dofs, 9))
        world = worlds.get(key)
        if world is None:
            world = worlds[key] = RobotWorld(robot, scene.obstacles, obj, hand_dofs=dofs, hand=scene.hand)
        world.hits = {c: 0 for c in world.hits}
        solver.checker = world  # collision-aware restarts: every converged start is checked against the scene
        T = _ee_matrix(g)[None]
        seeds = robot.home[None] if seed_home else None
        # per-grasp random starts seeded by the pose itself: a grasp's verdict does not depend on its list position
        h = int.from_bytes(hashlib.sha256(np.ascontiguousarray(T).tobytes()).digest()[:8], "little")
        res = solver.solve(T, seeds=seeds, rng=np.random.default_rng([s.seed, h]))
        ok = bool(res.success[0])
        out.append(GroundTruthIK(
            success=ok,
            q=res.q[0].copy() if ok else None,
            reason=Reason(int(res.reason[0])).name.lower(),
            pos_err=float(res.pos_err[0]),
            rot_err=float(res.rot_err[0]),
            collisions={c: n for c, n in world.hits.items() if n},
            seconds=time.perf_counter() - t0,
        ))
    return out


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
