"""The robot hand as GraspIt!'s eigengrasp planner sees it: DOFs, eigengrasps, virtual contacts, collision links.

Built from two sources:

* the robot's URDF (kinematics of the hand links below the palm, collision meshes as convex hulls), via Pinocchio;
* GraspIt!'s hand data carried into ``robot.toml`` ``[hand]`` (DOF couplings, eigengrasps, approach frame,
  friction) and into a converted virtual-contacts file (``hand_contacts.toml``, written offline by
  ``scripts/convert_graspit_contacts.py``), so run time never parses GraspIt XML.

Frames and units (metres, radians):

* ``palm`` is ``RobotConfig.palm_frame`` (Fetch ``wrist_roll_link``, Staubli-Barrett ``approach_tran``); every
  pose returned here is ``T_palm_*`` unless it says ``world``.
* A hand **DOF** is the value of its *driving* URDF joint (rad or m); coupled joints follow
  ``joint = ratio * dof`` (URDF mimic joints). GraspIt's own DOF d maps as ``dof = graspit_scale * d +
  graspit_offset`` (per DOF, in ``[hand.dofs]``).
* Eigengrasp amplitudes are in URDF DOF units: ``dofs = eg_origin + a @ eigengrasps`` (unit rows). The amplitude
  box is GraspIt's [-4, 4] scaled by the norm of each GraspIt eigengrasp mapped to URDF units (1 for the
  Barrett, 0.01 m for the Fetch), so the same search behaves as in GraspIt.

Model vs data as in Pinocchio: :class:`Hand` is immutable after :meth:`Hand.load`; the batched kernels allocate
their outputs (no shared scratch buffers), so a ``Hand`` can be used from several threads.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numba as nb
import numpy as np

from reachgrasp.errors import ReachgraspError
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.collision_world import CollisionWorld
    from reachgrasp.grasping.objects import GraspObject
    from reachgrasp.kinematics.robot import Robot, RobotConfig

__all__ = ["Hand", "HandConfig", "DofSpec", "HandContact", "AutograspResult", "HandConfigError"]

F64 = NDArray[np.float64]


class HandConfigError(ReachgraspError):
    """The ``[hand]`` section or the contacts file is malformed. The message names file, field and reason."""

    def __init__(self, path: Path | str, field_name: str, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"hand.{field_name}", reason, f"{path}: field 'hand.{field_name}': {reason}")


# ----------------------------------------------------------------------------------------------------------
# Config ([hand] section of robot.toml)
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DofSpec:
    """One hand DOF: a driving URDF joint plus coupled joints (``joint = ratio * dof``).

    ``graspit_scale``/``graspit_offset`` map GraspIt's DOF value d: ``dof = graspit_scale * d + graspit_offset``.
    ``close_velocity`` is GraspIt's defaultVelocity (autograsp moves ``0.01 * close_velocity * graspit_scale``
    per step; 0 = does not move). ``limits`` overrides the URDF limits of the driving joint if given.
    """

    name: str
    drive: str
    coupled: dict[str, float]
    graspit_scale: float = 1.0
    graspit_offset: float = 0.0
    close_velocity: float = 1.0
    breakaway: bool = False
    limits: tuple[float, float] | None = None
    # URDF joint values congruent with GraspIt's own kinematics at GraspIt DOF d: joint = ratio * d + offset.
    # Used by the converter and tests to relate GraspIt link frames to URDF link frames.
    graspit_joint_map: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def joints(self) -> dict[str, float]:
        return {self.drive: 1.0, **self.coupled}


@dataclass(frozen=True)
class HandConfig:
    """Parsed ``[hand]`` section. GraspIt-space eigengrasp data is kept as in GraspIt (converted by :class:`Hand`)."""

    path: Path
    name: str
    links: tuple[str, ...]
    dofs: tuple[DofSpec, ...]
    eigengrasps_graspit: F64  # (n_eigen, n_dof), GraspIt DOF space, not normalised
    eg_origin_graspit: F64  # (n_dof,)
    amplitude_range_graspit: tuple[float, float]
    approach_point: F64  # m, palm frame
    approach_direction: F64  # unit, palm frame
    mu: float
    contacts_file: Path
    radius: float

    @classmethod
    def from_robot_config(cls, cfg: "RobotConfig") -> "HandConfig":
        path = cfg.path
        h = cfg.raw.get("hand")
        if not isinstance(h, dict):
            raise HandConfigError(path, "<section>", "robot.toml has no [hand] table")

        def req(key: str) -> Any:
            if key not in h:
                raise HandConfigError(path, key, "required field is missing")
            return h[key]

        links = req("links")
        if not isinstance(links, list) or not links or not all(isinstance(s, str) for s in links):
            raise HandConfigError(path, "links", "expected a non-empty list of URDF link names")
        dofs_raw = req("dofs")
        if not isinstance(dofs_raw, list) or not dofs_raw:
            raise HandConfigError(path, "dofs", "expected an array of tables [[hand.dofs]]")
        dofs = []
        for i, d in enumerate(dofs_raw):
            try:
                lim = d.get("limits")
                dofs.append(
                    DofSpec(
                        name=str(d["name"]),
                        drive=str(d["drive"]),
                        coupled={str(k): float(v) for k, v in d.get("coupled", {}).items()},
                        graspit_scale=float(d.get("graspit_scale", 1.0)),
                        graspit_offset=float(d.get("graspit_offset", 0.0)),
                        close_velocity=float(d.get("close_velocity", 1.0)),
                        breakaway=bool(d.get("breakaway", False)),
                        limits=(float(lim[0]), float(lim[1])) if lim is not None else None,
                        graspit_joint_map={str(k): (float(v[0]), float(v[1]))
                                           for k, v in d.get("graspit_joint_map", {}).items()},
                    )
                )
            except (KeyError, TypeError, ValueError, IndexError) as e:
                raise HandConfigError(path, f"dofs[{i}]", f"bad DOF entry ({e!r})") from None
            if dofs[-1].graspit_scale == 0:
                raise HandConfigError(path, f"dofs[{i}].graspit_scale", "must be non-zero")
        n = len(dofs)
        E = np.asarray(req("eigengrasps"), dtype=np.float64)
        if E.ndim != 2 or E.shape[1] != n or not np.all(np.isfinite(E)) or np.any(np.linalg.norm(E, axis=1) == 0):
            raise HandConfigError(path, "eigengrasps", f"expected non-zero rows of {n} numbers (GraspIt DOF space)")
        origin = np.asarray(req("eg_origin"), dtype=np.float64)
        if origin.shape != (n,) or not np.all(np.isfinite(origin)):
            raise HandConfigError(path, "eg_origin", f"expected {n} numbers (GraspIt DOF space)")
        amp = h.get("amplitude_range", [-4.0, 4.0])
        if len(amp) != 2 or not amp[0] < amp[1]:
            raise HandConfigError(path, "amplitude_range", "expected [min, max] with min < max")
        ap = np.asarray(req("approach_point"), dtype=np.float64)
        ad = np.asarray(req("approach_direction"), dtype=np.float64)
        if ap.shape != (3,) or ad.shape != (3,) or not np.linalg.norm(ad) > 0:
            raise HandConfigError(path, "approach_direction", "expected 3-vectors, direction non-zero")
        mu = float(h.get("mu", 0.5))
        contacts = cfg.root / str(req("contacts"))
        if not contacts.is_file():
            raise HandConfigError(path, "contacts", f"file not found: {contacts}")
        return cls(
            path=path, name=str(h.get("name", cfg.name)), links=tuple(links), dofs=tuple(dofs),
            eigengrasps_graspit=E, eg_origin_graspit=origin, amplitude_range_graspit=(float(amp[0]), float(amp[1])),
            approach_point=ap, approach_direction=ad / np.linalg.norm(ad), mu=mu, contacts_file=contacts,
            radius=float(h.get("radius", 0.1)),
        )


@dataclass(frozen=True)
class HandContact:
    """A GraspIt virtual contact on a URDF link: position (m) and outward unit normal in the link frame."""

    link: str
    position: F64
    normal: F64
    mu: float
    edges: F64  # (E, 6) GraspIt friction edges (e0, e1, 0, 0, 0, e5)


def load_hand_contacts(path: Path) -> tuple[list[HandContact], dict[str, Any]]:
    """Read a converted ``hand_contacts.toml``; returns the contacts and the file's metadata table."""
    raw = tomllib.loads(Path(path).read_text())
    out = []
    for i, c in enumerate(raw.get("contact", [])):
        p = np.asarray(c["position"], dtype=np.float64)
        n = np.asarray(c["normal"], dtype=np.float64)
        e = np.asarray(c["edges"], dtype=np.float64).reshape(-1, 6)
        if p.shape != (3,) or n.shape != (3,) or abs(np.linalg.norm(n) - 1) > 1e-6:
            raise HandConfigError(path, f"contact[{i}]", "position/normal must be 3-vectors, normal of unit length")
        out.append(HandContact(link=str(c["link"]), position=p, normal=n, mu=float(c["mu"]), edges=e))
    if not out:
        raise HandConfigError(path, "contact", "no contacts in file")
    return out, {k: v for k, v in raw.items() if k != "contact"}


def approach_frame(point: ArrayLike, direction: ArrayLike) -> F64:
    """GraspIt's approach transform (robot.cpp): z = direction, x = x^ (or y^ if |z.x^| > 0.9), origin = point."""
    z = np.asarray(direction, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.array([0.0, 1.0, 0.0]) if abs(z[0]) > 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, point
    return T


# ----------------------------------------------------------------------------------------------------------
# Numba kernels: forward kinematics of the hand tree in the palm frame
# ----------------------------------------------------------------------------------------------------------
@nb.njit(cache=True, fastmath=False)
def _joint_values(dofs: F64, coupling: F64) -> F64:
    """(N, n_dof) -> (N, J) joint values: q = dofs @ coupling.T."""
    N, J = dofs.shape[0], coupling.shape[0]
    q = np.zeros((N, J))
    for n in range(N):
        for j in range(J):
            s = 0.0
            for k in range(coupling.shape[1]):
                s += coupling[j, k] * dofs[n, k]
            q[n, j] = s
    return q


@nb.njit(cache=True)
def _fk_joint(q: F64, parent: NDArray[np.int64], T_pj: F64, axis: F64, prismatic: NDArray[np.bool_], out: F64) -> None:
    """T_palm_joint for one configuration q (J,) into out (J, 4, 4); joints are in topological order."""
    J = q.shape[0]
    M = np.empty((4, 4))
    for j in range(J):
        # motion of joint j in its own (placement) frame
        for a in range(4):
            for b in range(4):
                M[a, b] = 1.0 if a == b else 0.0
        ax, ay, az = axis[j, 0], axis[j, 1], axis[j, 2]
        if prismatic[j]:
            M[0, 3], M[1, 3], M[2, 3] = ax * q[j], ay * q[j], az * q[j]
        else:
            c, s = math.cos(q[j]), math.sin(q[j])
            C = 1.0 - c
            M[0, 0], M[0, 1], M[0, 2] = c + ax * ax * C, ax * ay * C - az * s, ax * az * C + ay * s
            M[1, 0], M[1, 1], M[1, 2] = ay * ax * C + az * s, c + ay * ay * C, ay * az * C - ax * s
            M[2, 0], M[2, 1], M[2, 2] = az * ax * C - ay * s, az * ay * C + ax * s, c + az * az * C
        p = parent[j]
        if p < 0:
            A = T_pj[j]
        else:
            A = out[p] @ T_pj[j]
        out[j] = A @ M


@nb.njit(cache=True)
def _frames(dofs: F64, coupling: F64, parent: NDArray[np.int64], T_pj: F64, axis: F64,
            prismatic: NDArray[np.bool_], frame_joint: NDArray[np.int64], T_jf: F64) -> F64:
    """(N, n_dof) DOFs -> (N, F, 4, 4) T_palm_frame for frames fixed to joints (frame_joint -1 = palm)."""
    N, J, F = dofs.shape[0], parent.shape[0], frame_joint.shape[0]
    q = _joint_values(dofs, coupling)
    out = np.empty((N, F, 4, 4))
    Tj = np.empty((J, 4, 4))
    for n in range(N):
        _fk_joint(q[n], parent, T_pj, axis, prismatic, Tj)
        for f in range(F):
            j = frame_joint[f]
            out[n, f] = T_jf[f] if j < 0 else Tj[j] @ T_jf[f]
    return out


@nb.njit(cache=True)
def hand_contacts_kernel(dofs: F64, coupling: F64, parent: NDArray[np.int64], T_pj: F64, axis: F64,
                         prismatic: NDArray[np.bool_], contact_joint: NDArray[np.int64], p_joint: F64,
                         n_joint: F64) -> tuple[F64, F64]:
    """Virtual contacts in the palm frame: (N, n_dof) -> positions (N, K, 3), normals (N, K, 3).

    ``p_joint``/``n_joint`` are the contacts in their parent joint's frame (palm frame if contact_joint < 0).
    """
    N, J, K = dofs.shape[0], parent.shape[0], contact_joint.shape[0]
    q = _joint_values(dofs, coupling)
    P = np.empty((N, K, 3))
    Nn = np.empty((N, K, 3))
    Tj = np.empty((J, 4, 4))
    for n in range(N):
        _fk_joint(q[n], parent, T_pj, axis, prismatic, Tj)
        for k in range(K):
            j = contact_joint[k]
            for a in range(3):
                if j < 0:
                    P[n, k, a] = p_joint[k, a]
                    Nn[n, k, a] = n_joint[k, a]
                else:
                    P[n, k, a] = (Tj[j, a, 0] * p_joint[k, 0] + Tj[j, a, 1] * p_joint[k, 1]
                                  + Tj[j, a, 2] * p_joint[k, 2] + Tj[j, a, 3])
                    Nn[n, k, a] = Tj[j, a, 0] * n_joint[k, 0] + Tj[j, a, 1] * n_joint[k, 1] + Tj[j, a, 2] * n_joint[k, 2]
    return P, Nn


# ----------------------------------------------------------------------------------------------------------
# Kinematic tree extracted from Pinocchio
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HandKinematics:
    """The hand's joint tree relative to the palm (numba-friendly arrays), extracted from the Pinocchio model.

    Joint j moves its child frame by Rot(axis_j, q_j) or Trans(axis_j q_j) after the fixed placement
    ``T_parent_joint[j]`` (in the parent joint's frame, or the palm frame when ``parent[j] == -1``).
    """

    joint_names: tuple[str, ...]
    parent: NDArray[np.int64]
    T_parent_joint: F64
    axis: F64
    prismatic: NDArray[np.bool_]
    lower: F64
    upper: F64
    link_names: tuple[str, ...]  # every URDF body attached to the hand tree (incl. fixed children)
    link_joint: NDArray[np.int64]
    T_joint_link: F64

    def link_index(self, name: str) -> int:
        return self.link_names.index(name)


def _se3(M: Any) -> F64:
    return np.asarray(M.homogeneous, dtype=np.float64).copy()


def build_hand_kinematics(cfg: "RobotConfig", hand_joints: Sequence[str], hand_links: Sequence[str]):
    """Pinocchio model of the whole URDF with every non-hand joint locked at 0; tree re-expressed in the palm frame.

    Returns (HandKinematics, pinocchio reduced model, geometry model (collision), T_world_palm).
    """
    import pinocchio as pin

    full = pin.buildModelFromUrdf(str(cfg.urdf))
    names = list(full.names)
    for j in hand_joints:
        if j not in names:
            raise HandConfigError(cfg.path, "dofs", f"unknown URDF joint {j!r}")
    geom_full = pin.buildGeomFromUrdf(full, str(cfg.urdf), pin.COLLISION, package_dirs=[str(cfg.root)])
    lock = [i for i in range(1, full.njoints) if full.names[i] not in hand_joints]
    model, (geom,) = pin.buildReducedModel(full, [geom_full], lock, pin.neutral(full))
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    pin.updateFramePlacements(model, data)
    if not model.existFrame(cfg.palm_frame):
        raise HandConfigError(cfg.path, "palm_frame", f"unknown frame {cfg.palm_frame!r}")
    pid = model.getFrameId(cfg.palm_frame)
    if model.frames[pid].parentJoint != 0:
        raise HandConfigError(cfg.path, "palm_frame", "the palm must not move with a hand joint")
    T_world_palm = _se3(data.oMf[pid])
    T_palm_world = np.linalg.inv(T_world_palm)

    # joints in Pinocchio's (topological) order, mapped to 0..J-1
    jids = [model.getJointId(j) for j in hand_joints]
    order = sorted(jids)
    index = {jid: i for i, jid in enumerate(order)}
    J = len(order)
    parent = np.full(J, -1, dtype=np.int64)
    T_pj = np.empty((J, 4, 4))
    axis = np.zeros((J, 3))
    prismatic = np.zeros(J, dtype=np.bool_)
    lo, hi = np.empty(J), np.empty(J)
    for i, jid in enumerate(order):
        par = model.parents[jid]
        Mp = _se3(model.jointPlacements[jid])
        if par == 0:
            parent[i], T_pj[i] = -1, T_palm_world @ Mp
        else:
            parent[i], T_pj[i] = index[par], Mp
        jm = model.joints[jid]
        axis[i], prismatic[i] = _joint_axis(model, data, jid)
        lo[i], hi[i] = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]

    # every body frame on the hand tree (and on the palm's rigid body)
    lnames, ljoint, Tjl = [], [], []
    for f in model.frames:
        if f.type != pin.FrameType.BODY or f.name not in hand_links:
            continue
        lnames.append(f.name)
        if f.parentJoint == 0:
            ljoint.append(-1)
            Tjl.append(T_palm_world @ _se3(data.oMf[model.getFrameId(f.name)]))
        else:
            ljoint.append(index[f.parentJoint])
            Tjl.append(_se3(f.placement))
    missing = set(hand_links) - set(lnames)
    if missing:
        raise HandConfigError(cfg.path, "links", f"unknown URDF links {sorted(missing)}")
    kin = HandKinematics(
        joint_names=tuple(model.names[j] for j in order), parent=parent, T_parent_joint=T_pj, axis=axis,
        prismatic=prismatic, lower=lo, upper=hi, link_names=tuple(lnames),
        link_joint=np.asarray(ljoint, dtype=np.int64), T_joint_link=np.asarray(Tjl),
    )
    return kin, model, geom, T_world_palm


def _joint_axis(model: Any, data: Any, jid: int) -> tuple[F64, bool]:
    """Unit axis and prismatic flag of a 1-DOF joint, from its motion subspace S = (linear; angular)."""
    S = np.asarray(data.joints[jid].S, dtype=np.float64).reshape(6, -1)
    if S.shape[1] != 1:
        raise HandConfigError("<urdf>", "dofs", f"joint {model.names[jid]!r} is not a 1-DOF joint")
    lin, ang = S[:3, 0], S[3:, 0]
    if np.linalg.norm(ang) > 1e-9:
        return ang / np.linalg.norm(ang), False
    return lin / np.linalg.norm(lin), True


# ----------------------------------------------------------------------------------------------------------
# Hand
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AutograspResult:
    """Outcome of :meth:`Hand.autograsp`.

    ``contact_points_world`` (M, 3) are points on the object surface (m, world frame) where a hand link touches
    it; ``contact_normals_world`` (M, 3) are the object's **outward** unit surface normals there (the finger
    pushes along -normal, into the object). ``contact_links`` names the hand link of each contact.
    ``in_collision`` is True if the start posture was already in collision (nothing was moved then).
    ``joint_values`` (J,) are the closed URDF hand joint values (order ``Hand.joint_names``): with breakaway DOFs
    the coupled joints can stop at different values, which ``dofs`` alone does not show.
    """

    dofs: F64
    contact_points_world: F64
    contact_normals_world: F64
    in_collision: bool
    contact_links: tuple[str, ...] = ()
    steps: int = 0
    joint_values: F64 | None = None


def _as_robot_config(robot: "str | Path | RobotConfig | Robot") -> "RobotConfig":
    from reachgrasp.kinematics.robot import Robot, RobotConfig

    if isinstance(robot, Robot):
        return robot.config
    if isinstance(robot, RobotConfig):
        return robot
    return RobotConfig.load(robot)


class Hand:
    """A robot hand for grasp planning (immutable after construction; build with :meth:`load`).

    Attributes (frames explicit, metres / radians):

    * ``name``, ``n_dof``, ``n_eigen``; ``dof_names``; ``joint_names`` (URDF hand joints, incl. coupled ones)
    * ``dof_lower``, ``dof_upper`` (n_dof,): limits of the driving joints (URDF units)
    * ``eigengrasps`` (n_eigen, n_dof) unit rows, ``eg_origin`` (n_dof,), ``amp_lower``, ``amp_upper`` (n_eigen,)
    * ``T_palm_approach`` (4, 4): GraspIt's approach frame (z = approach direction) in the palm frame
    * ``n_contacts``, ``contact_links`` (K,), ``contact_mu`` (K,), ``contact_edges`` list of (E_k, 6)
    * ``link_names`` (L,): collision links; ``coupling`` (J, n_dof): joint values = dofs @ coupling.T
    """

    def __init__(self, robot_config: "RobotConfig", *, with_contacts: bool = True) -> None:
        import coal

        self.robot_config = robot_config
        self.config = hc = HandConfig.from_robot_config(robot_config) if with_contacts else _config_no_contacts(robot_config)
        self.name = hc.name
        self.dof_names = tuple(d.name for d in hc.dofs)
        self.n_dof = len(hc.dofs)
        joints: list[str] = []
        for d in hc.dofs:
            for j in d.joints:
                if j in joints:
                    raise HandConfigError(hc.path, "dofs", f"joint {j!r} is driven by two DOFs")
                joints.append(j)
        kin, model, geom, _ = build_hand_kinematics(robot_config, joints, hc.links)
        self.kin = kin
        self.joint_names = kin.joint_names
        self.link_names = kin.link_names
        J = len(kin.joint_names)
        C = np.zeros((J, self.n_dof))
        for k, d in enumerate(hc.dofs):
            for j, r in d.joints.items():
                C[kin.joint_names.index(j), k] = r
        self.coupling = C
        self.drive_index = np.array([kin.joint_names.index(d.drive) for d in hc.dofs])

        # DOF limits: the driving joint's URDF limits intersected with each coupled joint's limit / ratio.
        lo, hi = np.empty(self.n_dof), np.empty(self.n_dof)
        for k, d in enumerate(hc.dofs):
            if d.limits is not None:
                lo[k], hi[k] = d.limits
                continue
            lo[k], hi[k] = -np.inf, np.inf
            for j, r in d.joints.items():
                i = kin.joint_names.index(j)
                a, b = sorted((kin.lower[i] / r, kin.upper[i] / r))
                lo[k], hi[k] = max(lo[k], a), min(hi[k], b)
            if not lo[k] < hi[k]:
                raise HandConfigError(hc.path, f"dofs[{k}]", "empty DOF range (coupled joint limits)")
        self.dof_lower, self.dof_upper = lo, hi

        # Eigengrasps: GraspIt's (normalised) rows mapped to URDF DOF units; amplitudes scaled to match.
        scale = np.array([d.graspit_scale for d in hc.dofs])
        offset = np.array([d.graspit_offset for d in hc.dofs])
        self.graspit_scale, self.graspit_offset = scale, offset
        Eg = hc.eigengrasps_graspit / np.linalg.norm(hc.eigengrasps_graspit, axis=1, keepdims=True)
        Eu = Eg * scale
        rho = np.linalg.norm(Eu, axis=1)
        self.eigengrasps = Eu / rho[:, None]
        self.n_eigen = len(self.eigengrasps)
        self.eg_origin = np.clip(scale * hc.eg_origin_graspit + offset, lo, hi)  # GraspIt checkOrigin clamps too
        a0, a1 = hc.amplitude_range_graspit
        self.amp_lower, self.amp_upper = a0 * rho, a1 * rho
        self._proj = np.linalg.solve(self.eigengrasps @ self.eigengrasps.T, self.eigengrasps)  # (E E^T)^-1 E
        self.T_palm_approach = approach_frame(hc.approach_point, hc.approach_direction)
        self.close_velocity = np.array([d.close_velocity for d in hc.dofs])
        self.breakaway = np.array([d.breakaway for d in hc.dofs])

        # Collision geometry: URDF collision meshes of the hand links, as convex hulls (BVH kept for link_meshes).
        T_palm_world = np.linalg.inv(_palm_in_reduced_world(model, robot_config.palm_frame))
        self._bvh: list[Any] = []
        geoms, g_link, T_lg = [], [], []
        for o in geom.geometryObjects:
            f = model.frames[o.parentFrame]
            if f.name not in kin.link_names:
                continue
            li = kin.link_index(f.name)
            if f.parentJoint == 0:
                T = np.linalg.inv(kin.T_joint_link[li]) @ T_palm_world @ _se3(o.placement)
            else:
                T = np.linalg.inv(_se3(f.placement)) @ _se3(o.placement)
            g = o.geometry
            self._bvh.append((f.name, g, T))
            if isinstance(g, coal.BVHModelBase):
                g.buildConvexHull(True, "Qt")
                g = g.convex
            g.computeLocalAABB()
            geoms.append(g)
            g_link.append(li)
            T_lg.append(T)
        self.geometries = tuple(geoms)
        self.geom_link = np.asarray(g_link, dtype=np.int64)
        self.T_link_geom = np.asarray(T_lg)
        # geometry frames as frames of the joint tree, for one-shot FK
        self._geom_joint = kin.link_joint[self.geom_link].copy()
        self._T_joint_geom = np.einsum("gij,gjk->gik", kin.T_joint_link[self.geom_link], self.T_link_geom)
        aabb = np.array([[g.aabb_local.min_, g.aabb_local.max_] for g in geoms])
        self.geom_aabb_local = aabb  # (G, 2, 3) in the geometry frame

        # Virtual contacts (in their joint frame for the kernel)
        if with_contacts:
            cs, meta = load_hand_contacts(hc.contacts_file)
            self.contacts_meta = meta
            for c in cs:
                if c.link not in kin.link_names:
                    raise HandConfigError(hc.contacts_file, "contact.link", f"{c.link!r} is not a hand link {kin.link_names}")
        else:
            cs, self.contacts_meta = [], {}
        self.contact_links = tuple(c.link for c in cs)
        self.n_contacts = len(cs)
        self.contact_mu = np.array([c.mu for c in cs])
        self.contact_edges = [c.edges for c in cs]
        self.contact_positions_link = np.array([c.position for c in cs]).reshape(-1, 3)
        self.contact_normals_link = np.array([c.normal for c in cs]).reshape(-1, 3)
        li = np.array([kin.link_index(c.link) for c in cs], dtype=np.int64)
        self._contact_joint = kin.link_joint[li].copy() if len(cs) else np.zeros(0, dtype=np.int64)
        Tjl = kin.T_joint_link[li] if len(cs) else np.zeros((0, 4, 4))
        self._contact_p = np.einsum("kij,kj->ki", Tjl[:, :3, :3], self.contact_positions_link) + Tjl[:, :3, 3]
        self._contact_n = np.einsum("kij,kj->ki", Tjl[:, :3, :3], self.contact_normals_link)

    # -- construction -----------------------------------------------------------------------------------
    @classmethod
    def load(cls, robot: "str | Path | RobotConfig | Robot", *, with_contacts: bool = True) -> "Hand":
        """Hand of a robot (name, directory, RobotConfig or Robot). ``with_contacts=False`` skips the contacts file."""
        return cls(_as_robot_config(robot), with_contacts=with_contacts)

    # -- DOF spaces ---------------------------------------------------------------------------------------
    def clamp(self, dofs: ArrayLike) -> F64:
        return np.clip(np.asarray(dofs, dtype=np.float64), self.dof_lower, self.dof_upper)

    def dofs_from_amplitudes(self, a: ArrayLike) -> F64:
        """(N, n_eigen) amplitudes -> (N, n_dof) DOFs: origin + a @ E, clamped to the DOF limits (GraspIt)."""
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        return np.clip(self.eg_origin + a @ self.eigengrasps, self.dof_lower, self.dof_upper)

    def amplitudes_from_dofs(self, dofs: ArrayLike) -> F64:
        """(N, n_dof) -> (N, n_eigen): (E E^T)^-1 E (dofs - origin), GraspIt's projection."""
        d = np.atleast_2d(np.asarray(dofs, dtype=np.float64))
        return (d - self.eg_origin) @ self._proj.T

    def dofs_from_graspit(self, d: ArrayLike) -> F64:
        """GraspIt DOF values (rad / GraspIt units) -> URDF DOFs (not clamped)."""
        return np.asarray(d, dtype=np.float64) * self.graspit_scale + self.graspit_offset

    def dofs_to_graspit(self, dofs: ArrayLike) -> F64:
        return (np.asarray(dofs, dtype=np.float64) - self.graspit_offset) / self.graspit_scale

    def joint_values(self, dofs: ArrayLike) -> F64:
        """(N, n_dof) -> (N, J) URDF hand joint values (driving and coupled/mimic joints), order ``joint_names``."""
        return np.atleast_2d(np.asarray(dofs, dtype=np.float64)) @ self.coupling.T

    # -- kinematics ---------------------------------------------------------------------------------------
    def _kin_args(self) -> tuple:
        k = self.kin
        return k.parent, k.T_parent_joint, k.axis, k.prismatic

    def contacts(self, dofs: ArrayLike) -> tuple[F64, F64]:
        """Virtual contacts in the PALM frame: (N, n_dof) -> positions (N, K, 3) m, outward normals (N, K, 3)."""
        d = np.ascontiguousarray(np.atleast_2d(np.asarray(dofs, dtype=np.float64)))
        return hand_contacts_kernel(d, self.coupling, *self._kin_args(), self._contact_joint, self._contact_p, self._contact_n)

    @cached_property
    def contacts_kernel_args(self) -> tuple:
        """Arguments after ``dofs`` for :func:`hand_contacts_kernel` (to call it from other ``@njit`` code)."""
        return (self.coupling, *self._kin_args(), self._contact_joint, self._contact_p, self._contact_n)

    def link_transforms(self, dofs: ArrayLike) -> F64:
        """(N, n_dof) -> (N, L, 4, 4) T_palm_link for ``link_names``."""
        d = np.ascontiguousarray(np.atleast_2d(np.asarray(dofs, dtype=np.float64)))
        k = self.kin
        return _frames(d, self.coupling, *self._kin_args(), k.link_joint, k.T_joint_link)

    def link_transforms_from_joints(self, q: ArrayLike) -> F64:
        """(N, J) URDF joint values (order ``joint_names``, uncoupled) -> (N, L, 4, 4) T_palm_link."""
        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=np.float64)))
        k = self.kin
        return _frames(q, np.eye(len(k.joint_names)), *self._kin_args(), k.link_joint, k.T_joint_link)

    def geometry_transforms(self, dofs: ArrayLike) -> F64:
        """(N, n_dof) -> (N, G, 4, 4) T_palm_geom for ``geometries``."""
        d = np.ascontiguousarray(np.atleast_2d(np.asarray(dofs, dtype=np.float64)))
        return _frames(d, self.coupling, *self._kin_args(), self._geom_joint, self._T_joint_geom)

    def _geometry_transforms_q(self, q: F64) -> F64:
        return _frames(np.ascontiguousarray(q[None]), np.eye(len(q)), *self._kin_args(), self._geom_joint,
                       self._T_joint_geom)[0]

    # -- collision ----------------------------------------------------------------------------------------
    def collision_objects(self, dofs: ArrayLike) -> list[tuple[Any, F64]]:
        """[(coal convex geometry, T_palm_geom 4x4)] of the hand at one DOF vector."""
        T = self.geometry_transforms(np.asarray(dofs, dtype=np.float64).reshape(1, -1))[0]
        return [(g, T[i]) for i, g in enumerate(self.geometries)]

    def in_collision(self, T_world_palm: ArrayLike, dofs: ArrayLike, world: "CollisionWorld") -> bool:
        """True if any hand link intersects any body of ``world`` (hand self-collision is not checked)."""
        T = np.asarray(T_world_palm, dtype=np.float64) @ self.geometry_transforms(np.asarray(dofs, dtype=np.float64).reshape(1, -1))[0]
        return world.collides_arrays(self.geometries, T, self.geom_aabb_local)

    def in_collision_joints(self, T_world_palm: ArrayLike, joint_values: ArrayLike, world: "CollisionWorld") -> bool:
        """As :meth:`in_collision`, from URDF hand joint values (order ``joint_names``), e.g. a closed grasp's."""
        q = np.asarray(joint_values, dtype=np.float64).reshape(-1)
        T = np.asarray(T_world_palm, dtype=np.float64) @ self._geometry_transforms_q(q)
        return world.collides_arrays(self.geometries, T, self.geom_aabb_local)

    @cached_property
    def _joint_reach(self) -> F64:
        return _joint_reach(self)

    @cached_property
    def _link_samples(self) -> dict[str, F64]:
        """Surface samples (~2 mm apart, plus vertices) of each link's collision mesh, link frame."""
        import trimesh

        out = {}
        for name, m in self.link_meshes().items():
            n = int(min(20000, max(200, m.area / 2e-3**2)))
            S, _ = trimesh.sample.sample_surface(m, n, seed=0)
            out[name] = np.concatenate([np.asarray(S), m.vertices])
        return out

    def link_meshes(self) -> dict[str, Any]:
        """URDF collision meshes (trimesh, URDF scale applied) in their LINK frames, one per link (concatenated)."""
        import trimesh

        parts: dict[str, list] = {}
        for name, g, T in self._bvh:
            V = np.array(g.vertices())
            F = np.array([[g.tri_indices(i)[0], g.tri_indices(i)[1], g.tri_indices(i)[2]] for i in range(g.num_tris)])
            parts.setdefault(name, []).append(trimesh.Trimesh(V @ T[:3, :3].T + T[:3, 3], F, process=False))
        return {n: (p[0] if len(p) == 1 else trimesh.util.concatenate(p)) for n, p in parts.items()}

    # -- closing ------------------------------------------------------------------------------------------
    def autograsp(self, T_world_palm: ArrayLike, dofs: ArrayLike, world: "CollisionWorld",
                  obj: "GraspObject | None" = None, **kw: Any) -> AutograspResult:
        """Close the hand as GraspIt's static autoGrasp does; see :func:`reachgrasp.grasping.hand.autograsp`."""
        return autograsp(self, T_world_palm, dofs, world, obj, **kw)


def _palm_in_reduced_world(model: Any, palm: str) -> F64:
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    return _se3(pin.updateFramePlacement(model, data, model.getFrameId(palm)))


def _config_no_contacts(cfg: "RobotConfig") -> HandConfig:
    """HandConfig for the converter, before the contacts file exists."""
    raw = dict(cfg.raw)
    h = dict(raw.get("hand", {}))
    h["contacts"] = str(cfg.path.name)  # any existing file: ignored
    raw["hand"] = h
    from reachgrasp.kinematics.robot import RobotConfig

    c2 = RobotConfig.from_dict(raw, cfg.path)
    hc = HandConfig.from_robot_config(c2)
    return HandConfig(**{**hc.__dict__, "contacts_file": cfg.root / str(cfg.raw.get("hand", {}).get("contacts", ""))})


def autograsp(hand: Hand, T_world_palm: ArrayLike, dofs: ArrayLike, world: "CollisionWorld",
              obj: "GraspObject | None" = None, *, max_steps: int = 500, resolution: float = 1e-4,
              contact_tol: float = 1e-3, object_name: str | None = None) -> AutograspResult:
    """Close the fingers until contact, as GraspIt's static ``Hand::autoGrasp`` (graspit_spec.md section 8).

    Every DOF with a non-zero ``close_velocity`` moves toward its limit in steps of
    ``0.01 * close_velocity * graspit_scale`` (Barrett: 0.01 rad, spread fixed; Fetch: 0.1 mm per finger).
    When a step collides, the step is bisected until the motion left is below ``resolution`` (m, 0.1 mm);
    the joints of each touching link and the joints proximal to it stop. Rigid DOFs stop as a whole;
    breakaway DOFs (Barrett fingers) keep moving their distal joint after the proximal link is blocked.
    Contacts with any world body (object or obstacle) stop the links; the reported contacts are those with
    ``obj`` (points on its surface, world frame, outward object normals), found within ``contact_tol`` (m).
    """
    T_wp = np.asarray(T_world_palm, dtype=np.float64)
    d0 = hand.clamp(np.asarray(dofs, dtype=np.float64).reshape(-1))
    G = hand.geometries
    aabb = hand.geom_aabb_local
    kin = hand.kin
    q = hand.joint_values(d0)[0]

    def collides_q(qq: F64) -> set[int]:
        T = T_wp @ hand._geometry_transforms_q(qq)
        return world.colliding_geometries(G, T, aabb)

    if collides_q(q):
        return AutograspResult(d0, np.zeros((0, 3)), np.zeros((0, 3)), True, joint_values=q)

    J = len(kin.joint_names)
    # per joint: DOF, ratio, step; the chain (joint + its ancestors) of every link
    dof_of = np.argmax(np.abs(hand.coupling) > 0, axis=1)
    ratio = hand.coupling[np.arange(J), dof_of]
    step_dof = 0.01 * hand.close_velocity * hand.graspit_scale
    target = np.where(hand.close_velocity > 0, hand.dof_upper, hand.dof_lower)
    ancestors = []
    for li in range(len(hand.link_names)):
        a, j = [], int(kin.link_joint[li])
        while j >= 0:
            a.append(j)
            j = int(kin.parent[j])
        ancestors.append(a)
    reach = hand._joint_reach
    dof_val = d0.copy()
    joint_stopped = np.zeros(J, dtype=bool)
    dof_done = hand.close_velocity == 0
    steps = 0
    while steps < max_steps and not np.all(dof_done):
        steps += 1
        new_dof = dof_val.copy()
        for k in np.flatnonzero(~dof_done):
            new_dof[k] = np.clip(dof_val[k] + step_dof[k], min(dof_val[k], target[k]), max(dof_val[k], target[k]))
        q_new = q.copy()
        moving = ~joint_stopped & ~dof_done[dof_of]
        q_new[moving] = ratio[moving] * new_dof[dof_of[moving]]
        hit = collides_q(q_new)
        if hit:
            lo_t, hi_t = 0.0, 1.0
            motion = float(np.sum(np.abs(q_new - q) * reach))
            while (hi_t - lo_t) * motion > resolution:
                mid = 0.5 * (lo_t + hi_t)
                h = collides_q(q + mid * (q_new - q))
                if h:
                    hi_t, hit = mid, h
                else:
                    lo_t = mid
            q_new = q + lo_t * (q_new - q)
            new_dof = dof_val + lo_t * (new_dof - dof_val)
            for gi in hit:  # stop the touching links' joints and their proximal joints
                for j in ancestors[int(hand.geom_link[gi])]:
                    if hand.breakaway[dof_of[j]]:
                        joint_stopped[j] = True
                    else:
                        dof_done[dof_of[j]] = True
            for k in range(hand.n_dof):  # a breakaway DOF is done when all its joints stopped
                js = np.flatnonzero(dof_of == k)
                if hand.breakaway[k] and np.all(joint_stopped[js]):
                    dof_done[k] = True
        q = q_new
        dof_val = new_dof
        for k in np.flatnonzero(~dof_done):
            if dof_val[k] == target[k]:
                dof_done[k] = True
    # DOFs as the driving joints' values (the proximal joint may have stopped before the DOF value)
    dofs_out = q[hand.drive_index] / ratio[hand.drive_index]
    pts, nrm, links = np.zeros((0, 3)), np.zeros((0, 3)), ()
    if obj is not None:
        pts, nrm, links = _object_contacts(hand, T_wp, q, obj, contact_tol)
    return AutograspResult(dofs_out, pts, nrm, False, links, steps, joint_values=q.copy())


def _joint_reach(hand: Hand) -> F64:
    """Per joint, a bound (m per rad, or 1 for prismatic) of how far any point of the links it moves travels:
    the largest distance from the joint origin to the AABB corners of its descendant geometries, at q = 0."""
    k = hand.kin
    J = len(k.joint_names)
    T = hand._geometry_transforms_q(np.zeros(J))
    reach = np.ones(J)
    for j in range(J):
        if k.prismatic[j]:
            continue
        o = _joint_frame_q0(hand, j)[:3, 3]
        r = 1e-3
        for gi in range(len(hand.geometries)):
            jj = int(hand._geom_joint[gi])
            chain = []
            while jj >= 0:
                chain.append(jj)
                jj = int(k.parent[jj])
            if j not in chain:
                continue
            a = hand.geom_aabb_local[gi]
            c = np.array([[a[x][0], a[y][1], a[z][2]] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
            pw = c @ T[gi][:3, :3].T + T[gi][:3, 3]
            r = max(r, float(np.max(np.linalg.norm(pw - o, axis=1))))
        reach[j] = r
    return reach


def _joint_frame_q0(hand: Hand, j: int) -> F64:
    k = hand.kin
    T = k.T_parent_joint[j].copy()
    p = int(k.parent[j])
    while p >= 0:
        T = k.T_parent_joint[p] @ T
        p = int(k.parent[p])
    return T


def _object_contacts(hand: Hand, T_world_palm: F64, q: F64, obj: "GraspObject", tol: float):
    """Contacts between the hand link surfaces and the object (world frame).

    Each link's mesh surface is sampled (~2 mm); samples within ``tol`` of the object surface give contact
    points (the object's closest points) and the object's outward normals there. A touching link whose convex
    hull reached the object before its (concave) mesh did reports its single nearest sample if within 5 mm.
    The patch of each link is reduced to at most 8 spread-out points, like GraspIt's contact polygons.
    """
    T_wo = obj.T_base_object
    T_ow = np.linalg.inv(T_wo)
    Tl = hand.link_transforms_from_joints(q[None])[0]
    lo_o, hi_o = obj.mesh.bounds
    pts, nrm, links = [], [], []
    for name, S in hand._link_samples.items():
        li = hand.kin.link_index(name)
        T_ol = T_ow @ T_world_palm @ Tl[li]
        V = S @ T_ol[:3, :3].T + T_ol[:3, 3]  # samples in the object frame
        if np.any(V.max(0) < lo_o - tol) or np.any(V.min(0) > hi_o + tol):
            continue
        _, dist, _ = obj.closest_points(V)
        sel = np.abs(dist) < tol
        if not np.any(sel):
            k = int(np.argmin(dist))
            if dist[k] >= 5e-3:
                continue
            sel = np.zeros(len(V), dtype=bool)
            sel[k] = True
        cp, _, n = obj.closest_points_exact(V[sel])  # exact points and face normals (not the hot path)
        P, Nn = _reduce_patch(cp, n, cell=2e-3, max_points=8)
        pts.append(P)
        nrm.append(Nn)
        links += [name] * len(P)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3)), ()
    P, Nn = np.concatenate(pts), np.concatenate(nrm)
    return P @ T_wo[:3, :3].T + T_wo[:3, 3], Nn @ T_wo[:3, :3].T, tuple(links)


def _reduce_patch(P: F64, N: F64, cell: float, max_points: int) -> tuple[F64, F64]:
    """Merge contact points closer than ``cell`` and keep at most ``max_points`` spread-out ones."""
    key = np.floor(P / cell).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    P, N = P[np.sort(first)], N[np.sort(first)]
    if len(P) <= max_points:
        return P, N
    keep = [int(np.argmax(np.linalg.norm(P - P.mean(0), axis=1)))]
    d = np.linalg.norm(P - P[keep[0]], axis=1)
    while len(keep) < max_points:  # farthest-point sampling
        i = int(np.argmax(d))
        keep.append(i)
        d = np.minimum(d, np.linalg.norm(P - P[i], axis=1))
    return P[keep], N[keep]
