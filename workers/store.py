"""Job records in Redis (``rg:job:<id>`` hashes, no TTL), mirrored to ``jobs/<id>.json`` of the data directory.

A record has the fields of the API's ``Job`` model; status changes are Lua scripts, so a cancel and a worker's
claim never both win, and a worker finishes a job only for the attempt it claimed (a worker declared dead whose
message was requeued cannot overwrite the next attempt). Progress (``rg:progress:<id>``) and stop flags
(``rg:stop:<id>``) carry a TTL; finished jobs are announced on the ``rg:events`` stream for the APIs' metrics.
"""

from __future__ import annotations

import json
import logging
import time
from typing import Any

from . import keys
from .datadir import DataDir

__all__ = ["JobStore", "FINISHED"]

log = logging.getLogger("workers.store")

FINISHED = ("succeeded", "failed", "cancelled")
LIVE_TTL_S = 86400
EVENTS_MAXLEN = 10000

_CLAIM = """
local st = redis.call('hget', KEYS[1], 'status')
if not st then return {-1, ''} end
if st == 'succeeded' or st == 'failed' or st == 'cancelled' then return {0, st} end
if redis.call('exists', KEYS[2]) == 1 then return {-3, st} end
local ran = tonumber(redis.call('hget', KEYS[1], 'attempts') or '0')
if ran >= tonumber(ARGV[2]) then return {-2, tostring(ran)} end
local n = redis.call('hincrby', KEYS[1], 'attempts', 1)
redis.call('hset', KEYS[1], 'status', 'running', 'started_at', ARGV[1], 'worker', ARGV[3])
return {n, 'running'}
"""
_FINISH = """
local st = redis.call('hget', KEYS[1], 'status')
if not st then return 0 end
if st == 'succeeded' or st == 'failed' or st == 'cancelled' then return 0 end
if ARGV[1] ~= '' and redis.call('hget', KEYS[1], 'attempts') ~= ARGV[1] then return 0 end
redis.call('hset', KEYS[1], 'status', ARGV[2], 'finished_at', ARGV[3], 'timings', ARGV[4], 'error', ARGV[5])
if ARGV[6] ~= '' then redis.call('hset', KEYS[1], 'started_at', ARGV[6]) end
redis.call('xadd', KEYS[2], 'MAXLEN', '~', ARGV[8], '*', 'job', ARGV[7], 'status', ARGV[2], 'timings', ARGV[4])
return 1
"""
_CANCEL = """
local st = redis.call('hget', KEYS[1], 'status')
if not st then return false end
if st == 'queued' then
  redis.call('hset', KEYS[1], 'status', 'cancelled', 'finished_at', ARGV[1])
  redis.call('xadd', KEYS[3], 'MAXLEN', '~', ARGV[4], '*', 'job', ARGV[3], 'status', 'cancelled', 'timings', '{}')
  return 'cancelled'
end
if st == 'running' then redis.call('set', KEYS[2], '1', 'EX', ARGV[2]) end
return st
"""
_CHUNK_START = """
local st = redis.call('hget', KEYS[1], 'status')
if not st then return '' end
if st == 'queued' then
  redis.call('hset', KEYS[1], 'status', 'running', 'started_at', ARGV[1], 'attempts', 1, 'worker', ARGV[2])
  return 'running'
end
return st
"""
_CHUNK_DONE = """
local st = redis.call('hget', KEYS[1], 'status')
if not st then return {-1, 0} end
if st == 'succeeded' or st == 'failed' or st == 'cancelled' then return {-2, 0} end
redis.call('sadd', KEYS[2], ARGV[1])
redis.call('expire', KEYS[2], ARGV[3])
local n = redis.call('scard', KEYS[2])
redis.call('hset', KEYS[1], 'chunks_done', n)
if n >= tonumber(ARGV[2]) then return {n, 1} end
return {n, 0}
"""


def _loads(raw: Any, default: Any) -> Any:
    if raw in (None, b"", ""):
        return default
    try:
        return json.loads(raw)
    except ValueError:
        return default


def _num(raw: Any) -> float | None:
    return None if raw in (None, b"", "") else float(raw)


class JobStore:
    """Job records over one ``redis.Redis`` client (``decode_responses=False``) and the data directory."""

    def __init__(self, redis: Any, data: DataDir) -> None:
        self.r, self.data = redis, data
        self._claim = redis.register_script(_CLAIM)
        self._finish = redis.register_script(_FINISH)
        self._cancel = redis.register_script(_CANCEL)
        self._chunk_start = redis.register_script(_CHUNK_START)
        self._chunk_done = redis.register_script(_CHUNK_DONE)

    # -- records -----------------------------------------------------------------------------------------------
    def create(self, job_id: str, scene_id: str, request_json: dict[str, Any], created_at: float) -> dict[str, Any]:
        """A new queued record (Redis first, then the mirror); returns it."""
        with self.r.pipeline(transaction=True) as p:
            p.hset(keys.job(job_id), mapping={
                "id": job_id, "status": "queued", "scene_id": scene_id, "request": json.dumps(request_json),
                "created_at": repr(created_at), "attempts": 0, "timings": "{}", "error": ""})
            p.zadd(keys.JOBS, {job_id: 0})
            p.execute()
        return self.mirror(job_id) or {}

    def create_robot_build(self, job_id: str, robot: str, chunk_size: int, n_chunks: int,
                           created_at: float) -> dict[str, Any]:
        """A new queued robot build record (its chunks are sent by the caller); returns it."""
        with self.r.pipeline(transaction=True) as p:
            p.hset(keys.job(job_id), mapping={
                "id": job_id, "kind": "robot", "status": "queued", "robot": robot, "chunk_size": chunk_size,
                "n_chunks": n_chunks, "chunks_done": 0, "created_at": repr(created_at), "attempts": 0,
                "timings": "{}", "error": ""})
            p.zadd(keys.JOBS, {job_id: 0})
            p.execute()
        return self.mirror(job_id) or {}

    def chunk_started(self, job_id: str, worker_id: str) -> str:
        """A worker takes a chunk: the job turns ``running`` (first chunk); returns its status ('' if unknown)."""
        st = self._chunk_start(keys=[keys.job(job_id)], args=[repr(time.time()), worker_id])
        return st.decode() if isinstance(st, bytes) else str(st or "")

    def chunk_done(self, job_id: str, index: int, n_chunks: int) -> tuple[int, bool]:
        """Add a finished chunk to the job's set and count the set in one step (a Lua script): ``(finished, all
        done)``; all done is true for whoever completes the set (and for a redelivered chunk message after it, so
        a worker killed between the count and sending the assembly does not strand the job; the assembly is
        idempotent). ``(-1|-2, False)``: unknown or already finished job."""
        n, last = self._chunk_done(keys=[keys.job(job_id), keys.robot_chunks(job_id)],
                                   args=[index, n_chunks, LIVE_TTL_S])
        return int(n), bool(int(last))

    def set_assembling(self, job_id: str) -> None:
        self.r.hset(keys.job(job_id), "assembling", 1)

    def record(self, job_id: str, live: bool = True) -> dict[str, Any] | None:
        """The record as the API's ``Job`` model reads it (progress merged in when ``live``), or None."""
        with self.r.pipeline(transaction=False) as p:
            p.hgetall(keys.job(job_id))
            p.get(keys.progress(job_id))
            h, prog = p.execute()
        if not h:
            return None
        return self._to_record(h, prog if live else None)

    def records(self, job_ids: list[str]) -> list[dict[str, Any]]:
        with self.r.pipeline(transaction=False) as p:
            for j in job_ids:
                p.hgetall(keys.job(j))
                p.get(keys.progress(j))
            out = p.execute()
        return [self._to_record(h, prog) for h, prog in zip(out[::2], out[1::2]) if h]

    @staticmethod
    def _to_record(h: dict[bytes, bytes], prog: bytes | None) -> dict[str, Any]:
        g = {k.decode(): v.decode() for k, v in h.items()}
        kind = g.get("kind", "plan")
        rec: dict[str, Any] = {
            "id": g["id"], "kind": kind, "status": g["status"], "scene_id": g.get("scene_id"),
            "request": _loads(g.get("request"), {}) if kind == "plan" else None, "robot": g.get("robot"),
            "created_at": float(g["created_at"]),
            "started_at": _num(g.get("started_at")), "finished_at": _num(g.get("finished_at")),
            "progress": {"phase": "queued", "fraction": 0.0}, "timings": _loads(g.get("timings"), {}),
            "attempts": int(g.get("attempts") or 0), "error": _loads(g.get("error"), None),
        }
        if rec["status"] == "succeeded":
            rec["progress"] = {"phase": "done", "fraction": 1.0}
        elif kind == "robot":
            if rec["status"] == "running":
                n = max(1, int(g.get("n_chunks") or 1))
                rec["progress"] = ({"phase": "assembling", "fraction": 0.0} if g.get("assembling") else
                                   {"phase": "reachability", "fraction": min(1.0, int(g.get("chunks_done") or 0) / n)})
        elif rec["status"] in ("queued", "running") and prog:
            p = _loads(prog, {})
            if p.get("attempt") == rec["attempts"] and "phase" in p:
                rec["status"] = "running"
                rec["progress"] = {"phase": p["phase"], "fraction": float(p.get("fraction", 0.0))}
                if rec["started_at"] is not None:
                    rec["timings"]["queue_wait"] = rec["started_at"] - rec["created_at"]
        return rec

    def mirror(self, job_id: str) -> dict[str, Any] | None:
        """Write the record to ``jobs/<id>.json`` (best effort: Redis is the truth); returns it."""
        rec = self.record(job_id, live=False)
        if rec is not None:
            try:
                self.data.put_job(rec)
            except OSError as e:
                log.warning("could not mirror job %s to the data directory: %s", job_id, e)
        return rec

    def page(self, cursor: str | None, count: int) -> list[str]:
        """Up to ``count`` job ids, newest first, older than ``cursor``."""
        hi = f"({cursor}" if cursor else "+"
        return [m.decode() for m in self.r.zrevrangebylex(keys.JOBS, hi, "-", start=0, num=count)]

    # -- transitions -------------------------------------------------------------------------------------------
    def claim(self, job_id: str, worker_id: str, max_attempts: int) -> tuple[int, str]:
        """A worker takes the job: ``(attempt, 'running')``; ``(0, status)`` if finished; ``(-1, '')`` if unknown;
        ``(-2, n)`` if it ran ``max_attempts`` times already; ``(-3, status)`` if a stop was requested."""
        n, st = self._claim(keys=[keys.job(job_id), keys.stop(job_id)],
                            args=[repr(time.time()), max_attempts, worker_id])
        return int(n), st.decode() if isinstance(st, bytes) else str(st)

    def finish(self, job_id: str, attempt: int | None, status: str, timings: dict[str, Any],
               error: dict[str, Any] | None = None, started_at: float | None = None) -> bool:
        """Record a final state for ``attempt`` (None: whatever attempt); False if it was finished already or
        another attempt owns it."""
        ok = self._finish(keys=[keys.job(job_id), keys.EVENTS], args=[
            "" if attempt is None else str(attempt), status, repr(time.time()), json.dumps(timings),
            json.dumps(error) if error else "", "" if started_at is None else repr(started_at), job_id,
            EVENTS_MAXLEN])
        if ok:
            self.r.delete(keys.progress(job_id), keys.stop(job_id))
            self.mirror(job_id)
        return bool(ok)

    def cancel(self, job_id: str) -> str | None:
        """Cancel a queued job now (``'cancelled'``) or flag a running one to stop; returns the status seen."""
        st = self._cancel(keys=[keys.job(job_id), keys.stop(job_id), keys.EVENTS],
                          args=[repr(time.time()), LIVE_TTL_S, job_id, EVENTS_MAXLEN])
        if st is None:
            return None
        st = st.decode() if isinstance(st, bytes) else str(st)
        if st == "cancelled":
            self.mirror(job_id)
        return st

    # -- live state --------------------------------------------------------------------------------------------
    def put_progress(self, job_id: str, attempt: int, phase: str, fraction: float, started_at: float) -> None:
        self.r.set(keys.progress(job_id), json.dumps({
            "phase": phase, "fraction": max(0.0, min(1.0, float(fraction))), "attempt": attempt,
            "started_at": started_at}), ex=LIVE_TTL_S)

    def stop_requested(self, job_id: str) -> bool:
        return bool(self.r.exists(keys.stop(job_id)))
