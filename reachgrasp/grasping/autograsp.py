"""Closing the hand as GraspIt's static ``Hand::autoGrasp`` does, and the contacts it ends with.

:func:`autograsp` moves every closing DOF of a :class:`reachgrasp.grasping.hand.Hand` toward its limit until the
links touch the collision world, then reports the contacts with the target object (world frame, metres).
:meth:`Hand.autograsp` is the usual entry point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.grasping.hand import Hand
    from reachgrasp.grasping.objects import GraspObject
    from reachgrasp.kinematics.collision_world import CollisionWorld

__all__ = ["CONTACT_MODEL", "AutograspResult", "autograsp"]

F64 = NDArray[np.float64]

BOX_SLACK = 1e-9
"""Slack (m) of the contact search's shortcut: a link is skipped without posing its samples only if the corners of
their box miss the object's box by this much more than the contact tolerance."""

NEAR_SAMPLE = 5e-3
"""A link whose collision hull touches the object but whose samples all miss the contact tolerance reports its
nearest sample if nearer than this (m)."""

CLEAR_MARGIN = 1e-9
"""Slack (m) of the broadphase shortcut: a moved link counts as clear only if its boxes, grown by this much, miss
every body's, so rounding differences with the exact check never matter."""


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


CONTACT_TOL = 1e-3
"""A hand link this near (m) to a body touches it: the closing's contacts with the object are found within it."""


def autograsp(hand: "Hand", T_world_palm: ArrayLike, dofs: ArrayLike, world: "CollisionWorld",
              obj: "GraspObject | None" = None, *, max_steps: int = 500, resolution: float = 1e-4,
              contact_tol: float = CONTACT_TOL, object_name: str | None = None) -> AutograspResult:
    """Close the fingers until contact, as GraspIt's static ``Hand::autoGrasp`` (graspit_spec.md section 8).

    Every DOF with a non-zero ``close_velocity`` moves toward its limit in steps of
    ``0.01 * close_velocity * graspit_scale`` (Barrett: 0.01 rad, spread fixed; Fetch: 0.1 mm per finger).
    When a step collides, the step is bisected until the motion left is below ``resolution`` (m, 0.1 mm);
    the joints of each touching link and the joints proximal to it stop. Rigid DOFs stop as a whole;
    breakaway DOFs (Barrett fingers) keep moving their distal joint after the proximal link is blocked.
    Contacts with any world body (object or obstacle) stop the links; the reported contacts are those with
    ``obj`` (points on its surface, world frame, outward object normals), found within ``contact_tol`` (m).
    ``object_name``: the world's body (and its convex pieces ``name#i``) that is ``obj`` (default ``"object"``); a
    link stopped by another body (the table, an obstacle) reports no contact with ``obj`` it does not touch.
    Steps that cannot touch anything (each moving link stays within its distance to the world, :class:`_Clearance`)
    are taken without the collision check: the result is the one checking every step gives.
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

    step_collides = _step_check(hand, T_wp, world, collides_q)
    if collides_q(q):
        return AutograspResult(d0, np.zeros((0, 3)), np.zeros((0, 3)), True, joint_values=q)
    clear = _Clearance.of(hand, T_wp, world)
    if clear is not None:
        clear.refresh(q)

    J = len(kin.joint_names)
    # per joint: DOF, ratio, step; the chain (joint + its ancestors) of every link
    dof_of = hand.joint_dof
    ratio = hand.coupling[np.arange(J), dof_of]
    step_dof = 0.01 * hand.close_velocity * hand.graspit_scale
    target = hand.closed_dofs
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
    while steps < max_steps and not dof_done.all():
        if clear is not None and clear.usable:  # steps certainly clear of every body: no check needed
            steps = clear.advance(q, dof_val, dof_done, joint_stopped, step_dof, target, ratio, dof_of, steps, max_steps)
            if steps >= max_steps or dof_done.all():
                break
        steps += 1
        new_dof = dof_val.copy()
        for k in (~dof_done).nonzero()[0]:
            new_dof[k] = _clip(dof_val[k] + step_dof[k], min(dof_val[k], target[k]), max(dof_val[k], target[k]))
        q_new = q.copy()
        moving = ~joint_stopped & ~dof_done[dof_of]
        q_new[moving] = ratio[moving] * new_dof[dof_of[moving]]
        hit = step_collides(q_new, q)
        if hit:
            lo_t, hi_t = 0.0, 1.0
            motion = float(np.sum(np.abs(q_new - q) * reach))
            while (hi_t - lo_t) * motion > resolution:
                mid = 0.5 * (lo_t + hi_t)
                h = step_collides(q + mid * (q_new - q), q)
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
        for k in (~dof_done).nonzero()[0]:
            if dof_val[k] == target[k]:
                dof_done[k] = True
        if clear is not None:
            clear.after_step(q, bool(hit), joint_stopped, dof_done, dof_of)
    # DOFs as the driving joints' values (the proximal joint may have stopped before the DOF value)
    dofs_out = q[hand.drive_index] / ratio[hand.drive_index]
    pts, nrm, links = np.zeros((0, 3)), np.zeros((0, 3)), ()
    if obj is not None:
        touching = touching_links(hand, T_wp, q, world, object_name or "object", contact_tol)
        pts, nrm, links = _object_contacts(hand, T_wp, q, obj, contact_tol, touching)
    return AutograspResult(dofs_out, pts, nrm, False, links, steps, joint_values=q.copy())


@nb.njit(cache=True)
def _near_box(V: F64, lo_any: F64, hi_any: F64, lo_keep: F64, hi_keep: F64) -> NDArray[np.int64]:
    """Rows of ``V`` (n, 3) inside the box ``lo_keep``..``hi_keep`` (3,), in order; none when, along some axis, every
    row lies below ``lo_any`` or every row above ``hi_any`` (the points miss that box entirely)."""
    n = V.shape[0]
    for a in range(3):
        below = True
        above = True
        for i in range(n):
            if not V[i, a] < lo_any[a]:
                below = False
            if not V[i, a] > hi_any[a]:
                above = False
            if not below and not above:
                break
        if n == 0 or below or above:
            return np.empty(0, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if (V[i, 0] >= lo_keep[0] and V[i, 0] <= hi_keep[0] and V[i, 1] >= lo_keep[1] and V[i, 1] <= hi_keep[1]
                and V[i, 2] >= lo_keep[2] and V[i, 2] <= hi_keep[2]):
            out[m] = i
            m += 1
    return out[:m]


CLEARANCE_MARGIN = 1e-5
"""Slack (m) of the clearance shortcut: a step is taken without a collision check only if every moved geometry
stays this much farther from every body than it can have travelled (well above coal's distance tolerance)."""


class _Clearance:
    """Conservative advancement for :func:`autograsp`: at a collision-free configuration ``q_ref`` each geometry's
    distance to the world (:meth:`CollisionWorld.clearance`, a lower bound) limits how far its points can move
    before a collision is possible; while every moved geometry stays within that, the steps are taken without a
    check (the exact check would find nothing), with the same arithmetic as the checked ones."""

    def __init__(self, hand: "Hand", T_wp: F64, world: Any) -> None:
        self.hand, self.T_wp, self.world = hand, T_wp, world
        self.reach = hand._geom_reach  # (G, J)
        self.movable = np.flatnonzero(self.reach.any(axis=1))
        self.q_ref = np.zeros(self.reach.shape[1])
        self.bound = np.zeros(len(self.reach))
        self.usable = False
        self._fresh = False  # refreshed since the last step taken unchecked or the last contact

    @classmethod
    def of(cls, hand: "Hand", T_wp: F64, world: Any) -> "_Clearance | None":
        if not hasattr(world, "clearance") or not hasattr(hand, "_geom_reach"):
            return None
        return cls(hand, T_wp, world)

    def refresh(self, q: F64, moving: NDArray[np.bool_] | None = None) -> None:
        """Clearances at the collision-free joint values ``q`` (J,) of the geometries that the joints still
        ``moving`` (J,) (default: all) move; the others get 0 (they stay where they are)."""
        h = self.hand
        gs = self.movable if moving is None else np.flatnonzero(self.reach[:, moving].any(axis=1))
        self.bound[:] = 0.0
        if len(gs):
            T = self.T_wp @ h._geometry_transforms_q(q)[gs]
            self.bound[gs] = self.world.clearance([h.geometries[i] for i in gs], T, h.geom_aabb_local[gs])
        self.q_ref = q.copy()
        self.usable = True
        self._fresh = True

    def advance(self, q: F64, dof_val: F64, dof_done: Any, joint_stopped: Any, step_dof: F64, target: F64,
                ratio: F64, dof_of: Any, steps: int, max_steps: int) -> int:  # fmt: skip
        n = int(_advance(q, dof_val, dof_done, joint_stopped, step_dof, target, ratio, dof_of, steps, max_steps,
                         self.q_ref, self.reach, self.bound, CLEARANCE_MARGIN))  # fmt: skip
        if n > steps:
            self._fresh = False
        return n

    def after_step(self, q: F64, hit: bool, joint_stopped: Any, dof_done: Any, dof_of: Any) -> None:
        """After a checked step that reached ``q``: refresh (for the joints still closing) unless the last refresh
        already gave no step (the hand is about to touch; refreshing again before a link stops would cost more than
        it saves)."""
        if hit or not self._fresh:
            self.refresh(q, ~joint_stopped & ~dof_done[dof_of])


@nb.njit(cache=True)
def _advance(q, dof_val, dof_done, joint_stopped, step_dof, target, ratio, dof_of, steps, max_steps, q_ref, reach,
             bound, margin):  # fmt: skip
    """:func:`autograsp`'s closing steps, in place, while every geometry moved since ``q_ref`` (J,) has travelled
    (at most ``sum_j |dq_j| reach[g, j]``) less than its clearance ``bound[g]`` minus ``margin``; the step
    count after them."""
    J = q.shape[0]
    D = dof_val.shape[0]
    G = reach.shape[0]
    new_dof = np.empty(D)
    q_new = np.empty(J)
    while steps < max_steps:
        done = True
        for k in range(D):
            if not dof_done[k]:
                done = False
        if done:
            break
        for k in range(D):
            new_dof[k] = dof_val[k]
            if not dof_done[k]:
                a, t = dof_val[k], target[k]
                lo = t if t < a else a  # Python's min(a, t) and max(a, t)
                hi = t if t > a else a
                x = a + step_dof[k]
                m = x if (x != x or x > lo) else lo
                new_dof[k] = m if (m != m or m < hi) else hi
        for j in range(J):
            q_new[j] = q[j]
            if not joint_stopped[j] and not dof_done[dof_of[j]]:
                q_new[j] = ratio[j] * new_dof[dof_of[j]]
        for g in range(G):
            travel = 0.0
            for j in range(J):
                if reach[g, j] > 0.0:
                    travel += abs(q_new[j] - q_ref[j]) * reach[g, j]
            if travel > 0.0 and not travel < bound[g] - margin:
                return steps
        for j in range(J):
            q[j] = q_new[j]
        for k in range(D):
            dof_val[k] = new_dof[k]
        for k in range(D):
            if not dof_done[k] and dof_val[k] == target[k]:
                dof_done[k] = True
        steps += 1
    return steps


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of one value, with the ufunc's own comparisons (so ties and NaN give the same bits), without
    its per-call overhead."""
    m = x if (x != x or x > lo) else lo
    return m if (m != m or m < hi) else hi


def _step_check(hand: "Hand", T_wp: F64, world: "CollisionWorld",
                collides_q: Callable[[F64], set[int]]) -> Callable[[F64, F64], set[int]]:  # fmt: skip
    """``check(q_new, q)``: the geometries colliding at joint values ``q_new``, knowing that the hand does not collide
    at ``q``. Geometries whose joints did not move keep their (collision-free) pose; when every moved one is clear of
    all bodies' AABBs (:func:`~reachgrasp.grasping.hand.moved_geometries_clear`) nothing collides and the exact check (``collides_q``) is skipped; else it
    runs as before. A world without broadphase boxes always gets the exact check. The world's bodies are read once:
    the world must not change while the hand closes."""
    from reachgrasp.grasping.hand import moved_geometries_clear

    boxes = getattr(world, "broadphase_boxes", None)
    if boxes is None:
        return lambda q_new, q: collides_q(q_new)
    centers, halves, lo, hi = boxes()
    obbs = world.oriented_boxes() if hasattr(world, "oriented_boxes") else (np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    if len(obbs[0]) != len(centers):
        return lambda q_new, q: collides_q(q_new)
    k = hand.kin
    parent = np.asarray(k.parent, dtype=np.int64)
    gj = np.asarray(hand._geom_joint, dtype=np.int64)
    chain = np.zeros((len(gj), len(parent)), dtype=np.bool_)  # chain[g, j]: joint j moves geometry g
    for g, j in enumerate(gj):
        while j >= 0:
            chain[g, j] = True
            j = int(parent[j])
    args = (np.ascontiguousarray(T_wp), parent, *hand._kin_args()[1:], gj, np.ascontiguousarray(hand._T_joint_geom), chain,
            np.ascontiguousarray(hand.geom_aabb_local, dtype=np.float64), centers, halves, lo, hi, *obbs, CLEAR_MARGIN)  # fmt: skip

    def check(q_new: F64, q: F64) -> set[int]:
        if moved_geometries_clear(np.ascontiguousarray(q_new, dtype=np.float64), np.ascontiguousarray(q, dtype=np.float64), *args):
            return set()
        return collides_q(q_new)

    return check


def _box_corners(box: F64) -> F64:
    """The 8 corners (8, 3) of a box given by its min and max corners (2, 3)."""
    return np.array([[box[x][0], box[y][1], box[z][2]] for x in (0, 1) for y in (0, 1) for z in (0, 1)])


def _joint_reach(hand: "Hand") -> F64:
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
            c = _box_corners(a)
            pw = c @ T[gi][:3, :3].T + T[gi][:3, 3]
            r = max(r, float(np.max(np.linalg.norm(pw - o, axis=1))))
        reach[j] = r
    return reach


def _geometry_reach(hand: "Hand") -> F64:
    """(G, J) per geometry and joint, how far (m) any point of the geometry can move per unit of the joint's value
    (m per rad; 1 for a prismatic joint; 0 for joints that do not move it), in any configuration: for a revolute
    joint, the joint placements below it and the geometry's box corners summed (a bound of the distance from its
    axis), prismatic travel below it counted at its limit."""
    k = hand.kin
    G, J = len(hand.geometries), len(k.joint_names)
    out = np.zeros((G, J))
    span = np.maximum(np.abs(k.lower), np.abs(k.upper))
    for g in range(G):
        a = hand.geom_aabb_local[g]
        c = _box_corners(a)
        T = hand._T_joint_geom[g]
        r = float(np.max(np.linalg.norm(c @ T[:3, :3].T + T[:3, 3], axis=1)))  # from the geometry's joint origin
        j = int(hand._geom_joint[g])
        while j >= 0:
            out[g, j] = 1.0 if k.prismatic[j] else r
            r += float(np.linalg.norm(k.T_parent_joint[j][:3, 3])) + (float(span[j]) if k.prismatic[j] else 0.0)
            j = int(k.parent[j])
    return out


def _joint_frame_q0(hand: "Hand", j: int) -> F64:
    k = hand.kin
    T = k.T_parent_joint[j].copy()
    p = int(k.parent[j])
    while p >= 0:
        T = k.T_parent_joint[p] @ T
        p = int(k.parent[p])
    return T


def touching_links(hand: "Hand", T_world_palm: F64, q: F64, world: "CollisionWorld", object_name: str,
                   margin: float) -> Callable[[str], bool]:  # fmt: skip
    """``touching(link)``: whether a collision hull of the hand link (at joint values ``q`` (J,)) is within
    ``margin`` (m) of the world's body ``object_name`` (or one of its pieces); computed on first ask, then kept."""
    @functools.cache
    def poses() -> F64:  # (G, 4, 4) T_world_geom, posed only if a link is asked about
        return T_world_palm @ hand._geometry_transforms_q(q)

    @functools.cache
    def touching(link: str) -> bool:
        gs = np.flatnonzero(hand.geom_link == hand.kin.link_index(link))
        return bool(len(gs)) and bool(world.geometries_near(
            [hand.geometries[i] for i in gs], poses()[gs], margin, object_name, np.asarray(hand.geom_aabb_local)[gs]))

    return touching


def _object_contacts(hand: "Hand", T_world_palm: F64, q: F64, obj: "GraspObject", tol: float,
                     touching: Callable[[str], bool]):  # fmt: skip
    """Contacts between the hand link surfaces and the object (world frame).

    Each link's mesh surface is sampled (~2 mm); samples within ``tol`` of the object surface give contact
    points (the object's closest points) and the object's outward normals there. A link whose convex hull
    touches the object (``touching(link)``, :func:`touching_links`) although its (concave) mesh does not reports
    its single nearest sample if within 5 mm; a link stopped by another body, or by nothing, reports none.
    The patch of each link is reduced to at most 8 spread-out points, like GraspIt's contact polygons.
    """
    T_wo = obj.T_base_object
    T_ow = np.linalg.inv(T_wo)
    Tl = hand.link_transforms_from_joints(q[None])[0]
    lo_o, hi_o = obj.mesh.bounds
    reach = _sample_reach(obj)
    pts, nrm, links = [], [], []
    boxes = hand._link_sample_boxes
    for name, (S, Ns) in hand._link_surface.items():
        li = hand.kin.link_index(name)
        T_ol = T_ow @ T_world_palm @ Tl[li]
        C = boxes[name] @ T_ol[:3, :3].T + T_ol[:3, 3]  # the corners of the samples' box contain the samples
        if np.any(C.max(0) < lo_o - tol - BOX_SLACK) or np.any(C.min(0) > hi_o + tol + BOX_SLACK):
            continue
        V = S @ T_ol[:3, :3].T + T_ol[:3, 3]  # samples in the object frame
        # only samples near the object's box can be within 5 mm of it by the grid (1-Lipschitz within a cell)
        keep = _near_box(V, lo_o - tol, hi_o + tol, lo_o - reach, hi_o + reach)
        if len(keep) == 0:
            continue
        V = V[keep]
        _, dist, _ = obj.closest_points(V)
        sel = np.abs(dist) < tol
        if not np.any(sel):
            k = int(np.argmin(dist))
            if dist[k] >= NEAR_SAMPLE or not touching(name):
                continue
            sel = np.zeros(len(V), dtype=bool)
            sel[k] = True
        cp, _, n = obj.closest_points_exact(V[sel])  # exact points and face normals (not the hot path)
        if Ns is not None:
            n = _patch_normals(n, Ns[keep[sel]] @ T_ol[:3, :3].T, cp)
        P, Nn = _reduce_patch(cp, n, cell=2e-3, max_points=8)
        pts.append(P)
        nrm.append(Nn)
        links += [name] * len(P)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3)), ()
    P, Nn = np.concatenate(pts), np.concatenate(nrm)
    return P @ T_wo[:3, :3].T + T_wo[:3, 3], Nn @ T_wo[:3, :3].T, tuple(links)


CONTACT_MODEL = "patch-mean-touching"
"""Name of the closed-hand contact model (one normal per contact patch, :func:`_patch_normals`; contacts only on
links whose hull touches the object, :func:`touching_links`). Evaluations record it with their runs and feasibility
labels, so that results of another model are never mixed in. Earlier models: ``"patch-mean"`` (the same, but a link
stopped by another body, or by nothing, reported its nearest sample within 5 mm of the object) and
``"point-normal"`` (each contact with the object's own normal at its closest point)."""

PATCH_GAP = 6e-3
"""Contacts of one link closer than this (m) to each other belong to one contact patch (three times the ~2 mm
spacing of the link samples, so that one patch is not split by the gaps of random sampling)."""


def patch_labels(points: F64, gap: float) -> NDArray[np.int64]:
    """Connected components of points chained within ``gap`` (m).

    Args:
        points: (M, 3) contact points.
        gap: two points at most this far apart are in one component.

    Returns:
        (M,) component of each point, numbered 0, 1, ... in the order of each component's first point (as
        ``scipy.sparse.csgraph.connected_components`` numbers them); all pairs compared (these graphs have tens of
        nodes, where a tree or a sparse matrix costs more than the search).
    """
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    return _patch_labels(P, float(gap))


@nb.njit(cache=True)
def _patch_labels(P: F64, gap: float) -> NDArray[np.int64]:
    M = P.shape[0]
    root = np.arange(M)
    g2 = gap * gap
    for i in range(M):
        for j in range(i + 1, M):
            dx, dy, dz = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
            if dx * dx + dy * dy + dz * dz <= g2:
                a, b = i, j
                while root[a] != a:
                    a = root[a]
                while root[b] != b:
                    b = root[b]
                if a < b:
                    root[b] = a
                elif b < a:
                    root[a] = b
    label = np.empty(M, dtype=np.int64)
    n = 0
    for i in range(M):  # every root is its component's first point
        r = i
        while root[r] != r:
            r = root[r]
        if r == i:
            label[i] = n
            n += 1
        else:
            label[i] = label[r]
    return label


def _patch_normals(n_object: F64, n_link: F64, points: F64 | None = None) -> F64:
    """Contact normals (M, 3) of one link's contacts, outward from the object: one normal per contact patch.

    A patch (contacts chained within :data:`PATCH_GAP`, ``points`` (M, 3); all one patch without them) is one area
    of contact, which pushes within one friction cone about one normal. Within the contact tolerance both surfaces'
    normals fan out about it where they are curved (a flat pad over a plate's rim meets the rim's sides, whose
    normals point sideways), and the fan would act as several contacts pushing in different directions; the
    patch's normal is the mean of the object's normals ``n_object`` and the link face's (``-n_link``; NaN rows at
    the link's creases and corners are left out).
    """
    M = len(n_object)
    if M == 0:
        return n_object
    label = np.zeros(M, dtype=np.int64) if points is None or M == 1 else patch_labels(points, PATCH_GAP)
    ok = np.isfinite(n_link[:, 0])
    both = n_object + np.where(ok[:, None], -np.nan_to_num(n_link), 0.0)
    out = n_object.copy()
    for k in range(int(label.max()) + 1):
        sel = label == k
        m = both[sel].sum(0)
        nm = float(np.linalg.norm(m))
        if nm > 1e-9:
            out[sel] = m / nm
    return out


def _sample_reach(obj: "GraspObject") -> float:
    """How far outside the object's box (m) a link sample may be and still be within :data:`NEAR_SAMPLE` of the
    object by its distance grid. The grid interpolates exact node distances of a 1-Lipschitz function, so it reads at
    least the true distance minus a cell diagonal: a sample farther than NEAR_SAMPLE plus a diagonal from the box
    reads more than NEAR_SAMPLE."""
    return NEAR_SAMPLE + math.sqrt(3.0) * float(obj.distance_field.spacing) + BOX_SLACK


def _first_rows(key: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index of the first occurrence of each distinct row of (M, 3) integer ``key``, as
    ``np.unique(key, axis=0, return_index=True)[1]`` (same set), through one packed int64 per row when it fits."""
    off = 1 << 20
    if len(key) and np.all(np.abs(key) < off):
        k = key + off
        packed = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
        return np.asarray(np.unique(packed, return_index=True)[1], dtype=np.int64)
    return np.asarray(np.unique(key, axis=0, return_index=True)[1], dtype=np.int64)


def _reduce_patch(P: F64, N: F64, cell: float, max_points: int) -> tuple[F64, F64]:
    """Merge contact points closer than ``cell`` and keep at most ``max_points`` spread-out ones."""
    key = np.floor(P / cell).astype(np.int64)
    first = _first_rows(key)
    P, N = P[np.sort(first)], N[np.sort(first)]
    if len(P) <= max_points:
        return P, N
    keep = _farthest_points(np.ascontiguousarray(P), P.mean(0), max_points)
    return P[keep], N[keep]


@nb.njit(cache=True)
def _farthest_points(P: F64, center: F64, k: int) -> NDArray[np.int64]:
    """Farthest-point sampling of ``k`` rows of ``P`` (n, 3), n > k: first the row farthest from ``center`` (3,), then
    each time the row farthest from those taken (the first of equals)."""
    n = P.shape[0]
    keep = np.empty(k, dtype=np.int64)
    d = np.empty(n)
    best, arg = -1.0, 0
    for i in range(n):
        dx, dy, dz = P[i, 0] - center[0], P[i, 1] - center[1], P[i, 2] - center[2]
        e = math.sqrt(dx * dx + dy * dy + dz * dz)
        if e > best:
            best, arg = e, i
    keep[0] = arg
    for i in range(n):
        dx, dy, dz = P[i, 0] - P[arg, 0], P[i, 1] - P[arg, 1], P[i, 2] - P[arg, 2]
        d[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
    for m in range(1, k):
        best, arg = -1.0, 0
        for i in range(n):
            if d[i] > best:
                best, arg = d[i], i
        keep[m] = arg
        for i in range(n):
            dx, dy, dz = P[i, 0] - P[arg, 0], P[i, 1] - P[arg, 1], P[i, 2] - P[arg, 2]
            e = math.sqrt(dx * dx + dy * dy + dz * dz)
            if e < d[i]:
                d[i] = e
    return keep
