"""The evaluation matrix: scenes x planners x steps x seeds, in parallel processes, resumable.

One **run** = one scene, planner, number of annealing steps and seed:

1. plan 20 grasps (:func:`reachgrasp.grasping.planner.plan`) and time it (``plan_seconds``; for the embedded planners the
   obstacle embedding is timed separately as ``embed_seconds`` and done once per scene and mode);
2. **reachable fraction**: the fraction of the returned grasps with a collision-free IK solution in the full scene
   (:func:`reachgrasp.evaluation.ground_truth.grasp_ik`; 0 if the planner returned no grasp);
3. **plan attempts**: the grasps in the planner's order (as returned: SDF-reachable first for SA-Ours, closed force closure first, then annealing energy) are tried one by one: a
   grasp without IK is a failed attempt; otherwise an arm motion from ``robot.home`` to its IK solution is planned
   (:func:`reachgrasp.evaluation.motion.plan_arm_motion`, RRT-Connect, per-attempt time limit). ``attempts`` =
   number tried up to and including the first success; None if none succeeded within ``max_attempts`` (all the
   grasps by default) -- ``attempts_tried`` then says how many were tried;
4. **independent check**: every returned grasp is also solved by TRAC-IK with the same collision checks
   (:func:`reachgrasp.evaluation.tracik_check.cross_check`); the record keeps both verdicts per grasp
   (``ik_verdicts``, ``tracik_verdicts``) and their disagreement (``ik_only``: the evaluation's IK verified it,
   TRAC-IK did not; ``tracik_only``: the reverse). ``tracik_status`` is ``"ok"``, ``"unavailable"`` (pytracik not
   installed: no verdicts, never counted as agreement), ``"off"`` or ``"error: ..."``;
5. **lift success** of the first valid grasp (:func:`reachgrasp.evaluation.lift.simulate_lift`, MuJoCo,
   free-floating hand, the object's YCB mass); None when no grasp was valid. The lifted grasp is kept in the record
   (``lift_grasp``, the Grasp model as JSON), so that a changed simulation can re-lift it without planning again.

Planners: ``sa-cp`` (GraspIt contacts + potential), ``sa-ours`` (the shipped SDF), ``sa-ours-embedded`` (the
scene's obstacles embedded in the SDF, the paper's mode: grid positions inside an obstacle grown by
``robot.config.hand_radius``), ``sa-ours-hand`` / ``sa-ours-arm`` (hand-aware / arm-aware embeddings of
:func:`reachgrasp.reachability.sdf.embed_obstacles`), each with the core's fallback to a milder embedding where it
would leave too few approaches to the target (the record's ``embedding_used``). Embedded obstacles = the scene's obstacles (for the Staubli-Barrett the
table and walls are the robot's static environment, already in its shipped space); ``reachgrasp`` (the project's planner:
SA-Ours on the shipped SDF, every returned grasp closed and its arm verified by collision-free IK in the scene).

Records go to ``<out>/runs.jsonl``, one JSON line per finished run, written by the parent process as runs finish;
the key is (scene name, planner, steps, seed). A rerun skips keys already present with the same scene hash
(a changed scene is run again); runs that ended with an ``error`` are retried. The last record of a key wins.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import traceback
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from reachgrasp.evaluation.scenes import SceneEntry
from reachgrasp.grasping.autograsp import CONTACT_MODEL

__all__ = [
    "PLANNERS",
    "DEFAULT_PLANNERS",
    "EMBED_MODES",
    "EvalSettings",
    "contact_model_of",
    "Backends",
    "RunKey",
    "run_one",
    "run_matrix",
    "read_records",
    "matrix_keys",
    "RUNS_FILE",
]

PLANNERS = ("sa-cp", "sa-ours", "sa-ours-embedded", "sa-ours-hand", "sa-ours-arm", "reachgrasp", "reachgrasp-embedded")
DEFAULT_PLANNERS = ("sa-cp", "sa-ours", "sa-ours-embedded", "reachgrasp")  # the baselines beside the new one
EMBED_MODES = {"sa-ours-embedded": "paper", "sa-ours-hand": "hand", "sa-ours-arm": "arm", "reachgrasp-embedded": "paper"}
"""Planner name -> :func:`reachgrasp.reachability.sdf.embed_obstacles` mode."""
RUNS_FILE = "runs.jsonl"
RECORD_VERSION = 1


def base_planner(planner: str) -> str:
    """The core planner a matrix planner runs: ``sa-cp``, ``sa-ours`` (also the embedded variants) or
    ``reachgrasp`` (SA-Ours + closing and IK verification of every returned grasp; ``reachgrasp`` on the shipped
    SDF, ``reachgrasp-embedded`` on the paper's embedding with its fallback)."""
    if planner.startswith("reachgrasp"):
        return "reachgrasp"
    return planner if planner == "sa-cp" else "sa-ours"


@dataclass(frozen=True)
class EvalSettings:
    """Per-run settings (recorded in every run)."""

    n_grasps: int = 20
    max_attempts: int | None = None
    """Motion-planning attempts per run before giving up (None: every returned grasp)."""
    motion_time_limit: float = 3.0
    """RRT-Connect time limit per attempt (s)."""
    lift: bool = True
    lift_height: float = 0.10
    hold_seconds: float = 1.0
    cross_check: bool = True
    """Also solve every returned grasp with TRAC-IK (when pytracik is installed)."""
    contact_model: str = CONTACT_MODEL
    """The closed-hand contact model the run's force closure is judged in (recorded; not a choice)."""
    plan_options: dict[str, Any] = field(default_factory=dict)
    """Further :class:`~reachgrasp.models.PlanRequest` fields every ``plan()`` gets (e.g. ``{"antipodal": True}``)."""
    plan_with_mass: bool = False
    """Give ``plan()`` the object's mass (``object_mass_kg``, the mass the lift uses)."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("plan_options", "plan_with_mass"):  # recorded only when set: earlier records read the same
            if not d[k]:
                del d[k]
        return d


EARLIER_CONTACT_MODEL = "point-normal"
"""The contact model of run records and labels that record none (written before models were recorded)."""


def contact_model_of(entry: dict[str, Any]) -> str:
    """The closed-hand contact model a run record or a feasibility label was made with (its ``settings``)."""
    settings = entry.get("settings")
    model = settings.get("contact_model") if isinstance(settings, dict) else None
    return str(model) if model else EARLIER_CONTACT_MODEL


@dataclass(frozen=True)
class RunKey:
    scene: str
    planner: str
    steps: int
    seed: int

    @property
    def id(self) -> str:
        return f"{self.scene}|{self.planner}|{self.steps}|{self.seed}"

    @classmethod
    def of(cls, rec: dict[str, Any]) -> "RunKey":
        return cls(str(rec["scene"]), str(rec["planner"]), int(rec["steps"]), int(rec["seed"]))


# -- backends (real ones imported lazily; tests pass fakes) -------------------------------------------------------
def _real_build_scene(spec: SceneEntry) -> Any:
    from reachgrasp.evaluation.scenes import build_scene

    return build_scene(spec)


def _real_plan(scene: Any, planner: str, steps: int, n_grasps: int, seed: int, **options: Any) -> Any:
    from reachgrasp.grasping.planner import plan

    return plan(scene, planner=planner, steps=steps, n_grasps=n_grasps, seed=seed, **options)


def _real_grasp_ik(scene: Any, grasps: Sequence[Any]) -> list[Any]:
    from reachgrasp.evaluation.ground_truth import grasp_ik

    return grasp_ik(scene, grasps)


def _real_cross_check(scene: Any, grasps: Sequence[Any]) -> list[Any] | None:
    from reachgrasp.evaluation.tracik_check import cross_check

    return cross_check(scene, grasps)


def _real_motion(scene: Any, grasp: Any, q_start: Any, q_goal: Any, time_limit: float, seed: int) -> Any:
    """Home -> the grasp's IK solution; the hand travels open and may touch the object only near the goal, where
    it is checked closed at the grasp's DOFs (as in the ground truth)."""
    from reachgrasp.kinematics.robot_world import object_pieces
    from reachgrasp.evaluation.motion import plan_arm_motion

    return plan_arm_motion(scene.robot, q_start, q_goal, scene.obstacles, object_geometry=object_pieces(scene),
                           time_limit=time_limit, seed=seed, goal_hand_dofs=np.asarray(grasp.dofs, dtype=np.float64),
                           hand=scene.hand)  # fmt: skip


def _real_lift(scene: Any, grasp: Any, mass_kg: float, lift_height: float, hold_seconds: float, seed: int) -> Any:
    from reachgrasp.evaluation.lift import simulate_lift

    return simulate_lift(scene, grasp, mass_kg, lift_height=lift_height, hold_seconds=hold_seconds, seed=seed)


def _real_mass(spec: SceneEntry) -> float:
    from reachgrasp.evaluation.lift import ycb_mass

    return float(ycb_mass(spec.mesh_path))


def _real_embed(scene: Any, mode: str) -> Any:
    return embedded_sdf(scene, mode)


@dataclass(frozen=True)
class Backends:
    """The functions a run calls (module-level functions, so they pickle to spawned workers)."""

    build_scene: Callable[[SceneEntry], Any] = _real_build_scene
    plan: Callable[..., Any] = _real_plan
    grasp_ik: Callable[[Any, Sequence[Any]], list[Any]] = _real_grasp_ik
    motion: Callable[..., Any] = _real_motion
    lift: Callable[..., Any] = _real_lift
    mass: Callable[[SceneEntry], float] = _real_mass
    embed: Callable[[Any, str], Any] = _real_embed
    cross_check: Callable[[Any, Sequence[Any]], list[Any] | None] = _real_cross_check
    """Per-grasp verdicts of an independent solver (items with ``.success``, ``.reason``), None if unavailable."""


def embedded_sdf(scene: Any, mode: str) -> Any:
    """The scene's SDF with its obstacles embedded (``mode``: paper / hand / arm), by the core's
    :func:`reachgrasp.reachability.scene_field.scene_sdf`; embedded obstacles = the scene's obstacles."""
    from reachgrasp.reachability.scene_field import scene_sdf

    return scene_sdf(scene, mode)


# -- one run ------------------------------------------------------------------------------------------------------
class SceneCache:
    """Per-process cache: scene name -> (scene hash, Scene, {planner: (sdf, embed seconds)}); keeps the last few."""

    def __init__(self, backends: Backends, size: int = 4) -> None:
        self.backends, self.size = backends, size
        self._d: OrderedDict[str, tuple[str, Any, dict[str, tuple[Any, float]]]] = OrderedDict()

    def get(self, spec: SceneEntry) -> tuple[Any, dict[str, tuple[Any, float]]]:
        h = spec.hash
        hit = self._d.get(spec.name)
        if hit is None or hit[0] != h:
            scene = self.backends.build_scene(spec)
            hit = (h, scene, {"": (getattr(scene, "sdf", None), 0.0)})  # "": the scene's own (unembedded) SDF
            self._d[spec.name] = hit
            while len(self._d) > self.size:
                self._d.popitem(last=False)
        self._d.move_to_end(spec.name)
        return hit[1], hit[2]

    def sdf_for(self, spec: SceneEntry, planner: str) -> tuple[Any, Any, float]:
        """(scene, SDF to plan with, embedding seconds) -- the embedding is computed once per scene and mode."""
        scene, sdfs = self.get(spec)
        scene.sdf = sdfs[""][0]  # embed from the unembedded field
        if planner not in EMBED_MODES:
            return scene, sdfs[""][0], 0.0
        if planner not in sdfs:
            t0 = time.perf_counter()
            sdf = self.backends.embed(scene, EMBED_MODES[planner])
            sdfs[planner] = (sdf, time.perf_counter() - t0)
        return scene, sdfs[planner][0], sdfs[planner][1]


def _ik_ok(r: Any) -> tuple[bool, Any, str]:
    """(success, q, reason) from a grasp_ik item (GroundTruthIK or anything with .success / .q)."""
    ok = bool(getattr(r, "success", False))
    return ok, getattr(r, "q", None) if ok else None, str(getattr(r, "reason", "ok" if ok else "fail"))


def _as_float(x: Any) -> float | None:
    if x is None:
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def run_one(spec: SceneEntry, planner: str, steps: int, seed: int, settings: EvalSettings, cache: SceneCache,
            robot_name: str = "") -> dict[str, Any]:  # fmt: skip
    """One run -> its record (module docstring). Exceptions are caught into ``error`` (the run is retried later)."""
    b = cache.backends
    t_start = time.perf_counter()
    rec: dict[str, Any] = {
        "scene": spec.name, "scene_index": spec.index, "scene_hash": spec.hash, "kind": spec.kind,
        "object": spec.object_id, "robot": robot_name or spec.robot, "planner": planner, "steps": int(steps),
        "seed": int(seed), "version": RECORD_VERSION, "settings": settings.to_dict(), "error": None,
    }  # fmt: skip
    try:
        scene, sdf, embed_s = cache.sdf_for(spec, planner)
        rec["embed_seconds"] = embed_s
        if planner in EMBED_MODES:  # the embedding after any fallback (the base field itself: none)
            choice = getattr(sdf, "embedding_choice", None)
            rec["embedding_used"] = choice.used if choice is not None else (
                "none" if sdf is getattr(scene, "base_sdf", None) else EMBED_MODES[planner])
        # The cached Scene is reused by later runs: always set the SDF this run plans with (sa-cp keeps the
        # unembedded one, which only feeds the reported R of its grasps).
        scene.sdf = sdf
        t0 = time.perf_counter()
        options = dict(settings.plan_options)
        if settings.plan_with_mass:
            options["object_mass_kg"] = b.mass(spec)
        res = b.plan(scene, base_planner(planner), int(steps), settings.n_grasps, int(seed), **options)
        rec["plan_seconds"] = time.perf_counter() - t0
        grasps = list(res.grasps)
        rec["n_grasps"] = len(grasps)
        rec["dropped_in_collision"] = int(getattr(res, "dropped_in_collision", 0))
        Rs = [g.R for g in grasps if getattr(g, "R", None) is not None]
        rec["sdf_reachable"] = (sum(r > 0 for r in Rs) / len(Rs)) if Rs else None
        rec["mean_epsilon"] = float(np.mean([g.epsilon or 0.0 for g in grasps])) if grasps else None
        rec["force_closure"] = (sum(bool(g.force_closure) for g in grasps) / len(grasps)) if grasps else None
        # 2. ground truth
        t0 = time.perf_counter()
        gt = b.grasp_ik(scene, grasps) if grasps else []
        rec["ik_seconds"] = time.perf_counter() - t0
        oks = [_ik_ok(r) for r in gt]
        n_ok = sum(o[0] for o in oks)
        rec["n_reachable"] = n_ok
        rec["reachable_fraction"] = n_ok / len(grasps) if grasps else 0.0
        reasons: dict[str, int] = {}
        for o in oks:
            reasons[o[2]] = reasons.get(o[2], 0) + 1
        rec["ik_reasons"] = reasons
        rec["reachable_ranks"] = [i for i, o in enumerate(oks) if o[0]]
        rec["ik_verdicts"] = [bool(o[0]) for o in oks]
        rec["fc_verdicts"] = [bool(getattr(g, "force_closure", False)) for g in grasps]
        rec["n_feasible"] = sum(a and f for a, f in zip(rec["ik_verdicts"], rec["fc_verdicts"]))
        rec.update(independent_check(scene, grasps, rec["ik_verdicts"], b, settings.cross_check))
        # 3. plan attempts
        cap = len(grasps) if settings.max_attempts is None else min(len(grasps), settings.max_attempts)
        t0 = time.perf_counter()
        attempts, tried, valid = None, 0, None
        motion_fail = 0
        for k in range(cap):
            tried = k + 1
            ok, q, _ = oks[k]
            if not ok:
                continue
            m = b.motion(scene, grasps[k], np.asarray(scene.robot.home, dtype=np.float64),
                         np.asarray(q, dtype=np.float64), settings.motion_time_limit, int(seed) * 1000 + k)  # fmt: skip
            if bool(getattr(m, "success", False)):
                attempts, valid = k + 1, k
                break
            motion_fail += 1
        rec["motion_seconds"] = time.perf_counter() - t0
        rec["attempts"] = attempts
        rec["attempts_tried"] = tried
        rec["attempts_cap"] = cap
        rec["motion_failures"] = motion_fail
        rec["plan_found"] = attempts is not None
        rec["first_valid_rank"] = valid
        # 4. lift
        rec["lift_success"] = None
        rec["lift_rise_m"] = None
        rec["lift_seconds"] = 0.0
        if settings.lift and valid is not None:
            t0 = time.perf_counter()
            mass = b.mass(spec)
            lr = b.lift(scene, grasps[valid], mass, settings.lift_height, settings.hold_seconds, int(seed))
            rec["lift_seconds"] = time.perf_counter() - t0
            rec["mass_kg"] = mass
            rec["lift_success"] = bool(getattr(lr, "success", False))
            rec["lift_rise_m"] = _as_float(getattr(lr, "object_rise_m", None))
            rec["lift_slip_m"] = _as_float(getattr(lr, "slip_m", None))
            dump = getattr(grasps[valid], "model_dump", None)
            if dump is not None:  # the lifted grasp itself, so a change of the simulation can re-lift it
                rec["lift_grasp"] = dump(mode="json")
    except Exception as e:  # a failing run must not kill the matrix: record it, retry on the next invocation
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc(limit=6)
    rec["total_seconds"] = time.perf_counter() - t_start
    return rec


def independent_check(scene: Any, grasps: Sequence[Any], ik_verdicts: Sequence[bool], b: Backends,
                      enabled: bool = True) -> dict[str, Any]:  # fmt: skip
    """The TRAC-IK fields of a record (module docstring, step 4). A failing check does not fail the run: it is
    recorded as ``tracik_status = "error: ..."`` with no verdicts."""
    out: dict[str, Any] = {"tracik_status": "off", "tracik_verdicts": None, "tracik_reasons": None,
                           "n_reachable_tracik": None, "reachable_fraction_tracik": None, "ik_only": None,
                           "tracik_only": None, "tracik_seconds": 0.0}  # fmt: skip
    if not enabled:
        return out
    t0 = time.perf_counter()
    try:
        verdicts = b.cross_check(scene, grasps)
    except Exception as e:  # the check is a second opinion; its failure is reported, the run's numbers stand
        out["tracik_status"] = f"error: {type(e).__name__}: {e}"
        return out
    out["tracik_seconds"] = time.perf_counter() - t0
    if verdicts is None:
        out["tracik_status"] = "unavailable"
        return out
    tv = [bool(getattr(v, "success", False)) for v in verdicts]
    if len(tv) != len(ik_verdicts):
        out["tracik_status"] = f"error: {len(tv)} verdicts for {len(ik_verdicts)} grasps"
        return out
    reasons: dict[str, int] = {}
    for v in verdicts:
        r = str(getattr(v, "reason", "ok" if getattr(v, "success", False) else "fail"))
        reasons[r] = reasons.get(r, 0) + 1
    out.update(tracik_status="ok", tracik_verdicts=tv, tracik_reasons=reasons, n_reachable_tracik=sum(tv),
               reachable_fraction_tracik=(sum(tv) / len(tv)) if tv else 0.0,
               ik_only=sum(a and not t for a, t in zip(ik_verdicts, tv)),
               tracik_only=sum(t and not a for a, t in zip(ik_verdicts, tv)))  # fmt: skip
    return out


# -- records ------------------------------------------------------------------------------------------------------
def read_records(out_dir: str | Path) -> dict[str, dict[str, Any]]:
    """``runs.jsonl`` -> {key id: record}; the last line of a key wins; unreadable lines (a run killed mid-write)
    are skipped."""
    p = Path(out_dir) / RUNS_FILE
    out: dict[str, dict[str, Any]] = {}
    if not p.is_file():
        return out
    for line in p.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
            out[RunKey.of(rec).id] = rec
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _append(path: Path, rec: dict[str, Any]) -> None:
    line = json.dumps(rec, default=_json_default, allow_nan=False)
    with open(path, "a") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _clean(rec: dict[str, Any]) -> dict[str, Any]:
    """NaN / inf -> None (JSON lines stay strict)."""

    def c(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: c(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [c(x) for x in v]
        if isinstance(v, np.generic):
            return c(v.item())
        return v

    return c(rec)


def matrix_keys(specs: Sequence[SceneEntry], planners: Sequence[str], steps: Sequence[int], seeds: Sequence[int]) -> list[tuple[SceneEntry, RunKey]]:
    """All runs of the matrix, ordered scene-major (a worker reuses its loaded scene and embedded SDFs)."""
    return [(s, RunKey(s.name, p, int(n), int(sd))) for s in specs for p in planners for n in steps for sd in seeds]


def is_done(rec: dict[str, Any] | None, spec: SceneEntry) -> bool:
    return rec is not None and rec.get("error") is None and rec.get("scene_hash") == spec.hash


# -- workers ------------------------------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(robot_name: str, backends: Backends) -> None:
    # One robot model per worker process (load_robot caches it; scenes reuse it).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if backends.build_scene is _real_build_scene:
        from reachgrasp.resources import load_robot

        load_robot(robot_name)
    _WORKER["cache"] = SceneCache(backends)
    _WORKER["robot"] = robot_name


def _worker_run(spec: SceneEntry, planner: str, steps: int, seed: int, settings: EvalSettings) -> dict[str, Any]:
    return run_one(spec, planner, steps, seed, settings, _WORKER["cache"], _WORKER["robot"])


def run_matrix(
    specs: Sequence[SceneEntry],
    robot: str,
    planners: Sequence[str],
    steps: Sequence[int],
    seeds: Sequence[int],
    out_dir: str | Path,
    workers: int = 1,
    settings: EvalSettings = EvalSettings(),
    backends: Backends = Backends(),
    progress: bool = True,
    start_method: str = "spawn",
) -> dict[str, Any]:
    """Run every missing run of the matrix, appending records to ``<out_dir>/runs.jsonl``.

    Returns ``{"total": n, "skipped": n already done, "ran": n, "errors": n, "seconds": s}``.
    """
    for p in planners:
        if p not in PLANNERS:
            raise ValueError(f"planner: unknown {p!r}; choose from {list(PLANNERS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RUNS_FILE
    done = read_records(out)
    todo = [(s, k) for s, k in matrix_keys(specs, planners, steps, seeds) if not is_done(done.get(k.id), s)]
    total = len(specs) * len(planners) * len(steps) * len(seeds)
    t0 = time.perf_counter()
    n_err = 0
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"eval {robot}", unit="run", file=sys.stderr, dynamic_ncols=True, smoothing=0.05)
    try:
        if workers <= 1 or len(todo) <= 1:
            cache = SceneCache(backends)
            for s, k in todo:
                rec = _clean(run_one(s, k.planner, k.steps, k.seed, settings, cache, robot))
                _append(path, rec)
                n_err += rec["error"] is not None
                if bar:
                    bar.update(1)
                    bar.set_postfix_str(f"{k.scene} {k.planner} {k.steps}", refresh=False)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = mp.get_context(start_method)
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                     initargs=(robot, backends)) as ex:  # fmt: skip
                futs = {ex.submit(_worker_run, s, k.planner, k.steps, k.seed, settings): k for s, k in todo}
                for f in as_completed(futs):
                    k = futs[f]
                    try:
                        rec = _clean(f.result())
                    except Exception as e:  # worker died (e.g. killed): record, retry next time
                        rec = {**asdict(k), "error": f"{type(e).__name__}: {e}", "scene_hash": None}
                    _append(path, rec)
                    n_err += rec.get("error") is not None
                    if bar:
                        bar.update(1)
                        bar.set_postfix_str(f"{k.scene} {k.planner} {k.steps}", refresh=False)
    finally:
        if bar:
            bar.close()
    return {"total": total, "skipped": total - len(todo), "ran": len(todo), "errors": n_err,
            "seconds": time.perf_counter() - t0}  # fmt: skip
