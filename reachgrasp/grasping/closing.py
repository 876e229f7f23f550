"""Closing the hand on candidate grasps and scoring the closed grasp, shared by :func:`reachgrasp.plan` and
:func:`reachgrasp.rank`.

A candidate is a palm pose in the object frame (``T_object_palm``) plus a pre-grasp hand posture. Closing runs the
hand's autograsp in the scene's collision world; the closed grasp is scored from its **real** contacts (6-D L1
Ferrari-Canny epsilon and, when asked for, the wrench-space volume, torques scaled by the object's max radius, in
the object frame as GraspIt! does). :func:`make_grasp` turns a scored candidate into the result model with its pre-grasp pose.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.energy import EnergyTerms, GraspEnergy, grasp_energy_terms
from reachgrasp.grasping.quality import (GWSQuality, grasp_wrenches, gws_prefilter, gws_quality, gws_quality_no_volume,
                                        origin_in_hull)
from reachgrasp.grasping.search_space import states_to_poses
from reachgrasp.models import Grasp, Pose, PlanRequest
from reachgrasp.rotations import invert_transform

if TYPE_CHECKING:
    from reachgrasp.scene import Scene

__all__ = ["GridClosest", "Closed", "Candidates", "close_one", "screen", "finish_quality", "ee_matrix", "score_candidates", "score_poses", "make_grasp"]


class GridClosest:
    """Proxy of a GraspObject whose ``closest_points`` uses only the distance grid (far points: clamped to the
    grid plus the distance to it) instead of falling back to exact trimesh queries, which are slow and can
    exhaust memory for the many hand-mesh vertices autograsp asks about. Contacts need distances < 1 mm, all
    well inside the grid, so the result is the same."""

    def __init__(self, obj: Any) -> None:
        from reachgrasp.grasping.energy import _Closest

        self._obj = obj
        self._closest = _Closest(obj)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)

    def closest_points(self, points_object: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        if self._closest.args is None:
            return self._obj.closest_points(points_object)
        P = np.ascontiguousarray(np.asarray(points_object, dtype=np.float64).reshape(-1, 3))
        from reachgrasp.grasping.objects import closest_points_kernel

        C, D, Nn, ok = np.empty_like(P), np.empty(len(P)), np.empty_like(P), np.empty(len(P), dtype=np.bool_)
        closest_points_kernel(*self._closest.args, P, C, D, Nn, ok)
        return C, D, Nn


@dataclass
class Closed:
    """One closed grasp (autograsp) and its quality, from the real contacts.

    With the hull deferred (``close_one(..., defer_hull=True)``) and not yet decided by the cheap test,
    ``epsilon`` and ``volume`` are NaN and ``wrenches`` holds the (M, 6) contact wrenches for
    :func:`finish_quality`."""

    in_collision: bool
    dofs: NDArray[np.float64]
    joint_values: NDArray[np.float64]
    epsilon: float
    volume: float
    n_contacts: int
    wrenches: NDArray[np.float64] | None = None
    screened: bool = False
    """A pending grasp passed the separation test (:func:`screen`)."""
    contact_points: NDArray[np.float64] | None = None
    """(M, 3) contact points on the object (m, the scene's base frame)."""
    contact_normals: NDArray[np.float64] | None = None
    """(M, 3) unit contact normals into the object (base frame)."""
    contact_links: tuple[str, ...] = ()
    """The hand link of each contact."""

    @property
    def pending(self) -> bool:
        """The 6-D hull is still to be computed (:func:`finish_quality`)."""
        return self.wrenches is not None

    @property
    def may_hold(self) -> bool:
        """Force closure is possible: proved (epsilon > 0) or not yet ruled out (pending)."""
        return self.pending or self.epsilon > 0.0


def _hull_quality(w: NDArray[np.float64], volume: bool) -> GWSQuality:
    """Quality of wrenches the prefilter left open: the whole hull with ``volume``, else the epsilon alone."""
    return gws_quality(w, volume=volume, prefiltered=True) if volume else gws_quality_no_volume(w, prefiltered=True)


def close_one(scene: "Scene", T_base_palm: NDArray[np.float64], pre_dofs: NDArray[np.float64], grasp_obj: Any,
              defer_hull: bool = False, volume: bool = False, world: Any = None) -> Closed:  # fmt: skip
    """Close the hand from ``pre_dofs`` at ``T_base_palm``; quality in the object frame (GraspIt's world), torques
    scaled by the object's max radius. A grasp whose pre-grasp or closed posture makes two hand links touch that
    the robot's SRDF does not let pass (:attr:`Hand.self_collision`) counts as in collision.

    ``volume``: also compute the wrench space's volume (the whole 6-D hull, several times the cost of the epsilon
    alone, :func:`~reachgrasp.grasping.quality.gws_epsilon`); else ``volume`` is NaN.

    ``defer_hull``: decide force closure only where that needs neither a hull nor the separation test (no contacts, degenerate
    wrenches); otherwise leave the quality to :func:`screen` (the separation test that can prove "no force closure") and
    :func:`finish_quality`, so a caller that rejects the grasp on other grounds (e.g. its arm has no IK) never pays
    for them. The finished quality is the same as without deferring.

    ``world``: the collision world the hand closes in (default ``scene.world``)."""
    hand, obj = scene.hand, scene.object
    res = hand.autograsp(T_base_palm, pre_dofs, scene.world if world is None else world, grasp_obj)
    closed = np.asarray(res.dofs, dtype=np.float64).ravel()
    jv = getattr(res, "joint_values", None)
    if jv is None:
        jv = hand.joint_values(closed[None])
    jv = np.asarray(jv, dtype=np.float64).ravel()
    if bool(res.in_collision):
        return Closed(True, closed, jv, -1.0, 0.0, 0)
    sc = getattr(hand, "self_collision", None)  # hand models without link pairs to check have none
    if sc and (sc.collides(pre_dofs) or sc.collides_joints(jv)):  # fingers that would pass through each other
        return Closed(True, closed, jv, -1.0, 0.0, 0)
    T_ob = invert_transform(np.asarray(scene.T_base_object))
    cp = np.asarray(res.contact_points_world, dtype=np.float64).reshape(-1, 3)
    # autograsp reports the object's OUTWARD surface normals; the hand pushes along their opposite.
    cn = -np.asarray(res.contact_normals_world, dtype=np.float64).reshape(-1, 3)
    cp_o = cp @ T_ob[:3, :3].T + T_ob[:3, 3]
    cn_o = cn @ T_ob[:3, :3].T
    w = grasp_wrenches(cp_o, cn_o, np.asarray(obj.center_of_mass, dtype=np.float64), float(obj.max_radius))
    q: GWSQuality | None = GWSQuality(-1.0, 0.0) if len(w) == 0 else gws_prefilter(w, volume, separate=not defer_hull)
    touch = {"contact_points": cp, "contact_normals": cn, "contact_links": tuple(getattr(res, "contact_links", ()))}
    if q is None:
        if defer_hull:
            return Closed(False, closed, jv, float("nan"), float("nan"), len(cp), w, **touch)
        q = _hull_quality(w, volume)
    return Closed(False, closed, jv, float(q.epsilon), float(q.volume), len(cp), **touch)


def screen(closed: Closed, volume: bool = False) -> Closed:
    """A deferred grasp after the separation test that can prove "no force closure" (then epsilon -1, volume NaN, as
    :func:`close_one` would have returned); unchanged when decided, screened already, or ``volume`` is asked for
    (the whole hull then decides, as without deferring)."""
    if closed.wrenches is None or closed.screened or volume:
        return closed
    if origin_in_hull(closed.wrenches):
        return dataclasses.replace(closed, screened=True)
    return dataclasses.replace(closed, epsilon=-1.0, volume=float("nan"), wrenches=None)


def finish_quality(closed: Closed, volume: bool = False) -> Closed:
    """``closed`` with its deferred 6-D quality computed (unchanged when nothing is pending); ``volume`` as for
    :func:`close_one` (the same value it was closed with)."""
    if closed.wrenches is None:
        return closed
    q = _hull_quality(closed.wrenches, volume)
    return dataclasses.replace(closed, epsilon=float(q.epsilon), volume=float(q.volume), wrenches=None)


def ee_matrix(c: "Candidates", i: int) -> NDArray[np.float64]:
    """``T_base_ee`` (4, 4) of candidate ``i`` exactly as its :class:`~reachgrasp.models.Grasp` states it
    (``make_grasp(...).ee_pose.matrix()``: through the pose's quaternion)."""
    return Pose.from_matrix(c.terms.T_base_ee[i]).matrix()


def opt(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def approach_base(scene: "Scene", T_bp: NDArray[np.float64]) -> NDArray[np.float64]:
    d = T_bp[:3, :3] @ np.asarray(scene.hand.T_palm_approach, dtype=np.float64)[:3, 2]
    return d / np.linalg.norm(d)


@dataclass
class Candidates:
    """A best list scored by the planner's energy, in selection order."""

    T_op: NDArray[np.float64]
    """(N, 4, 4) palm poses in the object frame."""
    pre: NDArray[np.float64]
    """(N, n_dof) pre-grasp hand dofs."""
    amps: NDArray[np.float64]
    """(N, n_eigen) eigengrasp amplitudes."""
    terms: EnergyTerms
    order: NDArray[np.int64]
    """Candidate indices in selection order."""
    has_sdf: bool


def score_candidates(scene: "Scene", states: NDArray[np.float64], energy: GraspEnergy, request: PlanRequest,
                     reachable_first: bool) -> Candidates:  # fmt: skip
    """Energy terms of annealing states (N, 6 + n_eigen) and their selection order: energy ascending; with
    ``reachable_first`` the states the SDF calls reachable (R > 0) first, each group by energy."""
    hand = scene.hand
    T_op = states_to_poses(states, hand.T_palm_approach) if len(states) else np.zeros((0, 4, 4))
    amps = states[:, 6:]
    pre = np.asarray(hand.dofs_from_amplitudes(amps), dtype=np.float64).reshape(len(states), -1) if len(states) else np.zeros((0, int(hand.n_dof)))
    return score_poses(scene, T_op, pre, amps, energy, request, reachable_first)


def score_poses(scene: "Scene", T_op: NDArray[np.float64], pre: NDArray[np.float64], amps: NDArray[np.float64],
                energy: GraspEnergy, request: PlanRequest, reachable_first: bool) -> Candidates:  # fmt: skip
    """As :func:`score_candidates`, for palm poses in the object frame (N, 4, 4) and pre-grasp dofs (N, n_dof)."""
    sdf_ok = scene.sdf is not None
    en = energy if sdf_ok else GraspEnergy.for_planner("sa-cp", alpha1=request.weights.alpha1, alpha2=request.weights.alpha2, alpha3=request.weights.alpha3)
    terms = grasp_energy_terms(T_op, pre, scene, scene.hand, scene.sdf if sdf_ok else None, en)
    order = np.argsort(terms.energy, kind="stable")
    if reachable_first and sdf_ok:
        order = order[np.argsort(~terms.reachable[order], kind="stable")]
    return Candidates(T_op, pre, amps, terms, order, sdf_ok)


def make_grasp(scene: "Scene", c: Candidates, i: int, T_bp: NDArray[np.float64], closed: Closed, request: PlanRequest) -> Grasp:
    """The result model of candidate ``i`` closed at ``T_bp`` (``T_base_palm``); reachability by the SDF."""
    T_palm_ee = invert_transform(np.asarray(scene.robot.T_ee_palm, dtype=np.float64))
    a = approach_base(scene, T_bp)
    T_pre = T_bp.copy()
    T_pre[:3, 3] -= request.pregrasp_distance * a
    R = float(c.terms.R[i]) if c.has_sdf else None
    fc = closed.epsilon > 0.0
    joint_names = list(getattr(scene.hand, "joint_names", []))
    return Grasp(
        rank=0,
        pose_in_object=Pose.from_matrix(c.T_op[i]),
        pose_in_base=Pose.from_matrix(T_bp),
        ee_pose=Pose.from_matrix(c.terms.T_base_ee[i]),
        pregrasp_pose=Pose.from_matrix(T_pre),
        pregrasp_ee_pose=Pose.from_matrix(T_pre @ T_palm_ee),
        approach_direction=(float(a[0]), float(a[1]), float(a[2])),
        dofs=[float(v) for v in closed.dofs],
        joint_values={n: float(v) for n, v in zip(joint_names, closed.joint_values)},
        pregrasp_dofs=[float(v) for v in c.pre[i]],
        amplitudes=[float(v) for v in c.amps[i]],
        energy=float(c.terms.energy[i]),
        virtual_force_closure=bool(c.terms.force_closure[i]),
        force_closure=fc,
        epsilon=closed.epsilon if fc else None,
        volume=opt(closed.volume),
        R=R,
        reachable=None if R is None else R > 0,
        reachability_test="sdf" if c.has_sdf else None,
        n_contacts=closed.n_contacts,
        contact_energy=opt(c.terms.contact[i]),
        potential_energy=opt(c.terms.potential[i]),
    )
