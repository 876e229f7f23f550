"""Hands, target objects, GraspIt!-style energies, simulated annealing, grasp quality and the planner."""

from reachgrasp._lazy import lazy_exports

_NAMES = {
    "Hand": "hand", "HandConfig": "hand", "GraspObject": "objects", "GraspEnergy": "energy",
    "grasp_quality": "quality", "plan": "planner", "rank": "planner", "CONTACT_MODEL": "autograsp",
}
__all__ = sorted(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
