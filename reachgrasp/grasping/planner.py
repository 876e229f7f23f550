"""Grasp planning (SA-Ours / SA-C&P) and ranking of given grasps.

:func:`plan` runs GraspIt!'s simulated annealing (:mod:`reachgrasp.grasping.annealing`) over the axis-angle + eigengrasp
space (:mod:`reachgrasp.grasping.search_space`) with the chosen energy (:mod:`reachgrasp.grasping.energy`), optionally as several
independent chains in parallel processes, merges the best lists, closes the hand on the listed states
(``hand.autograsp``, spec §8) in selection order (SA-Ours: SDF-reachable first, then energy), scores the closed
grasp (6-D L1 Ferrari–Canny epsilon and GWS volume from the real contacts) and returns the first ``n_grasps``
collision-free ones.

:func:`rank` scores a list of given grasps (palm pose in the object frame + hand dofs) with the same energy,
batched, optionally keeping only reachable ones (R > 0).

Frames: ``pose_in_object`` is ``T_object_palm``, ``pose_in_base`` is ``T_base_palm``, ``ee_pose`` is
``T_base_ee`` (the arm's end-effector link, ``robot.config.ee_frame``); positions in metres, quaternions
(x, y, z, w).
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.annealing import ANNEAL_DEFAULT, AnnealParams, AnnealResult, BestList, anneal
from reachgrasp.grasping.energy import GraspEnergy, SearchEvaluator, SDFTable, ee_poses, grasp_energy_terms
from reachgrasp.grasping.quality import grasp_quality
from reachgrasp.rotations import invert_transform, matrix_to_pose7, pose7_to_matrix
from reachgrasp.grasping.search_space import SearchSpace, states_to_poses

__all__ = ["PLANNERS", "Pose", "Grasp", "PlanResult", "RankedGrasp", "plan", "rank", "run_chain"]

PLANNERS = ("sa-ours", "sa-cp")


@dataclass(frozen=True)
class Pose:
    """A rigid pose: ``position`` (3,) in metres and unit ``quaternion`` (4,) as (x, y, z, w)."""

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> "Pose":
        p = matrix_to_pose7(np.asarray(T, dtype=np.float64))
        return cls(tuple(float(v) for v in p[:3]), tuple(float(v) for v in p[3:]))  # type: ignore[arg-type]

    def matrix(self) -> NDArray[np.float64]:
        return pose7_to_matrix(np.r_[self.position, self.quaternion])

    def to_dict(self) -> dict[str, list[float]]:
        return {"position": list(self.position), "quaternion": list(self.quaternion)}

    @classmethod
    def from_dict(cls, d: Any, field_name: str = "pose") -> "Pose":
        """From ``{"position": [...], "quaternion": [...]}`` or 7 values (x y z qx qy qz qw)."""
        from reachgrasp.scene import parse_pose

        if isinstance(d, dict):
            if "position" not in d or "quaternion" not in d:
                raise ValueError(f"{field_name}: expected 'position' and 'quaternion'")
            v = list(d["position"]) + list(d["quaternion"])
        else:
            v = d
        parse_pose(v, field_name)  # validates (finite, 7 values, non-zero quaternion)
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (7,):
            raise ValueError(f"{field_name}: expected x y z qx qy qz qw")
        q = a[3:] / np.linalg.norm(a[3:])
        return cls(tuple(float(x) for x in a[:3]), tuple(float(x) for x in q))  # type: ignore[arg-type]


@dataclass
class Grasp:
    """One planned grasp, closed on the object."""

    energy: float
    """Annealing energy of the planned (pre-grasp) state; lower is better."""
    pose_in_object: Pose
    """Palm frame in the object frame (``T_object_palm``)."""
    pose_in_base: Pose
    """Palm frame in the robot base frame (``T_base_palm``)."""
    ee_pose: Pose
    """End-effector link pose for the arm (``T_base_ee``)."""
    dofs: list[float]
    """Hand dofs after closing (autograsp)."""
    joint_values: dict[str, float]
    """URDF hand joint values of the closed hand."""
    amplitudes: list[float]
    """Eigengrasp amplitudes of the planned posture (the search variables)."""
    pregrasp_dofs: list[float]
    """Hand dofs of the planned posture, before closing."""
    epsilon: float
    """Ferrari–Canny epsilon (L1, 6-D, torques / object max radius) of the closed grasp; -1 = no force closure."""
    volume: float
    """Volume of the closed grasp's 6-D L1 grasp wrench space."""
    R: float | None
    """Reachability SDF value at ``ee_pose`` (positive = reachable); None without an SDF."""
    in_collision: bool
    """Closed hand in collision with anything (always False for returned grasps)."""
    n_contacts: int = 0
    """Number of real contacts after closing."""
    contact_energy: float | None = None
    potential_energy: float | None = None
    rank: int = 0

    @property
    def reachable(self) -> bool | None:
        return None if self.R is None else bool(self.R > 0)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("pose_in_object", "pose_in_base", "ee_pose"):
            d[k] = getattr(self, k).to_dict()
        d["reachable"] = self.reachable
        return _jsonable(d)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Grasp":
        kw = {k: d[k] for k in d if k in cls.__dataclass_fields__}
        for k in ("pose_in_object", "pose_in_base", "ee_pose"):
            if k in kw:
                kw[k] = Pose.from_dict(kw[k], k)
        return cls(**kw)


@dataclass
class PlanResult:
    """Ranked grasps of one :func:`plan` call, plus run information."""

    grasps: list[Grasp]
    planner: str
    steps: int
    seed: int
    chains: int
    seconds: float
    stats: list[dict[str, Any]] = field(default_factory=list)
    """Per-chain annealing counters (:class:`reachgrasp.grasping.annealing.AnnealStats`)."""
    dropped_in_collision: int = 0
    """Candidates whose closed hand collided (not returned), among those closed."""

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(
            {
                "planner": self.planner,
                "steps": self.steps,
                "seed": self.seed,
                "chains": self.chains,
                "seconds": self.seconds,
                "dropped_in_collision": self.dropped_in_collision,
                "stats": self.stats,
                "grasps": [g.to_dict() for g in self.grasps],
            }
        )


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# -- annealing chains --------------------------------------------------------------------------------------------
def _check_args(planner: str, steps: int, n_grasps: int, chains: int) -> GraspEnergy:
    if planner not in PLANNERS:
        raise ValueError(f"planner: unknown {planner!r}; choose one of {list(PLANNERS)}")
    if not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps: expected an integer >= 0, got {steps!r}")
    if not isinstance(n_grasps, (int, np.integer)) or n_grasps < 1:
        raise ValueError(f"n_grasps: expected an integer >= 1, got {n_grasps!r}")
    if not isinstance(chains, (int, np.integer)) or chains < 1:
        raise ValueError(f"chains: expected an integer >= 1, got {chains!r}")
    return GraspEnergy.for_planner(planner)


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
    progress: Any = None,
    profile: bool = False,
) -> tuple[AnnealResult, SearchEvaluator]:
    """One SA chain on ``scene``; returns the annealing result and the evaluator (for its timers)."""
    ev = SearchEvaluator(scene, energy, profile=profile)
    rng = np.random.default_rng(seed)
    res = anneal(ev, ev.space, steps, rng, _r_obj_mm(scene), params, best_size, progress=progress)
    return res, ev


_FORK_STATE: dict[str, Any] = {}


def _chain_worker(i: int) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]]:
    st = _FORK_STATE
    res, _ = run_chain(st["scene"], st["energy"], st["steps"], st["seeds"][i], st["best_size"], st["params"])
    return res.states, res.energies, res.stats.to_dict()


def _run_chains(
    scene: Any, energy: GraspEnergy, steps: int, seeds: list, best_size: int, params: AnnealParams, progress: bool
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]]]:
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps * len(seeds), desc="annealing", unit="step", file=sys.stderr, leave=False)
    try:
        if len(seeds) == 1:
            res, _ = run_chain(scene, energy, steps, seeds[0], best_size, params, progress=bar.update if bar else None)
            return [(res.states, res.energies, res.stats.to_dict())]
        import multiprocessing as mp

        # Fork shares the loaded scene (coal objects are not picklable); each chain is independent.
        ctx = mp.get_context("fork")
        _FORK_STATE.update(scene=scene, energy=energy, steps=steps, seeds=seeds, best_size=best_size, params=params)
        out: list = [None] * len(seeds)
        n_proc = min(len(seeds), os.cpu_count() or 1)
        with ctx.Pool(n_proc) as pool:
            for i, r in zip(range(len(seeds)), pool.imap(_chain_worker, range(len(seeds)))):
                out[i] = r
                if bar:
                    bar.update(steps)
        return out
    finally:
        _FORK_STATE.clear()
        if bar:
            bar.close()


def _merge(results: Sequence[tuple[NDArray[np.float64], NDArray[np.float64], Any]], n_vars: int, r_obj_mm: float, size: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Union of best lists -> one distinct best list (same rule as within a chain)."""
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


def _close_and_score(scene: Any, states: NDArray[np.float64], energies: NDArray[np.float64], energy: GraspEnergy,
                     n_grasps: int | None = None, reachable_first: bool = False,
                     closure_first: bool = False) -> tuple[list[Grasp], int]:  # fmt: skip
    """Close the hand on candidate states in selection order until ``n_grasps`` are collision-free.

    Selection order: annealing energy ascending; with ``reachable_first`` (SA-Ours) the candidates the SDF calls
    reachable (R > 0) come first, each group by energy. With ``closure_first`` the selected grasps are then
    reordered (stably) so that closed grasps with force closure (epsilon > 0) lead inside each reachability group.
    Returns (grasps in that order, candidates dropped because the closed hand collided)."""
    hand = scene.hand
    if len(states) == 0:
        return [], 0
    T_op = states_to_poses(states, hand.T_palm_approach)
    amps = states[:, 6:]
    pre = np.asarray(hand.dofs_from_amplitudes(amps), dtype=np.float64).reshape(len(states), -1)
    sdf_ok = scene.sdf is not None
    terms = grasp_energy_terms(T_op, pre, scene, hand, scene.sdf if sdf_ok else None, energy if sdf_ok else GraspEnergy("sa-cp"))
    T_bo = np.asarray(scene.T_base_object)
    T_ob = invert_transform(T_bo)
    obj = scene.object
    grasp_obj = _GridClosest(obj)
    com = np.asarray(obj.center_of_mass, dtype=np.float64)
    joint_names = list(getattr(hand, "joint_names", []))
    grasps: list[Grasp] = []
    dropped = 0
    by_reach = reachable_first and sdf_ok
    order = np.argsort(energies, kind="stable")
    if by_reach:
        order = order[np.argsort(~terms.reachable[order], kind="stable")]
    limit = len(states) if n_grasps is None else int(n_grasps)
    for i in order:
        if len(grasps) >= limit:
            break
        T_bp = T_bo @ T_op[i]
        res = hand.autograsp(T_bp, pre[i], scene.world, grasp_obj)
        if bool(res.in_collision):
            dropped += 1
            continue
        closed = np.asarray(res.dofs, dtype=np.float64).ravel()
        cp = np.asarray(res.contact_points_world, dtype=np.float64).reshape(-1, 3)
        # autograsp reports the object's OUTWARD surface normals; the hand pushes along their opposite.
        cn = -np.asarray(res.contact_normals_world, dtype=np.float64).reshape(-1, 3)
        # Quality in the object frame (GraspIt's world = object frame), torques scaled by the max radius.
        cp_o = cp @ T_ob[:3, :3].T + T_ob[:3, 3]
        cn_o = cn @ T_ob[:3, :3].T
        q = grasp_quality(cp_o, cn_o, com, float(obj.max_radius))
        jv = getattr(res, "joint_values", None)
        if jv is None:
            jv = hand.joint_values(closed[None])
        jv = np.asarray(jv, dtype=np.float64).ravel()
        R = float(terms.R[i]) if sdf_ok else None
        grasps.append(
            Grasp(
                energy=float(energies[i]),
                pose_in_object=Pose.from_matrix(T_op[i]),
                pose_in_base=Pose.from_matrix(T_bp),
                ee_pose=Pose.from_matrix(terms.T_base_ee[i]),
                dofs=[float(v) for v in closed],
                joint_values={n: float(v) for n, v in zip(joint_names, jv)},
                amplitudes=[float(v) for v in amps[i]],
                pregrasp_dofs=[float(v) for v in pre[i]],
                epsilon=q.epsilon,
                volume=q.volume,
                R=R,
                in_collision=False,
                n_contacts=len(cp),
                contact_energy=float(terms.contact[i]),
                potential_energy=None if math.isnan(terms.potential[i]) else float(terms.potential[i]),
            )
        )
    if closure_first:  # stable: keeps the reachable-first groups and the energy order inside each
        grasps.sort(key=lambda g: (by_reach and not g.reachable, g.epsilon <= 0.0))
    for r, g in enumerate(grasps):
        g.rank = r
    return grasps, dropped


def plan(
    scene: Any,
    planner: str = "sa-ours",
    steps: int = 10000,
    n_grasps: int = 20,
    seed: int = 0,
    chains: int = 1,
    progress: bool = False,
    params: AnnealParams = ANNEAL_DEFAULT,
    candidates: int | None = None,
    reachable_first: bool = True,
    closure_first: bool = True,
) -> PlanResult:
    """Plan grasps on ``scene`` with ``planner`` ("sa-ours" or "sa-cp").

    ``steps`` SA iterations per chain (the paper's 10K / 40K); ``n_grasps`` = grasps returned (GraspIt: 20);
    ``chains`` independent chains in parallel processes with seeds derived from ``seed``
    (``SeedSequence(seed).spawn(chains)``), merged into one list. Deterministic for given inputs.

    The annealer keeps a best list of ``candidates`` distinct states (default ``3 * n_grasps``; GraspIt keeps
    exactly ``n_grasps``, pass ``candidates=n_grasps`` for that). The hand is closed on them in selection order
    until ``n_grasps`` are collision-free, so a closed hand that collides does not shorten the list. Selection
    order is the annealing energy; for SA-Ours with ``reachable_first`` the states the SDF calls reachable
    (R > 0) go first, each group by energy. With ``closure_first`` the returned grasps whose closed hand has force
    closure (6-D epsilon > 0) then lead inside each group (the energy rates the pre-grasp posture; closing decides
    whether the real contacts hold). ``candidates=n_grasps, reachable_first=False, closure_first=False`` is
    GraspIt!'s behaviour: the 20-state best list by energy. Returned grasps are closed (autograsp) and
    collision-free, ``rank`` = position in the list.
    """
    energy = _check_args(planner, steps, n_grasps, chains)
    if candidates is None:
        candidates = 3 * int(n_grasps)
    if not isinstance(candidates, (int, np.integer)) or candidates < n_grasps:
        raise ValueError(f"candidates: expected an integer >= n_grasps ({n_grasps}), got {candidates!r}")
    if energy.needs_sdf and scene.sdf is None:
        raise ValueError("planner: 'sa-ours' needs a reachability SDF (the scene has none)")
    t0 = time.perf_counter()
    seeds = np.random.SeedSequence(int(seed)).spawn(int(chains))
    results = _run_chains(scene, energy, int(steps), seeds, int(candidates), params, progress)
    space = SearchSpace.axis_angle(scene.hand.amp_lower, scene.hand.amp_upper)
    X, E = _merge(results, space.n_vars, _r_obj_mm(scene), int(candidates))
    grasps, dropped = _close_and_score(scene, X, E, energy, int(n_grasps), reachable_first and energy.needs_sdf, closure_first)
    return PlanResult(
        grasps=grasps,
        planner=planner,
        steps=int(steps),
        seed=int(seed),
        chains=int(chains),
        seconds=time.perf_counter() - t0,
        stats=[r[2] for r in results],
        dropped_in_collision=dropped,
    )


# -- ranking -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RankedGrasp:
    """A given grasp scored by :func:`rank`; ``index`` points into the input list."""

    index: int
    energy: float
    R: float | None
    reachable: bool | None
    force_closure: bool
    contact_energy: float
    potential_energy: float | None
    ee_pose: Pose

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ee_pose"] = self.ee_pose.to_dict()
        return _jsonable(d)


def _grasp_arrays(hand: Any, grasps: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Grasp list -> (T_object_palm (N, 4, 4), dofs (N, n_dof)).

    Accepts a ``(T_object_palm, dofs)`` tuple of arrays, or a sequence of :class:`Grasp` / dicts with
    ``pose_in_object`` (``{"position", "quaternion"}`` or 7 values) and ``dofs`` (else ``amplitudes``).
    """
    if isinstance(grasps, tuple) and len(grasps) == 2 and isinstance(grasps[0], np.ndarray):
        T = np.asarray(grasps[0], dtype=np.float64).reshape(-1, 4, 4)
        q = np.asarray(grasps[1], dtype=np.float64).reshape(len(T), -1)
        return T, q
    poses = np.empty((len(grasps), 7))
    dofs = []
    for i, g in enumerate(grasps):
        if isinstance(g, Grasp):
            poses[i] = np.r_[g.pose_in_object.position, g.pose_in_object.quaternion]
            dofs.append(g.dofs)
            continue
        if not isinstance(g, dict):
            raise ValueError(f"grasps[{i}]: expected a Grasp or a dict, got {type(g).__name__}")
        if "pose_in_object" not in g:
            raise ValueError(f"grasps[{i}].pose_in_object: required field is missing")
        p = g["pose_in_object"]
        v = (list(p["position"]) + list(p["quaternion"])) if isinstance(p, dict) else list(p)
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError, KeyError):
            raise ValueError(f"grasps[{i}].pose_in_object: expected 7 numbers") from None
        if a.shape != (7,) or not np.all(np.isfinite(a)) or np.linalg.norm(a[3:]) < 1e-9:
            raise ValueError(f"grasps[{i}].pose_in_object: expected finite x y z qx qy qz qw with a non-zero quaternion")
        poses[i] = a
        if "dofs" in g:
            dofs.append(g["dofs"])
        elif "amplitudes" in g:
            dofs.append(np.asarray(hand.dofs_from_amplitudes(np.asarray(g["amplitudes"], dtype=np.float64)[None])).ravel())
        else:
            raise ValueError(f"grasps[{i}]: give 'dofs' or 'amplitudes'")
    q = np.asarray(dofs, dtype=np.float64).reshape(len(poses), -1) if len(poses) else np.zeros((0, int(hand.n_dof)))
    if q.shape[1] != int(hand.n_dof):
        raise ValueError(f"grasps: dofs must have {hand.n_dof} values, got {q.shape[1]}")
    return pose7_to_matrix(poses) if len(poses) else np.zeros((0, 4, 4)), q


def rank(
    scene: Any,
    grasps: Any,
    reachable_only: bool = False,
    energy: GraspEnergy | str = "sa-ours",
) -> list[RankedGrasp]:
    """Score and sort given grasps by ``energy`` (default SA-Ours), ascending; batched over all grasps.

    ``grasps``: see :func:`_grasp_arrays` (Grasp objects, dicts, or ``(T_object_palm, dofs)`` arrays). With
    ``reachable_only`` grasps with R <= 0 are dropped. Collisions are not checked.
    """
    en = GraspEnergy.for_planner(energy) if isinstance(energy, str) else energy
    T_op, q = _grasp_arrays(scene.hand, grasps)
    if len(T_op) == 0:
        return []
    if en.needs_sdf and scene.sdf is None:
        raise ValueError("rank: SA-Ours energy needs a reachability SDF (the scene has none)")
    terms = grasp_energy_terms(T_op, q, scene, scene.hand, scene.sdf, en)
    has_R = scene.sdf is not None
    order = np.argsort(terms.energy, kind="stable")
    if reachable_only:
        if not has_R:
            raise ValueError("rank: reachable_only needs a reachability SDF (the scene has none)")
        order = order[terms.R[order] > 0]
    pose7 = matrix_to_pose7(terms.T_base_ee[order])
    out = []
    fc = terms.force_closure
    for j, i in enumerate(order):
        pe = terms.potential[i]
        out.append(
            RankedGrasp(
                index=int(i),
                energy=float(terms.energy[i]),
                R=float(terms.R[i]) if has_R else None,
                reachable=bool(terms.R[i] > 0) if has_R else None,
                force_closure=bool(fc[i]),
                contact_energy=float(terms.contact[i]),
                potential_energy=None if math.isnan(pe) else float(pe),
                ee_pose=Pose(tuple(pose7[j, :3].tolist()), tuple(pose7[j, 3:].tolist())),  # type: ignore[arg-type]
            )
        )
    return out
