"""Evaluation scene files: a list of planner scenes (:class:`reachgrasp.scene.Scene` dicts) with names.

File format (TOML or JSON; relative paths inside are relative to the file)::

    [[scenes]]
    name = "006_mustard_bottle_far0"      # unique; keys the run records (default: "scene<index>")
    kind = "far"                          # optional free-form tag (the shipped files: "far" / "near")
    robot = "fetch"
    sdf = "default"                       # optional: "default" (the robot's shipped space), a local SDF file, or omitted
    object = { mesh = "../objects/006_mustard_bottle/mesh.obj", pose = [0.97, -0.33, 0.72, 0, 0, 0.9463, 0.3233] }

    [[scenes.obstacles]]                  # zero or more reachgrasp.obstacles dicts
    type = "box"
    size = [0.8, 1.6, 0.04]
    pose = [0.82, 0.0, 0.70, 0, 0, 0, 1]

JSON: ``{"scenes": [ {...}, ... ]}`` or a bare list. Everything except ``name`` and ``kind`` is passed to
:meth:`Scene.from_spec` (one :class:`~reachgrasp.models.SceneSpec` per entry).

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

__all__ = ["SceneEntry", "SceneFileError", "load_scene_file", "parse_scene_list", "build_scene", "META_FIELDS"]

META_FIELDS = ("name", "kind")
"""Evaluation-only fields of a scene entry; stripped before :meth:`Scene.from_dict`."""


class SceneFileError(ReachgraspError):
    """A scene file is invalid. ``index`` is the scene's position in the list (None: the file itself)."""

    def __init__(self, index: int | None, field_name: str, reason: str) -> None:
        self.index = index
        where = "scenes" if index is None else f"scenes[{index}]"
        super().__init__(field_name, reason, f"{where}.{field_name}: {reason}" if field_name else f"{where}: {reason}")


@dataclass(frozen=True)
class SceneEntry:
    """One validated scene entry: ``spec`` is its :class:`~reachgrasp.models.SceneSpec`, ``data`` the raw dict
    (without name/kind), relative paths against ``base_dir``."""

    index: int
    name: str
    kind: str
    data: dict
    base_dir: Path
    spec: Any = None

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
        """sha256 (12 hex) of the scene dict with every referenced file (object mesh and collision mesh, mesh
        obstacles, a local SDF) replaced by the sha256 of its content: it changes when the scene or a file it uses
        changes, not when the checkout moves or a file is renamed."""
        d = json.loads(json.dumps(self.data, default=str))
        obj = d.get("object")
        if isinstance(obj, dict):
            for k in ("mesh", "collision_mesh"):
                if isinstance(obj.get(k), str) and obj[k] != "none":
                    obj[k] = self._content_ref(obj[k])
        for ob in d.get("obstacles") or ():
            if isinstance(ob, dict) and isinstance(ob.get("mesh"), str):
                ob["mesh"] = self._content_ref(ob["mesh"])
        if isinstance(d.get("sdf"), str) and d["sdf"] != "default":
            d["sdf"] = self._content_ref(d["sdf"])
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]

    def _content_ref(self, ref: str) -> str:
        p = Path(ref) if Path(ref).is_absolute() else self.base_dir / ref
        return "sha256:" + file_digest(p) if p.is_file() else ref


_DIGESTS: dict[tuple[str, int, int], str] = {}


def file_digest(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes; cached per (resolved path, size, mtime) within the process."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    hit = _DIGESTS.get(key)
    if hit is None:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        hit = _DIGESTS[key] = h.hexdigest()
    return hit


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


def load_scene_file(path: str | Path, robot: str | None = None) -> list[SceneEntry]:
    """Read and validate a scene file (module docstring). ``robot``: every scene must use this robot."""
    p = Path(path)
    return parse_scene_list(_read(p), p.parent, robot)


def parse_scene_list(data: Any, base_dir: str | Path, robot: str | None = None) -> list[SceneEntry]:
    """Validate an already-parsed scene list (``{"scenes": [...]}`` or a list)."""
    from reachgrasp.kinematics.robot import find_robot_config

    base = Path(base_dir)
    items = data.get("scenes") if isinstance(data, dict) else data
    if isinstance(data, dict) and set(data) - {"scenes"}:
        raise SceneFileError(None, "", f"unknown top-level field(s) {sorted(set(data) - {'scenes'})}; expected only 'scenes'")
    if not isinstance(items, list) or not items:
        raise SceneFileError(None, "", "expected a non-empty list of scenes ([[scenes]] tables)")
    out: list[SceneEntry] = []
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
        out.append(SceneEntry(i, name, kind, data_i, base, _validate(i, data_i, base, robot, robot_ok, find_robot_config)))
    return out


def _validate(i: int, d: dict, base: Path, robot: str | None, robot_ok: dict, find_robot_config: Any) -> Any:
    """One entry through :class:`~reachgrasp.models.SceneSpec`, plus the cheap file checks (robot known, mesh and
    SDF files exist); no robot model or mesh is loaded."""
    from reachgrasp.models import MeshObstacle, SceneSpec, validate

    try:
        spec = validate(SceneSpec, d)
    except ReachgraspError as e:
        raise SceneFileError(i, e.field if e.field != "scene" else "", e.reason) from None
    r = spec.robot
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
    refs = [("object.mesh", spec.object.mesh)]
    if spec.object.collision_mesh not in (None, "none"):
        refs.append(("object.collision_mesh", spec.object.collision_mesh))
    refs += [(f"obstacles[{j}].mesh", ob.mesh) for j, ob in enumerate(spec.obstacles) if isinstance(ob, MeshObstacle)]
    if spec.sdf not in (None, "default"):
        refs.append(("sdf", spec.sdf))
    for field_name, ref in refs:
        fp = Path(ref) if Path(ref).is_absolute() else base / ref
        if not fp.is_file():
            raise SceneFileError(i, field_name, f"file not found: {fp}")
    return spec


def build_scene(entry: SceneEntry, sdf: Any = "spec", resources: Any = None) -> Any:
    """The planner's :class:`~reachgrasp.scene.Scene` for an entry (robots and fields from ``resources``)."""
    from reachgrasp.scene import Scene

    try:
        return Scene.from_spec(entry.spec, resources=resources, sdf=sdf, base_dir=entry.base_dir)
    except ReachgraspError as e:
        raise SceneFileError(entry.index, e.field, e.reason) from None
