"""Grasp planning (SA-Ours / SA-C&P) and ranking of given grasps.

:func:`plan` runs GraspIt!'s simulated annealing (:mod:`reachgrasp.grasping.annealing`) over the axis-angle +
eigengrasp space (:mod:`reachgrasp.grasping.search_space`) with the chosen energy
(:mod:`reachgrasp.grasping.energy`), closes the hand on the best-list states (``hand.autograsp``) in selection
order (SA-Ours: SDF-reachable first, then energy), scores each closed grasp (6-D L1 Ferrari-Canny epsilon and GWS
volume from the real contacts) and returns the first ``n_grasps`` collision-free ones as a
:class:`~reachgrasp.models.PlanResult`.

:func:`rank` scores a list of given grasps (palm pose in the object frame + hand posture) with the same energy,
batched; with ``close`` it also closes the hand on each and reports the closed grasp's force closure exactly as
:func:`plan` does, so ranking the grasps a plan returned reproduces their energies and verdicts.

Frames: ``pose_in_object`` is ``T_object_palm``, ``pose_in_base`` is ``T_base_palm``, ``ee_pose`` is
``T_base_ee`` (the arm's end-effector link, ``robot.config.ee_frame``); positions in metres, quaternions
(x, y, z, w). There is no process pool here: to run chains in parallel, call :func:`run_chain` from the
caller's own executor and merge with :func:`merge_best_lists`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.annealing import ANNEAL_DEFAULT, AnnealParams, AnnealResult, BestList, anneal
from reachgrasp.grasping.energy import GraspEnergy, SearchEvaluator, ee_poses, grasp_energy_terms
from reachgrasp.grasping.quality import grasp_quality
from reachgrasp.grasping.search_space import SearchSpace, states_to_poses
from reachgrasp.models import EnergyWeights, Grasp, GraspInput, PlanRequest, PlanResult, Pose, RankedGrasp, RankRequest, validate
from reachgrasp.rotations import invert_transform, pose7_to_matrix

__all__ = ["PLANNERS", "PlanCancelled", "plan", "rank", "run_chain", "merge_best_lists"]

PLANNERS = ("sa-ours", "sa-cp")
ProgressFn = Callable[[str, float], None]
StopFn = Callable[[], bool]


class PlanCancelled(Exception):
    """:func:`plan` stopped because ``should_stop()`` returned True."""


def _energy(planner: str, weights: EnergyWeights) -> GraspEnergy:
    return GraspEnergy.for_planner(planner, alpha1=weights.alpha1, alpha2=weights.alpha2, alpha3=weights.alpha3)


def _r_obj_mm(scene: Any) -> float:
    r = float(scene.object.max_radius) * 1e3
    return r if r > 0 else 200.0  # GraspIt's fallback without a graspable body


def run_chain(
    scene: Any,
    energy: GraspEnergy,
    steps: int,
    seed: np.random.SeedSequence | int,
    best_size: int,
    params: AnnealParams = ANNEAL_DEFAULT,
    progress: Callable[[int], None] | None = None,
    profile: bool = False,
) -> tuple[AnnealResult, SearchEvaluator]:
    """One SA chain on ``scene``; returns the annealing result and the evaluator (for its timers)."""
    ev = SearchEvaluator(scene, energy, profile=profile)
    rng = np.random.default_rng(seed)
    res = anneal(ev, ev.space, steps, rng, _r_obj_mm(scene), params, best_size, progress=progress)
    return res, ev


def merge_best_lists(results: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]], n_vars: int, r_obj_mm: float,
                     size: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """Union of (states, energies) best lists -> one distinct best list (same rule as within a chain)."""
    X = np.concatenate([r[0] for r in results]) if results else np.zeros((0, n_vars))
    E = np.concatenate([r[1] for r in results]) if results else np.zeros(0)
    order = np.argsort(E, kind="stable")
    bl = BestList(n_vars, r_obj_mm, size)
    for i in order:
        bl.offer(X[i], float(E[i]))
    return bl.states(), bl.energies()


# -- post-processing ---------------------------------------------------------------------------------------------
class _GridClosest:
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
class _Closed:
    """One closed grasp (autograsp) and its quality, from the real contacts."""

    in_collision: bool
    dofs: NDArray[np.float64]
    joint_values: NDArray[np.float64]
    epsilon: float
    volume: float
    n_contacts: int


def _close_one(scene: Any, T_base_palm: NDArray[np.float64], pre_dofs: NDArray[np.float64], grasp_obj: Any) -> _Closed:
    """Close the hand from ``pre_dofs`` at ``T_base_palm``; quality in the object frame (GraspIt's world), torques
    scaled by the object's max radius."""
    hand, obj = scene.hand, scene.object
    res = hand.autograsp(T_base_palm, pre_dofs, scene.world, grasp_obj)
    closed = np.asarray(res.dofs, dtype=np.float64).ravel()
    jv = getattr(res, "joint_values", None)
    if jv is None:
        jv = hand.joint_values(closed[None])
    jv = np.asarray(jv, dtype=np.float64).ravel()
    if bool(res.in_collision):
        return _Closed(True, closed, jv, -1.0, 0.0, 0)
    T_ob = invert_transform(np.asarray(scene.T_base_object))
    cp = np.asarray(res.contact_points_world, dtype=np.float64).reshape(-1, 3)
    # autograsp reports the object's OUTWARD surface normals; the hand pushes along their opposite.
    cn = -np.asarray(res.contact_normals_world, dtype=np.float64).reshape(-1, 3)
    cp_o = cp @ T_ob[:3, :3].T + T_ob[:3, 3]
    cn_o = cn @ T_ob[:3, :3].T
    q = grasp_quality(cp_o, cn_o, np.asarray(obj.center_of_mass, dtype=np.float64), float(obj.max_radius))
    return _Closed(False, closed, jv, float(q.epsilon), float(q.volume), len(cp))


def _opt(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _approach_base(scene: Any, T_bp: NDArray[np.float64]) -> NDArray[np.float64]:
    d = T_bp[:3, :3] @ np.asarray(scene.hand.T_palm_approach, dtype=np.float64)[:3, 2]
    return d / np.linalg.norm(d)


def _close_and_score(scene: Any, states: NDArray[np.float64], energy: GraspEnergy, request: PlanRequest,
                     on_progress: ProgressFn | None, should_stop: StopFn | None) -> tuple[list[Grasp], int]:  # fmt: skip
    """Close the hand on candidate states in selection order until ``n_grasps`` are collision-free.

    Selection order: energy ascending; with ``reachable_first`` (SA-Ours) the candidates the SDF calls reachable
    (R > 0) come first, each group by energy. With ``closure_first`` the selected grasps are then reordered
    (stably) so that closed grasps with force closure (epsilon > 0) lead inside each reachability group.
    Returns (grasps in that order, candidates dropped because the closed hand collided)."""
    hand = scene.hand
    if len(states) == 0:
        return [], 0
    T_op = states_to_poses(states, hand.T_palm_approach)
    amps = states[:, 6:]
    pre = np.asarray(hand.dofs_from_amplitudes(amps), dtype=np.float64).reshape(len(states), -1)
    sdf_ok = scene.sdf is not None
    terms = grasp_energy_terms(T_op, pre, scene, hand, scene.sdf if sdf_ok else None, energy if sdf_ok else _energy("sa-cp", request.weights))
    T_bo = np.asarray(scene.T_base_object)
    T_ee_palm = np.asarray(scene.robot.T_ee_palm, dtype=np.float64)
    T_palm_ee = invert_transform(T_ee_palm)
    grasp_obj = _GridClosest(scene.object)
    joint_names = list(getattr(hand, "joint_names", []))
    by_reach = request.reachable_first and energy.needs_sdf and sdf_ok
    order = np.argsort(terms.energy, kind="stable")
    if by_reach:
        order = order[np.argsort(~terms.reachable[order], kind="stable")]
    grasps: list[Grasp] = []
    dropped = 0
    limit = int(request.n_grasps)
    for i in order:
        if len(grasps) >= limit:
            break
        if should_stop is not None and should_stop():
            raise PlanCancelled("stopped while closing the hand on the candidates")
        T_bp = T_bo @ T_op[i]
        c = _close_one(scene, T_bp, pre[i], grasp_obj)
        if c.in_collision:
            dropped += 1
            continue
        a = _approach_base(scene, T_bp)
        T_pre = T_bp.copy()
        T_pre[:3, 3] -= request.pregrasp_distance * a
        R = float(terms.R[i]) if sdf_ok else None
        fc = c.epsilon > 0.0
        grasps.append(
            Grasp(
                rank=0,
                pose_in_object=Pose.from_matrix(T_op[i]),
                pose_in_base=Pose.from_matrix(T_bp),
                ee_pose=Pose.from_matrix(terms.T_base_ee[i]),
                pregrasp_pose=Pose.from_matrix(T_pre),
                pregrasp_ee_pose=Pose.from_matrix(T_pre @ T_palm_ee),
                approach_direction=(float(a[0]), float(a[1]), float(a[2])),
                dofs=[float(v) for v in c.dofs],
                joint_values={n: float(v) for n, v in zip(joint_names, c.joint_values)},
                pregrasp_dofs=[float(v) for v in pre[i]],
                amplitudes=[float(v) for v in amps[i]],
                energy=float(terms.energy[i]),
                virtual_force_closure=bool(terms.force_closure[i]),
                force_closure=fc,
                epsilon=c.epsilon if fc else None,
                volume=_opt(c.volume),
                R=R,
                reachable=None if R is None else R > 0,
                reachability_test="sdf" if sdf_ok else None,
                n_contacts=c.n_contacts,
                contact_energy=_opt(terms.contact[i]),
                potential_energy=_opt(terms.potential[i]),
            )
        )
        if on_progress is not None:
            on_progress("closing", len(grasps) / limit)
    if request.closure_first:  # stable: keeps the reachable-first groups and the energy order inside each
        grasps.sort(key=lambda g: (by_reach and not g.reachable, not g.force_closure))
    for r, g in enumerate(grasps):
        g.rank = r
    return grasps, dropped


def _request(request: PlanRequest | dict | str | None, overrides: dict[str, Any]) -> PlanRequest:
    if isinstance(request, str):  # plan(scene, "sa-cp", steps=...)
        request = {"planner": request}
    base = {} if request is None else (request.model_dump() if isinstance(request, PlanRequest) else dict(request))
    if "weights" in overrides and isinstance(overrides["weights"], EnergyWeights):
        overrides = {**overrides, "weights": overrides["weights"].model_dump()}
    return validate(PlanRequest, {**base, **overrides}, "request")


def plan(
    scene: Any,
    request: PlanRequest | dict | str | None = None,
    on_progress: ProgressFn | None = None,
    should_stop: StopFn | None = None,
    params: AnnealParams = ANNEAL_DEFAULT,
    **overrides: Any,
) -> PlanResult:
    """Plan grasps on ``scene``.

    Args:
        scene: a :class:`~reachgrasp.scene.Scene` (thread-safe: the call holds ``scene.lock``).
        request: a :class:`~reachgrasp.models.PlanRequest`, its dict, or a planner name; keyword ``overrides``
            replace its fields, e.g. ``plan(scene, "sa-cp", steps=2000, seed=3)``.
        on_progress: called with (phase, fraction in [0, 1]); phases ``sdf``, ``annealing``, ``closing``.
        should_stop: polled at least every 500 annealing steps and before each candidate is closed; when it
            returns True the call raises :class:`PlanCancelled`.
        params: the annealing schedule (GraspIt!'s by default).

    The annealer keeps a best list of ``request.n_candidates`` distinct states (default ``3 * n_grasps``;
    GraspIt! keeps exactly ``n_grasps``). The hand is closed on them in selection order until ``n_grasps`` are
    collision-free (see :func:`_close_and_score`). ``candidates=n_grasps, reachable_first=False,
    closure_first=False`` is GraspIt!'s behaviour. Deterministic for given inputs and seed.

    Raises:
        ReachgraspError: invalid request (field named), or SA-Ours on a scene without an SDF.
        PlanCancelled: ``should_stop()`` returned True.
    """
    from reachgrasp import __version__

    req = _request(request, overrides)
    energy = _energy(req.planner, req.weights)
    if energy.needs_sdf and scene.sdf is None:
        raise ReachgraspError("planner", "'sa-ours' needs a reachability SDF (the scene has none)")
    with scene.lock:
        t0 = time.perf_counter()
        if on_progress is not None:
            on_progress("sdf", 1.0)
        steps = int(req.steps)

        done = [0]

        def progress(n: int) -> None:
            done[0] += n
            if should_stop is not None and should_stop():
                raise PlanCancelled(f"stopped after {done[0]} of {steps} annealing steps")
            if on_progress is not None:
                on_progress("annealing", min(1.0, done[0] / steps))

        if should_stop is not None and should_stop():
            raise PlanCancelled("stopped before annealing")
        # The chain's seed is the first child of SeedSequence(seed): the stream earlier versions used, so a seed
        # gives the same grasps as before.
        chain_seed = np.random.SeedSequence(int(req.seed)).spawn(1)[0]
        res, _ = run_chain(scene, energy, steps, chain_seed, req.n_candidates, params, progress=progress)
        t1 = time.perf_counter()
        space = SearchSpace.axis_angle(scene.hand.amp_lower, scene.hand.amp_upper)
        X, _E = merge_best_lists([(res.states, res.energies)], space.n_vars, _r_obj_mm(scene), req.n_candidates)
        grasps, dropped = _close_and_score(scene, X, energy, req, on_progress, should_stop)
        t2 = time.perf_counter()
    n = len(grasps)
    why = None
    if n < req.n_grasps:
        why = (f"the annealer's best list held {len(X)} distinct states and the closed hand collided on {dropped}; "
               f"{n} of {req.n_grasps} grasps are collision-free (try more steps or candidates)")  # fmt: skip
    cfg = scene.robot.config if hasattr(scene.robot, "config") else None
    return PlanResult(
        robot=str(getattr(scene.robot, "name", "robot")),
        base_frame=str(getattr(cfg, "base_frame", "base")),
        ee_frame=str(getattr(cfg, "ee_frame", "ee")),
        palm_frame=str(getattr(cfg, "palm_frame", "palm")),
        object_mesh=str(scene.object_path or getattr(scene.object, "name", "object")),
        object_pose=Pose.from_matrix(scene.T_base_object),
        planner=req.planner,
        request=req,
        version=__version__,
        grasps=grasps,
        n_requested=req.n_grasps,
        n_returned=n,
        shortfall_reason=why,
        timings={"sdf": float(getattr(scene, "embed_seconds", 0.0)), "annealing": t1 - t0, "closing": t2 - t1, "total": t2 - t0},
        sdf_cache_key=getattr(scene, "sdf_cache_key", None),
        embedding=str(getattr(scene, "embedding", "none")),
        dropped_in_collision=dropped,
        stats=[res.stats.to_dict()],
    )


# -- ranking -----------------------------------------------------------------------------------------------------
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


def rank(scene: Any, grasps: Any, **overrides: Any) -> list[RankedGrasp]:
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
        closed: dict[int, _Closed] = {}
        if req.close:
            grasp_obj = _GridClosest(scene.object)
            T_bo = np.asarray(scene.T_base_object)
            for i in order:
                closed[int(i)] = _close_one(scene, T_bo @ T_op[i], q[i], grasp_obj)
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
                potential_energy=_opt(terms.potential[i]),
                ee_pose=Pose.from_matrix(terms.T_base_ee[i]),
            )
        )
    return out
