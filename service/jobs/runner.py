"""What runs inside a runner process: warm-up, plan jobs, mesh preparation, ranking, slice images.

Each runner process holds one :class:`reachgrasp.Resources` (robots, base SDFs, prepared objects) for its life.
Progress and the stop request cross the process boundary as two small files in ``run/<job_id>/`` of the data
directory (:class:`service.storage.Storage`): the runner writes ``progress.json`` atomically (at most every
0.2 s and on each phase change) and ``should_stop`` is one ``stat`` of ``stop``. That needs no extra server
process (as a ``multiprocessing.Manager`` would), survives a runner crash without leaving a lock, and works the
same under ``spawn`` and ``forkserver``. Every function returns plain data (never raises across the boundary:
the core's exception classes do not all pickle).
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable

from workers import calls, robot_build

from workers.problems import core_problem as _core_problem, internal_problem, problem as _problem

from ..storage import Storage, atomic_write

__all__ = ["init_runner", "warm", "run_plan", "prepare_mesh", "rank", "reachability_png",
           "build_reachability_chunk", "assemble_reachability"]

log = logging.getLogger("service.runner")

_STATE: dict[str, Any] = {}
PROGRESS_EVERY_S = 0.2


def init_runner(data_dir: str, robots: list[str]) -> None:
    """Process initializer: open the data directory, load robots and compile the kernels once.

    Object distance fields are kept by the core's own disk cache (``$REACHGRASP_CACHE``, see
    :func:`reachgrasp.data.cache_dir`): cache, not user data, rebuilt from the stored mesh on a miss."""
    import reachgrasp

    robot_build.use_robots_dir(data_dir)
    _STATE["storage"] = Storage(data_dir)
    _STATE["resources"] = reachgrasp.Resources()
    t = time.perf_counter()
    reachgrasp.warmup(list(robots), resources=_STATE["resources"])  # kernels compiled, robots loaded
    for name in robots:  # the base fields scene keys and plans use
        _STATE["resources"].base_sdf(_STATE["resources"].robot(name))
    _STATE["warmup"] = {"pid": os.getpid(), "seconds": time.perf_counter() - t, "robots": list(robots)}
    _STATE["storage"].mark_warm(os.getpid(), _STATE["warmup"])


def warm() -> dict[str, Any]:
    """A no-op task: returns once this process's initializer finished (its warm-up report)."""
    return dict(_STATE["warmup"])


def _storage() -> Storage:
    return _STATE["storage"]


def _internal(e: BaseException) -> dict[str, Any]:
    return internal_problem(e, "runner", log)


# -- meshes -----------------------------------------------------------------------------------------------------
def _mesh_source(mesh_id: str) -> Any:
    """A stored mesh as the core's resolver answers it: ``(bytes, file_type)``, or a Trimesh scaled to metres."""
    st = _storage()
    meta = st.mesh_meta(mesh_id)
    if meta is None:
        from reachgrasp.errors import ReachgraspError

        raise ReachgraspError("mesh", f"unknown mesh id {mesh_id}")
    data = st.mesh_bytes(mesh_id)
    if float(meta.get("scale", 1.0)) == 1.0:
        return (data, meta["format"])

    from reachgrasp.grasping.objects import load_mesh

    return load_mesh(data, meta["format"], float(meta["scale"]))


def _prepared_object(mesh_id: str) -> Any:
    """The GraspObject of a stored mesh with its distance field built (kept in this runner's memory; the field
    itself is also in the core's disk cache). Marks the mesh prepared in the data directory."""
    import trimesh

    from reachgrasp.grasping.objects import GraspObject

    st = _storage()

    def build() -> Any:
        src = _mesh_source(mesh_id)
        obj = (GraspObject.from_trimesh(src, name=mesh_id[:12]) if isinstance(src, trimesh.Trimesh)
               else GraspObject.from_bytes(src[0], src[1], name=mesh_id[:12]))
        t = time.perf_counter()
        obj.distance_field  # noqa: B018 - builds (or loads from the core's disk cache) the ~5 s field
        obj.collision_geometries  # noqa: B018 - a scan's convex decomposition (disk-cached too)
        marker = st.object_field_path(mesh_id)
        if not marker.is_file():
            atomic_write(marker, json.dumps({"seconds": time.perf_counter() - t}).encode())
        return obj

    return _STATE["resources"].object(("service-object", mesh_id), build)


def prepare_mesh(mesh_id: str) -> dict[str, Any]:
    """Build (or load) a mesh's distance field; ``{"seconds": .., "error": problem | None}``."""
    t = time.perf_counter()
    try:
        _prepared_object(mesh_id)
        return {"seconds": time.perf_counter() - t, "error": None}
    except Exception as e:  # noqa: BLE001 - reported, never raised across the process boundary
        return {"seconds": time.perf_counter() - t, "error": _internal(e)}


def _resolver(spec: Any) -> Callable[[str], Any]:
    target = spec.object.mesh

    def resolve(ref: str) -> Any:
        return _prepared_object(ref) if ref == target else _mesh_source(ref)

    return resolve


# -- scenes and fields ------------------------------------------------------------------------------------------
def _scene(spec: Any) -> tuple[Any, dict[str, Any]]:
    """Build the Scene. Its field comes from this runner's memory, else from the disk cache (``cache/sdf``), else
    the core builds it (obstacles embedded) and it is written to the disk cache. Returns the scene and timings."""
    import reachgrasp
    from reachgrasp.reachability.sdf import ReachabilitySDF

    res, st = _STATE["resources"], _storage()
    timings: dict[str, Any] = {}
    t = time.perf_counter()
    resolve = _resolver(spec)
    resolve(spec.object.mesh)  # the target's distance field first, so its time counts as mesh preparation
    timings["mesh_preparation"] = time.perf_counter() - t
    t = time.perf_counter()
    key, hit, path = None, None, None
    if spec.sdf is not None and spec.embedding != "none" and spec.obstacles:
        robot = res.robot(spec.robot)
        key = reachgrasp.sdf_cache_key(spec, res.base_sdf(robot), robot)
        path = st.sdf_path(key)
        hit = ("key", key) in res.sdfs or path.is_file()
        if path.is_file() and ("key", key) not in res.sdfs:  # seed the core's memory cache from the disk cache
            try:
                res.sdf(key, lambda: ReachabilitySDF.from_bytes(path.read_bytes(), robot))
            except ValueError:  # a corrupt or stale cache entry: the core rebuilds the field
                hit = False
    elif spec.sdf is not None:
        hit = True  # the robot's base field, loaded at warm-up
    scene = reachgrasp.Scene.from_spec(spec, meshes=resolve, resources=res)
    if path is not None and not hit and scene.sdf is not None:
        atomic_write(path, scene.sdf.to_bytes())
    timings.update(sdf=time.perf_counter() - t, sdf_cache_hit=hit)
    return scene, timings


# -- plan jobs --------------------------------------------------------------------------------------------------
def run_plan(job_id: str, spec_json: dict[str, Any], request_json: dict[str, Any], submitted_at: float,
             timeout_s: float) -> dict[str, Any]:
    """Run one plan job; returns its outcome (see :data:`service.jobs.backend.Outcome`)."""
    import reachgrasp
    from reachgrasp.models import PlanRequest, SceneSpec

    st = _storage()
    started = time.time()
    deadline = started + timeout_s
    out: dict[str, Any] = {"started_at": started, "timings": {"queue_wait": max(0.0, started - submitted_at)}}
    last = {"t": 0.0, "phase": ""}

    def progress(phase: str, fraction: float) -> None:
        now = time.monotonic()
        if phase != last["phase"] or now - last["t"] >= PROGRESS_EVERY_S or fraction >= 1.0:
            last.update(t=now, phase=phase)
            st.put_progress(job_id, {"phase": phase, "fraction": max(0.0, min(1.0, float(fraction))),
                                     "started_at": started, "pid": os.getpid()})

    def should_stop() -> bool:
        return time.time() > deadline or st.stop_requested(job_id)

    def finish(status: str, **kw: Any) -> dict[str, Any]:
        out.update(status=status, finished_at=time.time(), **kw)
        out["timings"]["total"] = out["finished_at"] - submitted_at
        return out

    def stopped() -> dict[str, Any]:
        return finish("interrupted" if st.stop_reason(job_id) == "shutdown" else "cancelled")

    progress("preparing", 0.0)
    if st.stop_requested(job_id):
        return stopped()
    try:
        spec = SceneSpec.model_validate(spec_json)
        request = PlanRequest.model_validate(request_json)
        scene, t = _scene(spec)
        out["timings"].update(t)
        if should_stop():
            raise reachgrasp.PlanCancelled()
        t0 = time.perf_counter()
        result = reachgrasp.plan(scene, request, on_progress=progress, should_stop=should_stop)
        out["timings"]["plan"] = time.perf_counter() - t0
        for k in ("annealing", "closing"):
            if k in result.timings:
                out["timings"][k] = float(result.timings[k])
        progress("done", 1.0)
        return finish("succeeded", result_json=result.model_dump_json())
    except reachgrasp.PlanCancelled:
        if st.stop_requested(job_id):
            return stopped()
        return finish("failed", error=_problem(
            422, f"timeout_s: the job exceeded its time limit of {timeout_s:g} s and was stopped",
            "request.timeout_s", "timeout", "Time limit exceeded"))
    except reachgrasp.ReachgraspError as e:
        return finish("failed", error=_core_problem(e))
    except Exception as e:  # noqa: BLE001 - reported as a failed job
        return finish("failed", error=_internal(e))


# -- synchronous tasks ------------------------------------------------------------------------------------------
def _answer(fn: Any, *args: Any) -> dict[str, Any]:
    """Run a :mod:`workers.calls` task; core errors and anything else become ``{"error": problem}``."""
    import reachgrasp

    try:
        return fn(*args)
    except reachgrasp.ReachgraspError as e:
        return {"error": _core_problem(e)}
    except Exception as e:  # noqa: BLE001
        return {"error": _internal(e)}


def rank(spec_json: dict[str, Any], rank_json: dict[str, Any]) -> dict[str, Any]:
    """Rank grasps on a scene; ``{"ranked": [...]}`` or ``{"error": problem}``."""
    return _answer(calls.rank, _scene, spec_json, rank_json)


def reachability_png(spec_json: dict[str, Any], z: float, roll: float, pitch: float, yaw: float) -> dict[str, Any]:
    """The paper's Fig. 1 cross-section of the scene's field at height ``z`` (m) and one orientation (rad)."""
    return _answer(calls.reachability_png, _scene, spec_json, z, roll, pitch, yaw)


def scene_glb(spec_json: dict[str, Any], result_json: dict[str, Any]) -> dict[str, Any]:
    """A finished plan's scene as one GLB: ``{"glb": bytes}``."""
    return _answer(calls.scene_glb, _scene, spec_json, result_json)


def base_placement(request_json: dict[str, Any], overlay: bool = False) -> dict[str, Any]:
    """Base placement: ``{"result": ..., "png": bytes}``."""
    return _answer(calls.base_placement, _STATE["resources"], _mesh_source, request_json, overlay)


# -- robot builds -----------------------------------------------------------------------------------------------
def build_reachability_chunk(robot: str, chunk_size: int, index: int) -> dict[str, Any]:
    """One chunk of a robot's space into the data directory's chunk cache: ``{"computed", "seconds", "pid"}``."""
    return {**_answer(robot_build.run_chunk, _STATE["resources"], str(_storage().root), robot, chunk_size, index),
            "pid": os.getpid()}


def assemble_reachability(robot: str, chunk_size: int) -> dict[str, Any]:
    """Assemble a robot's finished chunks into its space file: ``{"n_poses", "n_reachable", ...}``."""
    return _answer(robot_build.assemble_space, _STATE["resources"], str(_storage().root), robot, chunk_size)
