"""Every Redis key the workers and the API's client use (prefix ``rg:``; Dramatiq's own keys are ``dramatiq:*``).

Keys without a TTL (jobs, the job index, stats, Dramatiq's queues) must never be evicted: the documented Redis
policy is ``volatile-lru``, which evicts only keys with a TTL (the SDF cache, progress, stop flags, heartbeats).
"""

from __future__ import annotations

PREFIX = "rg:"
JOBS = PREFIX + "jobs"  # sorted set of job ids (all scores 0: ordered by id = by creation time)
EVENTS = PREFIX + "events"  # stream of finished jobs (status, timings), read by every API for its metrics
STATS = PREFIX + "stats"  # hash of counters: sdf_builds, sdf_hits, sdf_misses, sdf_corrupt, sdf_takeovers
RECENT_MESHES = PREFIX + "meshes:recent"  # sorted set mesh id -> time prepared: every idle worker loads the newest


def job(job_id: str) -> str:
    return f"{PREFIX}job:{job_id}"


def progress(job_id: str) -> str:
    return f"{PREFIX}progress:{job_id}"


def stop(job_id: str) -> str:
    return f"{PREFIX}stop:{job_id}"


def reply(call_id: str) -> str:
    return f"{PREFIX}reply:{call_id}"


def worker(worker_id: str) -> str:
    return f"{PREFIX}worker:{worker_id}"


WORKER_PATTERN = PREFIX + "worker:*"


def preparing(mesh_id: str) -> str:
    return f"{PREFIX}preparing:{mesh_id}"


def sdf(key: str) -> str:
    return f"{PREFIX}sdf:{key}"


def sdf_lock(key: str) -> str:
    return f"{PREFIX}sdf-lock:{key}"


def sdf_fence(key: str) -> str:
    return f"{PREFIX}sdf-fence:{key}"


SDF_PATTERN = PREFIX + "sdf:*"


def robot_chunks(job_id: str) -> str:
    """Set of the finished chunk indices of a robot build job (the fan-in: the last one triggers the assembly)."""
    return f"{PREFIX}robot-chunks:{job_id}"


def robot_computed(job_id: str) -> str:
    """List of ``<chunk>:<worker id>`` for every chunk a worker computed (not read from the chunk cache), noted
    before the chunk is stored: a worker killed in between may leave a chunk noted twice, never one not noted."""
    return f"{PREFIX}robot-computed:{job_id}"
