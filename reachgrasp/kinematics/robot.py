"""Robot descriptions: one directory with a URDF, an SRDF, meshes and a ``robot.toml``.

``RobotConfig`` is the parsed, validated config file (pure data). ``Robot`` holds the immutable
Pinocchio model reduced to the planning joints and the coal collision geometry, built once.
Scratch buffers (``pin.Data``, ``pin.GeometryData``) are created by whoever needs them, as in
Pinocchio's own model / data split.

Joint values exposed here are *angles* (one number per planning joint, rad or m). Pinocchio stores
continuous joints as (cos, sin); :meth:`Robot.to_pin_q` converts.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from reachgrasp.errors import ReachgraspError
from numpy.typing import ArrayLike, NDArray

from reachgrasp.reachability.grid import GridSpec
from reachgrasp.rotations import pose6_to_matrix, pose7_to_matrix

__all__ = ["RobotConfig", "RobotConfigError", "Robot", "find_robot_config", "robots_dirs", "load_robot"]

CONFIG_NAME = "robot.toml"


class RobotConfigError(ReachgraspError):
    """A robot config is malformed or inconsistent with its URDF. The message names file, field and reason."""

    def __init__(self, path: Path | str, field_name: str, reason: str) -> None:
        self.path = str(path)
        super().__init__(field_name, reason, f"{path}: field '{field_name}': {reason}")


def robots_dirs() -> list[Path]:
    """Where robots are looked up by name: ``$REACHGRASP_ROBOTS`` (os.pathsep-separated), then the bundled ``robots/``."""
    dirs = [Path(p) for p in os.environ.get("REACHGRASP_ROBOTS", "").split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parents[2] / "robots")
    return dirs


def find_robot_config(name_or_path: str | Path) -> Path:
    """Resolve a robot name (``"fetch"``), a robot directory or a config file path to the config file."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir() and (p / CONFIG_NAME).is_file():
        return p / CONFIG_NAME
    for d in robots_dirs():
        c = d / str(name_or_path) / CONFIG_NAME
        if c.is_file():
            return c
    known = sorted({c.parent.name for d in robots_dirs() if d.is_dir() for c in d.glob(f"*/{CONFIG_NAME}")})
    raise FileNotFoundError(f"unknown robot {str(name_or_path)!r}: no {CONFIG_NAME} found; known robots: {known}")


def _pose_to_matrix(v: Any, path: Path, field_name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise RobotConfigError(path, field_name, f"expected a list of numbers, got {v!r}") from None
    if a.shape == (6,) and np.all(np.isfinite(a)):
        return pose6_to_matrix(a)
    if a.shape == (7,) and np.all(np.isfinite(a)) and np.linalg.norm(a[3:]) > 1e-9:
        return pose7_to_matrix(a)
    raise RobotConfigError(path, field_name, "expected [x, y, z, roll, pitch, yaw] or [x, y, z, qx, qy, qz, qw]")


@dataclass(frozen=True)
class RobotConfig:
    """A robot's ``robot.toml``, with paths resolved against its directory. Units: m, rad."""

    path: Path
    name: str
    urdf: Path
    srdf: Path | None
    licence: str
    base_frame: str
    ee_frame: str
    palm_frame: str
    group: str
    joints: tuple[str, ...]
    groups: dict[str, tuple[str, ...]]
    fixed_joints: dict[str, float]
    home: dict[str, float]
    collision_geometry: str
    collision_keep_mesh: tuple[str, ...]
    environment: tuple[dict[str, Any], ...]
    hand_radius: float
    grids: dict[str, GridSpec]
    default_grid: str
    T_ee_palm_override: NDArray[np.float64] | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def root(self) -> Path:
        return self.path.parent

    @classmethod
    def load(cls, name_or_path: str | Path, group: str | None = None) -> "RobotConfig":
        """Parse and validate a config file (file-level checks only; URDF checks happen in :class:`Robot`)."""
        path = find_robot_config(name_or_path)
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as e:
            raise RobotConfigError(path, "<file>", f"not valid TOML: {e}") from None
        return cls.from_dict(raw, path, group=group)

    @classmethod
    def from_dict(cls, raw: dict[str, Any], path: Path, group: str | None = None) -> "RobotConfig":
        def req(key: str, kind: type = str) -> Any:
            if key not in raw:
                raise RobotConfigError(path, key, "required field is missing")
            if not isinstance(raw[key], kind):
                raise RobotConfigError(path, key, f"expected {kind.__name__}, got {type(raw[key]).__name__}")
            return raw[key]

        root = path.parent
        urdf = root / req("urdf")
        if not urdf.is_file():
            raise RobotConfigError(path, "urdf", f"file not found: {urdf}")
        srdf = None
        if raw.get("srdf"):
            srdf = root / raw["srdf"]
            if not srdf.is_file():
                raise RobotConfigError(path, "srdf", f"file not found: {srdf}")

        groups_raw = raw.get("groups", {})
        groups: dict[str, tuple[str, ...]] = {}
        for g, js in groups_raw.items():
            if not isinstance(js, list) or not js or not all(isinstance(j, str) for j in js):
                raise RobotConfigError(path, f"groups.{g}", "expected a non-empty list of joint names")
            if len(set(js)) != len(js):
                raise RobotConfigError(path, f"groups.{g}", "joint names repeat")
            groups[g] = tuple(js)
        group = group or raw.get("planning", {}).get("group")
        if not group:
            raise RobotConfigError(path, "planning.group", "required field is missing")
        if group not in groups:
            raise RobotConfigError(path, "planning.group", f"unknown group {group!r}; groups: {sorted(groups)}")

        def floats(key: str) -> dict[str, float]:
            d = raw.get(key, {})
            if not isinstance(d, dict):
                raise RobotConfigError(path, key, "expected a table of joint = value")
            out = {}
            for k, v in d.items():
                if not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise RobotConfigError(path, f"{key}.{k}", f"expected a finite number, got {v!r}")
                out[k] = float(v)
            return out

        coll = raw.get("collision", {}).get("geometry", "convex_hull")
        if coll not in ("convex_hull", "mesh"):
            raise RobotConfigError(path, "collision.geometry", f"expected 'convex_hull' or 'mesh', got {coll!r}")

        keep_mesh = raw.get("collision", {}).get("keep_mesh", [])
        if not isinstance(keep_mesh, list) or not all(isinstance(k, str) for k in keep_mesh):
            raise RobotConfigError(path, "collision.keep_mesh", "expected a list of link names")

        env = raw.get("environment", [])
        if not isinstance(env, list) or not all(isinstance(e, dict) for e in env):
            raise RobotConfigError(path, "environment", "expected an array of tables ([[environment]])")
        for i, e in enumerate(env):
            if "type" not in e:
                raise RobotConfigError(path, f"environment[{i}].type", "required field is missing")
            if "pose" in e:
                _pose_to_matrix(e["pose"], path, f"environment[{i}].pose")

        hand = raw.get("hand", {})
        radius = hand.get("radius", 0.1)
        if not isinstance(radius, (int, float)) or not (0 <= radius < 1.0):
            raise RobotConfigError(path, "hand.radius", f"expected a number in [0, 1) m, got {radius!r}")

        grids_raw = dict(raw.get("grids", {}))
        default_grid = grids_raw.pop("default", None)
        grids: dict[str, GridSpec] = {}
        for g, spec in grids_raw.items():
            try:
                grids[g] = GridSpec.from_dict(spec)
            except (ValueError, TypeError) as e:
                raise RobotConfigError(path, f"grids.{g}", str(e)) from None
        if not grids:
            raise RobotConfigError(path, "grids", "at least one grid is required")
        default_grid = default_grid or next(iter(grids))
        if default_grid not in grids:
            raise RobotConfigError(path, "grids.default", f"unknown grid {default_grid!r}; grids: {sorted(grids)}")

        T_override = None
        if "T_ee_palm" in raw:
            T_override = _pose_to_matrix(raw["T_ee_palm"], path, "T_ee_palm")

        return cls(
            path=path.resolve(),
            name=req("name"),
            urdf=urdf.resolve(),
            srdf=srdf.resolve() if srdf else None,
            licence=str(raw.get("licence", "unknown")),
            base_frame=req("base_frame"),
            ee_frame=req("ee_frame"),
            palm_frame=str(raw.get("palm_frame", raw["ee_frame"])),
            group=group,
            joints=groups[group],
            groups=groups,
            fixed_joints=floats("fixed_joints"),
            home=floats("home"),
            collision_geometry=coll,
            collision_keep_mesh=tuple(keep_mesh),
            environment=tuple(env),
            hand_radius=float(radius),
            grids=grids,
            default_grid=default_grid,
            T_ee_palm_override=T_override,
            raw=raw,
        )

    def grid(self, name: str | None = None) -> GridSpec:
        """A named grid of this robot (the default if None)."""
        name = name or self.default_grid
        if name not in self.grids:
            raise KeyError(f"robot {self.name!r} has no grid {name!r}; grids: {sorted(self.grids)}")
        return self.grids[name]


class Robot:
    """Pinocchio kinematics and coal collision geometry of a robot's planning group (immutable model).

    ``model`` is reduced to the planning joints (others locked at ``fixed_joints``); its world frame
    is the URDF root. Poses returned here are in ``base_frame`` (``T_base_ee``).
    """

    def __init__(self, config: RobotConfig) -> None:
        import pinocchio as pin

        self.config = config
        path = config.path
        self.model_full = pin.buildModelFromUrdf(str(config.urdf))
        mf = self.model_full
        names = list(mf.names)
        for j in config.joints:
            if j not in names:
                raise RobotConfigError(path, f"groups.{config.group}", f"unknown joint {j!r} (not in {config.urdf.name})")
        for key, d in (("fixed_joints", config.fixed_joints), ("home", config.home)):
            for j in d:
                if j not in names:
                    raise RobotConfigError(path, f"{key}.{j}", f"unknown joint (not in {config.urdf.name})")
        for key in ("base_frame", "ee_frame", "palm_frame"):
            fname = getattr(config, key)
            if not mf.existFrame(fname):
                raise RobotConfigError(path, key, f"unknown frame {fname!r} (not in {config.urdf.name})")

        # Full configuration with fixed joint values (angles converted for continuous joints).
        q_full = pin.neutral(mf)
        for j, v in config.fixed_joints.items():
            self._set_joint(mf, q_full, j, v, path, f"fixed_joints.{j}")
        self.q_full_fixed = q_full

        geom_full = pin.buildGeomFromUrdf(mf, str(config.urdf), pin.COLLISION, package_dirs=[str(config.root)])
        self.mesh_files = sorted({o.meshPath for o in geom_full.geometryObjects if o.meshPath and Path(o.meshPath).is_file()})
        keep = {mf.getJointId(j) for j in config.joints}
        lock = [i for i in range(1, mf.njoints) if i not in keep]
        self.model, (geom,) = pin.buildReducedModel(mf, [geom_full], lock, q_full)
        m = self.model
        if config.collision_geometry == "convex_hull":
            for link in config.collision_keep_mesh:
                if not mf.existFrame(link):
                    raise RobotConfigError(path, "collision.keep_mesh", f"unknown link {link!r}")
            _to_convex_hulls(geom, keep=set(config.collision_keep_mesh), frames=m.frames)
        geom.addAllCollisionPairs()
        if config.srdf is not None:
            pin.removeCollisionPairs(m, geom, str(config.srdf))
        # Pairs fixed relative to each other can never change state: drop them.
        for cp in list(geom.collisionPairs):
            a, b = geom.geometryObjects[cp.first], geom.geometryObjects[cp.second]
            if a.parentJoint == b.parentJoint:
                geom.removeCollisionPair(cp)
        self.collision_model = geom

        # Planning joints, in config order.
        self.joint_names = tuple(config.joints)
        self.joint_ids = tuple(m.getJointId(j) for j in self.joint_names)
        self.idx_q = np.array([m.idx_qs[i] for i in self.joint_ids])
        self.nq_joint = np.array([m.nqs[i] for i in self.joint_ids])
        self.continuous = self.nq_joint == 2
        lo, hi = [], []
        for i, jid in enumerate(self.joint_ids):
            if self.continuous[i]:
                lo.append(-np.inf)
                hi.append(np.inf)
            else:
                lo.append(m.lowerPositionLimit[m.idx_qs[jid]])
                hi.append(m.upperPositionLimit[m.idx_qs[jid]])
        self.lower = np.array(lo)
        self.upper = np.array(hi)
        for i, j in enumerate(self.joint_names):
            if not self.continuous[i] and not self.lower[i] < self.upper[i]:
                raise RobotConfigError(path, f"groups.{config.group}", f"joint {j!r} limits reversed or empty in URDF")
        self.n_dof = len(self.joint_names)
        self.home = np.zeros(self.n_dof)
        for i, j in enumerate(self.joint_names):
            v = config.home.get(j, 0.0)
            if not self.continuous[i] and not (self.lower[i] - 1e-9 <= v <= self.upper[i] + 1e-9):
                raise RobotConfigError(path, f"home.{j}", f"{v} is outside the joint limits [{self.lower[i]}, {self.upper[i]}]")
            self.home[i] = v

        self.ee_frame_id = m.getFrameId(config.ee_frame)
        self.palm_frame_id = m.getFrameId(config.palm_frame)
        self.base_frame_id = m.getFrameId(config.base_frame)
        data = m.createData()
        pin.framesForwardKinematics(m, data, self.to_pin_q(self.home)[0])
        oMb = data.oMf[self.base_frame_id]
        if m.frames[self.base_frame_id].parentJoint not in (0,):
            raise RobotConfigError(path, "base_frame", "must be fixed to the robot root, not on a planning joint")
        self.T_world_base = oMb.homogeneous.copy()
        self.T_base_world = np.linalg.inv(self.T_world_base)
        if config.T_ee_palm_override is not None:
            self.T_ee_palm = config.T_ee_palm_override.copy()
        else:
            if m.frames[self.palm_frame_id].parentJoint != m.frames[self.ee_frame_id].parentJoint:
                raise RobotConfigError(path, "palm_frame", "must be rigidly attached to ee_frame")
            self.T_ee_palm = (data.oMf[self.ee_frame_id].actInv(data.oMf[self.palm_frame_id])).homogeneous.copy()

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path, group: str | None = None) -> "Robot":
        return cls(RobotConfig.load(name_or_path, group=group))

    @property
    def name(self) -> str:
        return self.config.name

    @cached_property
    def hash(self) -> str:
        """The robot hash: sha256 (16 hex) of what decides reachability.

        Covers the URDF, SRDF and collision mesh files (names and bytes) and the ``robot.toml`` fields base/ee
        frame, planning joints (the group), fixed joint values, collision settings (geometry, kept meshes) and the
        static environment. Edits elsewhere in ``robot.toml`` (the hand model, grids, palm frame) leave it
        unchanged. Reachability spaces and SDFs are keyed on it (``reachgrasp.reachability.space.robot_hash`` is
        the same value). Computed once per :class:`Robot`.
        """
        c = self.config
        h = hashlib.sha256()
        files = [c.urdf] + ([c.srdf] if c.srdf else []) + [Path(f) for f in self.mesh_files]
        for f in files:
            h.update(Path(f).name.encode())
            h.update(Path(f).read_bytes())
        fields = {
            "base_frame": c.base_frame, "ee_frame": c.ee_frame, "joints": list(self.joint_names),
            "fixed_joints": c.fixed_joints, "collision_geometry": c.collision_geometry,
            "keep_mesh": list(c.collision_keep_mesh), "environment": list(c.environment),
        }  # fmt: skip
        h.update(json.dumps(fields, sort_keys=True, default=str).encode())
        return h.hexdigest()[:16]

    @cached_property
    def environment(self) -> list:
        """Static obstacles of the robot's cell (in the base frame), as :mod:`reachgrasp.obstacles` objects."""
        from reachgrasp.obstacles import obstacle_from_dict

        out = []
        for i, d in enumerate(self.config.environment):
            try:
                out.append(obstacle_from_dict(d, base_dir=self.config.root))
            except TypeError:
                out.append(obstacle_from_dict(d))
            except ValueError as e:
                raise RobotConfigError(self.config.path, f"environment[{i}]", str(e)) from None
        return out

    # -- joint values ---------------------------------------------------------------------
    def to_pin_q(self, theta: ArrayLike) -> NDArray[np.float64]:
        """(N, n_dof) joint values -> (N, model.nq) Pinocchio configurations."""
        theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        q = np.zeros((len(theta), self.model.nq))
        for i in range(self.n_dof):
            k = self.idx_q[i]
            if self.continuous[i]:
                q[:, k] = np.cos(theta[:, i])
                q[:, k + 1] = np.sin(theta[:, i])
            else:
                q[:, k] = theta[:, i]
        return q

    def from_pin_q(self, q: ArrayLike) -> NDArray[np.float64]:
        """(N, model.nq) Pinocchio configurations -> (N, n_dof) joint values (continuous in [-pi, pi))."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        th = np.zeros((len(q), self.n_dof))
        for i in range(self.n_dof):
            k = self.idx_q[i]
            th[:, i] = np.arctan2(q[:, k + 1], q[:, k]) if self.continuous[i] else q[:, k]
        return th

    def within_limits(self, theta: ArrayLike, tol: float = 1e-9) -> NDArray[np.bool_]:
        theta = np.atleast_2d(theta)
        return np.all((theta >= self.lower - tol) & (theta <= self.upper + tol), axis=1)

    # -- kinematics (reference implementation; fast batched code lives in reachgrasp.kinematics.chain) ---
    def fk(self, theta: ArrayLike, frame: str | None = None) -> NDArray[np.float64]:
        """(N, n_dof) joint values -> (N, 4, 4) ``T_base_frame`` (default frame: ee_frame), via Pinocchio."""
        import pinocchio as pin

        fid = self.model.getFrameId(frame) if frame else self.ee_frame_id
        data = self.model.createData()
        q = self.to_pin_q(theta)
        out = np.empty((len(q), 4, 4))
        for n in range(len(q)):
            pin.forwardKinematics(self.model, data, q[n])
            out[n] = self.T_base_world @ pin.updateFramePlacement(self.model, data, fid).homogeneous
        return out

    def _set_joint(self, m: Any, q: NDArray[np.float64], joint: str, value: float, path: Path, fname: str) -> None:
        jid = m.getJointId(joint)
        k, nq = m.idx_qs[jid], m.nqs[jid]
        if nq == 2:
            q[k], q[k + 1] = math.cos(value), math.sin(value)
        elif nq == 1:
            lo, hi = m.lowerPositionLimit[k], m.upperPositionLimit[k]
            if not (lo - 1e-9 <= value <= hi + 1e-9):
                raise RobotConfigError(path, fname, f"{value} is outside the joint limits [{lo}, {hi}]")
            q[k] = value
        else:
            raise RobotConfigError(path, fname, f"joint with nq={nq} cannot be fixed to a single value")


def _to_convex_hulls(geom: Any, keep: set[str], frames: Any) -> None:
    """Replace each BVH mesh by its convex hull (GJK on hulls is ~2.5x faster than BVH for self-collision).

    Links named in ``keep`` (concave ones whose hull would report false collisions) stay meshes.
    """
    import coal

    for obj in geom.geometryObjects:
        if frames[obj.parentFrame].name in keep:
            continue
        g = obj.geometry
        if isinstance(g, coal.BVHModelBase):
            g.buildConvexHull(True, "Qt")
            obj.geometry = g.convex


_CACHE: dict[tuple[str, str | None], Robot] = {}


def load_robot(name_or_path: str | Path, group: str | None = None) -> Robot:
    """Load (once per process) and return a :class:`Robot`."""
    key = (str(find_robot_config(name_or_path).resolve()), group)
    if key not in _CACHE:
        _CACHE[key] = Robot.load(name_or_path, group=group)
    return _CACHE[key]
