"""Batched collision checks of planning-joint configurations: self-collision and static obstacles.

Two geometry models are checked with Pinocchio's broad-phase pools (a dynamic AABB tree culls
far pairs before coal's narrow phase; one C++ call per batch, no Python loop per configuration):

* self: the robot's SRDF-filtered pairs (``robot.collision_model``);
* environment: every moving robot geometry against every obstacle. Obstacles are in the robot
  base frame (``T_base_obstacle``); geometry on the root joint never moves and is not paired.

Joint values are angles in the config's joint order, (N, n_dof).
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot

__all__ = ["CollisionChecker", "checker_for", "SELF", "ENV", "FREE"]

FREE, SELF, ENV = 0, 1, 2


def _env_model(robot: "Robot", obstacles: Sequence[Any]):
    """Geometry model: moving robot geometry + obstacles (on the universe joint), paired only robot-obstacle."""
    import pinocchio as pin

    g = pin.GeometryModel()
    moving = []
    for obj in robot.collision_model.geometryObjects:
        if obj.parentJoint != 0:
            moving.append(g.addGeometryObject(obj))
    obs_ids = []
    for k, ob in enumerate(obstacles):
        geom, tf = ob.to_coal()
        T_base_obs = np.eye(4)
        T_base_obs[:3, :3] = np.asarray(tf.getRotation())
        T_base_obs[:3, 3] = np.asarray(tf.getTranslation())
        T_world_obs = robot.T_world_base @ T_base_obs
        placement = pin.SE3(T_world_obs[:3, :3].copy(), T_world_obs[:3, 3].copy())
        go = pin.GeometryObject(f"obstacle_{k}", 0, 0, placement, geom)
        obs_ids.append(g.addGeometryObject(go))
    for i in moving:
        for j in obs_ids:
            g.addCollisionPair(pin.CollisionPair(i, j))
    return g


class CollisionChecker:
    """Self- and environment-collision verdicts for batches of joint configurations.

    Not thread-safe (holds scratch data); create one per process or thread.
    """

    def __init__(self, robot: "Robot", obstacles: Sequence[Any] | None = None) -> None:
        import pinocchio as pin

        self.robot = robot
        self.obstacles = list(robot.environment if obstacles is None else obstacles)
        self._self_pool_: Any = None  # built on first use (arm_collides needs only the environment)
        self._env_geom = _env_model(robot, self.obstacles) if self.obstacles else None
        self._env_pool = (
            pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(robot.model, self._env_geom, 1)
            if self._env_geom is not None and len(self._env_geom.collisionPairs)
            else None
        )

    def _run(self, pool: Any, theta: NDArray[np.float64]) -> NDArray[np.bool_]:
        import pinocchio as pin

        if len(theta) == 0:
            return np.zeros(0, bool)
        Q = np.asfortranarray(self.robot.to_pin_q(theta).T)
        return np.asarray(pin.computeCollisionsInParallel(1, pool, Q, True), dtype=bool)

    def self_collides(self, theta: ArrayLike) -> NDArray[np.bool_]:
        """(N, n_dof) -> (N,) True where the robot collides with itself."""
        import pinocchio as pin

        if self._self_pool_ is None:
            self._self_pool_ = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
                self.robot.model, self.robot.collision_model, 1
            )
        return self._run(self._self_pool_, np.atleast_2d(np.asarray(theta, dtype=np.float64)))

    def env_collides(self, theta: ArrayLike) -> NDArray[np.bool_]:
        """(N, n_dof) -> (N,) True where a moving robot link collides with an obstacle."""
        th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        if self._env_pool is None:
            return np.zeros(len(th), bool)
        return self._run(self._env_pool, th)

    def classify(self, theta: ArrayLike) -> NDArray[np.int8]:
        """(N, n_dof) -> (N,) FREE (0), SELF (1) or ENV (2); self-collision is checked first."""
        th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        out = np.full(len(th), FREE, dtype=np.int8)
        s = self.self_collides(th)
        out[s] = SELF
        rest = np.flatnonzero(~s)
        out[rest[self.env_collides(th[rest])]] = ENV
        return out


_CHECKERS: "weakref.WeakKeyDictionary[Robot, CollisionChecker]" = weakref.WeakKeyDictionary()


def checker_for(robot: "Robot") -> CollisionChecker:
    """The (per-process, cached) checker of ``robot`` against its static environment."""
    if robot not in _CHECKERS:
        _CHECKERS[robot] = CollisionChecker(robot)
    return _CHECKERS[robot]
