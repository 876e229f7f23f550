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
from numpy.typing import ArrayLike, NDArray

from reachgrasp.data import bundled_robots_dir
from reachgrasp.errors import ReachgraspError
from reachgrasp.kinematics.package import NAME_RE, RobotConfigError, check_name, inside, read_srdf, read_urdf
from reachgrasp.numbers import parse_number
from reachgrasp.reachability.grid import GridSpec
from reachgrasp.rotations import pose6_to_matrix, pose7_to_matrix

__all__ = [
    "RobotConfig", "RobotConfigError", "RobotNotFoundError", "Robot", "find_robot_config", "robots_dirs",
    "bundled_robots_dir", "CONFIG_KEYS",
]  # fmt: skip

CONFIG_NAME = "robot.toml"
MAX_CONFIG_BYTES = 1024 * 1024
MAX_LINK_LENGTH = 10.0  # m; a joint offset or mesh extent over this is almost always a URDF in millimetres

# Every key robot.toml may hold (per table); anything else is an error with a did-you-mean. "*" = any sub-table name.
CONFIG_KEYS: dict[str, set[str]] = {
    "": {"name", "urdf", "srdf", "licence", "base_frame", "ee_frame", "palm_frame", "T_ee_palm", "planning", "groups",
         "fixed_joints", "home", "collision", "environment", "hand", "grids", "tcp"},
    "planning": {"group"},
    "collision": {"geometry", "keep_mesh"},
    "hand": {"radius", "name", "links", "mu", "contacts", "approach_point", "approach_direction", "eigengrasps",
             "eg_origin", "amplitude_range", "dofs"},
    "hand.dofs": {"name", "drive", "coupled", "graspit_scale", "graspit_offset", "close_velocity", "breakaway",
                  "self_locking", "effort", "limits", "graspit_joint_map"},
    "tcp": {"pose"},
    "grids.*": {"x", "y", "z", "roll", "pitch", "yaw"},
}  # fmt: skip


class RobotNotFoundError(RobotConfigError, FileNotFoundError):
    """No robot of that name (or no config at that path); a ``FileNotFoundError`` too, for existing handlers."""

    def __init__(self, name: str, reason: str) -> None:
        ReachgraspError.__init__(self, "robot", reason, f"unknown robot {name!r}: {reason}")
        self.path = name


def robots_dirs() -> list[Path]:
    """Where robots are looked up by name: ``$REACHGRASP_ROBOTS`` (os.pathsep-separated), then the bundled ``robots/``.

    A user directory never shadows a bundled robot: :func:`find_robot_config` refuses a name found in both.
    """
    dirs = [Path(p) for p in os.environ.get("REACHGRASP_ROBOTS", "").split(os.pathsep) if p]
    dirs.append(bundled_robots_dir())
    return dirs


def _known_robots() -> list[str]:
    return sorted({c.parent.name for d in robots_dirs() if d.is_dir() for c in d.glob(f"*/{CONFIG_NAME}")})


def find_robot_config(name_or_path: str | Path, allow_path: bool = True) -> Path:
    """Resolve a robot name (``"fetch"``), a robot directory or a config file path to the config file.

    Names are ``[a-z0-9_-]+`` and are looked up in :func:`robots_dirs` (``allow_path=False``: names only, as for
    packages received over the network). A name present both in a ``$REACHGRASP_ROBOTS`` directory and among the
    bundled robots, or in two user directories, is an error: a user robot never replaces a bundled one.

    Raises:
        RobotNotFoundError: no such robot (lists the known ones).
        RobotConfigError: the name is ambiguous or shadows a bundled robot.
    """
    s = str(name_or_path)
    if allow_path:
        p = Path(name_or_path)
        if p.is_file():
            return p
        if p.is_dir() and (p / CONFIG_NAME).is_file():
            return p / CONFIG_NAME
    if not NAME_RE.fullmatch(s):
        what = "not a robot directory or config file, and not" if allow_path else "not"
        raise RobotNotFoundError(s, f"{what} a robot name ([a-z0-9_-]+); known robots: {_known_robots()}")
    bundled = bundled_robots_dir().resolve()
    hits = []
    for d in robots_dirs():
        c = d / s / CONFIG_NAME
        if c.is_file() and c not in hits:
            hits.append(c)
    user = [c for c in hits if c.parent.parent.resolve() != bundled]
    in_bundle = [c for c in hits if c.parent.parent.resolve() == bundled]
    if in_bundle and user:
        raise RobotConfigError(user[0].parent, "name", f"robot {s!r} would shadow the bundled robot of that name; "
                               "rename the package (its directory and its name field)")  # fmt: skip
    if len(user) > 1:
        raise RobotConfigError(user[1].parent, "name", f"robot {s!r} is defined in more than one robots directory: "
                               f"{[str(c.parent) for c in user]}")  # fmt: skip
    if hits:
        return hits[0]
    raise RobotNotFoundError(s, f"no {CONFIG_NAME} found; known robots: {_known_robots()}")


def _check_keys(raw: dict[str, Any], path: Path) -> None:
    """Unknown keys anywhere in robot.toml are errors (typos such as ``srdff`` would otherwise be ignored)."""
    from reachgrasp.kinematics.package import _did_you_mean

    def check(table: Any, schema: str, where: str) -> None:
        if not isinstance(table, dict):
            return
        allowed = CONFIG_KEYS[schema]
        for k in table:
            if k not in allowed:
                raise RobotConfigError(path, f"{where}{k}", f"unknown key{_did_you_mean(k, allowed)}")

    check(raw, "", "")
    for sub in ("planning", "collision", "hand", "tcp"):
        check(raw.get(sub), sub, f"{sub}.")
    dofs = raw.get("hand", {}).get("dofs", []) if isinstance(raw.get("hand"), dict) else []
    for i, d in enumerate(dofs if isinstance(dofs, list) else []):
        check(d, "hand.dofs", f"hand.dofs[{i}].")
    grids = raw.get("grids", {})
    if isinstance(grids, dict):
        for g, spec in grids.items():
            if g != "default" and isinstance(spec, dict) and "mins" not in spec:
                check(spec, "grids.*", f"grids.{g}.")


def _pose_to_matrix(v: Any, path: Path, field_name: str) -> NDArray[np.float64]:
    if not isinstance(v, (list, tuple)):
        raise RobotConfigError(path, field_name, f"expected a list of numbers, got {v!r}")
    try:
        a = np.asarray([parse_number(x, field_name) for x in v], dtype=np.float64)
    except ReachgraspError as e:
        raise RobotConfigError(path, field_name, e.reason) from None
    if a.shape == (6,) and np.all(np.isfinite(a)):
        return pose6_to_matrix(a)
    if a.shape == (7,) and np.all(np.isfinite(a)) and np.linalg.norm(a[3:]) > 1e-9:
        return pose7_to_matrix(a)
    raise RobotConfigError(path, field_name, "expected [x, y, z, roll, pitch, yaw] or [x, y, z, qx, qy, qz, qw]")


def _obstacles(env: list[dict[str, Any]], root: Path, path: Path) -> list:
    """The static environment as :mod:`reachgrasp.obstacles` objects; a bad entry is a RobotConfigError."""
    from reachgrasp.obstacles import obstacle_from_dict

    out = []
    for i, d in enumerate(env):
        try:
            out.append(obstacle_from_dict(d, base_dir=root))
        except ReachgraspError as e:
            raise RobotConfigError(path, f"environment[{i}]", e.args[0] if e.args else e.reason) from None
        except (ValueError, TypeError, KeyError, OSError) as e:
            raise RobotConfigError(path, f"environment[{i}]", str(e).splitlines()[0] if str(e) else repr(e)) from None
    return out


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
    T_ee_tcp: NDArray[np.float64] | None = None  # ``[tcp] pose``: a hand-less arm's tool centre point in ee_frame

    @property
    def root(self) -> Path:
        return self.path.parent

    @classmethod
    def load(cls, name_or_path: str | Path, group: str | None = None) -> "RobotConfig":
        """Parse and validate a config file (file-level checks only; URDF checks happen in :class:`Robot`)."""
        path = find_robot_config(name_or_path)
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise RobotConfigError(path, "<file>", f"larger than {MAX_CONFIG_BYTES} bytes: not a robot.toml")
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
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

        for key in ("planning", "groups", "fixed_joints", "home", "collision", "hand", "grids", "tcp"):
            if key in raw and not isinstance(raw[key], dict):
                raise RobotConfigError(path, key, f"expected a table [{key}], got {type(raw[key]).__name__}")
        _check_keys(raw, path)
        root = path.parent
        check_name(req("name"), root.resolve(), path)
        urdf = inside(root, req("urdf"), path, "urdf")
        srdf = None
        if raw.get("srdf"):
            srdf = inside(root, req("srdf"), path, "srdf")
        licence = raw.get("licence", "unknown")
        if not isinstance(licence, str) or not licence.strip():
            raise RobotConfigError(path, "licence", f"expected a non-empty string (e.g. an SPDX id), got {licence!r}")
        hand_raw = raw.get("hand", {})
        if not isinstance(hand_raw, dict):
            raise RobotConfigError(path, "hand", "expected a table [hand]")
        if "contacts" in hand_raw:
            inside(root, hand_raw["contacts"], path, "hand.contacts")

        groups_raw = raw.get("groups", {})
        groups: dict[str, tuple[str, ...]] = {}
        for g, js in groups_raw.items():
            if not isinstance(js, list) or not js or not all(isinstance(j, str) for j in js):
                raise RobotConfigError(path, f"groups.{g}", "expected a non-empty list of joint names")
            if len(set(js)) != len(js):
                raise RobotConfigError(path, f"groups.{g}", "joint names repeat")
            groups[g] = tuple(js)
        group = group or raw.get("planning", {}).get("group")
        if group is not None and not isinstance(group, str):
            raise RobotConfigError(path, "planning.group", f"expected a group name, got {group!r}")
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
                try:
                    out[k] = parse_number(v, f"{key}.{k}")
                except ReachgraspError as e:
                    raise RobotConfigError(path, f"{key}.{k}", e.reason) from None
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
            if "path" in e:
                inside(root, e["path"], path, f"environment[{i}].path")
        _obstacles(env, root, path)  # shapes and sizes checked now, in the loading process

        radius = hand_raw.get("radius", 0.1)
        if not isinstance(radius, (int, float)) or isinstance(radius, bool) or not (0 <= radius < 1.0):
            raise RobotConfigError(path, "hand.radius", f"expected a number in [0, 1) m, got {radius!r}")

        grids_raw = dict(raw.get("grids", {}))
        default_grid = grids_raw.pop("default", None)
        grids: dict[str, GridSpec] = {}
        for g, spec in grids_raw.items():
            if not isinstance(spec, dict):
                raise RobotConfigError(path, f"grids.{g}", "expected a table of axes x, y, z, roll, pitch, yaw")
            try:
                grids[g] = GridSpec.from_dict(spec)
            except (ValueError, TypeError) as e:
                raise RobotConfigError(path, f"grids.{g}", str(e)) from None
        if not grids:
            raise RobotConfigError(path, "grids", "at least one grid is required")
        default_grid = default_grid or next(iter(grids))
        if not isinstance(default_grid, str) or default_grid not in grids:
            raise RobotConfigError(path, "grids.default", f"unknown grid {default_grid!r}; grids: {sorted(grids)}")

        T_override = None
        if "T_ee_palm" in raw:
            T_override = _pose_to_matrix(raw["T_ee_palm"], path, "T_ee_palm")
        T_tcp = None
        if "tcp" in raw:
            if not isinstance(raw["tcp"], dict) or "pose" not in raw["tcp"]:
                raise RobotConfigError(path, "tcp.pose", "required field is missing ([tcp] pose = [x, y, z, r, p, y])")
            T_tcp = _pose_to_matrix(raw["tcp"]["pose"], path, "tcp.pose")

        return cls(
            path=path.resolve(),
            name=req("name"),
            urdf=urdf.resolve(),
            srdf=srdf.resolve() if srdf else None,
            licence=licence.strip(),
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
            T_ee_tcp=T_tcp,
        )

    @property
    def has_hand(self) -> bool:
        """True if robot.toml describes a hand for the grasp planner (``[hand]`` with ``links``)."""
        h = self.raw.get("hand")
        return isinstance(h, dict) and "links" in h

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
        # Read the URDF / SRDF ourselves first: malformed XML, meshes outside the package, unknown SRDF links.
        self.urdf_info = read_urdf(config.urdf, config.root)
        self.srdf_pairs = read_srdf(config.srdf, self.urdf_info.links) if config.srdf is not None else []
        for uj in self.urdf_info.joints:
            if float(np.linalg.norm(uj.origin_xyz)) > MAX_LINK_LENGTH:
                raise RobotConfigError(config.urdf, f"joint[{uj.name}].origin", f"offset of {np.linalg.norm(uj.origin_xyz):.1f} m "
                                       f"(over {MAX_LINK_LENGTH:g} m): is the URDF in millimetres? URDF lengths are metres")  # fmt: skip
        self.model_full = _pin_call(config.urdf, lambda: pin.buildModelFromUrdf(str(config.urdf)))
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

        geom_full = _pin_call(config.urdf, lambda: pin.buildGeomFromUrdf(
            mf, str(config.urdf), pin.COLLISION, package_dirs=[str(config.root)]), self.urdf_info.meshes)  # fmt: skip
        _check_geometry(geom_full, mf, config)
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
            _pin_call(config.srdf, lambda: pin.removeCollisionPairs(m, geom, str(config.srdf)))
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
        self.environment  # noqa: B018 - built now, so a bad obstacle fails here and not in a worker process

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
        return _obstacles(list(self.config.environment), self.config.root, self.config.path)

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


def _pin_call(urdf: Path, fn: Any, meshes: Any = ()) -> Any:
    """Run a Pinocchio / coal loader; its (multi-line) errors become one RobotConfigError line.

    ``meshes`` (:class:`~reachgrasp.kinematics.package.UrdfMesh`): a mesh named in the error names its link.
    """
    try:
        return fn()
    except (ValueError, RuntimeError, OSError) as e:
        text = str(e)
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        msg = next((ln[len("message:"):].strip() for ln in lines if ln.startswith("message:")), lines[0] if lines else repr(e))
        extra = [ln for ln in lines if ln.startswith("Failed") or ln.startswith("Error")]
        reason = "; ".join([msg] + extra[:1])
        field_name = "<file>"
        for m in meshes:
            if m.kind == "collision" and (str(m.path) in text or m.filename in text):
                field_name = f"link[{m.link}].collision.mesh"
                reason = f"unreadable mesh {m.filename!r} ({reason})"
                break
        raise RobotConfigError(urdf, field_name, f"cannot load: {reason}") from None


def _check_geometry(geom: Any, model: Any, config: RobotConfig) -> None:
    """Every collision mesh lies inside the package and has a plausible size in metres."""
    import coal

    root = config.root.resolve()
    for obj in geom.geometryObjects:
        link = model.frames[obj.parentFrame].name
        if obj.meshPath and isinstance(obj.geometry, coal.BVHModelBase):
            mp = Path(obj.meshPath).resolve()
            if root not in mp.parents:
                raise RobotConfigError(config.urdf, f"link[{link}].collision.mesh", f"resolves outside the package: {mp}")
        g = obj.geometry
        try:
            v = np.asarray(g.vertices()) if hasattr(g, "vertices") else None
        except Exception:  # noqa: BLE001 - a geometry without vertices (primitive) has no extent to check
            v = None
        if v is not None and len(v):
            ext = float(np.max(v.max(axis=0) - v.min(axis=0)))
            if ext > MAX_LINK_LENGTH:
                raise RobotConfigError(config.urdf, f"link[{link}].collision.mesh", f"mesh is {ext:.1f} m across (over "
                                       f"{MAX_LINK_LENGTH:g} m): is it in millimetres? give <mesh scale=\"0.001 0.001 0.001\">")  # fmt: skip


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

