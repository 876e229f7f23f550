"""The Dramatiq actors; ``dramatiq workers.actors --processes N --threads 1`` (or ``reachgrasp worker``) runs them.

Importing this module sets Dramatiq's global broker to the Redis broker of ``REDIS_URL`` (:mod:`workers.broker`).
Its workers get, unless ``dramatiq_queue_prefetch`` is set, a prefetch of 1 (CPU-bound work: a worker holds one
message at a time, so a killed worker strands at most that one, and queued messages wait where any worker can take
them), and an idle poll of :data:`IDLE_POLL_MS`.
Each worker process warms up once at boot (:func:`workers.tasks.boot`) before it takes a message.

Actors (all ``max_retries=0``: the job store, not Dramatiq's retries, decides re-runs; a message whose worker died
is redelivered by the broker and claimed again):

* ``plan_grasps(job_id, spec_json, request_json, created_at, timeout_s)``: one plan job; its time limit is the
  message's ``time_limit`` option (the request's ``timeout_s`` plus a grace), mapped to a ``failed`` job.
* ``prepare_mesh(mesh_id)``: an uploaded mesh's distance field, stored once per mesh id.
* ``build_scene_sdf(spec_json)``: a scene's obstacle-embedded field into the Redis cache.
* ``run_call(call_id, fn, args)``: ranking and slice images; the reply goes to a Redis list the API waits on.
* ``build_reachability_chunk(job_id, robot, chunk_size, index, n_chunks)``: one chunk of a robot's reachability
  space into the shared chunk cache; the worker whose chunk completes the job's Redis set of finished chunks sends
  the assembly.
* ``assemble_reachability(job_id, robot, chunk_size)``: the space file from the chunks; the job succeeds.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import dramatiq
from dramatiq.middleware import Middleware, TimeLimitExceeded

from .broker import make_broker
from .settings import QUEUE, WorkerSettings
from .stranded import HeldMessages

__all__ = ["broker", "plan_grasps", "prepare_mesh", "build_scene_sdf", "run_call", "build_reachability_chunk",
           "assemble_reachability", "TIME_LIMIT_GRACE_S"]

log = logging.getLogger("workers")

TIME_LIMIT_GRACE_S = 30.0
"""Beyond a job's ``timeout_s``: the planner stops itself at the timeout; the broker's limit catches the rest."""
CALL_TIME_LIMIT_S = 300.0
ASSEMBLY_TIME_LIMIT_S = 3600.0

IDLE_POLL_MS = 20
"""Longest sleep of an idle consumer between fetches (Dramatiq's ``worker_timeout``, default 1 s, would add up to
a second of queue wait to every job); ``dramatiq_worker_timeout`` overrides it."""

SETTINGS = WorkerSettings()


class WarmBoot(Middleware):
    """Warm the process up once (after the broker is loaded, before the worker threads start), and give the
    worker prefetch 1 and a short idle poll before its consumers are created."""

    def after_process_boot(self, broker: Any) -> None:
        from . import tasks

        tasks.boot(SETTINGS, broker)

    def before_worker_boot(self, broker: Any, worker: Any) -> None:
        if not os.environ.get("dramatiq_queue_prefetch"):
            worker.queue_prefetch = 1
        if not os.environ.get("dramatiq_worker_timeout"):
            worker.worker_timeout = IDLE_POLL_MS


broker = make_broker(SETTINGS)
broker.add_middleware(HeldMessages())
broker.add_middleware(WarmBoot())
dramatiq.set_broker(broker)


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int((3600 + TIME_LIMIT_GRACE_S) * 1000))
def plan_grasps(job_id: str, spec_json: dict[str, Any], request_json: dict[str, Any], created_at: float,
                timeout_s: float) -> None:
    from . import tasks

    tasks.run_plan(job_id, spec_json, request_json, created_at, timeout_s, time_limited=TimeLimitExceeded)


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int(CALL_TIME_LIMIT_S * 1000))
def prepare_mesh(mesh_id: str) -> None:
    from . import tasks

    out = tasks.prepare_mesh(mesh_id)
    if out["error"]:
        log.error("preparing mesh %s failed: %s", mesh_id, out["error"]["detail"])


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int(CALL_TIME_LIMIT_S * 1000))
def build_scene_sdf(spec_json: dict[str, Any]) -> None:
    from . import tasks

    out = tasks.build_scene_sdf(spec_json)
    if out["error"]:
        log.error("building a scene field failed: %s", out["error"]["detail"])


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int(CALL_TIME_LIMIT_S * 1000))
def run_call(call_id: str, fn: str, args: list[Any]) -> None:
    from . import tasks

    tasks.run_call(call_id, fn, args)


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int(CALL_TIME_LIMIT_S * 1000))
def build_reachability_chunk(job_id: str, robot: str, chunk_size: int, index: int, n_chunks: int) -> None:
    from . import tasks

    if tasks.build_reachability_chunk(job_id, robot, chunk_size, index, n_chunks):
        assemble_reachability.send(job_id, robot, chunk_size)


@dramatiq.actor(queue_name=QUEUE, max_retries=0, time_limit=int(ASSEMBLY_TIME_LIMIT_S * 1000))
def assemble_reachability(job_id: str, robot: str, chunk_size: int) -> None:
    from . import tasks

    tasks.assemble_reachability(job_id, robot, chunk_size)
