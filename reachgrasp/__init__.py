"""reachgrasp: workspace-aware online grasp planning (reachability spaces, reachability SDFs, SA-Ours).

The public API::

    import reachgrasp as rg
    spec = rg.SceneSpec(robot="fetch", object={"mesh": "objects/006_mustard_bottle/mesh.obj",
                                                 "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]})
    scene = rg.Scene.from_spec(spec)
    result = rg.plan(scene, rg.PlanRequest(steps=10000, seed=0))

Names are loaded on first use, so ``import reachgrasp`` stays light.
"""

__version__ = "0.2.0"

from reachgrasp._lazy import lazy_exports

_NAMES = {
    "ReachgraspError": "errors",
    "SceneSpec": "models", "PlanRequest": "models", "PlanResult": "models", "Grasp": "models", "Pose": "models",
    "RankRequest": "models", "RankedGrasp": "models", "GraspInput": "models", "EnergyWeights": "models",
    "ObjectSpec": "models",
    "Scene": "scene",
    "Resources": "resources", "default_resources": "resources",
    "plan": "grasping.planner", "rank": "grasping.planner", "PlanCancelled": "grasping.planner",
    "load_robot": "resources",
    "ReachabilitySpace": "reachability.space", "ReachabilitySDF": "reachability.sdf",
    "scene_sdf": "reachability.scene_field", "sdf_cache_key": "reachability.scene_field",
    "warmup": "warmup",
}
__all__ = ["__version__", *sorted(_NAMES)]
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
