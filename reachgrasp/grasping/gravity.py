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

Frames: every input in one frame (the scene's base frame), gravity along ``-z`` unless given; metres, newtons.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.quality import contact_tangents

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.grasping.hand import Hand

__all__ = ["GRAVITY", "holding_weight", "joint_loads", "grasp_holding_weight"]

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
                   effort: ArrayLike | None = None, gravity_dir: ArrayLike = (0.0, 0.0, -1.0)) -> float:  # fmt: skip
    """Largest weight (N) the contacts hold against gravity (module docstring); 0.0 if none.

    Args:
        points: (M, 3) contact points on the object (m).
        normals: (M, 3) unit normals pointing into the object (the direction the hand pushes).
        com: (3,) the object's centre of mass (m).
        mu: Coulomb friction coefficient.
        loads: (J, M * E) joint loads per unit edge force (:func:`joint_loads`); None: no drive limits.
        effort: (J,) drive limit of each joint (N or N m).
        gravity_dir: unit direction of gravity.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return 0.0
    edges = _cone_edges(_unit(normals), float(mu))
    return _max_weight(P, edges, com, loads, effort, gravity_dir)


def _unit(normals: ArrayLike) -> F64:
    N = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def _max_weight(P: F64, edges: F64, com: ArrayLike, loads: ArrayLike | None, effort: ArrayLike | None,
                gravity_dir: ArrayLike) -> float:  # fmt: skip
    """The LP of :func:`holding_weight` on contacts ``P`` (M, 3) with cone edges (M, E, 3)."""
    from scipy.optimize import linprog

    r = P - np.asarray(com, dtype=np.float64)
    torque = np.cross(r[:, None, :], edges)
    K = edges.shape[0] * edges.shape[1]
    g = np.asarray(gravity_dir, dtype=np.float64)
    # contact forces + weight W g_hat = 0 (forces); contact torques about the centre of mass = 0
    A_eq = np.zeros((6, K + 1))
    A_eq[:3, :K] = edges.reshape(K, 3).T
    A_eq[3:, :K] = torque.reshape(K, 3).T
    A_eq[:3, K] = g
    if loads is not None and effort is not None:
        L = np.asarray(loads, dtype=np.float64)
        e = np.asarray(effort, dtype=np.float64)
        keep = np.abs(L).max(axis=1) > 0
        L, e = L[keep], e[keep]
        A_ub = np.vstack([np.c_[L, np.zeros(len(L))], np.c_[-L, np.zeros(len(L))]])
        b_ub = np.r_[e, e]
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


def grasp_holding_weight(hand: "Hand", T_base_palm: ArrayLike, joint_values: ArrayLike, points: ArrayLike,
                         normals: ArrayLike, links: Any, com: ArrayLike, mu: float | None = None) -> float:  # fmt: skip
    """:func:`holding_weight` of a closed grasp with the hand's drive limits (:attr:`Hand.dof_effort`).

    ``points`` (M, 3) and ``normals`` (M, 3, into the object) in the base frame, ``links`` (M,) the hand link of
    each contact, ``joint_values`` (J,) the closed URDF joint values, ``com`` (3,) in the base frame; ``mu``: the
    hand's real-contact friction (``hand.config.mu``) if None."""
    k = hand.kin
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = float(hand.config.mu) if mu is None else float(mu)
    if len(P) == 0:
        return 0.0
    J = len(k.joint_names)
    T_bp = np.asarray(T_base_palm, dtype=np.float64)
    Tj = T_bp @ _joint_frames(hand, np.asarray(joint_values, dtype=np.float64))
    axes = np.einsum("jab,jb->ja", Tj[:, :3, :3], k.axis)
    origins = Tj[:, :3, 3]
    # contact c loads joint j if j is its link's joint or an ancestor of it
    on_joint = np.zeros((J, len(P)), dtype=bool)
    for ci, name in enumerate(links):
        j = int(k.link_joint[k.link_index(str(name))])
        while j >= 0:
            on_joint[j, ci] = True
            j = int(k.parent[j])
    effort = np.asarray(hand.dof_effort, dtype=np.float64)[hand.joint_dof]
    edges = _cone_edges(_unit(normals), m)
    loads = joint_loads(P, edges, on_joint, axes, origins, k.prismatic)
    return _max_weight(P, edges, com, loads, effort, (0.0, 0.0, -1.0))
