"""Batched forward kinematics and geometric Jacobian of a robot's planning chain (numpy, N poses at once).

The chain is read once from the Pinocchio model reduced to the planning group (``jointPlacements``
and joint axes). Each joint frame is pre-rotated so that its axis is local z; a revolute joint is
then ``Rz(q)`` and a prismatic one a translation along z, which keeps the batched products small.

All results are in the robot's base frame: ``T_base_ee`` (N, 4, 4), metres and radians. Joint
values are angles in the config's joint order (continuous joints as one angle, not (cos, sin)).
The Jacobian ``J`` (N, 6, n_dof) maps joint velocities to ``[v; w]``: linear velocity of the ee
origin and angular velocity, both expressed in the base frame (Pinocchio's LOCAL_WORLD_ALIGNED).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot

__all__ = ["Chain", "chain_of", "fk", "fk_jacobian", "fk_rotation_position", "reach_bounds"]


def _align_z(axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation A with A @ e_z = axis (unit). Exact permutations for principal axes."""
    a = axis / np.linalg.norm(axis)
    for k in range(3):
        if abs(abs(a[k]) - 1.0) < 1e-12:
            s = np.sign(a[k])
            if k == 2:
                return np.diag([1.0, s, s])  # z or -z (rotation by pi about x for -z)
            if k == 0:  # columns (y, z, x): e_z -> s*x
                return np.array([[0.0, 0.0, s], [s, 0.0, 0.0], [0.0, 1.0, 0.0]])
            return np.array([[0.0, s, 0.0], [0.0, 0.0, s], [1.0, 0.0, 0.0]])  # e_z -> s*y
    t = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    return np.column_stack([t, np.cross(a, t), a])


@dataclass(frozen=True)
class Chain:
    """A serial chain in base frame, joints pre-aligned to z.

    ``F_R[i], F_p[i]``: fixed transform from (aligned) joint i-1 to (aligned) joint i, before the
    joint's own motion (joint 0's parent is the base frame). ``tip_R, tip_p``: from the last
    aligned joint frame to the ee frame. ``order[i]``: config index of chain joint i.
    """

    F_R: NDArray[np.float64]  # (n, 3, 3)
    F_p: NDArray[np.float64]  # (n, 3)
    prismatic: NDArray[np.bool_]  # (n,)
    tip_R: NDArray[np.float64]  # (3, 3)
    tip_p: NDArray[np.float64]  # (3,)
    order: NDArray[np.int64]  # (n,)

    @property
    def n_dof(self) -> int:
        return len(self.prismatic)


def _joint_axis(model, jid: int) -> tuple[NDArray[np.float64], bool]:
    """(unit axis in the joint frame, is_prismatic) of a 1-DOF joint, from its motion subspace."""
    import pinocchio as pin

    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    S = pin.getJointJacobian(model, data, jid, pin.LOCAL)[:, model.idx_vs[jid]]
    lin, ang = S[:3], S[3:]
    if np.linalg.norm(ang) > 1e-9:
        return ang / np.linalg.norm(ang), False
    return lin / np.linalg.norm(lin), True


_CHAINS: "weakref.WeakKeyDictionary[Robot, Chain]" = weakref.WeakKeyDictionary()


def chain_of(robot: "Robot") -> Chain:
    """The planning chain of ``robot`` (built once per robot object).

    Raises ValueError if the planning joints do not form a serial chain ending at the ee frame.
    """
    if robot in _CHAINS:
        return _CHAINS[robot]
    m = robot.model
    ids = sorted(robot.joint_ids)
    for k, jid in enumerate(ids):
        if m.nvs[jid] != 1:
            raise ValueError(f"joint {m.names[jid]!r}: only 1-DOF joints are supported")
        parent = m.parents[jid]
        if parent != (ids[k - 1] if k else 0):
            raise ValueError(f"planning joints of {robot.name!r} are not a serial chain at {m.names[jid]!r}")
    f = m.frames[robot.ee_frame_id]
    if f.parentJoint != ids[-1]:
        raise ValueError(f"ee frame {m.frames[robot.ee_frame_id].name!r} is not on the last planning joint")
    n = len(ids)
    F_R, F_p, pris = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros(n, bool)
    A_prev = np.eye(3)
    T0 = robot.T_base_world
    for k, jid in enumerate(ids):
        M = m.jointPlacements[jid]
        R, p = M.rotation.copy(), M.translation.copy()
        if k == 0:  # fold the base -> world transform into the first placement
            R, p = T0[:3, :3] @ R, T0[:3, :3] @ p + T0[:3, 3]
        axis, pris[k] = _joint_axis(m, jid)
        A = _align_z(axis)
        F_R[k] = A_prev.T @ R @ A
        F_p[k] = A_prev.T @ p
        A_prev = A
    tip_R = A_prev.T @ f.placement.rotation
    tip_p = A_prev.T @ f.placement.translation
    cfg_index = {jid: i for i, jid in enumerate(robot.joint_ids)}
    order = np.array([cfg_index[j] for j in ids])
    ch = Chain(F_R, F_p, pris, tip_R, tip_p, order)
    _CHAINS[robot] = ch
    return ch


def _forward(ch: Chain, theta: NDArray[np.float64], want_jac: bool):
    """Core loop: returns (R_ee (N,3,3), p_ee (N,3), z (N,n,3), o (N,n,3)) in base frame."""
    N = theta.shape[0]
    R = np.broadcast_to(np.eye(3), (N, 3, 3))
    p = np.zeros((N, 3))
    n = ch.n_dof
    zs = np.empty((N, n, 3)) if want_jac else None
    os_ = np.empty((N, n, 3)) if want_jac else None
    for k in range(n):
        q = theta[:, ch.order[k]]
        p = p + R @ ch.F_p[k]
        R = R @ ch.F_R[k]
        if ch.prismatic[k]:
            p = p + R[:, :, 2] * q[:, None]
        else:
            c, s = np.cos(q)[:, None], np.sin(q)[:, None]
            x, y = R[:, :, 0], R[:, :, 1]
            R = np.stack([c * x + s * y, c * y - s * x, R[:, :, 2]], axis=2)
        if want_jac:
            zs[:, k] = R[:, :, 2]
            os_[:, k] = p
    p_ee = p + R @ ch.tip_p
    R_ee = R @ ch.tip_R
    return R_ee, p_ee, zs, os_


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.cross(a, b)`` of (..., 3) arrays with the same products and differences, without its axis handling
    (which costs more than the arithmetic for one IK target)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def fk_rotation_position(robot_or_chain: "Robot | Chain", theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, n_dof) joint values -> (R_base_ee (N, 3, 3), p_base_ee (N, 3)): :func:`fk_jacobian` without the Jacobian."""
    ch = robot_or_chain if isinstance(robot_or_chain, Chain) else chain_of(robot_or_chain)
    R, p, _, _ = _forward(ch, np.atleast_2d(np.asarray(theta, dtype=np.float64)), False)
    return R, p


def fk(robot_or_chain: "Robot | Chain", theta: ArrayLike) -> NDArray[np.float64]:
    """(N, n_dof) joint values -> (N, 4, 4) ``T_base_ee``."""
    ch = robot_or_chain if isinstance(robot_or_chain, Chain) else chain_of(robot_or_chain)
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    R, p, _, _ = _forward(ch, th, False)
    T = np.zeros((len(th), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def fk_jacobian(
    robot_or_chain: "Robot | Chain", theta: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(N, n_dof) joint values -> (R_base_ee (N,3,3), p_base_ee (N,3), J (N,6,n_dof)).

    ``J`` columns are in config joint order; rows ``[v; w]`` in the base frame.
    """
    ch = robot_or_chain if isinstance(robot_or_chain, Chain) else chain_of(robot_or_chain)
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    R, p, z, o = _forward(ch, th, True)
    J = np.empty((len(th), 6, ch.n_dof))
    lin = _cross(z, p[:, None, :] - o)  # (N, n, 3)
    lin[:, ch.prismatic] = z[:, ch.prismatic]
    ang = z.copy()
    ang[:, ch.prismatic] = 0.0
    J[:, :3, ch.order] = np.swapaxes(lin, 1, 2)
    J[:, 3:, ch.order] = np.swapaxes(ang, 1, 2)
    return R, p, J


def reach_bounds(robot: "Robot") -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """A safe reach test for ee targets: (a, b, wrist_in_ee, radius).

    The origin of the last joint (the "wrist point") sits at the fixed offset ``wrist_in_ee`` in
    the ee frame whatever the last joint's value (revolute: on its axis). For any joint values it
    lies within ``radius`` (m) of the segment [a, b] in the base frame; [a, b] is the path of the
    first revolute joint's origin under leading prismatic joints (a == b if there are none).
    The radius is the triangle-inequality sum of the link offsets, so the test never rejects a
    reachable pose.
    """
    ch = chain_of(robot)
    if ch.prismatic[-1]:
        raise ValueError("reach test needs a revolute last joint")
    lo = robot.lower[ch.order]
    hi = robot.upper[ch.order]
    # Leading prismatic joints sweep the first revolute origin along a segment.
    k0 = 0
    R = np.eye(3)
    a = np.zeros(3)
    b = np.zeros(3)
    while ch.prismatic[k0]:
        a = a + R @ ch.F_p[k0]
        b = b + R @ ch.F_p[k0]
        R = R @ ch.F_R[k0]
        a, b = a + R[:, 2] * lo[k0], b + R[:, 2] * hi[k0]
        k0 += 1
    a, b = a + R @ ch.F_p[k0], b + R @ ch.F_p[k0]
    radius = 0.0
    for k in range(k0 + 1, ch.n_dof):
        radius += float(np.linalg.norm(ch.F_p[k]))
        if ch.prismatic[k]:
            radius += float(max(abs(lo[k]), abs(hi[k])))
    wrist_in_ee = -ch.tip_R.T @ ch.tip_p
    return a, b, wrist_in_ee, radius
