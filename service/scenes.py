"""Scene checks the service adds to the core's own validation, and scene registration (content-addressed)."""

from __future__ import annotations

from typing import Any

from reachgrasp.models import MeshObstacle, SceneSpec

from .problems import ApiProblem
from .robot_upload import require_ready
from .robots import robot_names
from .state import AppState

__all__ = ["check_scene", "register_scene", "scene_key", "load_scene"]


def check_scene(state: AppState, spec: SceneSpec, prefix: str = "") -> None:
    """Refuse what the service cannot or must not plan: unknown robot, mesh references that are not stored mesh
    ids (no server file paths), local SDF files, an object outside the robot's reachability grid. 422 naming the
    field (rooted at ``prefix`` in the request body)."""
    from reachgrasp.kinematics.robot import RobotConfig

    def f(name: str) -> str:
        return f"{prefix}.{name}" if prefix else name

    known = robot_names()
    if spec.robot not in known:
        raise ApiProblem(422, f"{f('robot')}: unknown robot {spec.robot!r}; known robots: {known}", f("robot"))
    require_ready(state, spec.robot, f("robot"))
    if spec.sdf not in ("default", None):
        raise ApiProblem(422, f"{f('sdf')}: the service plans with the robot's shipped field ('default') or none "
                              "(null); file paths are not accepted", f("sdf"))
    refs: list[tuple[str, str]] = [("object.mesh", spec.object.mesh)]
    if spec.object.collision_mesh not in (None, "none"):
        refs.append(("object.collision_mesh", spec.object.collision_mesh))  # type: ignore[arg-type]
    refs += [(f"obstacles[{i}].mesh", ob.mesh) for i, ob in enumerate(spec.obstacles) if isinstance(ob, MeshObstacle)]
    for name, ref in refs:
        if state.storage.mesh_meta(ref) is None:
            raise ApiProblem(422, f"{f(name)}: unknown mesh id {ref!r}; upload the mesh with POST /v1/meshes and "
                                  "use its mesh_id", f(name))
    g = RobotConfig.load(spec.robot).grid()
    p = spec.object.pose.position
    if not all(g.mins[i] <= p[i] < g.maxs[i] for i in range(3)):
        box = ", ".join(f"{'xyz'[i]} in [{g.mins[i]:g}, {g.maxs[i]:g})" for i in range(3))
        raise ApiProblem(422, f"{f('object.pose.position')}: {list(p)} is outside the robot's reachability grid "
                              f"({box}, m, base frame)", f("object.pose.position"))


def scene_key(state: AppState, spec: SceneSpec) -> str:
    """The SDF cache key of the field the scene plans with (the robot's base field for no embedding)."""
    import reachgrasp

    res = state.resources
    robot = res.robot(spec.robot)
    return reachgrasp.sdf_cache_key(spec, res.base_sdf(robot), robot)


def register_scene(state: AppState, spec: SceneSpec, prefix: str = "") -> tuple[str, bool]:
    """Check and store a scene; returns ``(scene_id, created)``."""
    check_scene(state, spec, prefix)
    scene_id = spec.canonical_hash()
    return scene_id, state.storage.put_scene(scene_id, spec.model_dump(mode="json"))


def sdf_cached(state: AppState, spec: SceneSpec, key: str) -> bool:
    """Whether planning the scene needs no field build: no embedding, or the embedded field is on disk."""
    if spec.sdf is None or spec.embedding == "none" or not spec.obstacles:
        return True
    backend_cached = getattr(state.backend, "sdf_cached", None)  # the Redis backend's shared field cache
    return bool(backend_cached(key)) if backend_cached is not None else state.storage.has_sdf(key)


def load_scene(state: AppState, scene_id: str, field: str = "scene_id", status: int = 404) -> tuple[SceneSpec, dict[str, Any]]:
    """A stored scene, or a problem naming the field (404 for a path parameter, 422 for a body reference)."""
    d = state.storage.scene(scene_id)
    if d is None:
        raise ApiProblem(status, f"{field}: unknown scene id {scene_id!r}; create it with POST /v1/scenes", field)
    return SceneSpec.model_validate(d), d
