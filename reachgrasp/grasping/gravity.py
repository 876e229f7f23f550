"""How heavy an object a closed grasp can hold against gravity, with the hand's drive limits.

Force closure says a grasp can resist *some* wrench in every direction; it says nothing about how much. A parallel
jaw pinching a hammer's handle far from its head has force closure, yet the head's weight twists the handle out of
the pads: point contacts with friction resist torque about the jaw axis only through the spread of each pad's contact
patch. :func:`holding_weight` answers the question the lift asks, as a linear program over the closed grasp's real
contacts (point contacts with friction, linearised cones):

    maximise W  s.t.  sum_c f_c = W g_hat,  sum_c (p_c - com) x f_c = 0,  f_c in its friction cone,
                      |tau_j| <= effort_j for every hand joint j,

where ``tau_j`` is the force (prismatic) or torque (revolute) the reactions ``-f_c`` of the contacts on the links
distal to joint ``j`` put on it, and ``effort_j`` is the joint's DOF drive limit (:attr:`Hand.dof_effort`). Contacts
on the palm are not limited (the arm holds the palm). ``W`` (N) is the largest weight the grasp holds statically.

A self-locking finger (a worm drive, :attr:`Hand.self_locking`: the Barrett's) behaves otherwise: a load cannot
open it, so its joints carry any opening load, and a finger that stalled on the object keeps pushing with its
drive's limit, so its load is *at least* that push (:func:`self_locking_pushes`). For those DOFs
:func:`grasp_holding_weight` replaces the bound by that squeeze: a finger whose push drives the object out of the
others' grip (a fingertip pressing along gravity, a squeeze the opposing friction cannot balance) lowers ``W``.

Frames: every input in one frame (the scene's base frame), gravity along ``-z`` unless given; metres, newtons.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.quality import contact_tangents

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.grasping.hand import Hand

__all__ = ["GRAVITY", "contact_joints", "holding_weight", "joint_loads", "grasp_holding_weight", "self_locking_pushes"]

F64 = NDArray[np.float64]

GRAVITY = 9.81
"""Standard gravity (m/s^2)."""

N_EDGES = 8
"""Edges of each linearised friction cone (GraspIt's point contact with friction)."""

W_CAP = 1e5
"""Weight (N) reported for grasps whose drive limits never bind (every load on the palm)."""


def _cone_edges(normals: F64, mu: float) -> F64:
    """(M, 3) inward unit normals -> (M, E, 3) friction cone edge forces with unit normal component."""
    t1, t2 = contact_tangents(normals)
    th = 2.0 * np.pi * np.arange(N_EDGES) / N_EDGES
    c, s = np.cos(th), np.sin(th)
    return normals[:, None, :] + mu * (c[None, :, None] * t1[:, None, :] + s[None, :, None] * t2[:, None, :])


def joint_loads(points: F64, edges: F64, on_joint: NDArray[np.bool_], axes: F64, origins: F64,
                prismatic: NDArray[np.bool_]) -> F64:  # fmt: skip
    """(J, M * E) load on each joint per unit of each edge force, from the reaction ``-f`` on the finger.

    ``points`` (M, 3), ``edges`` (M, E, 3), ``on_joint`` (J, M): contact ``c`` is on a link distal to joint ``j``;
    ``axes`` (J, 3) unit joint axes and ``origins`` (J, 3) points on them; ``prismatic`` (J,)."""
    M, E = edges.shape[:2]
    J = len(axes)
    out = np.zeros((J, M * E))
    for j in range(J):
        if not on_joint[j].any():
            continue
        if prismatic[j]:
            load = -(edges @ axes[j])  # (M, E)
        else:
            r = points - origins[j]
            load = -(np.cross(r[:, None, :], edges) @ axes[j])
        out[j] = np.where(on_joint[j][:, None], load, 0.0).ravel()
    return out


def holding_weight(points: ArrayLike, normals: ArrayLike, com: ArrayLike, mu: float, loads: ArrayLike | None = None,
                   effort: ArrayLike | None = None, gravity_dir: ArrayLike = (0.0, 0.0, -1.0),
                   pushes: ArrayLike | None = None, free: ArrayLike | None = None) -> float:  # fmt: skip
    """Largest weight (N) the contacts hold against gravity (module docstring); 0.0 if none.

    Args:
        points: (M, 3) contact points on the object (m).
        normals: (M, 3) unit normals pointing into the object (the direction the hand pushes).
        com: (3,) the object's centre of mass (m).
        mu: Coulomb friction coefficient.
        loads: (J, M * E) joint loads per unit edge force (:func:`joint_loads`); None: no drive limits.
        effort: (J,) drive limit of each joint (N or N m).
        gravity_dir: unit direction of gravity.
        pushes: (S, J) stalled self-locking drives, ``pushes @ tau <= -1`` (:func:`self_locking_pushes`); None: none.
        free: (J,) bool joints without the ``|tau| <= effort`` bound (self-locking); None: every joint bounded.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return 0.0
    edges = _cone_edges(_unit(normals), float(mu))
    return _max_weight(P, edges, com, loads, effort, gravity_dir, pushes, free)


def _unit(normals: ArrayLike) -> F64:
    N = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def _max_weight(P: F64, edges: F64, com: ArrayLike, loads: ArrayLike | None, effort: ArrayLike | None,
                gravity_dir: ArrayLike, pushes: ArrayLike | None = None, free: ArrayLike | None = None) -> float:  # fmt: skip
    """The LP of :func:`holding_weight` on contacts ``P`` (M, 3) with cone edges (M, E, 3)."""
    from scipy.optimize import linprog

    r = P - np.asarray(com, dtype=np.float64)
    M, E = edges.shape[:2]
    K = M * E
    torque = np.cross(r[:, None, :], edges)  # (M, E, 3)
    g = np.asarray(gravity_dir, dtype=np.float64)
    A_eq = np.zeros((6, K + 1))
    A_eq[:3, :K] = edges.reshape(K, 3).T
    A_eq[3:, :K] = torque.reshape(K, 3).T
    A_eq[:3, K] = g
    if loads is not None and effort is not None:
        L_all = np.asarray(loads, dtype=np.float64)
        keep = np.abs(L_all).max(axis=1) > 0
        if free is not None:
            keep &= ~np.asarray(free, dtype=bool)
        L, e = L_all[keep], np.asarray(effort, dtype=np.float64)[keep]
        A_ub = np.vstack([np.c_[L, np.zeros(len(L))], np.c_[-L, np.zeros(len(L))]])
        b_ub = np.r_[e, e]
        if pushes is not None and len(pushes):
            S = np.asarray(pushes, dtype=np.float64)
            A_ub = np.vstack([A_ub, np.c_[S @ L_all, np.zeros(len(S))]])
            b_ub = np.r_[b_ub, -np.ones(len(S))]
    else:
        A_ub, b_ub = None, None
    c = np.zeros(K + 1)
    c[K] = -1.0
    bounds = [(0.0, None)] * K + [(0.0, W_CAP)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(6), bounds=bounds, method="highs")
    if res.status != 0 or res.x is None:
        return 0.0
    return float(res.x[K])


def _joint_frames(hand: "Hand", joint_values: F64) -> F64:
    """(J, 4, 4) T_palm_joint of every hand joint at URDF joint values (J,), after the joint's motion."""
    from reachgrasp.grasping.hand import _frames

    k = hand.kin
    J = len(k.joint_names)
    q = np.ascontiguousarray(np.asarray(joint_values, dtype=np.float64).reshape(1, J))
    return _frames(q, np.eye(J), *hand._kin_args(), np.arange(J, dtype=np.int64), np.tile(np.eye(4), (J, 1, 1)))[0]


def contact_joints(hand: "Hand", links: Any) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which hand joints each contact loads.

    Args:
        hand: the hand.
        links: (M,) the hand link of each contact.

    Returns:
        ``on_joint`` (J, M) bool, contact ``c`` is on the link of joint ``j`` or of a joint distal to it, and
        ``touching`` (J,) bool, joint ``j``'s own link carries a contact.
    """
    k = hand.kin
    J = len(k.joint_names)
    on_joint = np.zeros((J, len(links)), dtype=bool)
    touching = np.zeros(J, dtype=bool)
    for ci, name in enumerate(links):
        j = int(k.link_joint[k.link_index(str(name))])
        if j >= 0:
            touching[j] = True
        while j >= 0:
            on_joint[j, ci] = True
            j = int(k.parent[j])
    return on_joint, touching


def self_locking_pushes(hand: "Hand", joint_values: ArrayLike, on_joint: NDArray[np.bool_],
                        touching: NDArray[np.bool_]) -> tuple[F64, NDArray[np.bool_]]:  # fmt: skip
    """The squeeze of the self-locking fingers that stalled on the object (module docstring).

    Per closing DOF with :attr:`Hand.self_locking`, its joints are free of the drive bound, and its push is a row of
    ``pushes @ tau <= -1`` (``tau`` the joints' loads, :func:`joint_loads`; ``v`` the DOF's closing velocity, ``r_j``
    joint ``j``'s coupling ratio):

    * the DOF's load by virtual work, ``sum_j sign(v r_j) |r_j| tau_j <= -effort``, while its driving joint's own
      link touches nothing (a finger stopped by its tip stays coupled and stalls at its drive limit);
    * once that link touches (a breakaway DOF's clutch slipped and holds the driving joint where it stopped), each
      other joint of the DOF with a contact distal to it pushes on alone, ``sign(v r_j) tau_j <= -effort``.

    A joint at its closed limit is held by the limit and pushes nothing; a DOF without a contact distal to one of its
    joints has no row.

    Args:
        hand: the hand.
        joint_values: (J,) closed URDF joint values.
        on_joint: (J, M) contact ``c`` is on a link distal to joint ``j``.
        touching: (J,) joint ``j``'s own link carries a contact.

    Returns:
        ``pushes`` (S, J) and ``free`` (J,) bool, the joints of self-locking DOFs.
    """
    q = np.asarray(joint_values, dtype=np.float64)
    J = len(q)
    dof_of = hand.joint_dof
    ratio = hand.coupling[np.arange(J), dof_of]
    loaded = on_joint.any(axis=1) & ~np.isclose(q, ratio * hand.closed_dofs[dof_of], rtol=0.0, atol=1e-9)
    rows: list[F64] = []
    free = np.zeros(J, dtype=bool)
    for k in np.flatnonzero(hand.self_locking & (hand.close_velocity != 0)):
        js = np.flatnonzero(dof_of == k)
        free[js] = True
        sign = np.sign(hand.close_velocity[k] * ratio)
        e = float(hand.dof_effort[k])
        drive = int(hand.drive_index[k])
        if hand.breakaway[k] and touching[drive]:
            for j in js[loaded[js] & (js != drive)]:
                row = np.zeros(J)
                row[j] = sign[j] / e
                rows.append(row)
        elif loaded[js].any():
            row = np.zeros(J)
            row[js] = sign[js] * np.abs(ratio[js]) / e
            rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, J), free


def grasp_holding_weight(hand: "Hand", T_base_palm: ArrayLike, joint_values: ArrayLike, points: ArrayLike,
                         normals: ArrayLike, links: Any, com: ArrayLike, mu: float | None = None) -> float:  # fmt: skip
    """:func:`holding_weight` of a closed grasp with the hand's drive limits (:attr:`Hand.dof_effort`).

    ``points`` (M, 3) and ``normals`` (M, 3, into the object) in the base frame, ``links`` (M,) the hand link of
    each contact, ``joint_values`` (J,) the closed URDF joint values, ``com`` (3,) in the base frame; ``mu``: the
    hand's real-contact friction (``hand.config.mu``) if None. Self-locking fingers (:attr:`Hand.self_locking`)
    squeeze at their drive limits and carry any opening load (:func:`self_locking_pushes`)."""
    k = hand.kin
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = float(hand.config.mu) if mu is None else float(mu)
    if len(P) == 0:
        return 0.0
    T_bp = np.asarray(T_base_palm, dtype=np.float64)
    Tj = T_bp @ _joint_frames(hand, np.asarray(joint_values, dtype=np.float64))
    axes = np.einsum("jab,jb->ja", Tj[:, :3, :3], k.axis)
    origins = Tj[:, :3, 3]
    on_joint, touching = contact_joints(hand, links)
    effort = np.asarray(hand.dof_effort, dtype=np.float64)[hand.joint_dof]
    edges = _cone_edges(_unit(normals), m)
    loads = joint_loads(P, edges, on_joint, axes, origins, k.prismatic)
    if not hand.self_locking.any():
        return _max_weight(P, edges, com, loads, effort, (0.0, 0.0, -1.0))
    pushes, free = self_locking_pushes(hand, joint_values, on_joint, touching)
    return _max_weight(P, edges, com, loads, effort, (0.0, 0.0, -1.0), pushes, free)
