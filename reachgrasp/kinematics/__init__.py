"""Robot models, forward kinematics, collision-free IK and collision checking (the arm side of the pipeline)."""

from reachgrasp._lazy import lazy_exports

_NAMES = {
    "Robot": "robot", "RobotConfig": "robot", "RobotConfigError": "robot", "find_robot_config": "robot",
    "robots_dirs": "robot",
    "Chain": "chain", "chain_of": "chain", "fk": "chain", "fk_jacobian": "chain", "reach_bounds": "chain",
    "CollisionChecker": "collision", "CollisionWorld": "collision_world",
    "IKSettings": "ik", "IKSolver": "ik", "Reason": "ik", "solve_ik": "ik",
}
__all__ = sorted(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
