"""Worker and client settings from the environment (plain variables, so a worker needs no pydantic-settings).

``REDIS_URL`` selects the broker and the stores; the data directory is the API's (``REACHGRASP_DATA_DIR``, the
same volume on every host). Times are seconds.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["WorkerSettings", "DEFAULT_REDIS_URL", "QUEUE"]

DEFAULT_REDIS_URL = "redis://127.0.0.1:6379/0"
QUEUE = "reachgrasp"
"""The one Dramatiq queue: with one thread and prefetch 1 per process a worker holds one message at a time."""


def _default_data_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "reachgrasp"


def _float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        v = float(raw)
    except ValueError:
        raise ValueError(f"{name}: not a number: {raw!r}") from None
    if not v > 0:
        raise ValueError(f"{name}: must be > 0, got {raw!r}")
    return v


def _list(name: str, default: list[str]) -> list[str]:
    raw = os.environ.get(name)
    return default if raw is None else [s.strip() for s in raw.split(",") if s.strip()]


@dataclass(frozen=True)
class WorkerSettings:
    """Everything a worker process or the API's client needs to find Redis, the data and each other.

    Attributes:
        redis_url: ``REDIS_URL``.
        data_dir: ``REACHGRASP_DATA_DIR`` (meshes, scenes, job records, results; shared by API and workers).
        warmup_robots: ``REACHGRASP_WARMUP_ROBOTS`` (comma-separated), loaded and warmed once per process.
        broker_heartbeat_s: ``REACHGRASP_BROKER_HEARTBEAT_S``: a worker silent this long is dead and its
            unacknowledged message goes back to the queue.
        worker_heartbeat_s: ``REACHGRASP_WORKER_HEARTBEAT_S``: how often a worker reports (its key lives 3x).
        sdf_ttl_s: ``REACHGRASP_SDF_TTL_S``: life of a cached scene field in Redis (refreshed on every hit).
        sdf_lock_s: ``REACHGRASP_SDF_LOCK_S``: the single-flight build lock's timeout (a dead holder's lock is
            taken over after it; a live holder keeps extending it).
        call_timeout_s: ``REACHGRASP_CALL_TIMEOUT_S``: the API's wait for a rank or slice task.
        max_attempts: ``REACHGRASP_MAX_ATTEMPTS``: runs of a job whose worker died under it.
    """

    redis_url: str = field(default_factory=lambda: os.environ.get("REDIS_URL") or DEFAULT_REDIS_URL)
    data_dir: Path = field(default_factory=lambda: Path(os.environ.get("REACHGRASP_DATA_DIR") or _default_data_dir()))
    warmup_robots: list[str] = field(default_factory=lambda: _list("REACHGRASP_WARMUP_ROBOTS", ["fetch"]))
    broker_heartbeat_s: float = field(default_factory=lambda: _float("REACHGRASP_BROKER_HEARTBEAT_S", 5.0))
    worker_heartbeat_s: float = field(default_factory=lambda: _float("REACHGRASP_WORKER_HEARTBEAT_S", 1.0))
    sdf_ttl_s: float = field(default_factory=lambda: _float("REACHGRASP_SDF_TTL_S", 7 * 86400.0))
    sdf_lock_s: float = field(default_factory=lambda: _float("REACHGRASP_SDF_LOCK_S", 60.0))
    call_timeout_s: float = field(default_factory=lambda: _float("REACHGRASP_CALL_TIMEOUT_S", 300.0))
    max_attempts: int = field(default_factory=lambda: int(_float("REACHGRASP_MAX_ATTEMPTS", 2)))

    @property
    def worker_id(self) -> str:
        """``<host>:<pid>`` of this process."""
        return f"{socket.gethostname()}:{os.getpid()}"
