"""Evaluation scene files: a list of planner scenes (:class:`reachgrasp.scene.Scene` dicts) with names.

File format (TOML or JSON; relative paths inside are relative to the file)::

    [[scenes]]
    name = "006_mustard_bottle_far0"      # unique; keys the run records (default: "scene<index>")
    kind = "far"                          # optional free-form tag (the shipped files: "far" / "near")
    robot = "fetch"
    sdf = "default"                       # optional, as in Scene.from_dict
    object = { mesh = "../objects/006_mustard_bottle/mesh.obj", pose = [0.97, -0.33, 0.72, 0, 0, 0.95, 0.33] }

    [[scenes.obstacles]]                  # zero or more reachgrasp.obstacles dicts
    type = "box"
    size = [0.8, 1.6, 0.04]
    pose = [0.82, 0.0, 0.70, 0, 0, 0, 1]

JSON: ``{"scenes": [ {...}, ... ]}`` or a bare list. Everything except ``name`` and ``kind`` is passed to
:meth:`Scene.from_dict` unchanged.

:func:`load_scene_file` validates cheaply (no robot model, no mesh loading): robot name, object mesh file exists,
poses parse, obstacles parse, names unique. Errors are :class:`SceneFileError` naming the scene index and field,
e.g. ``scenes[3].object.mesh: file not found: /x/y.obj``. :func:`build_scene` then makes the planner's Scene.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reachgrasp.errors import ReachgraspError

__all__ = ["SceneSpec", "SceneFileError", "load_scene_file", "parse_scene_list", "build_scene", "META_FIELDS"]

META_FIELDS = ("name", "kind")
"""Evaluation-only fields of a scene entry; stripped before :meth:`Scene.from_dict`."""


class SceneFileError(ReachgraspError):
    """A scene file is invalid. ``index`` is the scene's position in the list (None: the file itself)."""

    def __init__(self, index: int | None, field_name: str, reason: str) -> None:
        self.index = index
        where = "scenes" if index is None else f"scenes[{index}]"
        super().__init__(field_name, reason, f"{where}.{field_name}: {reason}" if field_name else f"{where}: {reason}")


@dataclass(frozen=True)
class SceneSpec:
    """One validated scene entry: ``data`` is the Scene dict (without name/kind), paths relative to ``base_dir``."""

    index: int
    name: str
    kind: str
    data: dict
    base_dir: Path

    @property
    def robot(self) -> str:
        return str(self.data["robot"])

    @property
    def object_id(self) -> str:
        """The object mesh's folder name (``objects/<id>/mesh.obj`` -> ``<id>``), else the mesh file stem."""
        p = self.mesh_path
        return p.parent.name if p.stem == "mesh" else p.stem

    @property
    def mesh_path(self) -> Path:
        obj = self.data.get("object", {})
        p = Path(obj.get("mesh", self.data.get("mesh")))
        return p if p.is_absolute() else (self.base_dir / p).resolve()

    @property
    def hash(self) -> str:
        """sha256 (12 hex) of the scene dict with the mesh path resolved (changes when the scene changes)."""
        d = dict(self.data)
        d["_mesh"] = str(self.mesh_path)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _read(path: Path) -> Any:
    if not path.is_file():
        raise SceneFileError(None, "", f"file not found: {path}")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            return tomllib.loads(text)
        return json.loads(text)
    except Exception as e:  # tomllib / json raise their own types
        raise SceneFileError(None, "", f"{path}: cannot parse ({e})") from None


def load_scene_file(path: str | Path, robot: str | None = None) -> list[SceneSpec]:
    """Read and validate a scene file (module docstring). ``robot``: every scene must use this robot."""
    p = Path(path)
    return parse_scene_list(_read(p), p.parent, robot)


def parse_scene_list(data: Any, base_dir: str | Path, robot: str | None = None) -> list[SceneSpec]:
    """Validate an already-parsed scene list (``{"scenes": [...]}`` or a list)."""
    from reachgrasp.kinematics.robot import find_robot_config

    base = Path(base_dir)
    items = data.get("scenes") if isinstance(data, dict) else data
    if isinstance(data, dict) and set(data) - {"scenes"}:
        raise SceneFileError(None, "", f"unknown top-level field(s) {sorted(set(data) - {'scenes'})}; expected only 'scenes'")
    if not isinstance(items, list) or not items:
        raise SceneFileError(None, "", "expected a non-empty list of scenes ([[scenes]] tables)")
    out: list[SceneSpec] = []
    names: dict[str, int] = {}
    robot_ok: dict[str, str | None] = {}
    for i, d in enumerate(items):
        if not isinstance(d, dict):
            raise SceneFileError(i, "", f"expected a table, got {type(d).__name__}")
        name = d.get("name", f"scene{i}")
        if not isinstance(name, str) or not name or any(c in name for c in "|\n"):
            raise SceneFileError(i, "name", f"expected a non-empty string without '|', got {name!r}")
        if name in names:
            raise SceneFileError(i, "name", f"duplicate name {name!r} (also scenes[{names[name]}])")
        names[name] = i
        kind = d.get("kind", "")
        if not isinstance(kind, str):
            raise SceneFileError(i, "kind", f"expected a string, got {kind!r}")
        data_i = {k: v for k, v in d.items() if k not in META_FIELDS}
        _validate(i, data_i, base, robot, robot_ok, find_robot_config)
        out.append(SceneSpec(i, name, kind, data_i, base))
    return out


def _validate(i: int, d: dict, base: Path, robot: str | None, robot_ok: dict, find_robot_config: Any) -> None:
    from reachgrasp.obstacles import obstacle_from_dict
    from reachgrasp.scene import SceneError, parse_pose

    known = {"robot", "object", "obstacles", "sdf", "mesh", "object_pose"}
    unknown = sorted(set(d) - known)
    if unknown:
        raise SceneFileError(i, "", f"unknown field(s) {unknown}; allowed: {sorted(known | set(META_FIELDS))}")
    r = d.get("robot")
    if not isinstance(r, str) or not r:
        raise SceneFileError(i, "robot", "required field is missing" if r is None else f"expected a robot name, got {r!r}")
    if r not in robot_ok:
        try:
            find_robot_config(r)
            robot_ok[r] = None
        except (FileNotFoundError, ValueError) as e:
            robot_ok[r] = str(e)
    if robot_ok[r] is not None:
        raise SceneFileError(i, "robot", f"unknown robot {r!r} ({robot_ok[r]})")
    if robot is not None and Path(r).name != Path(robot).name and r != robot:
        raise SceneFileError(i, "robot", f"scene is for {r!r}, but the evaluation robot is {robot!r}")
    obj = d.get("object", {})
    if not isinstance(obj, dict):
        raise SceneFileError(i, "object", "expected a table with 'mesh' and 'pose'")
    unknown_obj = sorted(set(obj) - {"mesh", "pose", "collision_mesh"})
    if unknown_obj:
        raise SceneFileError(i, "object", f"unknown field(s) {unknown_obj}; allowed: ['collision_mesh', 'mesh', 'pose']")
    mesh = obj.get("mesh", d.get("mesh"))
    pose = obj.get("pose", d.get("object_pose"))
    if mesh is None:
        raise SceneFileError(i, "object.mesh", "required field is missing")
    if not isinstance(mesh, str):
        raise SceneFileError(i, "object.mesh", f"expected a file path, got {mesh!r}")
    mp = Path(mesh) if Path(mesh).is_absolute() else base / mesh
    if not mp.is_file():
        raise SceneFileError(i, "object.mesh", f"file not found: {mp}")
    cm = obj.get("collision_mesh")
    if isinstance(cm, str) and cm != "none":
        cp = Path(cm) if Path(cm).is_absolute() else base / cm
        if not cp.is_file():
            raise SceneFileError(i, "object.collision_mesh", f"file not found: {cp}")
    if pose is None:
        raise SceneFileError(i, "object.pose", "required field is missing")
    try:
        parse_pose(pose, "object.pose")
    except SceneError as e:
        raise SceneFileError(i, "object.pose", e.reason) from None
    obs = d.get("obstacles", [])
    if not isinstance(obs, list):
        raise SceneFileError(i, "obstacles", f"expected a list of obstacle tables, got {type(obs).__name__}")
    for j, ob in enumerate(obs):
        try:
            obstacle_from_dict(ob, base_dir=base)
        except ValueError as e:
            raise SceneFileError(i, f"obstacles[{j}]", str(e)) from None
    sdf = d.get("sdf", "default")
    if sdf is not None and not isinstance(sdf, str):
        raise SceneFileError(i, "sdf", f"expected a file path, 'default' or null, got {sdf!r}")
    if isinstance(sdf, str) and sdf != "default":
        sp = Path(sdf) if Path(sdf).is_absolute() else base / sdf
        if not sp.is_file():
            raise SceneFileError(i, "sdf", f"file not found: {sp}")


def build_scene(spec: SceneSpec, sdf: Any = "from-dict") -> Any:
    """The planner's :class:`~reachgrasp.scene.Scene` for a spec (the robot model is loaded once per process)."""
    from reachgrasp.scene import Scene, SceneError

    try:
        return Scene.from_dict(spec.data, base_dir=spec.base_dir, sdf=sdf)
    except SceneError as e:
        raise SceneFileError(spec.index, e.field, e.reason) from None
