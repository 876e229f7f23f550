"""Scene fields cached in Redis by the core's ``sdf_cache_key``, built once across all workers (single-flight).

``get_or_build(key, build, robot)``:

1. ``GET rg:sdf:<key>``: decoded and returned (a hit; its TTL is refreshed). An entry that does not decode
   (corrupt, truncated, another format version) is deleted and rebuilt, never trusted.
2. Else take the build lock ``rg:sdf-lock:<key>`` (``SET NX PX``) with a fencing token (``INCR
   rg:sdf-fence:<key>``). The holder builds, extends the lock while it builds, and writes the field only if the
   lock still holds its token (a Lua compare-and-set), so a holder that stalled past its timeout and was taken
   over cannot overwrite the new holder's work or release its lock.
3. Others wait for the value (a hit for them) or for the lock to vanish; a lock whose holder died expires after
   ``lock_s`` and the next waiter takes over.

With ``write_behind`` the builder returns its field at once and encodes and writes it from a thread (holding and
extending the lock until written, so waiters still get this build): a plan starts without waiting for the write.

Counters in ``rg:stats``: ``sdf_builds``, ``sdf_hits``, ``sdf_misses``, ``sdf_corrupt``, ``sdf_waits``.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

from . import keys
from .sdf_codec import CorruptField, decode, encode

__all__ = ["SDFCache"]

_PUT = """
if redis.call('get', KEYS[1]) == ARGV[1] then
  redis.call('set', KEYS[2], ARGV[2], 'PX', ARGV[3])
  redis.call('del', KEYS[1])
  return 1
end
return 0
"""
_EXTEND = """
if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('pexpire', KEYS[1], ARGV[2]) end
return 0
"""
_RELEASE = """
if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) end
return 0
"""
_DEL_IF_SAME = """
if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) end
return 0
"""

POLL_S = 0.05
log = logging.getLogger("workers")


class SDFCache:
    """The Redis field cache.

    Args:
        redis: a ``redis.Redis`` client with ``decode_responses=False``.
        ttl_s: life of an entry (s); the policy ``volatile-lru`` may evict it earlier under ``maxmemory``.
        lock_s: build lock timeout (s).
    """

    def __init__(self, redis: Any, ttl_s: float = 7 * 86400.0, lock_s: float = 60.0, write_behind: bool = False) -> None:
        self.r = redis
        self.write_behind = write_behind
        self._writers: list[threading.Thread] = []
        self.ttl_ms = int(ttl_s * 1000)
        self.lock_ms = max(100, int(lock_s * 1000))
        self._put = redis.register_script(_PUT)
        self._extend = redis.register_script(_EXTEND)
        self._release = redis.register_script(_RELEASE)
        self._del_if_same = redis.register_script(_DEL_IF_SAME)

    def _count(self, name: str) -> None:
        self.r.hincrby(keys.STATS, name, 1)

    def exists(self, key: str) -> bool:
        return bool(self.r.exists(keys.sdf(key)))

    def get(self, key: str, robot: Any = None) -> Any | None:
        """The cached field or None; a corrupt entry is deleted (counted) and reads as None."""
        data = self.r.get(keys.sdf(key))
        if data is None:
            return None
        try:
            sdf = decode(data, robot)
        except CorruptField:
            self._count("sdf_corrupt")
            self._del_if_same(keys=[keys.sdf(key)], args=[data])
            return None
        self.r.pexpire(keys.sdf(key), self.ttl_ms)
        return sdf

    def put(self, key: str, sdf: Any) -> None:
        """Store a field unconditionally (tests and pre-warming; builders go through the fenced path)."""
        self.r.set(keys.sdf(key), encode(sdf), px=self.ttl_ms)

    def get_or_build(self, key: str, build: Callable[[], Any], robot: Any = None,
                     wait_s: float | None = None) -> tuple[Any, bool]:
        """The field of ``key`` and whether it was a hit (found, or built by another worker while we waited).

        Args:
            key: the core's ``sdf_cache_key`` (sha256 hex).
            build: builds the field (called at most once here, only while holding the lock).
            robot: passed to the decoder's robot check.
            wait_s: give up waiting for another builder after this long and build anyway (default 10 lock
                timeouts; a live builder extends its lock, so this only bounds a pathological case).
        """
        deadline = time.monotonic() + (wait_s if wait_s is not None else 10 * self.lock_ms / 1000)
        waited = False
        while True:
            sdf = self.get(key, robot)
            if sdf is not None:
                self._count("sdf_hits")
                return sdf, True
            token = str(self.r.incr(keys.sdf_fence(key)))
            self.r.pexpire(keys.sdf_fence(key), self.ttl_ms)
            if self.r.set(keys.sdf_lock(key), token, nx=True, px=self.lock_ms) or time.monotonic() > deadline:
                return self._build(key, token, build, robot)
            if not waited:
                waited = True
                self._count("sdf_waits")
            while self.r.exists(keys.sdf_lock(key)) and not self.r.exists(keys.sdf(key)):
                if time.monotonic() > deadline:
                    break
                time.sleep(POLL_S)

    def _build(self, key: str, token: str, build: Callable[[], Any], robot: Any) -> tuple[Any, bool]:
        sdf = self.get(key, robot)  # written between our miss and taking the lock
        if sdf is not None:
            self._release(keys=[keys.sdf_lock(key)], args=[token])
            self._count("sdf_hits")
            return sdf, True
        self._count("sdf_misses")
        stop = threading.Event()
        keeper = threading.Thread(target=self._keep, args=(key, token, stop), daemon=True, name="sdf-lock")
        keeper.start()
        try:
            sdf = build()
            self._count("sdf_builds")
        except BaseException:
            stop.set()
            self._release(keys=[keys.sdf_lock(key)], args=[token])
            raise
        if not self.write_behind:
            try:
                self._write(key, token, sdf)
            finally:
                stop.set()
            return sdf, False

        def write() -> None:
            try:
                self._write(key, token, sdf)
            except Exception as e:  # noqa: BLE001 - the lock then expires and the next miss builds it again
                log.warning("writing the field %s to the cache failed: %r", key[:12], e)
            finally:
                stop.set()

        t = threading.Thread(target=write, daemon=True, name="sdf-write")
        t.start()
        self._writers = [w for w in self._writers if w.is_alive()] + [t]
        return sdf, False

    def _write(self, key: str, token: str, sdf: Any) -> None:
        self._put(keys=[keys.sdf_lock(key), keys.sdf(key)], args=[token, encode(sdf), self.ttl_ms])

    def flush(self, timeout_s: float = 30.0) -> None:
        """Wait for the fields being written behind (tests; a worker's jobs never need to)."""
        for w in list(self._writers):
            w.join(timeout_s)

    def _keep(self, key: str, token: str, stop: threading.Event) -> None:
        """Extend the lock every third of its timeout while the build runs (until it is no longer ours)."""
        while not stop.wait(self.lock_ms / 3000):
            try:
                if not self._extend(keys=[keys.sdf_lock(key)], args=[token, self.lock_ms]):
                    return
            except Exception:  # noqa: BLE001 - Redis away: the lock expires and another worker may take over
                return
