"""The embedded job backend: a process pool on this machine, job records in memory mirrored to the data directory.

Runner processes are started with the ``spawn`` context (never ``fork`` after the API's threads exist), each holds
its own :class:`reachgrasp.Resources` and runs :func:`reachgrasp.warmup` in its initializer; one warm-up task per
runner is submitted at start so ``/readyz`` can tell when they are warm. A job record is written to
``jobs/<id>.json`` on every state change, so a restarted server answers for finished jobs and re-runs the ones
it was running or holding when it stopped (up to ``max_attempts`` runs in all).
"""

from __future__ import annotations

import asyncio
from collections import deque
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from reachgrasp.models import PlanRequest, PlanResult

from ..metrics import Metrics
from ..schemas import FINISHED, Job, JobTimings, Progress
from ..settings import Settings
from ..storage import Storage
from . import runner
from .backend import new_job_id

__all__ = ["EmbeddedBackend"]

log = logging.getLogger("service.jobs")

PHASES = ("queue_wait", "mesh_preparation", "sdf", "annealing", "closing", "total")


class EmbeddedBackend:
    """:class:`service.jobs.JobBackend` over a ``ProcessPoolExecutor`` of ``settings.workers`` processes."""

    def __init__(self, settings: Settings, storage: Storage, metrics: Metrics) -> None:
        self.settings, self.storage, self.metrics = settings, storage, metrics
        self._lock = threading.RLock()
        self._jobs: dict[str, Job] = {}
        self._futures: dict[str, Future] = {}
        self._pending: deque[str] = deque()  # queued job ids, oldest first; _futures holds the running ones
        self._specs: dict[str, dict[str, Any]] = {}
        self._preparing: dict[str, Future] = {}
        self._builds: dict[str, dict[str, Any]] = {}  # robot jobs: chunk size, chunk count, done, futures
        self._executor: ProcessPoolExecutor | None = None
        self._generation = 0  # bumped whenever a broken pool is replaced
        self._closed = False
        metrics.queue_depth.set_function(self._queue_depth)

    # -- lifecycle --------------------------------------------------------------------------------------------
    def _new_executor(self) -> ProcessPoolExecutor:
        """A pool whose processes all start now: one warm-up task per runner makes the pool spawn each (a
        runner marks itself warm in the data directory when its initializer is done). Each runner gets its share
        of the cores for numba's parallel kernels (children inherit the environment; a value already set wins)."""
        threads = str(max(1, (os.cpu_count() or 1) // self.settings.workers))
        for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, threads)
        ex = ProcessPoolExecutor(
            max_workers=self.settings.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=runner.init_runner, initargs=(str(self.storage.root), list(self.settings.warmup_robots)))
        for _ in range(self.settings.workers):
            ex.submit(runner.warm).add_done_callback(self._warmed)
        return ex

    def _warmed(self, fut: Future) -> None:
        try:
            info = fut.result()
        except BaseException as e:  # noqa: BLE001 - a runner that cannot warm up is reported by /readyz
            log.error("runner warm-up failed: %r", e)
            return
        log.info("runner %s warm in %.1f s (robots %s)", info["pid"], info["seconds"], info["robots"])

    def start(self) -> None:
        with self._lock:
            self.storage.clear_warm()
            self._executor = self._new_executor()
            for d in self.storage.jobs():
                try:
                    job = Job.model_validate(d)
                except ValueError:
                    log.warning("skipping unreadable job record %s", d.get("id"))
                    continue
                self._jobs[job.id] = job
                if job.status in FINISHED:
                    continue
                if job.kind == "robot":  # resumes from the chunks its last run finished
                    log.info("resuming robot build %s interrupted by a restart", job.id)
                    self._start_build(job)
                    continue
                spec = self.storage.scene(job.scene_id or "")
                if spec is None or job.attempts >= self.settings.max_attempts:
                    self._finish(job, "failed", error=self._interrupted(job))
                    continue
                log.info("re-running job %s interrupted by a restart", job.id)
                job.status, job.progress = "queued", Progress()
                self._dispatch(job, spec)

    def stop(self) -> None:
        with self._lock:
            self._closed = True
            ex, self._executor = self._executor, None
        if ex is not None:
            for jid, fut in list(self._futures.items()):
                if not fut.done():
                    self.storage.request_stop(jid, "shutdown")  # stop at the next check; re-run after a restart
            ex.shutdown(wait=True, cancel_futures=True)

    @staticmethod
    def _runner_pids(ex: ProcessPoolExecutor | None) -> list[int]:
        procs = getattr(ex, "_processes", None) or {}  # the pool's live processes (CPython keeps them here)
        return [int(pid) for pid, p in list(procs.items()) if p.is_alive()]

    def ready(self) -> dict[str, Any]:
        with self._lock:
            ex = self._executor
            live = set(self._runner_pids(ex))
            return {"backend_reachable": ex is not None and not self._closed,
                    "runners_warm": sum(1 for pid in self.storage.warm_pids() if pid in live)}

    # -- jobs -------------------------------------------------------------------------------------------------
    def submit(self, scene_id: str, spec_json: dict[str, Any], request: PlanRequest) -> Job:
        job = Job(id=new_job_id(), status="queued", scene_id=scene_id, request=request, created_at=time.time())
        with self._lock:
            self._jobs[job.id] = job
            self._dispatch(job, spec_json)
        return job.model_copy()

    def _dispatch(self, job: Job, spec_json: dict[str, Any]) -> None:
        """Queue a job (lock held). It goes to the pool only when a runner is free, so a queued job can be
        cancelled at once and the pool's own prefetch never holds a job a client believes is waiting."""
        self._specs[job.id] = spec_json
        self.storage.clear_run(job.id)
        self._save(job)
        self._pending.append(job.id)
        self._pump()

    def _pump(self) -> None:
        """Hand queued jobs to free runners (lock held)."""
        while self._pending and len(self._futures) < self.settings.workers and self._executor is not None:
            job = self._jobs[self._pending.popleft()]
            job.attempts += 1
            self._save(job)
            request = job.request or PlanRequest()
            timeout = min(request.timeout_s or self.settings.max_timeout_s, self.settings.max_timeout_s)
            fut = self._executor.submit(runner.run_plan, job.id, self._specs[job.id],
                                        request.model_dump(mode="json"),
                                        job.created_at if job.attempts == 1 else time.time(), timeout)
            self._futures[job.id] = fut
            fut.add_done_callback(lambda f, jid=job.id, gen=self._generation: self._done(jid, f, gen))

    def _done(self, job_id: str, fut: Future, generation: int) -> None:
        with self._lock:
            try:
                self._record_outcome(job_id, fut, generation)
            finally:
                self._pump()

    def _record_outcome(self, job_id: str, fut: Future, generation: int) -> None:
        """A plan future finished (lock held): record the job's outcome."""
        job = self._jobs.get(job_id)
        if self._futures.get(job_id) is fut:
            del self._futures[job_id]
        if job is None or job.status in FINISHED:
            return
        if fut.cancelled():
            self._finish(job, "cancelled")
            return
        exc = fut.exception()
        if exc is not None:
            self._runner_died(job, exc, generation)
            return
        out = fut.result()
        if out["status"] == "interrupted":  # stopped by the server's shutdown: stays unfinished on disk
            job.status, job.progress = "queued", Progress()
            self._save(job)
            return
        job.started_at = out.get("started_at")
        job.timings = JobTimings.model_validate({k: v for k, v in out.get("timings", {}).items()
                                                 if k in JobTimings.model_fields})
        if out["status"] == "succeeded":
            self.storage.put_result(job.id, out["result_json"])
        self._finish(job, out["status"], error=out.get("error"), finished_at=out.get("finished_at"))

    def _runner_died(self, job: Job, exc: BaseException, generation: int) -> None:
        """A runner process died under the job (lock held): a new pool (once per broken pool), then re-run or
        fail the job."""
        log.error("runner failed on job %s: %r", job.id, exc)
        self._replace_broken_pool(exc, generation)
        spec = self._specs.get(job.id)
        if not self._closed and spec is not None and job.attempts < self.settings.max_attempts:
            job.status, job.progress = "queued", Progress()
            self._dispatch(job, spec)
        else:
            self._finish(job, "failed", error={
                "type": "https://reachgrasp.dev/problems/runner", "title": "Runner failed", "status": 500,
                "detail": f"the runner process running this job died ({type(exc).__name__}) after "
                          f"{job.attempts} attempt(s)"})

    def _replace_broken_pool(self, exc: BaseException, generation: int) -> None:
        """A new pool once per broken pool (lock held)."""
        if isinstance(exc, BrokenProcessPool) and not self._closed and generation == self._generation:
            self._generation += 1
            old, self._executor = self._executor, None
            if old is not None:
                old.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new_executor()

    def _interrupted(self, job: Job) -> dict[str, Any]:
        return {"type": "https://reachgrasp.dev/problems/interrupted", "title": "Interrupted", "status": 500,
                "detail": f"the server stopped while the job ran ({job.attempts} attempt(s)); submit it again"}

    def _finish(self, job: Job, status: str, error: dict[str, Any] | None = None,
                finished_at: float | None = None) -> None:
        """Record a final state (lock held), mirror it to disk, count it."""
        job.status = status  # type: ignore[assignment]
        job.finished_at = finished_at or time.time()
        job.progress = Progress(phase="done", fraction=1.0) if status == "succeeded" else job.progress
        job.error = error  # type: ignore[assignment]
        if job.timings.total is None:
            job.timings.total = job.finished_at - job.created_at
        self._specs.pop(job.id, None)
        self._save(job)
        self.storage.clear_run(job.id)
        self.metrics.job_finished(status, job.timings)

    def _save(self, job: Job) -> None:
        self.storage.put_job(job.id, job.model_dump(mode="json", exclude={"result"}))

    def _live(self, job: Job) -> Job:
        """A copy of the record with the runner's progress merged in (lock held)."""
        j = job.model_copy(deep=True)
        if j.status in ("queued", "running"):
            p = self.storage.progress(j.id)
            if p is not None:
                j.status = "running"
                j.started_at = p.get("started_at")
                j.timings.queue_wait = (j.started_at - j.created_at) if j.started_at else None
                try:
                    j.progress = Progress(phase=p["phase"], fraction=p["fraction"])
                except (KeyError, ValueError):
                    pass
        return j

    def get(self, job_id: str, with_result: bool = True) -> Job | None:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                return None
            j = self._live(job)
        if with_result and j.status == "succeeded":
            r = self.storage.result(j.id)
            j.result = PlanResult.model_validate(r) if r is not None else None
        return j

    def list(self, cursor: str | None, limit: int, status: str | None = None) -> tuple[list[Job], str | None]:
        with self._lock:
            ids = sorted(self._jobs, reverse=True)
            if cursor is not None:
                ids = [i for i in ids if i < cursor]
            page: list[Job] = []
            for i in ids:
                j = self._live(self._jobs[i])
                if status is None or j.status == status:
                    page.append(j)
                    if len(page) > limit:
                        break
        more = len(page) > limit
        page = page[:limit]
        return page, (page[-1].id if more and page else None)

    def cancel(self, job_id: str) -> Job | None:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                return None
            if job.status in FINISHED:
                return self._live(job)
            if job.kind == "robot":
                for fut in self._builds.pop(job_id, {}).get("futures", []):
                    fut.cancel()  # queued chunks never start; running ones finish into the cache
                self._finish(job, "cancelled")
            elif job_id in self._pending:
                self._pending.remove(job_id)
                self._finish(job, "cancelled")
            else:
                self.storage.request_stop(job_id)  # the runner stops at its next should_stop check
            return self._live(job)

    def progress(self, job_id: str) -> Progress | None:
        j = self.get(job_id)
        return None if j is None else j.progress

    def result(self, job_id: str) -> dict[str, Any] | None:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None or job.status != "succeeded":
                return None
        return self.storage.result(job_id)

    def _queue_depth(self) -> float:
        with self._lock:
            return float(len(self._pending))

    # -- other work on the runners ----------------------------------------------------------------------------
    async def call(self, fn: str, *args: Any) -> Any:
        with self._lock:
            if self._executor is None:
                raise RuntimeError("job backend stopped")
            fut = self._executor.submit(getattr(runner, fn), *args)
        return await asyncio.wrap_future(fut)

    # -- robot builds -------------------------------------------------------------------------------------------
    def build_robot(self, robot: str, chunk_size: int, n_chunks: int) -> Job:
        """Build a robot's reachability space: every chunk a task on the runners, then one assembly task."""
        job = Job(id=new_job_id(), kind="robot", status="queued", robot=robot, created_at=time.time())
        with self._lock:
            self._jobs[job.id] = job
            self._builds[job.id] = {"chunk_size": chunk_size, "n": n_chunks}
            self._start_build(job)
        return job.model_copy()

    def _start_build(self, job: Job) -> None:
        """Queue every chunk of a robot job on the pool (lock held); cached chunks return at once."""
        b = self._builds.get(job.id)
        if b is None:  # recovered after a restart: the plan follows from the robot and the settings
            from workers.robot_build import grid_plan

            size, n = grid_plan(job.robot or "", self.settings.robot_chunk_size or None)
            b = self._builds[job.id] = {"chunk_size": size, "n": n}
        b.update(done=set(), computed=0, seconds=0.0, futures=[], started=time.time())
        job.attempts += 1
        job.status, job.progress = "queued", Progress()
        self._save(job)
        if self._executor is None:
            return
        for i in range(b["n"]):
            fut = self._executor.submit(runner.build_reachability_chunk, job.robot, b["chunk_size"], i)
            b["futures"].append(fut)
            fut.add_done_callback(lambda f, jid=job.id, i=i, g=self._generation: self._chunk_done(jid, i, f, g))

    def _build_failed(self, job: Job, detail: str, error: dict[str, Any] | None = None) -> None:
        self._builds.pop(job.id, None)
        self._finish(job, "failed", error=error or {
            "type": "https://reachgrasp.dev/problems/runner", "title": "Runner failed", "status": 500,
            "detail": f"{detail}; POST /v1/robots/{job.robot}/reachability resumes from the finished chunks"})

    def _chunk_done(self, job_id: str, index: int, fut: Future, generation: int) -> None:
        with self._lock:
            job, b = self._jobs.get(job_id), self._builds.get(job_id)
            if job is None or b is None or job.status in FINISHED or fut.cancelled():
                return
            exc = fut.exception()
            if exc is not None:
                self._replace_broken_pool(exc, generation)
            out = fut.result() if exc is None else {"error": None}
            if exc is not None or out.get("error"):
                self._build_failed(job, f"chunk {index} failed ({type(exc).__name__ if exc else 'error'})",
                                   out.get("error"))
                return
            b["done"].add(index)
            b["computed"] += int(out["computed"])
            if job.status == "queued":
                job.status, job.started_at = "running", b["started"]
            job.progress = Progress(phase="reachability", fraction=len(b["done"]) / b["n"])
            if len(b["done"]) < b["n"]:
                self._save(job)
                return
            job.progress = Progress(phase="assembling", fraction=0.0)
            self._save(job)
            if self._executor is None:
                return
            f2 = self._executor.submit(runner.assemble_reachability, job.robot, b["chunk_size"])
            f2.add_done_callback(lambda f, jid=job_id: self._assembled(jid, f))

    def _assembled(self, job_id: str, fut: Future) -> None:
        with self._lock:
            job, b = self._jobs.get(job_id), self._builds.pop(job_id, None)
            if job is None or b is None or job.status in FINISHED or fut.cancelled():
                return
            exc = fut.exception()
            out = fut.result() if exc is None else {"error": None}
            if exc is not None or out.get("error"):
                self._builds[job_id] = b
                self._build_failed(job, f"assembling the space failed ({type(exc).__name__ if exc else 'error'})",
                                   out.get("error"))
                return
            job.timings = JobTimings(queue_wait=(job.started_at or job.created_at) - job.created_at,
                                     reachability=time.time() - b["started"])
            self._finish(job, "succeeded")

    def prepare_mesh(self, mesh_id: str) -> None:
        with self._lock:
            if self._executor is None or mesh_id in self._preparing:
                return
            fut = self._executor.submit(runner.prepare_mesh, mesh_id)
            self._preparing[mesh_id] = fut

        def done(f: Future) -> None:
            with self._lock:
                self._preparing.pop(mesh_id, None)
            if not f.cancelled() and f.exception() is None and f.result().get("error"):
                log.error("preparing mesh %s failed: %s", mesh_id, f.result()["error"]["detail"])

        fut.add_done_callback(done)
