"""The Redis job backend: :class:`service.jobs.JobBackend` over the ``workers`` package (Dramatiq on Redis).

Selected when ``REDIS_URL`` is set. Job records, progress and stop flags live in Redis (and the data
directory), never in this process: any number of API processes can serve the same jobs. This adapter turns the
workers' plain records into the API's models, answers ``503`` (a problem body) while Redis is unreachable, and
counts finished jobs into this API's metrics from the workers' event stream (and on the first read of a
finished job, so a client that saw a job finish sees it counted).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from typing import Any, Callable, Iterator, TypeVar

import redis

from reachgrasp.models import PlanRequest, PlanResult

from ..metrics import Metrics
from ..problems import ApiProblem
from ..schemas import FINISHED, Job, JobTimings, Progress
from ..settings import Settings
from ..storage import Storage
from .backend import new_job_id

__all__ = ["RedisJobBackend"]

log = logging.getLogger("service.jobs")
T = TypeVar("T")
COUNTED_MAX = 100_000


def _unavailable(e: Exception) -> ApiProblem:
    return ApiProblem(503, f"backend: the job queue (Redis) is unreachable ({type(e).__name__}); retry later",
                      "backend", slug="unavailable", headers={"Retry-After": "1"})


class _WorkerStats:
    """Prometheus collector of the workers' shared counters and heartbeats (read from Redis at scrape time)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def collect(self) -> Iterator[Any]:
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        try:
            stats = self.client.stats()
            workers = self.client.workers()
        except redis.RedisError:
            return
        c = CounterMetricFamily("reachgrasp_sdf_builds", "Scene fields built by the workers (cache misses that "
                                "built; waiters on another worker's build count as hits).")
        c.add_metric([], float(stats.get("sdf_builds", 0)))
        yield c
        g = GaugeMetricFamily("reachgrasp_workers", "Live workers by warm state.", labels=["warm"])
        g.add_metric(["true"], float(sum(1 for w in workers if w.get("warm"))))
        g.add_metric(["false"], float(sum(1 for w in workers if not w.get("warm"))))
        yield g


class RedisJobBackend:
    """Jobs run by ``workers`` processes (``reachgrasp worker``) on the Redis at ``settings.redis_url``."""

    def __init__(self, settings: Settings, storage: Storage, metrics: Metrics) -> None:
        from workers.client import JobClient
        from workers.settings import WorkerSettings

        self.settings, self.storage, self.metrics = settings, storage, metrics
        self.client = JobClient(WorkerSettings(redis_url=str(settings.redis_url), data_dir=settings.data_dir,
                                               max_attempts=settings.max_attempts))
        self._counted: OrderedDict[str, None] = OrderedDict()
        self._count_lock = threading.Lock()
        self._stop = threading.Event()
        self._events: threading.Thread | None = None
        metrics.queue_depth.set_function(self._queue_depth)
        metrics.registry.register(_WorkerStats(self.client))

    def _guard(self, fn: Callable[[], T]) -> T:
        try:
            return fn()
        except redis.RedisError as e:
            raise _unavailable(e) from None

    # -- lifecycle --------------------------------------------------------------------------------------------
    def start(self) -> None:
        self._events = threading.Thread(target=self._follow_events, name="job-events", daemon=True)
        self._events.start()

    def stop(self) -> None:
        self._stop.set()
        if self._events is not None:
            self._events.join(timeout=5)
        self.client.close()

    def ready(self) -> dict[str, Any]:
        return self.client.ready()

    # -- metrics ----------------------------------------------------------------------------------------------
    def _count(self, job_id: str, status: str, timings: dict[str, Any]) -> None:
        with self._count_lock:
            if job_id in self._counted:
                return
            self._counted[job_id] = None
            while len(self._counted) > COUNTED_MAX:
                self._counted.popitem(last=False)
        self.metrics.job_finished(status, JobTimings.model_validate(
            {k: v for k, v in timings.items() if k in JobTimings.model_fields}))

    def _follow_events(self) -> None:
        last = None
        while not self._stop.is_set():
            try:
                if last is None:
                    last = self.client.last_event_id()
                for eid, ev in self.client.finished_events(last, block_ms=1000):
                    last = eid
                    if ev["job"] and ev["status"] in FINISHED:
                        self._count(ev["job"], ev["status"], ev["timings"])
            except redis.RedisError:
                self._stop.wait(1.0)
            except Exception:  # noqa: BLE001 - never let the metrics thread die
                log.exception("reading job events failed")
                self._stop.wait(1.0)

    def _queue_depth(self) -> float:
        try:
            return float(self.client.queue_depth())
        except redis.RedisError:
            return float("nan")

    # -- jobs -------------------------------------------------------------------------------------------------
    def _job(self, rec: dict[str, Any]) -> Job:
        rec = dict(rec)
        rec["timings"] = {k: v for k, v in rec["timings"].items() if k in JobTimings.model_fields}
        job = Job.model_validate(rec)
        if job.status in FINISHED:
            self._count(job.id, job.status, rec["timings"])
        return job

    def submit(self, scene_id: str, spec_json: dict[str, Any], request: PlanRequest) -> Job:
        timeout = min(request.timeout_s or self.settings.max_timeout_s, self.settings.max_timeout_s)
        rec = self._guard(lambda: self.client.submit(new_job_id(), scene_id, spec_json,
                                                     request.model_dump(mode="json"), timeout, time.time()))
        return self._job(rec)

    def build_robot(self, robot: str, chunk_size: int, n_chunks: int) -> Job:
        rec = self._guard(lambda: self.client.build_robot(new_job_id(), robot, chunk_size, n_chunks, time.time()))
        return self._job(rec)

    def get(self, job_id: str, with_result: bool = True) -> Job | None:
        rec = self._guard(lambda: self.client.get(job_id))
        if rec is None:
            return None
        job = self._job(rec)
        if with_result and job.status == "succeeded":
            r = self.storage.result(job.id)
            job.result = PlanResult.model_validate(r) if r is not None else None
        return job

    def list(self, cursor: str | None, limit: int, status: str | None = None) -> tuple[list[Job], str | None]:
        recs, nxt = self._guard(lambda: self.client.list(cursor, limit, status))
        return [self._job(r) for r in recs], nxt

    def cancel(self, job_id: str) -> Job | None:
        rec = self._guard(lambda: self.client.cancel(job_id))
        return None if rec is None else self._job(rec)

    def progress(self, job_id: str) -> Progress | None:
        j = self.get(job_id)
        return None if j is None else j.progress

    def result(self, job_id: str) -> dict[str, Any] | None:
        return self._guard(lambda: self.client.result(job_id))

    # -- other work -------------------------------------------------------------------------------------------
    async def call(self, fn: str, *args: Any) -> Any:
        try:
            return await self.client.call(fn, *args)
        except redis.RedisError as e:
            raise _unavailable(e) from None
        except TimeoutError as e:
            raise ApiProblem(503, f"backend: {e}; retry later", "backend", slug="unavailable",
                             headers={"Retry-After": "5"}) from None

    def prepare_mesh(self, mesh_id: str) -> None:
        self._guard(lambda: self.client.prepare_mesh(mesh_id))

    def sdf_cached(self, key: str) -> bool:
        """Whether the scene field of ``key`` is in the workers' Redis cache."""
        return self._guard(lambda: self.client.sdf_cached(key))
