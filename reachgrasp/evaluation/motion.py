"""Arm motion planning for the "plan attempts" metric: OMPL RRT-Connect with coal collision checks.

:func:`plan_arm_motion` plans a joint-space path of the planning group from ``q_start`` (e.g. ``robot.home``) to
``q_goal`` (a grasp's ground-truth IK solution) with OMPL's ``RRTConnect`` (``ompl`` 2.0.1, nanobind API). The
state validity checker is a plain Python function over :class:`~reachgrasp.kinematics.robot_world.RobotWorld`
(Pinocchio geometry model + coal narrow phase behind an AABB-tree broadphase):

* self-collision (SRDF-filtered pairs) and every moving link against ``robot.environment`` plus ``obstacles``
  (``obstacles`` are *added* to the robot's static environment; pass only the scene's obstacles);
* the arm links (all non-hand links) against the target object (``object_geometry``), always;
* the hand links against the target object everywhere except in the **approach region**: states whose palm origin
  is within ``approach_radius`` (default 5 cm; negative = no approach region) of the goal's palm origin. There the hand may touch the object
  (the grasp closes on it) and is posed at ``goal_hand_dofs`` (pass ``grasp.dofs`` to check the same closed hand
  as the ground truth); elsewhere the hand travels at ``hand_dofs`` (default: the planning model's fixed finger
  values, i.e. the open hand of ``robot.toml`` ``fixed_joints``; pass ``grasp.pregrasp_dofs`` for the preshape).

State space: ``RealVectorStateSpace(n_dof)`` with the URDF limits; continuous joints (Fetch upper-arm, forearm and
wrist roll) are bounded to ``[-pi, pi]`` (no wrap-around: a path never crosses +-pi, which only costs path length;
start and goal are wrapped into that range). Motions are validated by OMPL's discrete motion validator every
``resolution`` rad (L2 joint-space distance, default 0.02 rad). The path is shortened with OMPL's
``PathSimplifier.reduceVertices`` + ``collapseCloseVertices`` (``simplify="max"``: ``simplifyMax``, which costs about
as much again as the planning; ``simplify=False``: the raw RRT-Connect path); every shortened segment is
re-validated at the same resolution.

Determinism: OMPL's seed generator is re-seeded (``ompl.util.RNG.setSeed(seed + 1)``; OMPL rejects 0) before the
planner's samplers are created, so equal inputs give equal paths as long as the planner finishes before
``time_limit``. OMPL logs an error line when re-seeding after a first plan in the process; log output is
silenced (``LOG_NONE``) while planning.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.kinematics.robot_world import RobotWorld

__all__ = ["MotionResult", "plan_arm_motion", "MotionChecker"]


@dataclass
class MotionResult:
    """``path``: (M, n_dof) waypoints from start to goal (joint values, config order; continuous joints in
    [-pi, pi]), straight segments between them valid at the planner's resolution; None unless ``success``.
    ``reason``: ``"ok"``, ``"start_invalid"``, ``"goal_invalid"`` (with ``details["collision"]``), ``"timeout"``.
    ``seconds``: wall time of the whole call (setup, planning, simplification)."""

    success: bool
    path: NDArray[np.float64] | None
    seconds: float
    reason: str = "ok"
    n_checks: int = 0
    details: dict[str, Any] = field(default_factory=dict)


def _wrap(robot: Any, q: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64).reshape(-1).copy()
    if q.shape != (robot.n_dof,):
        raise ValueError(f"joint vector must have {robot.n_dof} values, got {q.size}")
    c = robot.continuous
    q[c] = (q[c] + np.pi) % (2.0 * np.pi) - np.pi
    return q


class MotionChecker:
    """The validity rule of :func:`plan_arm_motion` for one problem (see the module docstring)."""

    def __init__(self, robot: Any, q_goal: ArrayLike, obstacles: Sequence[Any] | None = None,
                 object_geometry: Sequence[Any] | None = None, hand_dofs: ArrayLike | None = None,
                 goal_hand_dofs: ArrayLike | None = None, approach_radius: float = 0.05, hand: Any | None = None) -> None:
        self.robot = robot
        self.travel = RobotWorld(robot, obstacles, object_geometry, hand_dofs=hand_dofs, hand=hand)
        if goal_hand_dofs is None or (hand_dofs is not None and np.allclose(goal_hand_dofs, hand_dofs)):
            self.goal = self.travel
        else:
            self.goal = RobotWorld(robot, obstacles, object_geometry, hand_dofs=goal_hand_dofs, hand=hand)
        self.approach_radius = float(approach_radius)
        self.goal_palm = self.travel.palm_position(q_goal)
        self.n_checks = 0

    def _world(self, theta: NDArray[np.float64]) -> tuple[RobotWorld, bool]:
        """(world to check, in the approach region) after FK of ``theta`` in that world."""
        t = self.travel
        t._fk(theta)
        near = float(np.linalg.norm(t.palm_position_after_fk() - self.goal_palm)) <= self.approach_radius
        w = self.goal if near else t
        if w is not t:
            w._fk(theta)
        return w, near

    def first_collision(self, theta: ArrayLike) -> str | None:
        """Colliding category of one configuration under the rule, or None if valid (diagnostics)."""
        th = np.asarray(theta, dtype=np.float64)
        self.n_checks += 1
        w, near = self._world(th)
        for c in ("self", "env", "arm_object") + (() if near else ("hand_object",)):
            if w._hit(c):
                return c
        return None

    def valid(self, theta: ArrayLike) -> bool:
        """The validity checker's verdict (one broadphase call for self + env + arm-object, one for the hand)."""
        th = np.asarray(theta, dtype=np.float64)
        self.n_checks += 1
        w, near = self._world(th)
        return not (w._hit("always", count=False) or (not near and w._hit("hand_object", count=False)))


def plan_arm_motion(
    robot: Any,
    q_start: ArrayLike,
    q_goal: ArrayLike,
    obstacles: Sequence[Any] | None,
    object_geometry: Sequence[Any] | None = None,
    time_limit: float = 1.0,
    seed: int = 0,
    *,
    hand_dofs: ArrayLike | None = None,
    goal_hand_dofs: ArrayLike | None = None,
    approach_radius: float = 0.05,
    resolution: float = 0.02,
    simplify: bool | str = True,
    hand: Any | None = None,
) -> MotionResult:
    """Plan a collision-free joint path with RRT-Connect (see the module docstring for the collision rule).

    ``obstacles``: scene obstacles (added to ``robot.environment``); ``object_geometry``: the target object as
    ``(coal geometry, T_base_geom)`` pairs (e.g. :func:`reachgrasp.kinematics.robot_world.object_pieces`) or
    obstacle objects; None = no target object. ``time_limit`` (s) bounds the RRT-Connect search only.
    """
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    t0 = time.perf_counter()
    n = robot.n_dof
    qs, qg = _wrap(robot, q_start), _wrap(robot, q_goal)
    chk = MotionChecker(robot, qg, obstacles, object_geometry, hand_dofs, goal_hand_dofs, approach_radius, hand)
    lo = np.where(robot.continuous, -np.pi, robot.lower)
    hi = np.where(robot.continuous, np.pi, robot.upper)
    for name, q in (("start", qs), ("goal", qg)):
        if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
            return MotionResult(False, None, time.perf_counter() - t0, f"{name}_invalid", chk.n_checks,
                                {"collision": None, "limits": True})
    qs, qg = np.clip(qs, lo, hi), np.clip(qg, lo, hi)
    for name, q in (("start", qs), ("goal", qg)):
        c = chk.first_collision(q)
        if c is not None:
            return MotionResult(False, None, time.perf_counter() - t0, f"{name}_invalid", chk.n_checks, {"collision": c})

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) + 1)  # before any sampler of this problem exists; 0 is not a valid OMPL seed
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)

        def is_valid(state: Any) -> bool:
            return chk.valid(np.fromiter((state[i] for i in range(n)), dtype=np.float64, count=n))

        ss.setStateValidityChecker(is_valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(float(resolution) / space.getMaximumExtent())
        start, goal = space.allocState(), space.allocState()
        for i in range(n):
            start[i], goal[i] = float(qs[i]), float(qg[i])
        ss.setStartAndGoalStates(start, goal)
        ss.setPlanner(og.RRTConnect(si))
        solved = ss.solve(float(time_limit))
        exact = bool(solved) and ss.haveExactSolutionPath()
        path = None
        if exact:
            p = ss.getSolutionPath()
            if simplify == "max":
                ss.getPathSimplifier().simplifyMax(p)
            elif simplify:
                ps = ss.getPathSimplifier()
                ps.reduceVertices(p)  # straight-line shortcuts between vertices (~10 % of the planning cost)
                ps.collapseCloseVertices(p)
            path = np.array([[p.getState(k)[i] for i in range(n)] for k in range(p.getStateCount())])
        ss.clear()
        del ss, si, space, bounds, start, goal
    finally:
        ou.setLogLevel(level)
    dt = time.perf_counter() - t0
    if path is None:
        return MotionResult(False, None, dt, "timeout", chk.n_checks)
    return MotionResult(True, path, dt, "ok", chk.n_checks,
                        {"length_rad": float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))})
