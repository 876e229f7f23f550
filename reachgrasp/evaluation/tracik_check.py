"""Independent reachability check of grasps: TRAC-IK (``pytracik``) plus the evaluation's collision checks.

The evaluation's ground truth (:mod:`reachgrasp.evaluation.ground_truth`) uses the same batched LM solver as the
``reachgrasp`` planner's verification, so the two cannot disagree by construction. This check solves each grasp's
``ee_pose`` (``T_base_ee``) with a different solver, TRAC-IK (KDL Newton + SQP, random restarts inside its time
budget), on the URDF chain from the first planning joint's parent link to the ee frame, and accepts a solution only
if

* robot FK (Pinocchio) of the solution is within 1 mm / 0.01 rad of the target pose (catches frame mistakes), and
* it is free in the same collision world as the ground truth
  (:class:`~reachgrasp.kinematics.robot_world.RobotWorld` with the hand at the grasp's closed DOFs): self,
  environment and obstacles, arm links against the target object; the hand may touch the target.

TRAC-IK knows no collisions: it is started from ``starts`` seeds (the robot's home, then uniform random joint values
seeded by the pose) and the first collision-free solution wins. Verdicts are per grasp; ``reason`` is ``"ok"``,
``"no_ik"`` (no start converged) or ``"collision"`` (every converged start collided; ``collisions`` counts the
categories seen).

``pytracik`` is optional (the ``bench`` and ``test`` extras); :func:`tracik_available` says whether it imports and
:func:`cross_check` returns None without it, so a missing solver is reported as unavailable, never as agreement.
"""

from __future__ import annotations

import hashlib
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["TracIKVerdict", "TracIKChecker", "tracik_available", "tracik_solver", "cross_check", "TRACIK_SETTINGS"]


@dataclass(frozen=True)
class TracIKSettings:
    """TRAC-IK effort per grasp: ``starts`` seeds of ``timeout`` seconds each (``Distance`` mode refines within
    the time budget), position tolerance ``eps`` (m); FK acceptance ``pos_tol`` (m) / ``rot_tol`` (rad)."""

    timeout: float = 0.01
    starts: int = 12
    eps: float = 1e-5
    pos_tol: float = 1e-3
    rot_tol: float = 1e-2
    seed: int = 0


TRACIK_SETTINGS = TracIKSettings()


@dataclass
class TracIKVerdict:
    """One grasp's TRAC-IK verdict; ``q`` (n_dof,) in config joint order (rad / m), None unless ``success``."""

    success: bool
    q: NDArray[np.float64] | None
    reason: str
    converged_starts: int = 0
    collisions: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def tracik_available() -> bool:
    """True when ``pytracik`` imports."""
    try:
        import pytracik  # noqa: F401
    except ImportError:
        return False
    return True


def tracik_solver(robot: Any, timeout: float, eps: float = 1e-5, mode: str = "Distance") -> tuple[Any, NDArray[np.float64], NDArray[np.int64]]:
    """TRAC-IK on the URDF chain from the first planning joint's parent link to the ee frame.

    Returns ``(solver, T_root_base, order)``: ``T_root_base`` (4, 4) maps base-frame poses into the chain root's
    frame (joints outside the group keep their fixed values); ``order`` maps chain joints to config indices.
    """
    import pytracik

    from reachgrasp.kinematics.chain import chain_of

    urdf = robot.config.urdf.read_text()
    root = ET.fromstring(urdf)
    ch = chain_of(robot)
    order = np.asarray(ch.order, dtype=np.int64)
    first = robot.joint_names[int(order[0])]
    parent = next(j.find("parent").get("link") for j in root.iter("joint") if j.get("name") == first)  # type: ignore[union-attr]
    s = pytracik.TRAC_IK(parent, robot.config.ee_frame, urdf, timeout, eps, getattr(pytracik.SolveType, mode))
    # pytracik misreads URDF limits: set them (continuous joints get a finite +-2 pi range).
    lo = np.where(np.isfinite(robot.lower), robot.lower, -2 * np.pi)[order]
    hi = np.where(np.isfinite(robot.upper), robot.upper, 2 * np.pi)[order]
    pytracik.set_joint_limits(s, list(lo), list(hi))
    T_base_root = robot.fk(np.zeros((1, robot.n_dof)), frame=parent)[0]
    return s, np.linalg.inv(T_base_root), order


def _ee_matrix(grasp: Any) -> NDArray[np.float64]:
    p = grasp.ee_pose
    return p.matrix() if hasattr(p, "matrix") else np.asarray(p, dtype=np.float64)


class TracIKChecker:
    """TRAC-IK + collision verdicts for the grasps of one scene (one collision world per closed hand posture)."""

    def __init__(self, scene: Any, settings: TracIKSettings = TRACIK_SETTINGS) -> None:
        from reachgrasp.kinematics.robot_world import object_pieces

        self.scene, self.settings = scene, settings
        self.robot = scene.robot
        self.solver, self.T_root_base, self.order = tracik_solver(self.robot, settings.timeout, settings.eps)
        self.obj = object_pieces(scene)
        r = self.robot
        self.lo = np.where(np.isfinite(r.lower), r.lower, -np.pi)
        self.hi = np.where(np.isfinite(r.upper), r.upper, np.pi)
        self._worlds: dict[tuple, Any] = {}

    def _world(self, dofs: NDArray[np.float64]) -> Any:
        from reachgrasp.kinematics.robot_world import RobotWorld

        key = tuple(np.round(dofs, 9))
        w = self._worlds.get(key)
        if w is None:
            w = self._worlds[key] = RobotWorld(self.robot, self.scene.obstacles, self.obj, hand_dofs=dofs, hand=self.scene.hand)
        return w

    def _pose_ok(self, q: NDArray[np.float64], T: NDArray[np.float64]) -> bool:
        Tq = self.robot.fk(q[None])[0]
        dp = float(np.linalg.norm(Tq[:3, 3] - T[:3, 3]))
        c = (np.trace(Tq[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
        ang = float(np.arccos(np.clip(c, -1.0, 1.0)))
        return dp <= self.settings.pos_tol and ang <= self.settings.rot_tol

    def check(self, grasp: Any) -> TracIKVerdict:
        """TRAC-IK verdict of one grasp (``ee_pose`` and closed ``dofs``); deterministic per pose."""
        import pytracik

        from reachgrasp.rotations import matrix_to_quat

        t0 = time.perf_counter()
        s, r = self.settings, self.robot
        T = _ee_matrix(grasp)
        Tr = self.T_root_base @ T
        qx, qy, qz, qw = (float(v) for v in matrix_to_quat(Tr[:3, :3]))
        world = self._world(np.asarray(grasp.dofs, dtype=np.float64).reshape(-1))
        h = int.from_bytes(hashlib.sha256(np.ascontiguousarray(T).tobytes()).digest()[:8], "little")
        rng = np.random.default_rng([s.seed, h])
        cats = ("self", "env", "arm_object")
        converged, hits = 0, {c: 0 for c in cats}
        for k in range(s.starts):
            start = np.asarray(r.home, dtype=np.float64) if k == 0 else self.lo + (self.hi - self.lo) * rng.random(r.n_dof)
            out = pytracik.ik(self.solver, start[self.order], Tr[0, 3], Tr[1, 3], Tr[2, 3], qx, qy, qz, qw)
            if out[0] < 0:
                continue
            q = np.asarray(start, dtype=np.float64).copy()
            q[self.order] = np.asarray(out[1:], dtype=np.float64)
            if not self._pose_ok(q, T):
                continue
            converged += 1
            c = world.first_collision(q, cats)
            if c is None:
                return TracIKVerdict(True, q, "ok", converged, {k: n for k, n in hits.items() if n}, time.perf_counter() - t0)
            hits[c] += 1
        reason = "collision" if converged else "no_ik"
        return TracIKVerdict(False, None, reason, converged, {k: n for k, n in hits.items() if n}, time.perf_counter() - t0)


def cross_check(scene: Any, grasps: Sequence[Any], settings: TracIKSettings = TRACIK_SETTINGS) -> list[TracIKVerdict] | None:
    """TRAC-IK verdict per grasp (module docstring); None when ``pytracik`` is not installed."""
    if not tracik_available():
        return None
    if not grasps:
        return []
    c = TracIKChecker(scene, settings)
    return [c.check(g) for g in grasps]
