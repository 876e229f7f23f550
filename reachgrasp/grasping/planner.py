"""Grasp planning (SA-Ours / SA-C&P) and ranking of given grasps.

:func:`plan` runs GraspIt!'s simulated annealing (:mod:`reachgrasp.grasping.annealing`) over the axis-angle +
eigengrasp space (:mod:`reachgrasp.grasping.search_space`) with the chosen energy
(:mod:`reachgrasp.grasping.energy`), closes the hand on the best-list states (``hand.autograsp``) in selection
order (SA-Ours: SDF-reachable first, then energy), scores each closed grasp (6-D L1 Ferrari-Canny epsilon, and the
GWS volume with ``request.gws_volume``, from the real contacts) and returns the first ``n_grasps`` collision-free ones as a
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

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.antipodal import antipodal_candidates
from reachgrasp.grasping.autograsp import CONTACT_TOL
from reachgrasp.grasping.annealing import ANNEAL_DEFAULT, AnnealParams, AnnealResult, BestList, anneal
from reachgrasp.grasping.closing import (Candidates, GridClosest, approach_base, close_one, ee_matrix, finish_quality,
                                        make_grasp, score_candidates, score_poses, screen)
from reachgrasp.grasping.energy import GraspEnergy, SearchEvaluator, grasp_energy_terms
from reachgrasp.grasping.gravity import GRAVITY, grasp_holding_weight
from reachgrasp.grasping.preshape import approach_is_free, synchronized_preshape
from reachgrasp.grasping.search_space import SearchSpace
from reachgrasp.models import EnergyWeights, Grasp, PlanRequest, PlanResult, Pose, validate

if TYPE_CHECKING:
    from reachgrasp.scene import Scene

__all__ = ["PLANNERS", "PlanCancelled", "plan", "rank", "run_chain", "merge_best_lists"]

PLANNERS = ("reachgrasp", "sa-ours", "sa-cp")
ProgressFn = Callable[[str, float], None]
StopFn = Callable[[], bool]


class PlanCancelled(Exception):
    """:func:`plan` stopped because ``should_stop()`` returned True."""


def _energy(planner: str, weights: EnergyWeights) -> GraspEnergy:
    return GraspEnergy.for_planner(planner, alpha1=weights.alpha1, alpha2=weights.alpha2, alpha3=weights.alpha3)


def _r_obj_mm(scene: "Scene") -> float:
    r = float(scene.object.max_radius) * 1e3
    return r if r > 0 else 200.0  # GraspIt's fallback without a graspable body


def run_chain(
    scene: "Scene",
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



# -- closing the hand on the candidates ---------------------------------------------------------------------------
def _close_and_score(scene: "Scene", states: NDArray[np.float64], energy: GraspEnergy, request: PlanRequest,
                     on_progress: ProgressFn | None, should_stop: StopFn | None) -> tuple[list[Grasp], int]:  # fmt: skip
    """SA-Ours / SA-C&P: close the hand on candidate states in selection order until ``n_grasps`` are collision-free.

    Selection order: :func:`~reachgrasp.grasping.closing.score_candidates` (SA-Ours with ``reachable_first``:
    SDF-reachable first). With ``closure_first`` the selected grasps are then reordered (stably) so that closed
    grasps with force closure lead inside each reachability group.
    Returns (grasps in that order, candidates dropped because the closed hand collided)."""
    if len(states) == 0:
        return [], 0
    by_reach = request.reachable_first and energy.needs_sdf and scene.sdf is not None
    c = score_candidates(scene, states, energy, request, by_reach)
    T_bo = np.asarray(scene.T_base_object)
    grasp_obj = GridClosest(scene.object)
    grasps: list[Grasp] = []
    dropped = 0
    limit = int(request.n_grasps)
    for i in c.order:
        if len(grasps) >= limit:
            break
        if should_stop is not None and should_stop():
            raise PlanCancelled("stopped while closing the hand on the candidates")
        T_bp = T_bo @ c.T_op[i]
        closed = close_one(scene, T_bp, c.pre[i], grasp_obj, volume=request.gws_volume)
        if closed.in_collision:
            dropped += 1
            continue
        grasps.append(make_grasp(scene, c, int(i), T_bp, closed, request))
        if on_progress is not None:
            on_progress("closing", len(grasps) / limit)
    if request.closure_first:  # stable: keeps the reachable-first groups and the energy order inside each
        grasps.sort(key=lambda g: (by_reach and not g.reachable, not g.force_closure))
    return grasps, dropped


def _synchronize(scene: "Scene", energy: GraspEnergy, request: PlanRequest, c: Candidates, i: int,
                 T_bp: NDArray[np.float64], closed: Any, grasp_obj: Any, verifier: Any) -> tuple[Candidates, int, Any, Any] | None:  # fmt: skip
    """Candidate ``i`` with its touching fingers started equally far from the object
    (:func:`~reachgrasp.grasping.preshape.synchronized_preshape`): the one-row candidate, its index, the grasp
    closed from that pre-shape and its arm's IK; None (keep the annealer's pre-shape) when nothing changes, the hand
    in that pre-shape would touch anything on the approach, or the grasp it closes to lost force closure or IK."""
    hand = scene.hand
    pre = synchronized_preshape(hand, c.pre[i], closed.dofs, closed.contact_links)
    if pre is None or not approach_is_free(hand, T_bp, pre, scene.world, approach_base(scene, T_bp), request.pregrasp_distance):
        return None
    again = close_one(scene, T_bp, pre, grasp_obj, volume=request.gws_volume)
    if again.in_collision or not again.epsilon > 0.0:
        return None
    one = Candidates(c.T_op[i : i + 1], pre[None], np.asarray(hand.amplitudes_from_dofs(pre[None]), dtype=np.float64).reshape(1, -1),
                     grasp_energy_terms(c.T_op[i : i + 1], pre[None], scene, hand, scene.sdf if c.has_sdf else None,
                                        energy if c.has_sdf else GraspEnergy.for_planner("sa-cp")),
                     np.zeros(1, dtype=np.int64), c.has_sdf)  # fmt: skip
    ik = verifier.verify_pose(ee_matrix(one, 0), again.dofs)
    if not ik.success:
        return None
    return one, 0, again, ik


@dataclass
class _VerifiedStats:
    rounds: int = 0
    closed: int = 0
    dropped: int = 0
    ik_checked: int = 0
    ik_failed: int = 0
    budget_stop: bool = False
    too_weak: int = 0
    synchronized: int = 0
    lifted_lost: int = 0
    antipodal: int = 0
    repaired: int = 0
    marginal: int = 0
    annealing_s: float = 0.0  # wall time in the annealing chains (the rest is closing, scoring and IK)


def _pose_candidates(scene: "Scene", energy: GraspEnergy, request: PlanRequest, T_op: NDArray[np.float64],
                     pre: NDArray[np.float64]) -> Candidates:  # fmt: skip
    """Scored candidates at palm poses ``T_op`` (N, 4, 4, object frame) with pre-grasp DOFs ``pre`` (N, n_dof)."""
    amps = np.asarray(scene.hand.amplitudes_from_dofs(pre), dtype=np.float64).reshape(len(pre), -1)
    return score_poses(scene, T_op, pre, amps, energy, request, True)


def _antipodal(scene: "Scene", energy: GraspEnergy, request: PlanRequest,
               seed: np.random.SeedSequence) -> Candidates | None:  # fmt: skip
    """Antipodal pinch candidates (:mod:`reachgrasp.grasping.antipodal`): the SDF-reachable ones first, those
    pinching nearest the object's centre of mass first (the least gravity torque about the pinch), then the others
    nearest to reachable first (highest SDF value: only the arm's reach can still rule them out); None when the
    object offers none."""
    T_op, pre, target = antipodal_candidates(scene, np.random.default_rng(seed))
    if len(T_op) == 0:
        return None
    c = _pose_candidates(scene, energy, request, T_op, pre)
    lever = np.linalg.norm(target - np.asarray(scene.object.center_of_mass, dtype=np.float64), axis=1)
    if not c.has_sdf:
        return dataclasses.replace(c, order=np.argsort(lever, kind="stable"))
    ok = np.flatnonzero(c.terms.reachable)
    rest = np.flatnonzero(~c.terms.reachable)
    order = np.concatenate([ok[np.argsort(lever[ok], kind="stable")], rest[np.argsort(-c.terms.R[rest], kind="stable")]])
    return dataclasses.replace(c, order=order)


REPAIR_KEEP = 2000
"""Near misses (closed, collision-free, no IK) a plan keeps for the reach repair."""

REPAIR_ANGLES = (0.1, -0.1, 0.2, -0.2, 0.3, -0.3, 0.4, -0.4)
"""Turns (rad) of a near miss about its contacts' centroid that the reach repair tries, smallest first."""

REPAIR_PER_GRASP = 2
"""Reachable turns of one near miss the repair closes at most (the smallest)."""


def _repaired(scene: "Scene", energy: GraspEnergy, request: PlanRequest, verifier: Any,
              near: list[tuple[Candidates, int, Any]]) -> Candidates | None:  # fmt: skip
    """Near misses (closed, collision-free, force closure, no IK) turned about their contacts' centroid, about each
    palm axis by each of :data:`REPAIR_ANGLES`, where the arm reaches them (a turn about a pinch's axis keeps its
    contacts; a small one about another axis keeps them near): at most :data:`REPAIR_PER_GRASP` turns per near miss,
    the smallest, near misses with the most real contacts first; None when none qualifies."""
    from scipy.spatial.transform import Rotation

    T_bo = np.asarray(scene.T_base_object, dtype=np.float64)
    T_ob = np.linalg.inv(T_bo)
    T_palm_ee = np.linalg.inv(np.asarray(scene.robot.T_ee_palm, dtype=np.float64))
    rotvecs = np.array([a * e for a in REPAIR_ANGLES for e in np.eye(3)])  # (K, 3), palm frame, smallest first
    turns = Rotation.from_rotvec(rotvecs).as_matrix()
    fc = []
    for c, i, closed in near:
        closed = finish_quality(closed, volume=False)
        if closed.epsilon > 0.0 and closed.contact_points is not None and len(closed.contact_points):
            fc.append((c, i, closed))
    if not fc:
        return None
    fc.sort(key=lambda x: -x[2].n_contacts)
    poses = np.empty((len(fc), len(turns), 4, 4))
    for m, (c, i, closed) in enumerate(fc):
        T_op = c.T_op[i]
        centre = T_ob[:3, :3] @ closed.contact_points.mean(axis=0) + T_ob[:3, 3]  # object frame
        R = T_op[:3, :3] @ turns @ T_op[:3, :3].T  # (K, 3, 3) turns about the palm's axes, object frame
        poses[m] = np.eye(4)
        poses[m, :, :3, :3] = R @ T_op[:3, :3]
        poses[m, :, :3, 3] = centre + (R @ (T_op[:3, 3] - centre)[:, None])[..., 0]
    T_be = T_bo @ poses.reshape(-1, 4, 4) @ T_palm_ee
    ok = verifier.screen_poses(T_be).reshape(len(fc), len(turns))
    T_sel, pre_sel = [], []
    for m, (c, i, _closed) in enumerate(fc):
        for k in np.flatnonzero(ok[m])[:REPAIR_PER_GRASP]:
            T_sel.append(poses[m, k])
            pre_sel.append(c.pre[i])
    if not T_sel:
        return None
    c = _pose_candidates(scene, energy, request, np.array(T_sel), np.array(pre_sel))
    return dataclasses.replace(c, order=np.arange(len(T_sel)))


def _lifted(scene: "Scene", T_bp: NDArray[np.float64], pre: NDArray[np.float64], closed: Any, grasp_obj: Any,
            volume: bool) -> Any:  # fmt: skip
    """The grasp once the object has left the table: a finger the table or an obstacle held back closes on (the
    drives keep pushing), so its force closure and holding weight are those of the hand closed from the pre-shape
    ``pre`` in a world of the object alone (:attr:`Scene.object_world`); the fingers that closed on the object take
    the same path there. ``closed`` (closed from ``pre`` in the scene) itself when no hand link touches anything
    but the object (within the closing's contact tolerance), or when the closing comes out the same."""
    hand = scene.hand
    T_geoms = T_bp @ hand._geometry_transforms_q(np.asarray(closed.joint_values, dtype=np.float64))
    if not scene.world.geometries_near(hand.geometries, T_geoms, CONTACT_TOL, "object", hand.geom_aabb_local,
                                       other_than=True):  # fmt: skip
        return closed
    again = close_one(scene, T_bp, pre, grasp_obj, volume=volume, world=scene.object_world)
    if again.in_collision or np.array_equal(again.joint_values, closed.joint_values):
        return closed
    return finish_quality(again, volume=volume)


def _close_and_verify(scene: "Scene", energy: GraspEnergy, request: PlanRequest, params: AnnealParams,
                      progress: Callable[[int], None], on_progress: ProgressFn | None,
                      should_stop: StopFn | None) -> tuple[list[Grasp], _VerifiedStats, list[dict[str, Any]]]:  # fmt: skip
    """The ``reachgrasp`` planner: SA-Ours annealing, then every candidate closed, scored and its arm verified by
    collision-free IK in the scene (:mod:`reachgrasp.grasping.verify`); only verified grasps are returned.

    Candidates are taken in SA-Ours order (SDF-reachable first, then energy). Verified grasps with force closure
    are collected until ``n_grasps`` and returned with the most real contacts first (``request.order``); with ``request.require_force_closure`` off, verified ones without force
    closure fill the list when too few hold.
    With ``request.object_mass_kg`` a grasp with force closure counts as found only if it also holds the object's
    weight (:func:`~reachgrasp.grasping.gravity.grasp_holding_weight`); the too-weak ones follow the found ones,
    strongest first. A grasp that holds but whose epsilon is below ``request.min_epsilon`` is marginal: the search
    stops only once it holds ``n_grasps`` grasps at least one of which is not marginal (the rescue rounds and the
    last resorts run while every grasp found is marginal), and the marginal ones follow the others (highest epsilon
    first), ahead of the too-weak.
    Force closure and holding weight are judged on the grasp as it will be once lifted
    (:func:`_lifted`: fingers the table or an obstacle held back close on); a grasp that loses force closure then is
    dropped.
    When a round's best list runs out first, up to ``request.extra_rounds`` further annealing chains (seeds
    derived from ``request.seed``) supply more candidates; when none of them gave a verified grasp that holds, up
    to ``request.rescue_rounds`` more run until one does (a hard scene gets more search, a found grasp stops it).
    Still none: antipodal pinches (``request.antipodal_rescue``, :func:`_antipodal`), then the near misses turned
    to where the arm reaches (``request.reach_repair``, :func:`_repaired`). Deterministic for a given seed."""
    from reachgrasp.grasping.verify import GraspVerifier

    n = int(request.n_grasps)
    verifier = GraspVerifier(scene)
    grasp_obj = GridClosest(scene.object)
    T_bo = np.asarray(scene.T_base_object)
    joint_names = list(getattr(scene.robot, "joint_names", []))
    good: list[Grasp] = []
    weak: list[Grasp] = []  # force closure, but too weak for the object's weight (with object_mass_kg)
    marginal: list[Grasp] = []  # force closure and strong enough, but epsilon below request.min_epsilon
    min_eps = float(request.min_epsilon)
    fill: list[Grasp] = []
    fill_cap = 0 if request.require_force_closure else n
    weight_n = None if request.object_mass_kg is None else float(request.object_mass_kg) * GRAVITY
    com_base = T_bo[:3, :3] @ np.asarray(scene.object.center_of_mass, dtype=np.float64) + T_bo[:3, 3]

    def fill_full() -> bool:
        return len(fill) >= min(fill_cap, n - len(good) - len(marginal))

    def enough() -> bool:
        """``n`` grasps that hold, at least one of them not marginal: the search may stop."""
        return len(good) >= n or (bool(good) and len(good) + len(marginal) >= n)

    def consider(c: Candidates, i: int) -> None:
        """Close candidate ``i``, verify its arm and file it under good / weak / fill (or drop it)."""
        if should_stop is not None and should_stop():
            raise PlanCancelled("stopped while closing and verifying the candidates")
        T_bp = T_bo @ c.T_op[i]
        closed = close_one(scene, T_bp, c.pre[i], grasp_obj, defer_hull=True, volume=request.gws_volume)
        st.closed += 1
        if closed.in_collision:
            st.dropped += 1
            return
        if fill_full():  # only a grasp with force closure could still be returned
            closed = screen(closed, volume=request.gws_volume)
            if not closed.may_hold:
                return  # no need to verify it
        ik = verifier.verify_pose(ee_matrix(c, i), closed.dofs)  # before the hull: IK is cheaper
        st.ik_checked += 1
        if not ik.success:
            st.ik_failed += 1
            if repairing and ik.reason in ("no_ik", "out_of_reach") and len(near_misses) < REPAIR_KEEP:
                near_misses.append((c, i, closed))
            return
        closed = finish_quality(closed, volume=request.gws_volume)
        fc = closed.epsilon > 0.0
        if not fc and fill_full():
            return
        cg, ig = c, i
        if fc and request.preshape == "synchronized":
            synced = _synchronize(scene, energy, request, c, ig, T_bp, closed, grasp_obj, verifier)
            if synced is not None:
                cg, ig, closed, ik = synced
                st.synchronized += 1
        held = closed
        if fc:
            held = _lifted(scene, T_bp, cg.pre[ig], closed, grasp_obj, request.gws_volume)
            if held is not closed and not held.epsilon > 0.0:
                st.lifted_lost += 1
                return
        g = make_grasp(scene, cg, ig, T_bp, closed, request)
        g.reachable, g.reachability_test = True, "ik"
        g.arm_joint_values = {j: float(v) for j, v in zip(joint_names, np.asarray(ik.q).ravel())}
        if fc and weight_n is not None:
            g.holding_weight_n = grasp_holding_weight(scene.hand, T_bp, held.joint_values, held.contact_points,
                                                      held.contact_normals, held.contact_links, com_base)  # fmt: skip
            if g.holding_weight_n < weight_n:
                weak.append(g)
                st.too_weak += 1
                return
        if fc and closed.epsilon < min_eps:
            marginal.append(g)
            st.marginal += 1
            return
        (good if fc else fill).append(g)
        if on_progress is not None:
            on_progress("closing", min(1.0, len(good) / n))

    st = _VerifiedStats()
    repairing = bool(request.reach_repair)
    near_misses: list[tuple[Candidates, int, Any]] = []  # closed, collision-free, no IK: (candidates, index, closed)
    stats: list[dict[str, Any]] = []
    rounds = 1 + int(request.extra_rounds)
    rescue = int(request.rescue_rounds)
    # spawn(k)[:m] == spawn(m): the first rounds' seeds do not depend on how many rescue rounds may follow
    seeds = np.random.SeedSequence(int(request.seed)).spawn(rounds + rescue + 1)
    seeds_last = seeds[-1]
    t_start = time.perf_counter()
    budget = request.rescue_budget_s
    for r in range(rounds + rescue):
        if r >= rounds and good:
            break
        if r >= rounds and budget is not None and time.perf_counter() - t_start >= budget:
            st.budget_stop = True
            break
        ta = time.perf_counter()
        res, _ = run_chain(scene, energy, int(request.steps), seeds[r], request.n_candidates, params, progress=progress)
        st.annealing_s += time.perf_counter() - ta
        stats.append(res.stats.to_dict())
        st.rounds += 1
        c = score_candidates(scene, res.states, energy, request, True)
        for i in c.order:
            if enough():
                break
            consider(c, int(i))
        if enough():
            break
    if not good and request.antipodal_rescue:  # the last resort: pinch candidates from the object's surface
        ca = _antipodal(scene, energy, request, seeds_last)
        for i in [] if ca is None else ca.order[: int(request.antipodal_candidates)]:
            if enough():
                break
            st.antipodal += 1
            consider(ca, int(i))
    if not good and repairing:  # near misses: grasps that hold, moved to where the arm reaches
        cr = _repaired(scene, energy, request, verifier, near_misses)
        for i in [] if cr is None else cr.order:
            if enough():
                break
            st.repaired += 1
            consider(cr, int(i))
    if on_progress is not None:
        on_progress("closing", 1.0)
    if request.order == "contacts":  # stable: ties keep the search order
        good.sort(key=lambda g: -g.n_contacts)
        fill.sort(key=lambda g: -g.n_contacts)
    marginal.sort(key=lambda g: -(g.epsilon or 0.0))  # stable: ties keep the search order
    weak.sort(key=lambda g: -(g.holding_weight_n or 0.0))  # the strongest of the too-weak first
    held = good + marginal[: n - len(good)]
    held += weak[: n - len(held)]
    return held + fill[: min(fill_cap, n - len(held))], st, stats


def _request(request: PlanRequest | dict | str | None, overrides: dict[str, Any]) -> PlanRequest:
    if isinstance(request, str):  # plan(scene, "sa-cp", steps=...)
        request = {"planner": request}
    base = {} if request is None else (request.model_dump() if isinstance(request, PlanRequest) else dict(request))
    if "weights" in overrides and isinstance(overrides["weights"], EnergyWeights):
        overrides = {**overrides, "weights": overrides["weights"].model_dump()}
    return validate(PlanRequest, {**base, **overrides}, "request")


def plan(
    scene: "Scene",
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
    energy = _energy("sa-ours" if req.planner == "reachgrasp" else req.planner, req.weights)
    if energy.needs_sdf and scene.sdf is None:
        raise ReachgraspError("planner", f"{req.planner!r} needs a reachability SDF (the scene has none)")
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
        if on_progress is not None:  # a cold process compiles its kernels now: show the phase while it does
            on_progress("annealing", 0.0)
        if req.planner == "reachgrasp":
            grasps, vst, stats = _close_and_verify(scene, energy, req, params, progress, on_progress, should_stop)
            t2 = time.perf_counter()
            t1 = t0 + vst.annealing_s  # the rounds interleave: annealing is their chains' time, closing the rest
            dropped = vst.dropped
            n_fc = sum(g.force_closure for g in grasps)
            why = None
            if req.object_mass_kg is not None and vst.too_weak:
                w = req.object_mass_kg * GRAVITY
                n_hold = sum(g.holding_weight_n is not None and g.holding_weight_n >= w for g in grasps)
                if n_hold < req.n_grasps:
                    why = (f"{n_hold} returned grasps hold the object's weight ({w:.2f} N); {vst.too_weak} with "
                           "force closure were too weak for it (they follow, strongest first)")
            n_marginal = sum(bool(g.force_closure) and (g.epsilon or 0.0) < req.min_epsilon for g in grasps)
            if n_marginal and n_marginal == n_fc:  # the search went on for a better one and found none
                why = ((why + "; ") if why else "") + (
                    f"every returned grasp is marginal (force closure with epsilon below {req.min_epsilon:g}; "
                    f"{vst.marginal} such grasps found, the highest epsilon first)")
            if n_fc < req.n_grasps:
                why = (f"{vst.rounds} annealing round(s)"
                       + (f" and {vst.antipodal} antipodal pinch candidates" if vst.antipodal else "")
                       + (f" and {vst.repaired} reach-repaired candidates" if vst.repaired else "")
                       + f", {vst.closed} candidates closed: {vst.dropped} collided, "
                       f"{vst.ik_failed} of {vst.ik_checked} verified had no collision-free IK; "
                       + (f"{vst.lifted_lost} lost force closure once lifted (a finger the table or an obstacle had held "
                          "back closed on); " if vst.lifted_lost else "")
                       + f"{n_fc} verified grasps "
                       f"with force closure{f' and {len(grasps) - n_fc} without' if len(grasps) > n_fc else ''}"
                       + (f"; rescue rounds stopped at the {req.rescue_budget_s:g} s budget" if vst.budget_stop else "")
                       + (f"; {why}" if why else ""))  # fmt: skip
                hint = _too_wide(scene) if n_fc == 0 else None
                if hint:
                    why += f"; {hint}"
        else:
            # The chain's seed is the first child of SeedSequence(seed): the stream earlier versions used, so a
            # seed gives the same grasps as before.
            chain_seed = np.random.SeedSequence(int(req.seed)).spawn(1)[0]
            res, _ = run_chain(scene, energy, steps, chain_seed, req.n_candidates, params, progress=progress)
            t1 = time.perf_counter()
            space = SearchSpace.axis_angle(scene.hand.amp_lower, scene.hand.amp_upper)
            X, _E = merge_best_lists([(res.states, res.energies)], space.n_vars, _r_obj_mm(scene), req.n_candidates)
            grasps, dropped = _close_and_score(scene, X, energy, req, on_progress, should_stop)
            t2 = time.perf_counter()
            stats = [res.stats.to_dict()]
            why = None
            if len(grasps) < req.n_grasps:
                why = (f"the annealer's best list held {len(X)} distinct states and the closed hand collided on {dropped}; "
                       f"{len(grasps)} of {req.n_grasps} grasps are collision-free (try more steps or candidates)")  # fmt: skip
    for r, g in enumerate(grasps):
        g.rank = r
    n = len(grasps)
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
        timings=_timings(scene, t0, t1, t2, req.planner == "reachgrasp"),
        sdf_cache_key=getattr(scene, "sdf_cache_key", None),
        embedding=str(getattr(scene, "embedding", "none")),
        embedding_fallback=getattr(scene, "embedding_fallback", None),
        dropped_in_collision=dropped,
        stats=stats,
    )


def _too_wide(scene: "Scene") -> str | None:
    """Why no grasp may hold, when the object is wider than the hand opens in every direction (its oriented
    bounding box's smallest extent against the widest fingertip gap of the hand's pinch); None otherwise."""
    from reachgrasp.grasping.antipodal import pinch_family

    fam = pinch_family(scene.hand)
    if fam is None:
        return None
    widest = float(np.max(fam[0]))
    narrowest = float(np.min(scene.object.mesh.bounding_box_oriented.extents))
    if narrowest <= widest:
        return None
    return (f"the object's narrowest width ({100 * narrowest:.1f} cm across its oriented bounding box) exceeds the "
            f"hand's widest opening ({100 * widest:.1f} cm between its fingertips): only an edge, a rim or a handle "
            "could be held")


def _timings(scene: "Scene", t0: float, t1: float, t2: float, verified: bool) -> dict[str, float]:
    d = {"sdf": float(getattr(scene, "embed_seconds", 0.0)), "total": t2 - t0}
    d["annealing"], d["closing"] = t1 - t0, t2 - t1  # verified: closing includes scoring and the arm's IK
    if verified:
        d["annealing_and_verification"] = t2 - t0
    return d



from reachgrasp.grasping.ranking import rank  # noqa: E402  (re-exported: plan and rank are the planner's face)
