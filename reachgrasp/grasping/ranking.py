"""Ranking given grasps (e.g. MoveIt's candidate grasps) by the planner's energy, batched over the list.

``energy`` and ``virtual_force_closure`` are the planner's (pre-grasp posture, virtual contacts); with ``close``
the hand is also closed on each grasp and ``force_closure`` / ``epsilon`` / ``in_collision`` are the closed
grasp's, computed as :func:`reachgrasp.plan` computes them, so ranking the grasps a plan returned reproduces their
energies and verdicts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.closing import Closed, GridClosest, close_one, opt
from reachgrasp.grasping.energy import GraspEnergy, grasp_energy_terms
from reachgrasp.models import EnergyWeights, Grasp, GraspInput, Pose, RankedGrasp, RankRequest, validate
from reachgrasp.rotations import pose7_to_matrix

if TYPE_CHECKING:
    from reachgrasp.scene import Scene

__all__ = ["rank"]


def _energy(name: str, w: EnergyWeights) -> GraspEnergy:
    return GraspEnergy.for_planner(name, alpha1=w.alpha1, alpha2=w.alpha2, alpha3=w.alpha3)


def _as_rank_request(grasps: Any, overrides: dict[str, Any]) -> tuple[RankRequest | None, NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """A RankRequest (or its dict), a list of grasp dicts / Grasps, or ``(T_object_palm (N,4,4), dofs (N,n))``."""
    if isinstance(grasps, tuple) and len(grasps) == 2 and isinstance(grasps[0], np.ndarray):
        T = np.asarray(grasps[0], dtype=np.float64).reshape(-1, 4, 4)
        q = np.asarray(grasps[1], dtype=np.float64).reshape(len(T), -1)
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(q))):
            raise ReachgraspError("grasps", "poses and dofs must be finite")
        return validate(RankRequest, {"grasps": [], **overrides}), T, q
    if isinstance(grasps, RankRequest):
        return grasps.model_copy(update=overrides) if overrides else grasps, None, None
    if isinstance(grasps, dict):
        return validate(RankRequest, {**grasps, **overrides}), None, None
    items = [g.model_dump() if isinstance(g, (Grasp, GraspInput)) else g for g in grasps]
    return validate(RankRequest, {"grasps": items, **overrides}), None, None


def _grasp_arrays(hand: Any, req: RankRequest) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """RankRequest grasps -> (T_object_palm (N, 4, 4), dofs (N, n_dof)); posture: pregrasp_dofs, else dofs,
    else eigengrasp amplitudes. Dofs must lie within the hand's joint limits."""
    n_dof = int(hand.n_dof)
    N = len(req.grasps)
    if N == 0:
        return np.zeros((0, 4, 4)), np.zeros((0, n_dof))
    poses = np.array([g.pose_in_object.as7() for g in req.grasps], dtype=np.float64)
    q = np.empty((N, n_dof))
    lo = np.asarray(hand.dof_lower, dtype=np.float64) - 1e-6
    hi = np.asarray(hand.dof_upper, dtype=np.float64) + 1e-6
    for i, g in enumerate(req.grasps):
        if g.pregrasp_dofs is not None or g.dofs is not None:
            d = np.asarray(g.pregrasp_dofs if g.pregrasp_dofs is not None else g.dofs, dtype=np.float64)
            name = "pregrasp_dofs" if g.pregrasp_dofs is not None else "dofs"
            if d.shape != (n_dof,):
                raise ReachgraspError(f"grasps[{i}].{name}", f"expected {n_dof} values for this hand, got {d.size}")
            if np.any(d < lo) or np.any(d > hi):
                raise ReachgraspError(f"grasps[{i}].{name}", f"outside the hand's joint limits [{np.round(lo + 1e-6, 4).tolist()}, {np.round(hi - 1e-6, 4).tolist()}]")
            q[i] = d
        else:
            a = np.asarray(g.amplitudes, dtype=np.float64)
            if a.shape != (len(hand.amp_lower),):
                raise ReachgraspError(f"grasps[{i}].amplitudes", f"expected {len(hand.amp_lower)} values, got {a.size}")
            q[i] = np.asarray(hand.dofs_from_amplitudes(a[None]), dtype=np.float64).ravel()
    return pose7_to_matrix(poses), q


def rank(scene: "Scene", grasps: Any, **overrides: Any) -> list[RankedGrasp]:
    """Score and sort given grasps by the planner's energy (default SA-Ours), ascending; batched.

    Args:
        scene: the :class:`~reachgrasp.scene.Scene` (the call holds ``scene.lock``).
        grasps: a :class:`~reachgrasp.models.RankRequest` (or its dict), a list of grasp dicts /
            :class:`~reachgrasp.models.Grasp` (e.g. a plan's result), or ``(T_object_palm (N, 4, 4), dofs (N, n))``.
        overrides: RankRequest fields, e.g. ``energy="sa-cp"``, ``reachable_only=True``, ``close=True``.

    ``energy`` and ``virtual_force_closure`` are the planner's (pre-grasp posture, virtual contacts); with
    ``close`` the hand is also closed on each grasp and ``force_closure`` / ``epsilon`` / ``in_collision`` are the
    closed grasp's, computed as :func:`plan` does. Collisions are not checked without ``close``.
    """
    req, T_op, q = _as_rank_request(grasps, overrides)
    assert req is not None
    en = _energy(req.energy, req.weights)
    if en.needs_sdf and scene.sdf is None:
        raise ReachgraspError("energy", "'sa-ours' needs a reachability SDF (the scene has none)")
    if req.reachable_only and scene.sdf is None:
        raise ReachgraspError("reachable_only", "needs a reachability SDF (the scene has none)")
    if T_op is None:
        T_op, q = _grasp_arrays(scene.hand, req)
    if len(T_op) == 0:
        return []
    with scene.lock:
        terms = grasp_energy_terms(T_op, q, scene, scene.hand, scene.sdf, en)
        has_R = scene.sdf is not None
        order = np.argsort(terms.energy, kind="stable")
        if req.reachable_only:
            order = order[terms.R[order] > 0]
        closed: dict[int, Closed] = {}
        if req.close:
            grasp_obj = GridClosest(scene.object)
            T_bo = np.asarray(scene.T_base_object)
            for i in order:
                closed[int(i)] = close_one(scene, T_bo @ T_op[i], q[i], grasp_obj)
    out = []
    for j, i in enumerate(order):
        c = closed.get(int(i))
        fc = None if c is None else (not c.in_collision and c.epsilon > 0.0)
        out.append(
            RankedGrasp(
                index=int(i),
                rank=j,
                energy=float(terms.energy[i]),
                R=float(terms.R[i]) if has_R else None,
                reachable=bool(terms.R[i] > 0) if has_R else None,
                reachability_test="sdf" if has_R else None,
                virtual_force_closure=bool(terms.force_closure[i]),
                force_closure=fc,
                epsilon=(c.epsilon if fc else None) if c is not None else None,
                in_collision=None if c is None else c.in_collision,
                contact_energy=float(terms.contact[i]),
                potential_energy=opt(terms.potential[i]),
                ee_pose=Pose.from_matrix(terms.T_base_ee[i]),
            )
        )
    return out
