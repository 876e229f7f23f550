"""Reliability of the Redis backend with real processes: a private ``redis-server`` per test group, real
``dramatiq`` worker processes, a real API server. A worker killed mid-job, flushed and corrupt cache entries, a
cold field raced by two workers, a stale build lock, 20 plans at once, and Redis restarted under queued jobs."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from .conftest import BACKENDS, OBJECTS, Server, is_problem, upload, wait_job
from .test_flow import metric, scene_body

pytestmark = pytest.mark.skipif("redis" not in BACKENDS, reason="the Redis backend needs the redis-server executable (apt-get install redis-server; .ci/run installs it) and the test extra's dramatiq and redis")

MESH = OBJECTS / "001_chips_can" / "mesh.obj"


class Stack:
    def __init__(self, base, workers: int) -> None:
        from .stack import RedisServer, Workers

        self.redis = RedisServer(base / "redis").start()
        from .conftest import CORE_CACHE

        cache = {"REACHGRASP_CACHE": str(CORE_CACHE[0])} if CORE_CACHE else {}
        self.workers = Workers(self.redis.url, base / "data", base, **cache)
        self.workers.start(1, wait=False, cli=True)  # `reachgrasp worker` and plain `dramatiq workers.actors`
        if workers > 1:
            self.workers.start(workers - 1, wait=False)
        self.workers.wait_warm(workers)
        self.server = Server(base / "data", REDIS_URL=self.redis.url).start()
        self.r = self.redis.client()

    def stop(self) -> None:
        self.server.stop()
        self.workers.stop()
        self.redis.stop()

    def stat(self, name: str) -> int:
        return int(self.r.hget("rg:stats", name) or 0)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("reliability"), workers=2)
    yield s
    s.stop()


@pytest.fixture()
def c(stack):
    with stack.server.client() as client:
        yield client


def _mesh(c) -> str:
    return upload(c, MESH).json()["mesh_id"]


def _scene(c, x: float, embedding: str = "paper") -> dict:
    """A scene whose field is its own (the field's key depends on the obstacles, not on the object)."""
    body = scene_body(_mesh(c), x=x)
    body["embedding"] = embedding
    body["obstacles"][1]["pose"] = [0.8, 0.3 + (x - 0.7), 0.8, 0, 0, 0, 1]
    r = c.post("/v1/scenes", json=body)
    assert r.status_code in (200, 201), r.text
    return r.json()


def _plan(c, scene_id: str, **request) -> str:
    r = c.post("/v1/plans", json={"scene_id": scene_id, "request": {"steps": 400, "n_grasps": 3, "seed": 0, **request}})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def test_flushed_cache_is_rebuilt_and_counted(stack, c):
    scene = _scene(c, 0.70)
    first = wait_job(c, _plan(c, scene["scene_id"]))
    assert first["status"] == "succeeded" and first["timings"]["sdf_cache_hit"] is False
    assert c.get(f"/v1/scenes/{scene['scene_id']}").json()["sdf_cached"] is True
    misses, builds = metric(c.get("/metrics").text, "reachgrasp_sdf_cache_total", outcome="miss"), stack.stat("sdf_builds")
    for k in stack.r.scan_iter(match="rg:sdf:*"):  # the cache keys only: jobs and the queue stay
        stack.r.delete(k)
    assert c.get(f"/v1/scenes/{scene['scene_id']}").json()["sdf_cached"] is False
    again = wait_job(c, _plan(c, scene["scene_id"]))
    assert again["status"] == "succeeded" and again["timings"]["sdf_cache_hit"] is False
    assert again["result"]["grasps"] == first["result"]["grasps"]
    text = c.get("/metrics").text
    assert metric(text, "reachgrasp_sdf_cache_total", outcome="miss") == misses + 1
    assert stack.stat("sdf_builds") == builds + 1
    assert re.search(rf"^reachgrasp_sdf_builds_total {builds + 1}\.0$", text, re.M), text
    assert metric(text, "reachgrasp_workers", warm="true") == 2


def test_corrupt_cache_entry_is_rebuilt(stack, c):
    scene = _scene(c, 0.72)
    key = scene["sdf_cache_key"]
    stack.r.set(f"rg:sdf:{key}", b"RGSDF\n\x00 truncated or from another version", ex=600)
    corrupt = stack.stat("sdf_corrupt")
    job = wait_job(c, _plan(c, scene["scene_id"]))
    assert job["status"] == "succeeded" and job["timings"]["sdf_cache_hit"] is False
    assert stack.stat("sdf_corrupt") == corrupt + 1
    from workers.sdf_codec import decode

    assert decode(stack.r.get(f"rg:sdf:{key}")).grid is not None  # the rebuilt entry is a real field


def test_two_workers_on_one_cold_key_build_once(stack, c):
    scene = _scene(c, 0.74)
    builds = stack.stat("sdf_builds")
    body = {"plans": [{"scene_id": scene["scene_id"], "request": {"steps": 400, "n_grasps": 3, "seed": s}}
                      for s in (1, 2)]}
    jobs = [wait_job(c, j["id"]) for j in c.post("/v1/plans:batch", json=body).json()["jobs"]]
    assert [j["status"] for j in jobs] == ["succeeded", "succeeded"]
    assert stack.stat("sdf_builds") == builds + 1
    assert sorted(j["timings"]["sdf_cache_hit"] for j in jobs) == [False, True]


def test_stale_build_lock_is_taken_over(stack, c):
    scene = _scene(c, 0.76)
    stack.r.set(f"rg:sdf-lock:{scene['sdf_cache_key']}", "12345", px=1500)  # its holder died
    job = wait_job(c, _plan(c, scene["scene_id"]))
    assert job["status"] == "succeeded" and job["timings"]["sdf_cache_hit"] is False
    assert job["timings"]["sdf"] >= 1.0  # it waited out the dead holder's lock
    assert stack.r.exists(f"rg:sdf:{scene['sdf_cache_key']}")


def test_twenty_plans_at_once_on_two_workers(stack, c):
    scene = _scene(c, 0.78, embedding="none")
    events = stack.r.xlen("rg:events")
    held: list[int] = []  # messages each worker holds unacknowledged (prefetch 1: at most one)
    done = threading.Event()

    def sample() -> None:
        r = stack.redis.client()
        while not done.wait(0.05):
            held.extend(r.scard(k) for k in r.scan_iter(match="dramatiq:__acks__.*.reachgrasp"))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    with ThreadPoolExecutor(20) as ex:
        ids = list(ex.map(lambda s: _plan(c, scene["scene_id"], steps=300, seed=s), range(20)))
        jobs = list(ex.map(lambda j: wait_job(c, j, timeout=300), ids))
    done.set()
    sampler.join(5)
    assert held and max(held) == 1, held
    assert len(set(ids)) == 20
    assert all(j["status"] == "succeeded" and j["attempts"] == 1 and j["result"]["grasps"] for j in jobs)
    finished = [e[1][b"job"].decode() for e in stack.r.xrange("rg:events")[events:]]
    assert sorted(finished) == sorted(ids)  # each finished exactly once
    assert len({h["pid"] for h in stack.workers.heartbeats()}) == 2
    totals = sorted(j["timings"]["total"] for j in jobs)
    print(f"20 plans on 2 workers: p50 {totals[9]:.2f} s, p95 {totals[18]:.2f} s (end to end)")


def test_build_scene_sdf_prewarms_the_cache(stack, c):
    from workers.client import JobClient
    from workers.settings import WorkerSettings

    scene = _scene(c, 0.77)
    assert scene["sdf_cached"] is False
    client = JobClient(WorkerSettings(redis_url=stack.redis.url, data_dir=stack.server.data_dir))
    client.build_scene_sdf(scene["spec"])
    deadline = time.monotonic() + 120
    while not client.sdf_cached(scene["sdf_cache_key"]):
        assert time.monotonic() < deadline, "build_scene_sdf did not fill the cache"
        time.sleep(0.1)
    client.close()
    assert c.get(f"/v1/scenes/{scene['scene_id']}").json()["sdf_cached"] is True
    job = wait_job(c, _plan(c, scene["scene_id"]))
    assert job["status"] == "succeeded" and job["timings"]["sdf_cache_hit"] is True


def test_broker_time_limit_is_a_clean_failed_job(stack, c):
    """Dramatiq's time limit (here shorter than the request's own timeout) ends the job as ``failed``."""
    from workers.broker import enqueue, make_broker
    from workers.client import JobClient
    from workers.settings import WorkerSettings

    scene = _scene(c, 0.79, embedding="none")
    spec = c.get(f"/v1/scenes/{scene['scene_id']}").json()["spec"]
    client = JobClient(WorkerSettings(redis_url=stack.redis.url, data_dir=stack.server.data_dir))
    job_id = "j%016x%08x" % (time.time_ns(), 1)
    client.store.create(job_id, scene["scene_id"], {"steps": 200000, "n_grasps": 3, "seed": 0}, time.time())
    broker = make_broker(client.settings, middleware=[])
    enqueue(broker, "plan_grasps", (job_id, spec, {"steps": 200000, "n_grasps": 3, "seed": 0}, time.time(), 600.0),
            time_limit_s=1.0)
    j = wait_job(c, job_id, timeout=120)
    assert j["status"] == "failed" and j["error"]["field"] == "request.timeout_s", j["error"]
    assert "time limit" in j["error"]["detail"] and j["result"] is None
    broker.close()
    client.close()


def _running_worker_pid(stack, job_id: str, timeout: float = 120.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rec = stack.r.hgetall(f"rg:job:{job_id}")
        prog = stack.r.get(f"rg:progress:{job_id}")
        if rec.get(b"status") == b"running" and prog and b'"annealing"' in prog:
            return int(rec[b"worker"].decode().rsplit(":", 1)[1])
        time.sleep(0.02)
    raise AssertionError(f"job {job_id} never reached annealing")


def test_worker_killed_mid_job_is_requeued_with_the_same_grasps(stack, c):
    """Last in the module: it leaves one worker."""
    scene = _scene(c, 0.80, embedding="none")
    request = {"steps": 60000, "seed": 7}  # a few seconds of annealing: a window to kill it in
    reference = wait_job(c, _plan(c, scene["scene_id"], **request), timeout=300)
    assert reference["status"] == "succeeded"
    job_id = _plan(c, scene["scene_id"], **request)
    pid = _running_worker_pid(stack, job_id)
    victim = next(p for p in stack.workers.procs if os.getpgid(pid) == p.pid)
    stack.workers.kill(victim)  # SIGKILL mid-plan: no ack, no clean-up
    assert victim.returncode == -signal.SIGKILL
    done = wait_job(c, job_id, timeout=300)
    assert done["status"] == "succeeded" and done["attempts"] == 2, done
    assert done["result"]["grasps"] == reference["result"]["grasps"]
    survivor = int(stack.r.hget(f"rg:job:{job_id}", "worker").decode().rsplit(":", 1)[1])
    assert survivor != pid


def test_redis_restart_with_queued_jobs(tmp_path):
    s = Stack(tmp_path, workers=1)
    try:
        with s.server.client() as c:
            scene = _scene(c, 0.75, embedding="none")
            ids = [_plan(c, scene["scene_id"], steps=300, seed=i) for i in range(6)]
            s.redis.stop()  # SIGTERM: the AOF is flushed; queued messages and job records are in it
            down = c.get(f"/v1/jobs/{ids[-1]}")
            body = is_problem(down, 503, "backend")
            assert "Redis" in body["detail"] and down.headers.get("retry-after")
            is_problem(c.post("/v1/plans", json={"scene_id": scene["scene_id"]}), 503, "backend")
            ready = c.get("/readyz")
            assert ready.status_code == 503 and ready.json()["backend_reachable"] is False
            time.sleep(1.0)
            s.redis.start()
            jobs = [wait_job(c, j, timeout=300) for j in ids]
            assert [j["status"] for j in jobs] == ["succeeded"] * 6, jobs
            deadline = time.monotonic() + 30
            while c.get("/readyz").status_code != 200:
                assert time.monotonic() < deadline, "not ready again after Redis came back"
                time.sleep(0.2)
    finally:
        s.stop()
