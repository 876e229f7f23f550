"""Arm verification of grasps: collision-free IK of each grasp's end-effector pose with the whole robot in the scene.

For every grasp, :func:`verify_grasps` solves IK for ``grasp.ee_pose`` (``T_base_ee``) with the batched LM solver
of :mod:`reachgrasp.kinematics.ik` (more effort than the offline reachability build: ``IKSettings(restarts=30,
max_iter=200)`` by default, and the robot's home configuration tried as a first seed) and accepts a solution only
if it is collision-free in the full collision world (:class:`~reachgrasp.kinematics.robot_world.RobotWorld`):

* self-collision of the robot (SRDF-filtered pairs);
* every moving link (arm and hand) against the robot's static environment (``robot.environment``: floor, cell
  walls) and the scene's obstacles (table, distractors);
* the arm links (every link that is not a hand link) against the target object;
* the hand links are **not** checked against the target object: a closed grasp touches it by construction.

The hand is posed at the grasp's closed DOFs (``grasp.dofs``): the reduced planning model fixes the finger joints
at ``robot.toml`` ``fixed_joints`` (the open hand), so the hand links are re-posed from the
:class:`~reachgrasp.grasping.hand.Hand` model at the grasp's DOFs on the palm's parent joint. The collision checks
run inside the IK's restart loop (the solver's checker is replaced by the scene's), so a solution that collides with
the scene is discarded and the next start is tried: collision-aware restarts, not a post-hoc filter.

Random starts are seeded by the pose itself, so a grasp's verdict does not depend on its position in a list: the
planner's verification and the evaluation's ground truth agree grasp by grasp.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.kinematics.ik import IKSettings, IKSolver, Reason
from reachgrasp.kinematics.robot_world import RobotWorld, object_pieces

if TYPE_CHECKING:
    from reachgrasp.scene import Scene

__all__ = ["GraspIK", "verify_grasps", "VERIFY_SETTINGS", "GraspVerifier"]

VERIFY_SETTINGS = IKSettings(restarts=30, max_iter=200)
"""IK effort of the verification (the offline build uses ``IKSettings()``: 6 restarts, 40 iterations)."""


@dataclass
class GraspIK:
    """Collision-free IK of one grasp.

    ``reason``: ``"ok"``, ``"no_ik"`` (no converged solution from any start), ``"out_of_reach"`` (wrist point
    beyond the arm's reach), ``"self_collision"`` or ``"env_collision"`` (IK exists but every converged solution
    collided; ``collisions`` counts the colliding categories seen: ``self``, ``env`` (environment/obstacles),
    ``arm_object``). ``q`` (n_dof,) joint values in config order (rad / m), None unless ``success``.
    """

    success: bool
    q: NDArray[np.float64] | None
    reason: str
    pos_err: float = float("nan")
    rot_err: float = float("nan")
    collisions: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def _pose_hash(T: NDArray[np.float64]) -> int:
    """64-bit hash of poses (N, 4, 4): seeds random IK starts by the pose itself, not by its place in a list."""
    return int.from_bytes(hashlib.sha256(np.ascontiguousarray(T).tobytes()).digest()[:8], "little")


def _ee_matrix(grasp: Any) -> NDArray[np.float64]:
    p = grasp.ee_pose
    if hasattr(p, "matrix"):
        return p.matrix()
    return np.asarray(p, dtype=np.float64)


class GraspVerifier:
    """Verifies grasps of one scene in one collision world whose hand is re-posed at each grasp's closed posture.

    Not thread-safe (the worlds hold scratch data); one per call of :func:`reachgrasp.plan`.
    """

    def __init__(self, scene: "Scene", settings: IKSettings | None = None, seed_home: bool = True) -> None:
        self.scene = scene
        self.settings = settings or VERIFY_SETTINGS
        self.solver = IKSolver(scene.robot, self.settings)
        self.obj = object_pieces(scene)
        self.seed_home = seed_home
        self._world: RobotWorld | None = None  # one collision world, its hand re-posed per closed posture
        self._world_key: tuple | None = None
        self._posed: dict[tuple, NDArray[np.float64]] = {}
        self._screen: IKSolver | None = None

    def verify(self, grasp: Any) -> GraspIK:
        """Collision-free IK of one grasp (``ee_pose`` and closed ``dofs``)."""
        return self.verify_pose(_ee_matrix(grasp), grasp.dofs)

    def verify_pose(self, T_base_ee: NDArray[np.float64], dofs: Any) -> GraspIK:
        """Collision-free IK of the end-effector pose ``T_base_ee`` (4, 4) with the hand at the closed ``dofs``
        (n_dof,): :meth:`verify` before the grasp's result model exists."""
        robot, s = self.scene.robot, self.settings
        t0 = time.perf_counter()
        dofs = np.asarray(dofs, dtype=np.float64).reshape(-1)
        key = tuple(np.round(dofs, 9))
        posed = self._posed.setdefault(key, dofs)  # a posture within 1e-9 of an earlier one reuses its pose
        world = self._world
        if world is None:
            world = self._world = RobotWorld(robot, self.scene.obstacles, self.obj, hand_dofs=posed, hand=self.scene.hand)
        elif key != self._world_key:
            world.set_hand_dofs(posed)
        self._world_key = key
        world.hits = {c: 0 for c in world.hits}
        self.solver.checker = world  # collision-aware restarts: every converged start is checked against the scene
        T = np.asarray(T_base_ee, dtype=np.float64).reshape(1, 4, 4)
        seeds = robot.home[None] if self.seed_home else None
        h = _pose_hash(T)
        res = self.solver.solve(T, seeds=seeds, rng=np.random.default_rng([s.seed, h]))
        ok = bool(res.success[0])
        return GraspIK(
            success=ok,
            q=res.q[0].copy() if ok else None,
            reason=Reason(int(res.reason[0])).name.lower(),
            pos_err=float(res.pos_err[0]),
            rot_err=float(res.rot_err[0]),
            collisions={c: n for c, n in world.hits.items() if n},
            seconds=time.perf_counter() - t0,
        )

    def screen_poses(self, T_base_ee: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N,) whether the arm reaches each end-effector pose (N, 4, 4) by the offline build's IK effort
        (``IKSettings()``) and the robot's own collision checks (itself, its static environment), the scene's
        obstacles and object not checked: a fast screen, the verdict is :meth:`verify_pose`'s."""
        T = np.asarray(T_base_ee, dtype=np.float64).reshape(-1, 4, 4)
        if self._screen is None:
            self._screen = IKSolver(self.scene.robot, IKSettings(seed=self.settings.seed))
        h = _pose_hash(T)
        return self._screen.solve(T, seeds=self.scene.robot.home, rng=np.random.default_rng([self.settings.seed, h])).success


def verify_grasps(scene: "Scene", grasps: Sequence[Any], settings: IKSettings | None = None,
                  seed_home: bool = True) -> list[GraspIK]:  # fmt: skip
    """Collision-free IK for each grasp of ``scene`` (module docstring); deterministic for given settings."""
    v = GraspVerifier(scene, settings, seed_home)
    return [v.verify(g) for g in grasps]
