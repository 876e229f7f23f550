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

Split: :mod:`reachgrasp.grasping.hand_config` parses the ``[hand]`` section, :mod:`reachgrasp.grasping.autograsp`
closes the hand; their public names are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.autograsp import AutograspResult, _geometry_reach, _joint_reach, autograsp
from reachgrasp.kinematics.obb import obb_overlap as _obb_overlap
from reachgrasp.kinematics.obb import world_box
from reachgrasp.grasping.hand_config import (
    DofSpec,
    HandConfig,
    HandConfigError,
    HandContact,
    config_without_contacts,
    load_hand_contacts,
)

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.collision_world import CollisionWorld
    from reachgrasp.grasping.objects import GraspObject
    from reachgrasp.kinematics.robot import Robot, RobotConfig
    from reachgrasp.grasping.self_collision import HandSelfCollision

__all__ = ["Hand", "HandConfig", "DofSpec", "HandContact", "AutograspResult", "HandConfigError"]

F64 = NDArray[np.float64]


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
def moved_geometries_clear(q_new: F64, q: F64, T_wp: F64, parent: Any, T_pj: F64, axis: F64, prismatic: Any, geom_joint: Any,
                           T_jg: F64, chain: Any, aabb_local: F64, centers: F64, halves: F64, lo: F64, hi: F64,
                           obb_R: F64, obb_c: F64, obb_h: F64, margin: float) -> bool:  # fmt: skip
    """True when every hand geometry moved between joint values ``q`` and ``q_new`` (J,) is, at ``q_new``, certainly
    clear of every body: its world AABB (grown by ``margin``) overlaps no body's world AABB (centres/half extents
    (B, 3), bounds ``lo``/``hi``), or its oriented box (local AABB posed, grown by ``margin``) is separated from the
    body's oriented box (``obb_R`` (B, 3, 3), ``obb_c`` / ``obb_h`` (B, 3)). Each geometry lies inside its box, so
    the exact check would find no collision for them."""
    J = q.shape[0]
    G = geom_joint.shape[0]
    moved = np.zeros(J, dtype=np.bool_)
    for j in range(J):
        moved[j] = q_new[j] != q[j]
    Tj = np.empty((J, 4, 4))
    _fk_joint(q_new, parent, T_pj, axis, prismatic, Tj)
    Tg = np.empty((4, 4))
    Tw = np.empty((4, 4))
    cw = np.empty(3)
    hw = np.empty(3)
    ha = np.empty(3)
    hb = np.empty(3)
    for g in range(G):
        m = False
        for j in range(J):
            if chain[g, j] and moved[j]:
                m = True
                break
        if not m:
            continue
        j = geom_joint[g]
        if j < 0:
            Tg[:, :] = T_jg[g]
        else:
            Tg[:, :] = Tj[j] @ T_jg[g]
        Tw[:, :] = T_wp @ Tg
        world_box(aabb_local[g], Tw, cw, hw)
        for a in range(3):
            hw[a] += margin
        if not (np.isfinite(cw[0]) and np.isfinite(cw[1]) and np.isfinite(cw[2]) and np.isfinite(hw[0])
                and np.isfinite(hw[1]) and np.isfinite(hw[2])):
            return False  # let the exact check decide
        if (cw[0] + hw[0] < lo[0] or cw[0] - hw[0] > hi[0] or cw[1] + hw[1] < lo[1] or cw[1] - hw[1] > hi[1]
                or cw[2] + hw[2] < lo[2] or cw[2] - hw[2] > hi[2]):
            continue
        for b in range(centers.shape[0]):
            if (abs(cw[0] - centers[b, 0]) <= hw[0] + halves[b, 0] and abs(cw[1] - centers[b, 1]) <= hw[1] + halves[b, 1]
                    and abs(cw[2] - centers[b, 2]) <= hw[2] + halves[b, 2]):
                for a in range(3):
                    ha[a] = 0.5 * (aabb_local[g, 1, a] - aabb_local[g, 0, a]) + margin
                    hb[a] = obb_h[b, a] + margin
                if _obb_overlap(Tw[:3, :3], cw, ha, obb_R[b], obb_c[b], hb):
                    return False
    return True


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
        self.config = hc = HandConfig.from_robot_config(robot_config) if with_contacts else config_without_contacts(robot_config)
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
        # Drive limits: N (prismatic) or N m (revolute) per DOF, the config's ``effort`` else the URDF's.
        self.dof_effort = np.array([d.effort if d.effort is not None else
                                    float(model.effortLimit[model.joints[model.getJointId(d.drive)].idx_v])
                                    for d in hc.dofs])  # fmt: skip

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
        self.self_locking = np.array([d.self_locking for d in hc.dofs], dtype=bool)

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
        return _frames(np.ascontiguousarray(q[None]), self._eye_joints, *self._kin_args(), self._geom_joint,
                       self._T_joint_geom)[0]

    @cached_property
    def _eye_joints(self) -> F64:
        return np.eye(len(self.kin.joint_names))

    @cached_property
    def closed_dofs(self) -> F64:
        """(n_dof,) where each DOF closes to: its upper limit if it closes upward, else its lower one."""
        return np.where(self.close_velocity > 0, self.dof_upper, self.dof_lower)

    @cached_property
    def open_dofs(self) -> F64:
        """(n_dof,) the open hand: closing DOFs at the far end from :attr:`closed_dofs`, the others at the
        eigengrasp origin."""
        cv = self.close_velocity
        return np.where(cv > 0, self.dof_lower, np.where(cv < 0, self.dof_upper, self.eg_origin))

    @cached_property
    def joint_dof(self) -> NDArray[np.int64]:
        """(J,) the DOF that drives each hand joint (order ``joint_names``)."""
        return np.argmax(np.abs(self.coupling) > 0, axis=1)

    # -- collision ----------------------------------------------------------------------------------------
    def collision_objects(self, dofs: ArrayLike) -> list[tuple[Any, F64]]:
        """[(coal convex geometry, T_palm_geom 4x4)] of the hand at one DOF vector."""
        T = self.geometry_transforms(np.asarray(dofs, dtype=np.float64).reshape(1, -1))[0]
        return [(g, T[i]) for i, g in enumerate(self.geometries)]

    @cached_property
    def self_collision(self) -> "HandSelfCollision":
        """Self-collision test over the link pairs the robot's SRDF does not disable (none without an SRDF)."""
        from reachgrasp.grasping.self_collision import HandSelfCollision
        from reachgrasp.kinematics.package import read_srdf, read_urdf

        srdf = getattr(self.robot_config, "srdf", None)
        if srdf is None:
            return HandSelfCollision(self, None)
        links = read_urdf(self.robot_config.urdf, self.robot_config.root).links  # read_srdf checks names against them
        return HandSelfCollision(self, read_srdf(srdf, links))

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
    def _geom_reach(self) -> F64:
        return _geometry_reach(self)

    @cached_property
    def _link_samples(self) -> dict[str, F64]:
        """Surface samples (~2 mm apart, plus vertices) of each link's collision mesh, link frame."""
        return {name: S for name, (S, _) in self._link_surface.items()}

    @cached_property
    def _link_surface(self) -> dict[str, tuple[F64, F64 | None]]:
        """Per link: its surface samples (n, 3) (link frame) and, where the link's surface is smooth at a sample,
        the outward unit normal there (n, 3), NaN at creases and corners (:func:`sample_normals`); None for a mesh
        whose outward side is unknown (inconsistent winding)."""
        import trimesh

        out: dict[str, tuple[F64, F64 | None]] = {}
        for name, m in self.link_meshes().items():
            n = int(min(20000, max(200, m.area / 2e-3**2)))
            S, face = trimesh.sample.sample_surface(m, n, seed=0)
            P = np.concatenate([np.asarray(S), m.vertices])
            out[name] = (P, sample_normals(m, P, np.asarray(face)))
        return out

    @cached_property
    def _link_sample_boxes(self) -> dict[str, F64]:
        """(8, 3) corners of the axis-aligned box of each link's surface samples (link frame)."""
        out = {}
        for name, S in self._link_samples.items():
            lo, hi = S.min(0), S.max(0)
            out[name] = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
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
        """Close the hand as GraspIt's static autoGrasp does; see :func:`reachgrasp.grasping.autograsp.autograsp`."""
        return autograsp(self, T_world_palm, dofs, world, obj, **kw)


CREASE_ANGLE = math.radians(30.0)
"""Dihedral angle (rad) above which two faces of a link mesh meet at a crease (an edge of the link)."""

CREASE_BAND = 1.0e-3
"""Samples nearer than this (m) to a crease have no single surface normal."""


def sample_normals(mesh: Any, points: F64, face: NDArray[np.int64]) -> F64 | None:
    """Outward unit normals (P, 3) of a link mesh at ``points``: its surface samples (on faces ``face``, (n,))
    followed by its vertices (P = n + n_vertices); NaN rows within :data:`CREASE_BAND` of a crease
    (:data:`CREASE_ANGLE`), which every vertex on one is. None when the mesh's winding is inconsistent (its outward
    side is unknown).

    Args:
        mesh: the link's trimesh, link frame.
        points: (P, 3) samples then vertices, link frame (m).
        face: (n,) face index of each surface sample.
    """
    if not mesh.is_winding_consistent:
        return None
    sign = -1.0 if float(mesh.volume) < 0.0 else 1.0
    N = np.concatenate([np.asarray(mesh.face_normals, dtype=np.float64)[face],
                        np.asarray(mesh.vertex_normals, dtype=np.float64)]) * sign
    V = np.asarray(mesh.vertices, dtype=np.float64)
    edges = np.asarray(mesh.face_adjacency_edges, dtype=np.int64)[np.asarray(mesh.face_adjacency_angles) > CREASE_ANGLE]
    if len(edges) == 0:
        return N
    from scipy.spatial import cKDTree

    # the creases as points every CREASE_BAND / 4; a sample within CREASE_BAND of one of them is on a crease
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / (0.25 * CREASE_BAND))).astype(np.int64)
    e = np.repeat(np.arange(len(edges)), n + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in n])
    C = a[e] + t[:, None] * (b - a)[e]
    d, _ = cKDTree(C).query(points, distance_upper_bound=CREASE_BAND)
    near = np.isfinite(d)
    N[near] = np.nan
    return N


def _palm_in_reduced_world(model: Any, palm: str) -> F64:
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    return _se3(pin.updateFramePlacement(model, data, model.getFrameId(palm)))
