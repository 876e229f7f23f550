"""The API's side of the Redis backend: submit, read, list and cancel jobs, run calls, read worker heartbeats.

Plain data in and out (job records are dicts with the fields of the API's ``Job`` model), so this module needs
neither the API nor the core. Every method may raise ``redis.RedisError`` when Redis is away; the API maps that
to ``503``.
"""

from __future__ import annotations

import asyncio
import base64
import builtins
import json
import secrets
import time
from typing import Any

import redis as redis_lib

from . import keys
from .broker import enqueue, make_broker
from .datadir import DataDir
from .sdf_cache import SDFCache
from .settings import QUEUE, WorkerSettings
from .store import JobStore

__all__ = ["JobClient"]

TIME_LIMIT_GRACE_S = 30.0  # workers.actors.TIME_LIMIT_GRACE_S (not imported: that module sets the global broker)
PREPARE_DEDUP_S = 600


class JobClient:
    """Jobs in Redis + the data directory, executed by the workers."""

    def __init__(self, settings: WorkerSettings | None = None) -> None:
        self.settings = settings or WorkerSettings()
        self.r = redis_lib.Redis.from_url(self.settings.redis_url, socket_connect_timeout=1, socket_timeout=5)
        self.data = DataDir(self.settings.data_dir)
        self.store = JobStore(self.r, self.data)
        self.cache = SDFCache(self.r, self.settings.sdf_ttl_s, self.settings.sdf_lock_s)
        self.broker = make_broker(self.settings, middleware=[])

    def close(self) -> None:
        self.r.close()
        self.broker.close()

    # -- jobs ----------------------------------------------------------------------------------------------------
    def submit(self, job_id: str, scene_id: str, spec_json: dict[str, Any], request_json: dict[str, Any],
               timeout_s: float, created_at: float) -> dict[str, Any]:
        """Record a queued job and send its message; returns the record."""
        rec = self.store.create(job_id, scene_id, request_json, created_at)
        try:
            enqueue(self.broker, "plan_grasps", (job_id, spec_json, request_json, created_at, timeout_s),
                    time_limit_s=timeout_s + TIME_LIMIT_GRACE_S)
        except redis_lib.RedisError:  # recorded but never queued: do not leave it 'queued' forever
            try:
                self.store.finish(job_id, None, "failed", {}, error={
                    "type": "https://reachgrasp.dev/problems/unavailable", "title": "Service unavailable",
                    "status": 503, "detail": "the job could not be queued (Redis went away); submit it again"})
            except redis_lib.RedisError:
                pass
            raise
        return rec

    def build_robot(self, job_id: str, robot: str, chunk_size: int, n_chunks: int,
                    created_at: float) -> dict[str, Any]:
        """Record a robot build job and send one ``build_reachability_chunk`` message per chunk (any worker takes
        any chunk; the one that finishes the set sends ``assemble_reachability``); returns the record."""
        rec = self.store.create_robot_build(job_id, robot, chunk_size, n_chunks, created_at)
        try:
            for i in range(n_chunks):
                enqueue(self.broker, "build_reachability_chunk", (job_id, robot, chunk_size, i, n_chunks))
        except redis_lib.RedisError:
            try:
                self.store.finish(job_id, None, "failed", {}, error={
                    "type": "https://reachgrasp.dev/problems/unavailable", "title": "Service unavailable",
                    "status": 503, "detail": "the build could not be queued (Redis went away); POST "
                                             f"/v1/robots/{robot}/reachability resumes it"})
            except redis_lib.RedisError:
                pass
            raise
        return rec

    def get(self, job_id: str) -> dict[str, Any] | None:
        return self.store.record(job_id)

    def list(self, cursor: str | None, limit: int, status: str | None = None) -> tuple[builtins.list[dict[str, Any]], str | None]:
        """Records newest first after ``cursor``; ``(page, next_cursor)``."""
        page: builtins.list[dict[str, Any]] = []
        cur = cursor
        while len(page) <= limit:
            ids = self.store.page(cur, max(limit + 1, 50))
            if not ids:
                break
            for rec in self.store.records(ids):
                if status is None or rec["status"] == status:
                    page.append(rec)
            cur = ids[-1]
        more = len(page) > limit
        page = page[:limit]
        return page, (page[-1]["id"] if more and page else None)

    def cancel(self, job_id: str) -> dict[str, Any] | None:
        if self.store.cancel(job_id) is None:
            return None
        return self.store.record(job_id)

    def result(self, job_id: str) -> dict[str, Any] | None:
        rec = self.store.record(job_id, live=False)
        if rec is None or rec["status"] != "succeeded":
            return None
        return self.data.result(job_id)

    def queue_depth(self) -> int:
        return int(self.broker.do_qsize(QUEUE))

    # -- other work ----------------------------------------------------------------------------------------------
    def prepare_mesh(self, mesh_id: str) -> None:
        if self.r.set(keys.preparing(mesh_id), "1", nx=True, ex=PREPARE_DEDUP_S):
            enqueue(self.broker, "prepare_mesh", (mesh_id,))

    def build_scene_sdf(self, spec_json: dict[str, Any]) -> None:
        enqueue(self.broker, "build_scene_sdf", (spec_json,))

    async def call(self, fn: str, *args: Any) -> dict[str, Any]:
        """Run ``fn`` (``rank`` | ``reachability_png``) on a worker and await its reply."""
        call_id = secrets.token_hex(12)
        await asyncio.to_thread(enqueue, self.broker, "run_call", (call_id, fn, list(args)))
        deadline = time.monotonic() + self.settings.call_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no worker answered the {fn} call in {self.settings.call_timeout_s:g} s")
            got = await asyncio.to_thread(self.r.blpop, [keys.reply(call_id)], min(2, max(1, int(left))))
            if got is not None:
                out = json.loads(got[1])
                return {k: (base64.b64decode(v["__b64__"]) if isinstance(v, dict) and "__b64__" in v else v)
                        for k, v in out.items()}

    # -- health, cache, stats ------------------------------------------------------------------------------------
    def workers(self) -> builtins.list[dict[str, Any]]:
        """The live workers' heartbeats (each key expires when its worker stops beating)."""
        names = builtins.list(self.r.scan_iter(match=keys.WORKER_PATTERN, count=100))
        if not names:
            return []
        out: builtins.list[dict[str, Any]] = []
        for raw in self.r.mget(names):
            if raw is not None:
                try:
                    out.append(json.loads(raw))
                except ValueError:
                    pass
        return out

    def ready(self) -> dict[str, Any]:
        """``backend_reachable`` (Redis answers) and ``runners_warm`` (live workers that finished warming up)."""
        try:
            self.r.ping()
            warm = sum(1 for w in self.workers() if w.get("warm"))
        except redis_lib.RedisError:
            return {"backend_reachable": False, "runners_warm": 0}
        return {"backend_reachable": True, "runners_warm": warm}

    def sdf_cached(self, key: str) -> bool:
        return self.cache.exists(key)

    def stats(self) -> dict[str, int]:
        """The workers' shared counters (``rg:stats``: sdf_builds, sdf_hits, sdf_misses, sdf_corrupt, ...)."""
        raw: Any = self.r.hgetall(keys.STATS)
        return {k.decode(): int(v) for k, v in raw.items()}

    def finished_events(self, last_id: str, block_ms: int = 1000) -> builtins.list[tuple[str, dict[str, Any]]]:
        """Finished-job events after stream id ``last_id`` (``$``: from now); ``[(id, {job, status, timings})]``."""
        got: Any = self.r.xread({keys.EVENTS: last_id}, count=500, block=block_ms)
        out: builtins.list[tuple[str, dict[str, Any]]] = []
        for _stream, entries in got or []:
            for eid, fields in entries:
                f = {k.decode(): v.decode() for k, v in fields.items()}
                out.append((eid.decode(), {"job": f.get("job"), "status": f.get("status"),
                                           "timings": json.loads(f.get("timings") or "{}")}))
        return out

    def last_event_id(self) -> str:
        """The stream's newest id (``0-0`` if empty): where a new reader starts."""
        info: Any = self.r.xinfo_stream(keys.EVENTS) if self.r.exists(keys.EVENTS) else None
        return info["last-generated-id"].decode() if info else "0-0"
