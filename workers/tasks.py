"""What a worker process does: warm up once, beat, and run the actors' work (plans, meshes, fields, calls).

One process holds one :class:`reachgrasp.Resources` (robots, base fields, prepared objects) for its life, loaded
and warmed at boot (:func:`boot`), never per job. Scene fields are not kept in the process: every job reads its
field from the Redis cache (:class:`workers.sdf_cache.SDFCache`), so all workers share one copy and a flushed or
corrupt entry is rebuilt once. Job outcomes go to the Redis job store; results to the data directory.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import redis as redis_lib

from . import calls, keys, robot_build
from .broker import beat
from .datadir import DataDir
from .sdf_cache import SDFCache
from .problems import core_problem as _core_problem, problem as _problem
from .problems import internal_problem
from .settings import QUEUE, WorkerSettings
from .store import JobStore
from .stranded import HeldMessages, StrandedSweeper

__all__ = ["boot", "run_plan", "prepare_mesh", "build_scene_sdf", "run_call", "state", "build_reachability_chunk",
           "assemble_reachability"]

log = logging.getLogger("workers")

PROGRESS_EVERY_S = 0.2
STOP_CHECK_EVERY_S = 0.1
RETRY_FOR_S = 600.0  # how long an outcome write waits for Redis to come back
REPLY_TTL_S = 120

_STATE: dict[str, Any] = {}


def state() -> dict[str, Any]:
    """This process's state (``settings``, ``redis``, ``store``, ``cache``, ``data``, ``resources``, ``info``)."""
    if "store" not in _STATE:
        _open(WorkerSettings())
    return _STATE


def _open(settings: WorkerSettings) -> None:
    r = redis_lib.Redis.from_url(settings.redis_url, socket_connect_timeout=2, socket_timeout=10,
                                 health_check_interval=5)
    data = DataDir(settings.data_dir)
    robot_build.use_robots_dir(data.root)  # robots added over HTTP
    # object distance fields: the core's disk cache, by default on the data volume so every host shares them
    os.environ.setdefault("REACHGRASP_CACHE", str(data.core_cache))
    _STATE.update(settings=settings, redis=r, data=data, store=JobStore(r, data),
                  cache=SDFCache(r, settings.sdf_ttl_s, settings.sdf_lock_s, write_behind=True),
                  info={"id": settings.worker_id, "pid": os.getpid(), "host": settings.worker_id.rsplit(":", 1)[0],
                        "warm": False, "robots": [], "started_at": time.time(), "jobs": 0, "job": None})


def _resources() -> Any:
    res = _STATE.get("resources")
    if res is None:
        res = _STATE["resources"] = _job_resources()
    return res


def _job_resources() -> Any:
    """Resources whose scene fields are never kept: ``sdf(key, build)`` answers the field this job read from the
    Redis cache, else builds it (robots, base fields and objects stay cached as usual)."""
    import reachgrasp

    class JobResources(reachgrasp.Resources):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.job_fields: dict[str, Any] = {}

        def sdf(self, key: str, build: Callable[[], Any]) -> Any:
            f = self.job_fields.get(key)
            if f is None:  # kept for this job only (a fallback decision and the scene share one field)
                f = self.job_fields[key] = build()
            return f

    return JobResources()


# -- boot and heartbeat -------------------------------------------------------------------------------------------
def boot(settings: WorkerSettings, broker: Any) -> None:
    """Process start: open the stores, start beating, load the robots and warm up (compile kernels) once."""
    _open(settings)
    threading.Thread(target=_beat_forever, args=(broker,), name="heartbeat", daemon=True).start()
    import reachgrasp

    t = time.perf_counter()
    res = _resources()
    reachgrasp.warmup(list(settings.warmup_robots), resources=res)
    for name in settings.warmup_robots:
        res.base_sdf(res.robot(name))
    _STATE["info"].update(warm=True, robots=list(settings.warmup_robots), warmup_s=time.perf_counter() - t)
    log.info("worker %s warm in %.1f s", settings.worker_id, time.perf_counter() - t)
    _report()
    threading.Thread(target=_warm_meshes_forever, name="mesh-warmer", daemon=True).start()


def _report() -> None:
    s: WorkerSettings = _STATE["settings"]
    _STATE["redis"].set(keys.worker(s.worker_id), json.dumps(_STATE["info"]),
                        px=int(3000 * s.worker_heartbeat_s))


def _beat_forever(broker: Any) -> None:
    s: WorkerSettings = _STATE["settings"]
    every = min(s.worker_heartbeat_s, s.broker_heartbeat_s / 3)
    held = next((m for m in getattr(broker, "middleware", []) if isinstance(m, HeldMessages)), None)
    sweeper = StrandedSweeper(broker, held, QUEUE) if held is not None else None
    while True:
        try:
            beat(broker)
            _report()
            if sweeper is not None:
                sweeper.sweep()
        except Exception as e:  # noqa: BLE001 - Redis away: keep trying; the broker requeues if we stay silent
            log.debug("heartbeat failed: %r", e)
        time.sleep(every)


@contextmanager
def _busy(what: str) -> Iterator[None]:
    """Mark the process busy (``info["job"]``: the heartbeat reports it; the mesh warmer waits) while it runs."""
    _STATE["info"].update(job=what)
    try:
        yield
    finally:
        _STATE["info"].update(job=None)


# -- problems -----------------------------------------------------------------------------------------------------
def _timeout_problem(timeout_s: float, broker: bool = False) -> dict[str, Any]:
    detail = (f"timeout_s: the job exceeded the worker's time limit (timeout_s = {timeout_s:g} s plus a grace) "
              "outside the planner's own checks and was stopped" if broker else
              f"timeout_s: the job exceeded its time limit of {timeout_s:g} s and was stopped")
    return _problem(422, detail, "request.timeout_s", "timeout", "Time limit exceeded")


def _retry(fn: Callable[[], Any], what: str) -> Any:
    """Run a Redis write, waiting (up to RETRY_FOR_S) for Redis to come back if it is away."""
    deadline = time.monotonic() + RETRY_FOR_S
    delay = 0.2
    while True:
        try:
            return fn()
        except (redis_lib.ConnectionError, redis_lib.TimeoutError) as e:
            if time.monotonic() > deadline:
                raise
            log.warning("%s: Redis unreachable (%s); retrying", what, e)
            time.sleep(delay)
            delay = min(2.0, delay * 2)


# -- meshes -------------------------------------------------------------------------------------------------------
def _mesh_source(mesh_id: str) -> Any:
    """A stored mesh as the core's resolver answers it: ``(bytes, file_type)``, or a Trimesh scaled to metres."""
    data: DataDir = _STATE["data"]
    meta = data.mesh_meta(mesh_id)
    if meta is None:
        from reachgrasp.errors import ReachgraspError

        raise ReachgraspError("mesh", f"unknown mesh id {mesh_id}")
    raw = data.mesh_bytes(mesh_id) or b""
    if float(meta.get("scale", 1.0)) == 1.0:
        return (raw, meta["format"])
    from reachgrasp.grasping.objects import load_mesh

    return load_mesh(raw, meta["format"], float(meta["scale"]))


def _object_key(mesh_id: str) -> tuple[str, str]:
    return ("service-object", mesh_id)


PREPARATION_WAIT_S = 300.0
"""Longest a job waits for another live worker's running preparation of its mesh before preparing it itself."""


def _wait_for_preparation(mesh_id: str, limit_s: float = PREPARATION_WAIT_S) -> float:
    """Wait while another live worker prepares ``mesh_id`` (its ``prepare_mesh`` marks ``rg:preparing:<id>``
    ``running:<worker id>``), so that this process then loads the result from the shared cache instead of
    computing it a second time; returns the seconds waited."""
    r, data = _STATE["redis"], _STATE["data"]
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s and not data.is_prepared(mesh_id):
        try:
            v = r.get(keys.preparing(mesh_id))
            holder = v.decode() if isinstance(v, bytes) else v
            if not (holder and holder.startswith("running:")) or holder[8:] == _STATE["settings"].worker_id \
                    or not r.exists(keys.worker(holder[8:])):
                break
        except redis_lib.RedisError:
            break
        time.sleep(0.1)
    return time.monotonic() - t0


def _prepared_object(mesh_id: str, wait: bool = True) -> Any:
    """The GraspObject of a stored mesh with its distance field and collision geometry (process memory; both are
    in the core's disk cache on the data volume, built once per mesh id); marks the mesh prepared and announces it
    (:data:`keys.RECENT_MESHES`) so that every idle worker loads it before a plan needs it. ``wait``: first wait
    for another worker's running preparation of it (:func:`_wait_for_preparation`)."""
    import trimesh

    from reachgrasp.grasping.objects import GraspObject

    def build() -> Any:
        if wait:
            _wait_for_preparation(mesh_id)
        src = _mesh_source(mesh_id)
        obj = (GraspObject.from_trimesh(src, name=mesh_id[:12]) if isinstance(src, trimesh.Trimesh)
               else GraspObject.from_bytes(src[0], src[1], name=mesh_id[:12]))
        t = time.perf_counter()
        obj.distance_field  # noqa: B018 - builds (or loads from the core's disk cache) the field
        obj.collision_geometries  # noqa: B018 - a scan's convex decomposition (disk-cached too)
        _STATE["data"].mark_prepared(mesh_id, time.perf_counter() - t)
        try:
            with _STATE["redis"].pipeline(transaction=True) as p:
                p.zadd(keys.RECENT_MESHES, {mesh_id: time.time()})
                p.zremrangebyrank(keys.RECENT_MESHES, 0, -(WARM_MESHES + 1))
                p.execute()
        except redis_lib.RedisError as e:  # advisory: the other workers then load it on first use
            log.debug("mesh %s not announced: %r", mesh_id, e)
        return obj

    return _resources().object(_object_key(mesh_id), build)


WARM_MESHES = 16
"""The most recently prepared meshes every worker keeps loaded (within the process's object cache)."""
WARM_POLL_S = 0.25


def warm_meshes(limit: int = WARM_MESHES) -> list[str]:
    """Load the most recently prepared meshes this process does not hold yet, while it runs no job (a job that
    needs one meanwhile waits for that load instead of repeating it); returns the mesh ids loaded."""
    res, data = _resources(), _STATE["data"]
    loaded = []
    for raw in _STATE["redis"].zrevrange(keys.RECENT_MESHES, 0, limit - 1):
        mesh_id = raw.decode() if isinstance(raw, bytes) else str(raw)
        if _STATE["info"].get("job") is not None:
            break
        if _object_key(mesh_id) in res.objects or data.mesh_meta(mesh_id) is None:
            continue
        _prepared_object(mesh_id)
        loaded.append(mesh_id)
    return loaded


def _warm_meshes_forever() -> None:
    while True:
        time.sleep(WARM_POLL_S)
        if _STATE["info"].get("job") is not None:
            continue
        try:
            for mesh_id in warm_meshes():
                log.info("worker %s loaded mesh %s", _STATE["settings"].worker_id, mesh_id[:12])
        except Exception as e:  # noqa: BLE001 - Redis away or a mesh that fails to load: a job reports it
            log.debug("mesh warming: %r", e)


def prepare_mesh(mesh_id: str) -> dict[str, Any]:
    """Build (or load) a mesh's distance field; ``{"seconds", "error"}``."""
    st = state()
    t = time.perf_counter()
    try:
        with _busy(f"mesh:{mesh_id}"):
            try:  # jobs that need this mesh meanwhile wait for it instead of preparing it a second time
                st["redis"].set(keys.preparing(mesh_id), f"running:{st['settings'].worker_id}", ex=600)
            except redis_lib.RedisError:
                pass
            _prepared_object(mesh_id, wait=False)
        return {"seconds": time.perf_counter() - t, "error": None}
    except Exception as e:  # noqa: BLE001
        return {"seconds": time.perf_counter() - t, "error": _internal(e)}
    finally:
        try:
            st["redis"].delete(keys.preparing(mesh_id))
        except redis_lib.RedisError:
            pass


def _resolver(spec: Any) -> Callable[[str], Any]:
    target = spec.object.mesh

    def resolve(ref: str) -> Any:
        return _prepared_object(ref) if ref == target else _mesh_source(ref)

    return resolve


# -- scenes and their fields --------------------------------------------------------------------------------------
def _scene(spec: Any) -> tuple[Any, dict[str, Any]]:
    """The Scene of a spec with its field from the Redis cache (built once across workers on a miss); timings."""
    import reachgrasp

    res = _resources()
    res.job_fields.clear()
    try:
        return _scene_of(spec, res)
    finally:
        res.job_fields.clear()  # the scene holds its field; nothing of this job stays in the process


def _scene_of(spec: Any, res: Any) -> tuple[Any, dict[str, Any]]:
    import reachgrasp

    cache = _STATE["cache"]
    timings: dict[str, Any] = {}
    t = time.perf_counter()
    resolve = _resolver(spec)
    resolve(spec.object.mesh)
    timings["mesh_preparation"] = time.perf_counter() - t
    t = time.perf_counter()
    hit: bool | None = None
    if spec.sdf is not None and spec.embedding != "none" and spec.obstacles:
        robot = res.robot(spec.robot)
        key = reachgrasp.sdf_cache_key(spec, res.base_sdf(robot), robot)
        built: dict[str, Any] = {}

        def build() -> Any:
            built["scene"] = reachgrasp.Scene.from_spec(spec, meshes=resolve, resources=res)
            return built["scene"].sdf

        field, hit = _retry(lambda: cache.get_or_build(key, build, robot), "sdf cache")
        scene = built.get("scene")
        if scene is None:
            res.job_fields[key] = field
            scene = reachgrasp.Scene.from_spec(spec, meshes=resolve, resources=res)
    else:
        hit = True if spec.sdf is not None else None  # the robot's base field, loaded at warm-up
        scene = reachgrasp.Scene.from_spec(spec, meshes=resolve, resources=res)
    timings.update(sdf=time.perf_counter() - t, sdf_cache_hit=hit)
    return scene, timings


def build_scene_sdf(spec_json: dict[str, Any]) -> dict[str, Any]:
    """Make sure a scene's (obstacle-embedded) field is in the cache; ``{"hit", "seconds", "error"}``."""
    from reachgrasp.models import SceneSpec

    state()
    t = time.perf_counter()
    try:
        with _busy("scene-sdf"):
            _, timings = _scene(SceneSpec.model_validate(spec_json))
        return {"hit": timings["sdf_cache_hit"], "seconds": time.perf_counter() - t, "error": None}
    except Exception as e:  # noqa: BLE001
        return {"hit": None, "seconds": time.perf_counter() - t, "error": _internal(e)}


# -- plan jobs ----------------------------------------------------------------------------------------------------
def run_plan(job_id: str, spec_json: dict[str, Any], request_json: dict[str, Any], created_at: float,
             timeout_s: float, time_limited: type[BaseException] | None = None) -> str:
    """Run one plan job to its final state in the job store; returns that state (or why it did not run).

    ``time_limited``: the exception the broker's time limit raises in this thread (mapped to a failed job)."""
    import reachgrasp
    from reachgrasp.models import PlanRequest, SceneSpec

    st = state()
    store: JobStore = st["store"]
    s: WorkerSettings = st["settings"]
    attempt, status = _retry(lambda: store.claim(job_id, s.worker_id, s.max_attempts), "claim")
    if attempt == 0 or attempt == -1:
        return status or "unknown"
    if attempt == -3:
        _retry(lambda: store.finish(job_id, None, "cancelled", {}), "finish")
        return "cancelled"
    if attempt == -2:
        _retry(lambda: store.finish(job_id, None, "failed", {}, error=_problem(
            500, f"the worker running this job died {s.max_attempts} time(s); not retried again", None,
            "runner", "Runner failed")), "finish")
        return "failed"
    st["info"].update(job=job_id)
    started = time.time()
    deadline = started + timeout_s
    timings: dict[str, Any] = {"queue_wait": max(0.0, started - created_at)}
    last: dict[str, Any] = {"t": 0.0, "phase": "", "stop_t": 0.0, "stop": False}

    def progress(phase: str, fraction: float) -> None:
        now = time.monotonic()
        if phase != last["phase"] or now - last["t"] >= PROGRESS_EVERY_S or fraction >= 1.0:
            last.update(t=now, phase=phase)
            try:
                store.put_progress(job_id, attempt, phase, fraction, started)
            except redis_lib.RedisError as e:  # progress is advisory; the outcome write waits for Redis
                log.debug("progress of %s not written: %r", job_id, e)

    def stop_flag() -> bool:
        now = time.monotonic()
        if not last["stop"] and now - last["stop_t"] >= STOP_CHECK_EVERY_S:
            last["stop_t"] = now
            try:
                last["stop"] = store.stop_requested(job_id)
            except redis_lib.RedisError:
                pass
        return bool(last["stop"])

    def should_stop() -> bool:
        return time.time() > deadline or stop_flag()

    def finish(status: str, error: dict[str, Any] | None = None) -> str:
        timings["total"] = time.time() - created_at
        _retry(lambda: store.finish(job_id, attempt, status, timings, error, started), "finish")
        st["info"].update(job=None, jobs=st["info"]["jobs"] + 1)
        return status

    try:
        progress("preparing", 0.0)  # inside the try: the broker's time limit may already fire here
        spec = SceneSpec.model_validate(spec_json)
        request = PlanRequest.model_validate(request_json)
        scene, t = _scene(spec)
        timings.update(t)
        if should_stop():
            raise reachgrasp.PlanCancelled()
        t0 = time.perf_counter()
        result = reachgrasp.plan(scene, request, on_progress=progress, should_stop=should_stop)
        timings["plan"] = time.perf_counter() - t0
        for k in ("annealing", "closing"):
            if k in result.timings:
                timings[k] = float(result.timings[k])
        st["data"].put_result(job_id, result.model_dump_json())
        progress("done", 1.0)
        return finish("succeeded")
    except reachgrasp.PlanCancelled:
        if stop_flag() or _retry(lambda: store.stop_requested(job_id), "stop"):
            return finish("cancelled")
        return finish("failed", _timeout_problem(timeout_s))
    except reachgrasp.ReachgraspError as e:
        return finish("failed", _core_problem(e))
    except Exception as e:  # noqa: BLE001 - reported as a failed job
        if time_limited is not None and _caused_by(e, time_limited):
            # the limit's asynchronous exception may surface wrapped, e.g. as a SystemError out of a numba kernel
            return finish("failed", _timeout_problem(timeout_s, broker=True))
        return finish("failed", _internal(e))
    except BaseException as e:
        if time_limited is not None and isinstance(e, time_limited):  # an Interrupt is not an Exception
            return finish("failed", _timeout_problem(timeout_s, broker=True))
        raise


def _caused_by(e: BaseException, kind: type[BaseException]) -> bool:
    """Whether ``e`` is, or was raised while handling / because of, an exception of type ``kind``."""
    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, kind):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


# -- robot builds -------------------------------------------------------------------------------------------------
def _build_failed(store: JobStore, job_id: str, e: Exception) -> None:
    import reachgrasp

    err = _core_problem(e) if isinstance(e, reachgrasp.ReachgraspError) else _internal(e)
    _retry(lambda: store.finish(job_id, None, "failed", {}, error=err), "finish")


def build_reachability_chunk(job_id: str, robot: str, chunk_size: int, index: int, n_chunks: int) -> bool:
    """One chunk of a robot build into the shared chunk cache; returns whether the build's set of finished chunks
    is complete (the caller then sends the assembly). A chunk already in the cache is not computed again, so a
    message redelivered after its worker died, or a resumed build, costs a file read."""
    st = state()
    store: JobStore = st["store"]
    s: WorkerSettings = st["settings"]
    status = _retry(lambda: store.chunk_started(job_id, s.worker_id), "claim")
    if status not in ("running", "queued"):
        return False
    if _retry(lambda: store.stop_requested(job_id), "stop"):
        _retry(lambda: store.finish(job_id, None, "cancelled", {}), "finish")
        return False

    def note() -> None:
        def push() -> None:
            with st["redis"].pipeline(transaction=True) as p:
                p.rpush(keys.robot_computed(job_id), f"{index}:{s.worker_id}")
                p.expire(keys.robot_computed(job_id), 86400)
                p.execute()

        try:
            _retry(push, "chunk note")
        except Exception as e:  # noqa: BLE001 - the note is a diagnostic; the chunk itself still counts
            log.warning("job %s chunk %d: computed, but not noted: %s", job_id, index, e)

    st["info"].update(job=job_id)
    try:
        robot_build.run_chunk(_resources(), st["data"].root, robot, chunk_size, index, on_computed=note)
    except Exception as e:  # noqa: BLE001 - the build fails with the reason; finished chunks stay cached
        _build_failed(store, job_id, e)
        return False
    finally:
        st["info"].update(job=None)
    _, last = _retry(lambda: store.chunk_done(job_id, index, n_chunks), "chunk done")
    return last


def assemble_reachability(job_id: str, robot: str, chunk_size: int) -> str:
    """Assemble a robot's chunks into its space file and finish the job (idempotent); returns the job's status."""
    st = state()
    store: JobStore = st["store"]
    rec = _retry(lambda: store.record(job_id, live=False), "record")
    if rec is None or rec["status"] in ("succeeded", "failed", "cancelled"):
        return rec["status"] if rec else "unknown"
    _retry(lambda: store.set_assembling(job_id), "assembling")
    try:
        robot_build.assemble_space(_resources(), st["data"].root, robot, chunk_size)
    except Exception as e:  # noqa: BLE001
        _build_failed(store, job_id, e)
        return "failed"
    started = rec.get("started_at") or rec["created_at"]
    now = time.time()
    timings = {"queue_wait": started - rec["created_at"], "reachability": now - started,
               "total": now - rec["created_at"]}
    _retry(lambda: store.finish(job_id, None, "succeeded", timings), "finish")
    return "succeeded"


# -- short synchronous tasks (the API waits for their reply) ------------------------------------------------------
CALLS: dict[str, Callable[..., dict[str, Any]]] = {
    "rank": lambda *a: calls.rank(_scene, *a),
    "reachability_png": lambda *a: calls.reachability_png(_scene, *a),
    "scene_glb": lambda *a: calls.scene_glb(_scene, *a),
    "base_placement": lambda *a: calls.base_placement(_resources(), _mesh_source, *a),
}


def run_call(call_id: str, fn: str, args: list[Any]) -> None:
    """Run a short task and push its reply (JSON; bytes as ``{"__b64__": ...}``) to ``rg:reply:<call_id>``."""
    import reachgrasp

    st = state()
    try:
        with _busy(f"call:{fn}"):
            out = CALLS[fn](*args)
    except reachgrasp.ReachgraspError as e:
        out = {"error": _core_problem(e)}
    except Exception as e:  # noqa: BLE001
        out = {"error": _internal(e)}
    body = json.dumps({k: ({"__b64__": base64.b64encode(v).decode()} if isinstance(v, bytes) else v)
                       for k, v in out.items()})

    def push() -> None:
        with st["redis"].pipeline(transaction=True) as p:
            p.rpush(keys.reply(call_id), body)
            p.expire(keys.reply(call_id), REPLY_TTL_S)
            p.execute()

    _retry(push, "reply")


def _internal(e: BaseException) -> dict[str, Any]:
    return internal_problem(e, "worker", log)
