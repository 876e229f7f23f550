"""What the routes share: settings, storage, the job backend, metrics, and the API process's own core resources
(robot configs and base fields, used only to compute scene cache keys — never to plan)."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from fastapi import Request

from .jobs.backend import JobBackend
from .metrics import Metrics
from .settings import Settings
from .storage import Storage

__all__ = ["AppState", "get_state"]


@dataclass
class AppState:
    settings: Settings
    storage: Storage
    backend: JobBackend
    metrics: Metrics
    resources: Any
    idempotency_lock: threading.Lock = field(default_factory=threading.Lock)


def get_state(request: Request) -> AppState:
    return request.app.state.reachgrasp
