"""Messages stranded in this worker's acknowledgement set by a reply Redis never delivered.

Dramatiq's Redis broker fetches with a server-side script that moves message ids from the queue into the set of
messages this broker holds unacknowledged (``<namespace>:__acks__.<broker_id>.<queue>``). If the connection drops
after the script ran and before its reply arrived (Redis stopped or restarted, a network cut), the consumer only
sees a connection error: the moved messages sit in the set of a broker that is alive and beating, so the
dead-worker requeue never returns them and their jobs stay queued for ever.

After any failed command on the broker's connection (:class:`CountingRedis`), :class:`StrandedSweeper` compares
that set with the messages this process is working on (:class:`HeldMessages`) twice, one heartbeat apart, and
requeues the ids found unheld both times. A message in transit between the fetch and its worker thread is held
by the second look; a requeued message whose job already finished is skipped by the job store's claim.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import redis
from dramatiq.middleware import Middleware

__all__ = ["CountingRedis", "HeldMessages", "StrandedSweeper", "ack_set_key"]

log = logging.getLogger("workers")


class CountingRedis(redis.Redis):
    """A Redis client that counts the commands that failed on the connection (``connection_errors``)."""

    connection_errors: int = 0

    def execute_command(self, *args: Any, **options: Any) -> Any:
        try:
            return super().execute_command(*args, **options)
        except (redis.ConnectionError, redis.TimeoutError):
            self.connection_errors += 1
            raise


class HeldMessages(Middleware):
    """The broker message ids (``redis_message_id``) this process has taken and not finished processing."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ids: set[str] = set()

    def ids(self) -> set[str]:
        with self._lock:
            return set(self._ids)

    def before_process_message(self, broker: Any, message: Any) -> None:
        mid = message.options.get("redis_message_id")
        if mid:
            with self._lock:
                self._ids.add(mid)

    def after_process_message(self, broker: Any, message: Any, *, result: Any = None,
                              exception: BaseException | None = None) -> None:
        self._drop(message)

    def after_skip_message(self, broker: Any, message: Any) -> None:
        self._drop(message)

    def _drop(self, message: Any) -> None:
        with self._lock:
            self._ids.discard(message.options.get("redis_message_id"))


def ack_set_key(broker: Any, queue_name: str) -> str:
    """The Redis set of ``queue_name`` messages ``broker`` fetched and has not acknowledged."""
    return f"{broker.namespace}:__acks__.{broker.broker_id}.{queue_name}"


class StrandedSweeper:
    """Requeue, after a connection failure, the messages in this broker's acknowledgement set it does not hold.

    Call :meth:`sweep` on every heartbeat; it does nothing until the client has counted a failed command.

    Args:
        broker: the Dramatiq Redis broker whose client is a :class:`CountingRedis`.
        held: the process's :class:`HeldMessages` middleware.
        queue_name: the queue to sweep.
    """

    def __init__(self, broker: Any, held: HeldMessages, queue_name: str) -> None:
        self.broker = broker
        self.held = held
        self.queue_name = queue_name
        self._errors_seen = 0
        self._armed = False
        self._first_look: set[str] | None = None

    def sweep(self) -> list[str]:
        """One look; returns the ids requeued (empty unless two looks in a row found them unheld)."""
        errors = int(getattr(self.broker.client, "connection_errors", 0))
        if errors != self._errors_seen:
            self._errors_seen, self._armed, self._first_look = errors, True, None
        if not self._armed:
            return []
        members = self.broker.client.smembers(ack_set_key(self.broker, self.queue_name))
        unheld = {m.decode() if isinstance(m, bytes) else str(m) for m in members} - self.held.ids()
        if int(getattr(self.broker.client, "connection_errors", 0)) != self._errors_seen:
            return []  # failed again in between: start over on the next look
        if self._first_look is None:
            self._first_look = unheld
            return []
        stranded = sorted(unheld & self._first_look)
        if stranded:
            self.broker.do_requeue(self.queue_name, *stranded)
            log.warning("requeued %d message(s) stranded by a lost Redis reply: %s", len(stranded), stranded)
        self._armed, self._first_look = False, None
        return stranded
