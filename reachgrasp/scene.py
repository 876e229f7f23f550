"""A grasp planning scene: robot, target object and its pose in the robot base frame, obstacles, reachability SDF.

The planner's world frame is the robot **base** frame. ``T_base_object`` places the object (its mesh frame);
obstacles carry their own ``T_base_obstacle``; the robot's static environment (``robot.environment``, e.g. the
floor or the cell's walls) is added to the collision world too. The table is an ordinary obstacle.

Dict / JSON / TOML form (shared with the evaluation harness and the HTTP service)::

    {
      "robot": "fetch",
      "object": {"mesh": "objects/025_mug/mesh.obj", "pose": [0.7, 0.0, 0.8, 0, 0, 0, 1],
                 "collision_mesh": "objects/025_mug/collision_vhacd.stl"},
      "obstacles": [{"type": "box", "size": [0.6, 1.2, 0.05], "pose": [0.7, 0, 0.7, 0, 0, 0, 1]}],
      "sdf": "default"
    }

``pose`` is ``[x, y, z, qx, qy, qz, qw]`` (m, quaternion scalar last) or ``[x, y, z, roll, pitch, yaw]`` (rad).
``sdf`` is a path to a saved :class:`~reachgrasp.reachability.sdf.ReachabilitySDF`, ``"default"`` (the robot's shipped
reachability space, converted once per process) or ``null`` (no reachability term; SA-C&P only). Relative paths
are resolved against ``base_dir`` (the file's directory). Errors are :class:`SceneError` naming the field.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError

__all__ = ["Scene", "SceneError", "parse_pose", "default_sdf", "convex_pieces", "DEFAULT_SPACE_NAME", "COLLISION_MESH_NAME"]

COLLISION_MESH_NAME = "collision_vhacd.stl"
"""A file of this name next to the object mesh (as in ``objects/<name>/``) is used for collision checks (its convex
pieces) unless ``object.collision_mesh`` says otherwise (a path, or "none" for the exact mesh)."""
DEFAULT_SPACE_NAME = "paper"
"""File stem of a robot's shipped reachability space: ``robots/<name>/reachability/paper.npz``."""


class SceneError(ReachgraspError):
    """A scene description is invalid; ``field`` names the offending entry."""


def parse_pose(value: Any, field_name: str = "pose") -> NDArray[np.float64]:
    """7 values (x y z qx qy qz qw), 6 values (x y z roll pitch yaw), a 4x4 matrix, or a string of 6/7 numbers
    -> (4, 4) rigid transform. Raises :class:`SceneError` naming ``field_name``."""
    from reachgrasp.rotations import pose6_to_matrix, pose7_to_matrix

    if isinstance(value, str):
        parts = value.replace(",", " ").split()
        try:
            value = [float(p) for p in parts]
        except ValueError:
            raise SceneError(field_name, f"expected numbers, got {value!r}") from None
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(field_name, f"expected a list of numbers, got {value!r}") from None
    if not np.all(np.isfinite(a)):
        raise SceneError(field_name, "values must be finite")
    if a.shape == (7,):
        if np.linalg.norm(a[3:]) < 1e-9:
            raise SceneError(field_name, "quaternion (qx qy qz qw) must be non-zero")
        return pose7_to_matrix(a)
    if a.shape == (6,):
        return pose6_to_matrix(a)
    if a.shape == (4, 4):
        R = a[:3, :3]
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(a[3], [0, 0, 0, 1])):
            raise SceneError(field_name, "4x4 matrix is not a rigid transform")
        return a.copy()
    raise SceneError(field_name, f"expected 7 values (x y z qx qy qz qw) or 6 (x y z roll pitch yaw), got shape {a.shape}")


_SDF_CACHE: dict[str, Any] = {}


def default_sdf(robot: Any) -> Any:
    """The robot's shipped reachability space (``reachability/paper.npz``) as an SDF, built once per process."""
    path = Path(robot.config.root) / "reachability" / f"{DEFAULT_SPACE_NAME}.npz"
    key = str(path.resolve())
    if key not in _SDF_CACHE:
        if not path.is_file():
            raise SceneError("sdf", f"robot {robot.name!r} ships no reachability space ({path} not found); pass an SDF file")
        from reachgrasp.reachability.space import ReachabilitySpace
        from reachgrasp.reachability.sdf import ReachabilitySDF

        _SDF_CACHE[key] = ReachabilitySDF.from_space(ReachabilitySpace.load(path))
    return _SDF_CACHE[key]


def _load_sdf(value: Any, robot: Any, base_dir: Path | None) -> Any:
    if value is None:
        return None
    if isinstance(value, str) and value == "default":
        return default_sdf(robot)
    if not isinstance(value, (str, Path)):
        raise SceneError("sdf", f"expected a file path, 'default' or null, got {value!r}")
    p = Path(value)
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    if not p.is_file():
        raise SceneError("sdf", f"file not found: {p}")
    from reachgrasp.reachability.sdf import ReachabilitySDF

    try:
        return ReachabilitySDF.load(p, robot=robot)
    except ValueError as e:
        raise SceneError("sdf", str(e)) from None


@dataclass
class Scene:
    """Robot + object (pose ``T_base_object``, metres) + obstacles (base frame) + optional reachability SDF.

    ``hand`` is loaded from the robot on first use if not given; ``world`` (the collision world: object,
    obstacles, robot environment, all in the base frame) is built on first use.
    """

    robot: Any
    object: Any
    T_base_object: NDArray[np.float64]
    obstacles: list = field(default_factory=list)
    sdf: Any | None = None
    hand: Any | None = None
    object_path: str | None = None
    """Mesh file the object was loaded from (for :meth:`to_dict`)."""
    world_factory: Callable[[], Any] | None = field(default=None, repr=False)
    """Makes an empty collision world (default: :class:`reachgrasp.kinematics.collision_world.CollisionWorld`)."""
    object_collision: tuple | None = field(default=None, repr=False)
    """Convex pieces (coal geometries, object frame) standing in for the object in collision checks; None = the
    object's own collision geometry (its exact mesh BVH unless it has a collision mesh)."""
    object_collision_path: str | None = None

    def __post_init__(self) -> None:
        self.T_base_object = parse_pose(self.T_base_object, "object.pose")
        self.obstacles = list(self.obstacles)
        if hasattr(self.object, "T_base_object") and not np.array_equal(self.object.T_base_object, self.T_base_object):
            # The object carries its pose too (autograsp reads it): give this scene its own posed copy,
            # sharing the mesh, collision geometry and distance field (shallow copy keeps cached properties).
            self.object = copy.copy(self.object)
            self.object.T_base_object = self.T_base_object.copy()
        if self.hand is None:
            from reachgrasp.grasping.hand import Hand

            self.hand = Hand.load(self.robot)

    # -- collision world ----------------------------------------------------------------------------------
    @cached_property
    def world(self) -> Any:
        """CollisionWorld in the base frame: "object", "obstacle_<i>", "env_<i>"."""
        if self.world_factory is None:
            from reachgrasp.kinematics.collision_world import CollisionWorld

            w = CollisionWorld()
        else:
            w = self.world_factory()
        if self.object_collision is not None:
            for i, g in enumerate(self.object_collision):
                w.add("object" if i == 0 else f"object#{i}", g, self.T_base_object)
        elif hasattr(w, "add_object"):
            w.add_object(self.object, "object", self.T_base_object)
        else:  # minimal worlds (tests): one geometry
            w.add("object", self.object.geometry, self.T_base_object)
        for i, ob in enumerate(self.obstacles):
            g, _ = ob.to_coal()
            w.add(f"obstacle_{i}", g, np.asarray(ob.T_base_obstacle))
        for i, ob in enumerate(getattr(self.robot, "environment", []) or []):
            g, _ = ob.to_coal()
            w.add(f"env_{i}", g, np.asarray(ob.T_base_obstacle))
        return w

    def with_object_pose(self, T_base_object: ArrayLike) -> "Scene":
        """Same scene, object moved (shares robot, hand, object, SDF; new collision world)."""
        return Scene(
            self.robot, self.object, np.asarray(T_base_object), self.obstacles, self.sdf, self.hand, self.object_path,
            self.world_factory, self.object_collision, self.object_collision_path,
        )

    # -- dict form -----------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict[str, Any], base_dir: str | Path | None = None, sdf: Any = "from-dict") -> "Scene":
        """Build from the dict form (module docstring). ``sdf`` overrides the dict's ``sdf`` entry if given
        (an SDF object, a path, ``"default"`` or None)."""
        if not isinstance(d, dict):
            raise SceneError("scene", f"expected a table/dict, got {type(d).__name__}")
        bd = Path(base_dir) if base_dir is not None else None
        known = {"robot", "object", "obstacles", "sdf", "mesh", "object_pose"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise SceneError("scene", f"unknown field(s) {unknown}; allowed: {sorted(known)}")
        if "robot" not in d:
            raise SceneError("robot", "required field is missing")
        if not isinstance(d["robot"], str):
            raise SceneError("robot", f"expected a robot name or path, got {d['robot']!r}")
        obj = d.get("object", {})
        if not isinstance(obj, dict):
            raise SceneError("object", "expected a table with 'mesh' and 'pose'")
        mesh = obj.get("mesh", d.get("mesh"))
        pose = obj.get("pose", d.get("object_pose"))
        if mesh is None:
            raise SceneError("object.mesh", "required field is missing")
        if pose is None:
            raise SceneError("object.pose", "required field is missing")
        T = parse_pose(pose, "object.pose")
        robot = _load_robot(d["robot"])
        unknown_obj = sorted(set(obj) - {"mesh", "pose", "collision_mesh"})
        if unknown_obj:
            raise SceneError("object", f"unknown field(s) {unknown_obj}; allowed: ['collision_mesh', 'mesh', 'pose']")
        grasp_object, mesh_path = _load_object(mesh, bd)
        coll_path = _collision_path(obj.get("collision_mesh"), mesh_path, bd)
        pieces = convex_pieces(coll_path) if coll_path is not None else None
        obstacles = _load_obstacles(d.get("obstacles", []), bd)
        sdf_obj = _load_sdf(d.get("sdf", "default"), robot, bd) if isinstance(sdf, str) and sdf == "from-dict" else (
            _load_sdf(sdf, robot, bd) if isinstance(sdf, (str, Path)) or sdf is None else sdf
        )
        return cls(robot, grasp_object, T, obstacles, sdf_obj, object_path=str(mesh_path), object_collision=pieces,
                   object_collision_path=None if coll_path is None else str(coll_path))

    @classmethod
    def load(cls, path: str | Path, sdf: Any = "from-dict") -> "Scene":
        """From a .json or .toml file; relative paths inside are relative to the file."""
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
        """The dict form; the SDF is not serialised (``sdf`` is ``"default"`` if one is set, else None)."""
        from reachgrasp.rotations import matrix_to_pose7

        return {
            "robot": self.robot.name,
            "object": {"mesh": self.object_path, "pose": [float(v) for v in matrix_to_pose7(self.T_base_object)]}
            | ({"collision_mesh": self.object_collision_path} if self.object_collision_path else {}),
            "obstacles": [ob.to_dict() for ob in self.obstacles],
            "sdf": "default" if self.sdf is not None else None,
        }


def _load_robot(name: str) -> Any:
    from reachgrasp.kinematics.robot import load_robot

    try:
        return load_robot(name)
    except FileNotFoundError as e:
        raise SceneError("robot", str(e)) from None
    except ValueError as e:
        raise SceneError("robot", str(e)) from None


def _load_object(mesh: Any, base_dir: Path | None) -> tuple[Any, Path]:
    if not isinstance(mesh, (str, Path)):
        raise SceneError("object.mesh", f"expected a file path, got {mesh!r}")
    p = Path(mesh)
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    if not p.is_file():
        raise SceneError("object.mesh", f"file not found: {p}")
    from reachgrasp.grasping.objects import GraspObject

    try:
        return GraspObject.from_file(p), p
    except (ValueError, OSError) as e:
        raise SceneError("object.mesh", str(e)) from None


def _collision_path(value: Any, mesh_path: Path, base_dir: Path | None) -> Path | None:
    """Explicit ``object.collision_mesh``, else a ``collision_vhacd.stl`` next to the mesh (``objects/<name>/``)."""
    if value is None:
        auto = mesh_path.parent / COLLISION_MESH_NAME
        return auto if auto.is_file() else None
    if value is False or value == "none":
        return None
    if not isinstance(value, (str, Path)):
        raise SceneError("object.collision_mesh", f"expected a file path, got {value!r}")
    c = Path(value)
    if base_dir is not None and not c.is_absolute():
        c = base_dir / c
    if not c.is_file():
        raise SceneError("object.collision_mesh", f"file not found: {c}")
    return c


def convex_pieces(path: str | Path) -> tuple:
    """Convex decomposition file (all pieces in one mesh, e.g. V-HACD output) -> coal convex hulls, one per
    connected component (object frame, metres). Connected components via scipy (no networkx needed)."""
    import coal
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    try:
        m = trimesh.load(Path(path), force="mesh", process=True)
    except Exception as e:  # trimesh raises many types for bad files
        raise SceneError("object.collision_mesh", f"{path}: cannot read mesh ({e})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or not np.all(np.isfinite(m.vertices)):
        raise SceneError("object.collision_mesh", f"{path}: empty or non-finite mesh")
    F = np.asarray(m.faces)
    nv = len(m.vertices)
    rows = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    cols = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    n, label = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(nv, nv)), directed=False)
    out = []
    for k in range(n):
        V = np.asarray(m.vertices[label == k], dtype=np.float64)
        if len(V) < 4 or np.linalg.matrix_rank(V - V.mean(0), tol=1e-9) < 3:
            continue
        b = coal.BVHModelOBBRSS()
        b.beginModel(0, len(V))
        b.addVertices(V)
        b.endModel()
        b.buildConvexHull(True, "Qt")
        out.append(b.convex)
    if not out:
        raise SceneError("object.collision_mesh", f"{path}: no 3-D piece found")
    return tuple(out)


def _load_obstacles(items: Any, base_dir: Path | None) -> list:
    from reachgrasp.obstacles import obstacles_from_config

    try:
        return obstacles_from_config(items, base_dir=base_dir)
    except ValueError as e:
        raise SceneError("obstacles", str(e)) from None
