"""A grasp planning scene: robot, target object and its pose in the robot base frame, obstacles, reachability SDF.

The planner's world frame is the robot **base** frame. ``T_base_object`` places the object (its mesh frame);
obstacles carry their own ``T_base_obstacle``; the robot's static environment (``robot.environment``, e.g. the
floor or the cell's walls) is added to the collision world too. The table is an ordinary obstacle.

A scene is described by a :class:`reachgrasp.models.SceneSpec` (the JSON / TOML form shared by scene files, the
CLI and the HTTP service) and built with :meth:`Scene.from_spec`; mesh references (mesh ids or paths) are resolved
by a caller-given resolver, so nothing needs a server file path. With ``spec.embedding`` other than ``none`` the
scene plans with its obstacles embedded in the SDF (:mod:`reachgrasp.reachability.scene_field`).

Thread safety: a Scene holds mutable scratch state (its collision world, the object's proximity structures).
:func:`reachgrasp.plan` and :func:`reachgrasp.rank` hold ``scene.lock`` while they use it, so planning on one
Scene from several threads is safe (the calls run one at a time); scenes made by :meth:`with_object_pose` share
the lock of the scene they came from. Build one Scene per thread to plan in parallel.
"""

from __future__ import annotations

import copy
import json
import threading
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Protocol, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError

__all__ = [
    "Scene",
    "SceneError",
    "MeshSource",
    "MeshResolver",
    "parse_pose",
    "path_resolver",
    "convex_pieces",
    "DEFAULT_SPACE_NAME",
    "COLLISION_MESH_NAME",
]

COLLISION_MESH_NAME = "collision_vhacd.stl"
"""A file of this name next to the object mesh (as in ``objects/<name>/``) is used for collision checks (its convex
pieces) unless ``object.collision_mesh`` says otherwise (a reference, or "none" for the exact mesh)."""
DEFAULT_SPACE_NAME = "paper"
"""File stem of a robot's shipped reachability space when its config names no grid (``robot.toml`` ``[grids] default``
names it; :meth:`reachgrasp.resources.Resources.space_path`)."""

MeshSource = Union[str, Path, tuple[bytes, str], Any]
"""What a mesh resolver returns: a file path, ``(data, file_type)`` with file_type stl/obj/ply/glb, or a
``trimesh.Trimesh``."""
MeshResolver = Callable[[str], MeshSource]
"""Mesh reference (mesh id or path, as written in a SceneSpec) -> its source."""


class CollisionWorldLike(Protocol):
    """What a scene needs of its collision world (:class:`reachgrasp.kinematics.collision_world.CollisionWorld`;
    tests pass small stand-ins)."""

    def add(self, name: str, geometry: Any, T_world: Any) -> None: ...

    def add_object(self, obj: Any, name: str = "object", T_world_object: Any = None) -> None: ...

    def collides(self, geoms_with_T: Any, names: Any = None) -> bool: ...


class SceneError(ReachgraspError):
    """A scene description is invalid; ``field`` names the offending entry."""


def parse_pose(value: Any, field_name: str = "pose") -> NDArray[np.float64]:
    """7 values (x y z qx qy qz qw), 6 values (x y z roll pitch yaw), a pose dict, a string of 6/7 numbers or a
    rigid 4x4 matrix -> (4, 4) transform. The quaternion must be unit within 1e-3. Raises :class:`SceneError`
    naming ``field_name``."""
    from reachgrasp.models import Pose, validate

    if isinstance(value, np.ndarray) and value.shape == (4, 4) or (
        isinstance(value, (list, tuple)) and len(value) == 4 and all(isinstance(r, (list, tuple, np.ndarray)) for r in value)
    ):
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise SceneError(field_name, "expected a 4x4 numeric matrix") from None
        R = a[:3, :3]
        if not (np.all(np.isfinite(a)) and np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
                and np.allclose(a[3], [0, 0, 0, 1]) and np.all(np.abs(a[:3, 3]) <= 1e3)):  # fmt: skip
            raise SceneError(field_name, "4x4 matrix is not a rigid transform")
        return a.copy()
    try:
        return validate(Pose, value).matrix()
    except ReachgraspError as e:
        sub = e.field.split(".")[-1] if e.field else ""
        raise SceneError(field_name, f"{sub}: {e.reason}" if sub in ("position", "quaternion_xyzw") else e.reason) from None


def path_resolver(base_dir: str | Path | None = None) -> MeshResolver:
    """A resolver that reads mesh references as file paths (relative ones against ``base_dir``)."""
    bd = Path(base_dir) if base_dir is not None else None

    def resolve(ref: str) -> MeshSource:
        p = Path(ref)
        if bd is not None and not p.is_absolute():
            p = bd / p
        if not p.is_file():
            raise ReachgraspError("mesh", f"file not found: {p}")
        return p

    return resolve


@dataclass
class Scene:
    """Robot + object (pose ``T_base_object``, metres) + obstacles (base frame) + optional reachability SDF.

    ``sdf`` is the field the planner uses (with the scene's obstacles embedded when ``spec.embedding`` asks for
    it); ``base_sdf`` the robot's field without them. ``hand`` is loaded from the robot if not given; ``world`` (the
    collision world: object, obstacles, robot environment, all in the base frame) is built on first use.
    """

    robot: Any
    object: Any
    T_base_object: NDArray[np.float64]
    obstacles: list = field(default_factory=list)
    sdf: Any | None = None
    hand: Any = None
    object_path: str | None = None
    """The object's mesh reference (mesh id or file path)."""
    world_factory: Callable[[], "CollisionWorldLike"] | None = field(default=None, repr=False)
    """Makes an empty collision world (default: :class:`reachgrasp.kinematics.collision_world.CollisionWorld`)."""
    object_collision: tuple | None = field(default=None, repr=False)
    """Convex pieces (coal geometries, object frame) standing in for the object in collision checks; None = the
    object's own collision geometry (its exact mesh BVH unless it has a collision mesh)."""
    object_collision_path: str | None = None
    spec: Any | None = field(default=None, repr=False)
    """The :class:`~reachgrasp.models.SceneSpec` this scene was built from (None for hand-built scenes)."""
    base_sdf: Any | None = field(default=None, repr=False)
    sdf_cache_key: str | None = None
    embed_seconds: float = 0.0
    """Time spent embedding the obstacles into the SDF when the scene was built (0 on a cache hit)."""
    lock: Any = field(default_factory=threading.RLock, repr=False, compare=False)
    embedding_used: str | None = None
    """The embedding the field was built with: ``spec.embedding`` unless it fell back to a milder one."""
    embedding_fallback: str | None = None
    """None, or why the scene plans with a milder embedding than asked
    (:func:`reachgrasp.reachability.scene_field.choose_embedding`)."""

    def __post_init__(self) -> None:
        self.T_base_object = parse_pose(self.T_base_object, "object.pose")
        self.obstacles = list(self.obstacles)
        if self.base_sdf is None:
            self.base_sdf = self.sdf
        if hasattr(self.object, "T_base_object") and not np.array_equal(self.object.T_base_object, self.T_base_object):
            # The object carries its pose too (autograsp reads it): give this scene its own posed copy,
            # sharing the mesh, collision geometry and distance field (shallow copy keeps cached properties).
            self.object = copy.copy(self.object)
            self.object.T_base_object = self.T_base_object.copy()
        if self.hand is None:
            from reachgrasp.grasping.hand import Hand

            self.hand = Hand.load(self.robot)

    @property
    def embedding(self) -> str:
        """The embedding the scene plans with (``spec.embedding``, or the milder one it fell back to)."""
        if self.embedding_used is not None:
            return self.embedding_used
        return "none" if self.spec is None else str(self.spec.embedding)

    # -- collision world ----------------------------------------------------------------------------------
    def _world_with_object(self) -> Any:
        if self.world_factory is None:
            from reachgrasp.kinematics.collision_world import CollisionWorld

            w = CollisionWorld()
        else:
            w = self.world_factory()
        if self.object_collision is not None:
            for i, g in enumerate(self.object_collision):
                w.add("object" if i == 0 else f"object#{i}", g, self.T_base_object)
        else:
            w.add_object(self.object, "object", self.T_base_object)
        return w

    @cached_property
    def object_world(self) -> Any:
        """CollisionWorld in the base frame holding the object alone ("object" and its pieces): the hand's world
        once the object is lifted off the table, away from the obstacles."""
        return self._world_with_object()

    @cached_property
    def world(self) -> Any:
        """CollisionWorld in the base frame: "object", "obstacle_<i>", "env_<i>"."""
        w = self._world_with_object()
        for i, ob in enumerate(self.obstacles):
            g, _ = ob.to_coal()
            w.add(f"obstacle_{i}", g, np.asarray(ob.T_base_obstacle))
        for i, ob in enumerate(getattr(self.robot, "environment", []) or []):
            g, _ = ob.to_coal()
            w.add(f"env_{i}", g, np.asarray(ob.T_base_obstacle))
        return w

    def with_object_pose(self, T_base_object: ArrayLike) -> "Scene":
        """Same scene, object moved (shares robot, hand, object, SDF and lock; new collision world)."""
        spec = self.spec
        if spec is not None:
            from reachgrasp.models import Pose

            spec = spec.model_copy(update={"object": spec.object.model_copy(update={"pose": Pose.from_matrix(T_base_object)})})
        return Scene(
            self.robot, self.object, np.asarray(T_base_object), self.obstacles, self.sdf, self.hand, self.object_path,
            self.world_factory, self.object_collision, self.object_collision_path, spec, self.base_sdf,
            self.sdf_cache_key, 0.0, self.lock, self.embedding_used, self.embedding_fallback,
        )

    # -- from a spec ---------------------------------------------------------------------------------------
    @classmethod
    def from_spec(
        cls,
        spec: Any,
        meshes: MeshResolver | None = None,
        resources: Any = None,
        sdf: Any = "spec",
        base_dir: str | Path | None = None,
    ) -> "Scene":
        """Build the planner's scene from a :class:`~reachgrasp.models.SceneSpec` (or its dict form).

        Args:
            spec: the scene description; validated here (errors name the field).
            meshes: resolves every mesh reference (mesh id or path) to a source (:data:`MeshSource`); default: file
                paths relative to ``base_dir``.
            resources: :class:`~reachgrasp.resources.Resources` to load robots, base SDFs and objects from (default:
                the process-wide one).
            sdf: override of the field: a :class:`~reachgrasp.reachability.sdf.ReachabilitySDF` (obstacles are
                embedded into it per ``spec.embedding``), None (no reachability term), ``"default"`` or a file path,
                or ``"spec"`` (use ``spec.sdf``: the robot's shipped space, none, or a local file).
            base_dir: directory relative paths in ``spec`` are read from (scene files: the file's directory).

        Raises:
            ReachgraspError: naming the field (``robot``, ``object.mesh``, ``object.pose``, ``obstacles[i]...``).
        """
        import time

        from reachgrasp.models import SceneSpec, validate
        from reachgrasp.resources import default_resources

        try:
            spec = validate(SceneSpec, spec)
        except ReachgraspError as e:
            raise SceneError(e.field, e.reason) from None
        res = resources if resources is not None else default_resources()
        resolve = meshes if meshes is not None else path_resolver(base_dir)
        robot = _load_robot(spec.robot, res)
        if not getattr(robot.config, "has_hand", True):
            raise SceneError("robot", f"robot {robot.name!r} has no [hand] section; planning and ranking with contacts "
                                      "need one (README, section 'The [hand] section')")  # fmt: skip
        grasp_object, obj_key = _load_object(spec.object.mesh, resolve, res)
        pieces, coll_ref = _object_collision(spec, obj_key, resolve, res, meshes is None)
        if pieces is None:
            # Derived once on the shared (cached) object: the scene's posed shallow copy then shares it instead
            # of rebuilding it (a convex decomposition or a BVH of a large mesh) for every scene.
            grasp_object.collision_geometries  # noqa: B018
        obstacles = _build_obstacles(spec, resolve)
        if isinstance(sdf, (str, Path)):  # "spec": the spec's own entry; else "default" or a file path
            base = _load_sdf(spec.sdf if sdf == "spec" else str(sdf), robot, res, base_dir)
        else:
            base = sdf
        if base is not None:
            _check_robot_of_sdf(base, robot)
            _check_object_in_grid(spec, base)
        field_, key, t_embed, choice = base, None, 0.0, None
        if base is not None:
            from reachgrasp.reachability.scene_field import (
                choose_embedding, embed_scene_obstacles, field_key, infer_choice, sdf_cache_key)  # fmt: skip

            key = sdf_cache_key(spec, base, robot)
            if spec.embedding != "none" and obstacles:
                space = res.space(robot) if spec.embedding == "arm" else None
                t0 = time.perf_counter()

                def field_of(mode: str) -> Any:  # one field per embedding, shared by scenes of any object
                    if mode == "none":
                        return base
                    return res.sdf(field_key(spec, base, robot, mode),
                                   lambda: embed_scene_obstacles(base, robot, obstacles, mode, space))  # fmt: skip

                made: dict[str, Any] = {}

                def build() -> Any:
                    T = spec.object.pose.matrix()
                    centre = T[:3, :3] @ np.asarray(grasp_object.center_of_mass) + T[:3, 3]
                    made["choice"] = choose_embedding(base, robot, obstacles, spec.embedding, centre, space, field_of)
                    return field_of(made["choice"].used)

                field_ = res.sdf(key, build)
                # A cache hit (here or a worker's shared cache) carries no choice: read it off the field.
                choice = made.get("choice") or infer_choice(field_, base, robot, obstacles, spec.embedding, space)
                t_embed = time.perf_counter() - t0
        return cls(
            robot, grasp_object, spec.object.pose.matrix(), obstacles, field_, res.hand(robot), spec.object.mesh,
            object_collision=pieces, object_collision_path=coll_ref, spec=spec, base_sdf=base, sdf_cache_key=key,
            embed_seconds=t_embed, embedding_used=None if choice is None else choice.used,
            embedding_fallback=None if choice is None else choice.fallback,
        )

    @classmethod
    def from_dict(cls, d: dict[str, Any], base_dir: str | Path | None = None, sdf: Any = "spec",
                  resources: Any = None) -> "Scene":  # fmt: skip
        """Build from the dict form of a SceneSpec, mesh paths relative to ``base_dir`` (see :meth:`from_spec`)."""
        if not isinstance(d, dict):
            raise SceneError("scene", f"expected a table/dict, got {type(d).__name__}")
        return cls.from_spec(d, resources=resources, sdf=sdf, base_dir=base_dir)

    @classmethod
    def load(cls, path: str | Path, sdf: Any = "spec") -> "Scene":
        """From a .json or .toml file holding one SceneSpec; relative paths inside are relative to the file."""
        p = Path(path)
        if not p.is_file():
            raise SceneError("scene", f"file not found: {p}")
        try:
            if p.suffix.lower() == ".toml":
                import tomllib

                d = tomllib.loads(p.read_text())
            else:
                d = json.loads(p.read_text())
        except Exception as e:
            raise SceneError("scene", f"{p}: cannot parse ({e})") from None
        return cls.from_dict(d, base_dir=p.parent, sdf=sdf)

    def to_dict(self) -> dict[str, Any]:
        """The SceneSpec dict form (hand-built scenes: obstacles and pose from the scene's own state)."""
        if self.spec is not None:
            return self.spec.model_dump(mode="json")
        from reachgrasp.rotations import matrix_to_pose7

        return {
            "robot": self.robot.name,
            "object": {"mesh": self.object_path, "pose": [float(v) for v in matrix_to_pose7(self.T_base_object)]},
            "obstacles": [ob.to_dict() for ob in self.obstacles],
            "sdf": "default" if self.sdf is not None else None,
        }


def _load_robot(name: str, res: Any) -> Any:
    try:
        return res.robot(name)
    except FileNotFoundError as e:
        raise SceneError("robot", str(e)) from None
    except ReachgraspError:
        raise
    except ValueError as e:
        raise SceneError("robot", str(e)) from None


def _mesh_from_source(src: MeshSource, field_name: str) -> Any:
    """A resolver's answer -> trimesh.Trimesh (read by :func:`reachgrasp.grasping.objects.load_mesh`; finite
    vertices and at least one triangle)."""
    import trimesh

    from reachgrasp.grasping.objects import load_mesh

    if isinstance(src, trimesh.Trimesh):
        m = src
    else:
        try:
            m = load_mesh(src[0], src[1]) if isinstance(src, tuple) else load_mesh(Path(src))
        except ReachgraspError as e:
            raise SceneError(field_name, e.reason) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise SceneError(field_name, "cannot read mesh: no triangles")
    if not np.all(np.isfinite(m.vertices)):
        raise SceneError(field_name, "mesh has non-finite vertices")
    return m


def _resolve(resolve: MeshResolver, ref: str, field_name: str) -> MeshSource:
    try:
        return resolve(ref)
    except ReachgraspError as e:
        raise SceneError(field_name, e.reason) from None
    except (OSError, KeyError, ValueError) as e:
        raise SceneError(field_name, f"cannot resolve mesh {ref!r} ({e})") from None


def _load_object(ref: str, resolve: MeshResolver, res: Any) -> tuple[Any, str]:
    """The target object for a mesh reference, prepared once per (resolved) reference."""
    from reachgrasp.grasping.objects import GraspObject

    src = _resolve(resolve, ref, "object.mesh")
    key = str(Path(src).resolve()) if isinstance(src, (str, Path)) else ref

    def build() -> Any:
        if isinstance(src, GraspObject):
            return src
        mesh = _mesh_from_source(src, "object.mesh")
        name = Path(src).parent.name if isinstance(src, (str, Path)) and Path(src).stem in ("mesh", "textured") else (
            Path(src).stem if isinstance(src, (str, Path)) else ref[:12])  # fmt: skip
        try:
            return GraspObject.from_trimesh(mesh, name=name)
        except ReachgraspError as e:
            raise SceneError("object.mesh", e.reason) from None
        except ValueError as e:
            raise SceneError("object.mesh", str(e)) from None

    return res.object(("object", key), build), key


def _object_collision(spec: Any, obj_key: str, resolve: MeshResolver, res: Any, paths: bool) -> tuple[tuple | None, str | None]:
    """Convex pieces standing in for the object: ``object.collision_mesh``, else (file paths only) a
    ``collision_vhacd.stl`` beside the mesh file."""
    ref = spec.object.collision_mesh
    if ref == "none":
        return None, None
    if ref is None:
        if not paths:
            return None, None
        auto = Path(obj_key).parent / COLLISION_MESH_NAME
        if not auto.is_file():
            return None, None
        src: MeshSource = auto
        ref = str(auto)
    else:
        src = _resolve(resolve, ref, "object.collision_mesh")
    key = str(Path(src).resolve()) if isinstance(src, (str, Path)) else ref
    return res.object(("pieces", key), lambda: convex_pieces(_mesh_from_source(src, "object.collision_mesh"))), ref


def convex_pieces(mesh: Any) -> tuple:
    """Convex decomposition (all pieces in one mesh, e.g. V-HACD output; a trimesh or a file path) -> coal convex
    hulls, one per piece (object frame, metres). Pieces are faces joined by shared edges: hulls that touch at a
    corner share that vertex once the mesh's duplicate vertices are merged, and must stay apart (joined, a hammer's
    pieces became one hull of the whole hammer)."""
    import coal

    from reachgrasp.grasping.objects import _split_components

    m = mesh if not isinstance(mesh, (str, Path)) else _mesh_from_source(Path(mesh), "object.collision_mesh")
    out = []
    for piece in _split_components(m):  # faces joined by shared edges
        V = np.asarray(piece.vertices, dtype=np.float64)
        if len(piece.faces) < 4 or len(V) < 4 or np.linalg.matrix_rank(V - V.mean(0), tol=1e-9) < 3:  # no closed piece
            continue
        b = coal.BVHModelOBBRSS()
        b.beginModel(0, len(V))
        b.addVertices(V)
        b.endModel()
        b.buildConvexHull(True, "Qt")
        out.append(b.convex)
    if not out:
        raise SceneError("object.collision_mesh", "no 3-D piece found")
    return tuple(out)


def _build_obstacles(spec: Any, resolve: MeshResolver) -> list:
    from reachgrasp.models import BoxObstacle, CylinderObstacle, MeshObstacle as MeshSpec, SphereObstacle
    from reachgrasp.obstacles import Box, Cylinder, MeshObstacle, Sphere

    out: list = []
    for i, ob in enumerate(spec.obstacles):
        T = ob.pose.matrix()
        try:
            if isinstance(ob, BoxObstacle):
                out.append(Box(ob.size, T))
            elif isinstance(ob, SphereObstacle):
                out.append(Sphere(ob.radius, T))
            elif isinstance(ob, CylinderObstacle):
                out.append(Cylinder(ob.radius, ob.length, T))
            elif isinstance(ob, MeshSpec):
                src = _resolve(resolve, ob.mesh, f"obstacles[{i}].mesh")
                m = _mesh_from_source(src, f"obstacles[{i}].mesh")
                source = str(src) if isinstance(src, (str, Path)) else ob.mesh
                out.append(MeshObstacle(np.asarray(m.vertices) * ob.scale, np.asarray(m.faces), T, source=source, scale=ob.scale))
        except ReachgraspError:
            raise
        except ValueError as e:
            raise SceneError(f"obstacles[{i}]", str(e)) from None
    return out


def _load_sdf(value: Any, robot: Any, res: Any, base_dir: str | Path | None) -> Any:
    if value is None:
        return None
    if value == "default":
        return res.base_sdf(robot)
    p = Path(value)
    if base_dir is not None and not p.is_absolute():
        p = Path(base_dir) / p
    if not p.is_file():
        raise SceneError("sdf", f"file not found: {p}")
    from reachgrasp.reachability.sdf import ReachabilitySDF

    try:
        return res.sdf(f"file:{p.resolve()}:{p.stat().st_mtime_ns}", lambda: ReachabilitySDF.load(p))
    except ReachgraspError:
        raise
    except ValueError as e:
        raise SceneError("sdf", str(e)) from None


def _check_robot_of_sdf(sdf: Any, robot: Any) -> None:
    name = getattr(sdf, "robot_name", None)
    if name is not None and name != robot.name:
        raise SceneError("sdf", f"the reachability SDF was built for robot {name!r}, not {robot.name!r}")
    rhash = getattr(sdf, "robot_hash", None)  # Robot.hash: what decides reachability
    if rhash is not None and rhash != robot.hash:
        raise SceneError("sdf", f"the reachability SDF was built for robot {name!r} with hash {rhash}, but the loaded "
                                f"robot has hash {robot.hash} (its files changed); rebuild the SDF")  # fmt: skip


def _check_object_in_grid(spec: Any, sdf: Any) -> None:
    """An object outside the field's position box cannot be grasped reachably: say so instead of planning."""
    g = sdf.grid
    lo, hi = np.asarray(g.mins[:3], dtype=float), np.asarray(g.maxs[:3], dtype=float)
    p = np.asarray(spec.object.pose.position, dtype=float)
    if np.any(p < lo) or np.any(p > hi):
        ext = ", ".join(f"{a} [{l:.2f}, {h:.2f}]" for a, l, h in zip("xyz", lo, hi))
        raise SceneError("object.pose", f"position {p.round(3).tolist()} m is outside the robot's reachability grid ({ext} m, base frame)")
