"""Dramatiq's Redis broker tuned for at-least-once delivery of CPU-bound jobs.

* ``heartbeat_timeout`` of a few seconds (``REACHGRASP_BROKER_HEARTBEAT_S``): a worker process that stops
  beating (SIGKILL, power loss) is declared dead that soon and its unacknowledged message goes back to the queue.
  Live workers beat from a thread (:func:`beat`) even while one long job keeps their consumer from fetching.
* maintenance on every broker command (``maintenance_chance`` = the scale), so the requeue happens on the next
  pass of any worker instead of once in a thousand commands.
* one queue (:data:`workers.settings.QUEUE`); workers run one thread with prefetch 1.
* a client that counts failed commands (:class:`workers.stranded.CountingRedis`), so a worker can requeue the
  messages a lost fetch reply stranded in its own acknowledgement set (:mod:`workers.stranded`).

The API enqueues by actor name (:func:`enqueue`) without importing the actors, so it never loads the core.
"""

from __future__ import annotations

from typing import Any

import dramatiq
from dramatiq.brokers.redis import MAINTENANCE_SCALE, RedisBroker

from .settings import QUEUE, WorkerSettings
from .stranded import CountingRedis

__all__ = ["make_broker", "enqueue", "beat"]


def make_broker(settings: WorkerSettings, middleware: list[Any] | None = None) -> RedisBroker:
    """A Redis broker on ``settings.redis_url`` (``middleware``: None = Dramatiq's defaults)."""
    client = CountingRedis.from_url(settings.redis_url, socket_connect_timeout=2, socket_timeout=10,
                                  health_check_interval=5)
    broker = RedisBroker(client=client, heartbeat_timeout=int(settings.broker_heartbeat_s * 1000),
                         maintenance_chance=MAINTENANCE_SCALE, middleware=middleware)
    broker.declare_queue(QUEUE)
    return broker


def enqueue(broker: RedisBroker, actor_name: str, args: tuple[Any, ...], time_limit_s: float | None = None) -> str:
    """Queue a message for ``actor_name`` on the one queue; returns its message id."""
    options: dict[str, Any] = {"max_retries": 0}
    if time_limit_s is not None:
        options["time_limit"] = int(time_limit_s * 1000)
    msg: dramatiq.Message[Any] = dramatiq.Message(queue_name=QUEUE, actor_name=actor_name, args=args, kwargs={}, options=options)
    return broker.enqueue(msg).message_id


def beat(broker: RedisBroker) -> None:
    """One broker heartbeat for this process (any dispatched command records one; ``qsize`` changes nothing
    and also runs the maintenance pass that requeues dead workers' messages)."""
    broker.do_qsize(QUEUE)
