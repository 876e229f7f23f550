"""Scene export: one glTF binary (GLB) of a planned scene, for any glTF viewer and the browser viewer.

:func:`scene_glb` writes, with trimesh:

* ``robot``: the whole robot at its home configuration (``robot.toml`` ``[home]``, other joints at
  ``fixed_joints``), from the URDF's visual meshes (read by trimesh, or as loaded by Pinocchio / coal where trimesh
  cannot read the format; a link without a readable visual falls back to its collision mesh);
* ``arm_NN``: for grasp rank NN, the moving part of the robot (every link below the first planning joint, hand
  closed at the grasp's ``joint_values``) at that grasp's arm solution, only where one exists;
* ``object``: the target object's mesh at ``T_base_object``;
* ``obstacle_NN``: the scene's obstacles; ``environment_NN``: the robot's static environment (Fetch: the floor);
* ``grasp_NN``: every returned grasp as the hand links' visual meshes at the grasp's closed posture, the palm at
  ``pose_in_base``; material ``reachable`` (green) or ``unreachable`` (red) after ``Grasp.reachable``.

NN is the grasp's rank, zero-padded to two digits (three from 100 grasps), so any glTF viewer lists the grasps in
rank order.

Frames and units: metres; every node below the root is in the robot **base frame** (z up). glTF is y-up, so the
single root node ``base_link`` (named after ``robot.config.base_frame``) carries the fixed rotation
``R_x(-pi/2)`` that maps base-frame z to glTF y (base x stays glTF x, base y becomes glTF -z): viewers show the
scene upright, and a node's transform relative to the root is its pose in the base frame.

Arm solutions: :func:`arm_solutions` takes the planner's verified solution where a grasp carries one
(``Grasp.arm_joint_values``), else solves the core's collision-free IK of the grasp in its scene
(:func:`reachgrasp.grasping.verify.verify_grasps`: self-collision, every link against the robot's environment and
the scene's obstacles, the arm against the target object, the hand at the grasp's closed posture).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.models import PlanResult
    from reachgrasp.scene import Scene

__all__ = [
    "scene_glb",
    "arm_solutions",
    "grasp_node_name",
    "Y_UP",
    "COLOURS",
]

Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])
"""The root node's transform: base frame (z up) -> glTF (y up), ``R_x(-pi/2)``."""
COLOURS: dict[str, tuple[int, int, int, int]] = {
    "reachable": (40, 180, 60, 255),
    "unreachable": (210, 40, 40, 255),
    "unknown": (150, 150, 150, 255),
    "robot": (200, 200, 205, 255),
    "arm": (120, 150, 210, 255),
    "object": (230, 180, 40, 255),
    "obstacle": (140, 110, 90, 255),
    "environment": (120, 120, 120, 90),  # translucent: a cell's walls do not hide the robot
}
"""RGBA (0-255) base colours of the materials, by material name."""


def _arm_settings() -> Any:
    """IK effort of :func:`arm_solutions` when none is given."""
    from reachgrasp.kinematics.ik import IKSettings

    return IKSettings(restarts=20, max_iter=100)


def grasp_node_name(rank: int, n_grasps: int, prefix: str = "grasp") -> str:
    """``grasp_00``: the node name of a grasp by rank (digits: at least 2, enough for ``n_grasps``)."""
    width = max(2, len(str(max(n_grasps - 1, 0))))
    return f"{prefix}_{rank:0{width}d}"


# -- robot meshes ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Piece:
    """One visual geometry of the full URDF model: its link, joint, placement on the joint and mesh (geometry frame)."""

    link: str
    geom_index: int
    mesh: Any  # trimesh.Trimesh in the geometry frame, metres


def _primitive_mesh(geometry: Any) -> Any | None:
    import coal
    import trimesh

    if isinstance(geometry, coal.Box):
        return trimesh.creation.box(2.0 * np.asarray(geometry.halfSide))
    if isinstance(geometry, coal.Sphere):
        return trimesh.creation.icosphere(subdivisions=2, radius=float(geometry.radius))
    if isinstance(geometry, coal.Cylinder):
        return trimesh.creation.cylinder(radius=float(geometry.radius), height=2.0 * float(geometry.halfLength), sections=24)
    return None


def _load_mesh(path: str, scale: NDArray[np.float64]) -> Any | None:
    import trimesh

    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception:  # trimesh raises many types for unreadable files
        return None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        return None
    m = trimesh.Trimesh(np.asarray(m.vertices) * scale, np.asarray(m.faces), process=False)
    return m


def _coal_mesh(geometry: Any) -> Any | None:
    """A coal BVH model's triangles (already scaled by the URDF's mesh scale) as a trimesh."""
    import coal
    import trimesh

    if not isinstance(geometry, coal.BVHModelBase) or geometry.num_tris == 0:
        return None
    V = np.asarray(geometry.vertices(), dtype=np.float64)
    F = np.empty((geometry.num_tris, 3), dtype=np.int64)
    for i in range(geometry.num_tris):
        t = geometry.tri_indices(i)
        F[i] = (t[0], t[1], t[2])
    return trimesh.Trimesh(V, F, process=False)


class _RobotModel:
    """The full URDF model (every joint, hand included) with visual meshes, for posing the whole robot."""

    def __init__(self, robot: "Robot") -> None:
        import pinocchio as pin

        cfg = robot.config
        self.robot = robot
        self.model = robot.model_full
        dirs = [str(cfg.root)]
        vis = pin.buildGeomFromUrdf(self.model, str(cfg.urdf), pin.VISUAL, package_dirs=dirs)
        col = pin.buildGeomFromUrdf(self.model, str(cfg.urdf), pin.COLLISION, package_dirs=dirs)
        col_by_frame: dict[int, list[Any]] = {}
        for o in col.geometryObjects:
            col_by_frame.setdefault(int(o.parentFrame), []).append(o)
        self.geom_model = pin.GeometryModel()
        self.pieces: list[_Piece] = []
        for o in vis.geometryObjects:
            mesh = self._mesh_of(o)
            src = o
            if mesh is None:  # unreadable visual: the link's collision geometry instead
                for c in col_by_frame.get(int(o.parentFrame), []):
                    mesh = self._mesh_of(c)
                    if mesh is not None:
                        src = c
                        break
            if mesh is None:
                continue
            k = self.geom_model.addGeometryObject(src)
            self.pieces.append(_Piece(self.model.frames[o.parentFrame].name, k, mesh))
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)
        first = min(robot.model_full.getJointId(j) for j in robot.joint_names)
        self.moving_joints = self._subtree(first)
        self.palm_frame = self.model.getFrameId(cfg.palm_frame)

    @staticmethod
    def _mesh_of(o: Any) -> Any | None:
        """The geometry as a trimesh (geometry frame, m): the mesh file (trimesh), else the triangles coal loaded
        from it (e.g. COLLADA files, which trimesh reads only with pycollada), else a primitive shape."""
        path = getattr(o, "meshPath", "")
        if path and Path(path).is_file():
            m = _load_mesh(path, np.asarray(o.meshScale, dtype=np.float64))
            if m is not None:
                return m
            return _coal_mesh(o.geometry)
        return _primitive_mesh(o.geometry)

    def _subtree(self, jid: int) -> set[int]:
        out = {jid}
        for j in range(jid + 1, self.model.njoints):
            if self.model.parents[j] in out:
                out.add(j)
        return out

    def q(self, arm: NDArray[np.float64] | None, joints: Mapping[str, float] | None = None) -> NDArray[np.float64]:
        """Full Pinocchio configuration: fixed joints, then ``arm`` (planning joints, config order), then ``joints``."""
        import math

        m = self.model
        q = self.robot.q_full_fixed.copy()
        values: dict[str, float] = {}
        if arm is not None:
            values.update(zip(self.robot.joint_names, (float(v) for v in arm)))
        values.update(joints or {})
        for name, v in values.items():
            if not m.existJointName(name):
                continue
            jid = m.getJointId(name)
            k, nq = m.idx_qs[jid], m.nqs[jid]
            if nq == 2:
                q[k], q[k + 1] = math.cos(v), math.sin(v)
            elif nq == 1:
                q[k] = min(max(v, m.lowerPositionLimit[k]), m.upperPositionLimit[k])
        return q

    def placements(self, q: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
        """(T_base_geom per piece, T_base_palm) at full configuration ``q``."""
        import pinocchio as pin

        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data)
        Tb = self.robot.T_base_world
        Ts = [Tb @ self.geom_data.oMg[p.geom_index].homogeneous for p in self.pieces]
        return Ts, Tb @ self.data.oMf[self.palm_frame].homogeneous

    def is_moving(self, piece: _Piece) -> bool:
        return int(self.geom_model.geometryObjects[piece.geom_index].parentJoint) in self.moving_joints


@lru_cache(maxsize=8)
def _robot_model(robot: "Robot") -> _RobotModel:
    return _RobotModel(robot)


# -- IK ---------------------------------------------------------------------------------------------------------
def arm_solutions(scene: "Scene", result: "PlanResult", settings: Any = None) -> list[NDArray[np.float64] | None]:
    """Collision-free arm solution of each grasp of ``result`` (module docstring), None where IK finds none.

    A grasp the planner verified carries its solution (``Grasp.arm_joint_values``); the others are verified here
    with :func:`reachgrasp.grasping.verify.verify_grasps` (``settings``: IK effort, default 20 restarts x 100
    iterations).

    Returns:
        one entry per grasp, in the result's order: (n_dof,) joint values (config order, rad / m) or None.
    """
    from reachgrasp.grasping.verify import verify_grasps

    robot = scene.robot
    out: list[NDArray[np.float64] | None] = [None] * len(result.grasps)
    todo = []
    for k, g in enumerate(result.grasps):
        jv = getattr(g, "arm_joint_values", None)
        if jv and all(j in jv for j in robot.joint_names):
            out[k] = np.array([jv[j] for j in robot.joint_names], dtype=np.float64)
        else:
            todo.append(k)
    if todo:
        for k, ik in zip(todo, verify_grasps(scene, [result.grasps[k] for k in todo], settings or _arm_settings())):
            out[k] = None if ik.q is None else np.asarray(ik.q, dtype=np.float64).copy()
    return out


# -- the GLB ---------------------------------------------------------------------------------------------------
def _material(name: str) -> Any:
    from trimesh.visual.material import PBRMaterial

    r, g, b, a = COLOURS[name]
    return PBRMaterial(name=name, baseColorFactor=[r, g, b, a], metallicFactor=0.1, roughnessFactor=0.7,
                       alphaMode="BLEND" if a < 255 else None, doubleSided=True)  # fmt: skip


def _coloured(mesh: Any, material: str) -> Any:
    import trimesh

    m = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    m.visual = trimesh.visual.TextureVisuals(material=_material(material))
    return m


class _Builder:
    def __init__(self, root: str) -> None:
        import trimesh

        self.scene = trimesh.Scene()
        self.root = root
        self.scene.graph.update(frame_from=self.scene.graph.base_frame, frame_to=root, matrix=Y_UP)
        self._names: set[str] = {root}
        self._geoms: dict[tuple[int, str], str] = {}
        self._keep: list[Any] = []  # meshes keyed by id() stay alive

    def group(self, name: str, parent: str | None = None) -> str:
        if name in self._names:
            raise ValueError(f"duplicate node {name!r}")
        self._names.add(name)
        self.scene.graph.update(frame_from=parent or self.root, frame_to=name, matrix=np.eye(4))
        return name

    def mesh(self, name: str, mesh: Any, material: str, T: NDArray[np.float64], parent: str) -> None:
        """A node ``name`` under ``parent`` at ``T`` (parent frame) showing ``mesh`` in ``material``; a mesh used
        again with the same material shares one glTF mesh (the arm copies stay small)."""
        base, k = name, 1
        while name in self._names:
            k += 1
            name = f"{base}#{k}"
        self._names.add(name)
        key = (id(mesh), material)
        geom = self._geoms.get(key)
        if geom is None:
            geom = self._geoms[key] = f"{material}/{name}"
            self._keep.append(mesh)
            self.scene.add_geometry(_coloured(mesh, material), node_name=name, geom_name=geom, parent_node_name=parent,
                                    transform=np.asarray(T, dtype=np.float64))  # fmt: skip
        else:
            self.scene.graph.update(frame_from=parent, frame_to=name, matrix=np.asarray(T, dtype=np.float64), geometry=geom)


def _check_solutions(arm: Any, n: int, n_dof: int) -> list[NDArray[np.float64] | None]:
    if isinstance(arm, Mapping):
        items = [arm.get(i) for i in range(n)]
    else:
        items = list(arm)
        if len(items) != n:
            raise ReachgraspError("arm_solutions", f"expected {n} entries (one per grasp), got {len(items)}")
    out: list[NDArray[np.float64] | None] = []
    for i, q in enumerate(items):
        if q is None:
            out.append(None)
            continue
        a = np.asarray(q, dtype=np.float64).reshape(-1)
        if a.shape != (n_dof,) or not np.all(np.isfinite(a)):
            raise ReachgraspError(f"arm_solutions[{i}]", f"expected {n_dof} finite joint values, got shape {a.shape}")
        out.append(a)
    return out


def scene_glb(scene: "Scene", result: "PlanResult", arm_solutions: Sequence[Any] | Mapping[int, Any] | None = None,
              ik_settings: Any = None) -> bytes:  # fmt: skip
    """The scene and its planned grasps as one GLB (module docstring for nodes, frames and units).

    Args:
        scene: the scene the grasps were planned in (robot, object, obstacles, base frame).
        result: :func:`reachgrasp.grasping.planner.plan`'s result for ``scene``.
        arm_solutions: per grasp (list in the result's order, or {index: q}) the arm's joint values (n_dof,) or
            None; default: solved here with :func:`arm_solutions` (``ik_settings``).

    Returns:
        the GLB file's bytes.

    Raises:
        ReachgraspError: ``arm_solutions`` has the wrong length or shape.
    """
    robot = scene.robot
    n = len(result.grasps)
    if arm_solutions is None:
        sols = globals()["arm_solutions"](scene, result, ik_settings)
    else:
        sols = _check_solutions(arm_solutions, n, robot.n_dof)
    rm = _robot_model(robot)
    hand_links = set(getattr(scene.hand, "link_names", ()) or ())
    b = _Builder(robot.config.base_frame)

    # robot at home
    g = b.group("robot")
    Ts, _ = rm.placements(rm.q(robot.home))
    for p, T in zip(rm.pieces, Ts):
        b.mesh(f"robot/{p.link}", p.mesh, "robot", T, g)

    # object, obstacles, environment
    b.mesh("object", scene.object.mesh, "object", scene.T_base_object, b.root)
    for i, ob in enumerate(scene.obstacles):
        b.mesh(f"obstacle_{i:02d}", ob.to_trimesh(), "obstacle", np.eye(4), b.root)
    for i, ob in enumerate(getattr(robot, "environment", []) or []):
        b.mesh(f"environment_{i:02d}", ob.to_trimesh(), "environment", np.eye(4), b.root)

    # grasps: hand at the closed posture, palm at pose_in_base; the arm at its solution
    for k, gr in enumerate(result.grasps):
        name = grasp_node_name(gr.rank, n)
        mat = "unknown" if gr.reachable is None else ("reachable" if gr.reachable else "unreachable")
        Ts, T_base_palm = rm.placements(rm.q(robot.home, gr.joint_values))
        T_move = gr.pose_in_base.matrix() @ np.linalg.inv(T_base_palm)
        node = b.group(name)
        for p, T in zip(rm.pieces, Ts):
            if p.link in hand_links:
                b.mesh(f"{name}/{p.link}", p.mesh, mat, T_move @ T, node)
        q = sols[k]
        if q is None:
            continue
        arm = b.group(grasp_node_name(gr.rank, n, "arm"))
        Ts, _ = rm.placements(rm.q(q, gr.joint_values))
        for p, T in zip(rm.pieces, Ts):
            if rm.is_moving(p):
                b.mesh(f"{arm}/{p.link}", p.mesh, "arm", T, arm)

    b.scene.metadata["reachgrasp"] = {
        "robot": robot.name,
        "base_frame": robot.config.base_frame,
        "units": {"length": "m"},
        "up": "root node rotates base-frame z to glTF y",
        "grasps": [{"node": grasp_node_name(gr.rank, n), "rank": gr.rank, "reachable": gr.reachable,
                    "arm": sols[k] is not None} for k, gr in enumerate(result.grasps)],  # fmt: skip
    }
    buf = io.BytesIO()
    b.scene.export(buf, file_type="glb")
    return buf.getvalue()
