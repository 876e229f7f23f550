"""The interface every job backend implements (the embedded process pool here; a Redis/Dramatiq one later).

Jobs are plan jobs: a stored scene plus a :class:`~reachgrasp.models.PlanRequest`. A backend owns their records
(:class:`service.schemas.Job`), runs them off the API's event loop and threads, and reports progress. Besides jobs
it runs short synchronous computations (ranking, slice images) on the same runners through :meth:`call`, so no
planning code ever runs in the API process.
"""

from __future__ import annotations

import secrets
import time
from typing import Any, Protocol, runtime_checkable

from reachgrasp.models import PlanRequest

from ..schemas import Job, Progress

__all__ = ["JobBackend", "new_job_id", "Outcome"]

Outcome = dict[str, Any]
"""What a runner returns for a job: ``status`` (a final status, or ``interrupted`` when the server's shutdown
stopped it), ``started_at``, ``finished_at``, ``timings``, ``result_json`` or
``error`` (a problem dict). Plain data, so it crosses process (or network) boundaries as it is."""


def new_job_id() -> str:
    """``j`` + 16 hex of the creation time (ns) + 8 random hex: unique and sortable by creation time."""
    return f"j{time.time_ns():016x}{secrets.token_hex(4)}"


@runtime_checkable
class JobBackend(Protocol):
    """Submit, look up, list and cancel plan jobs; read their progress and results."""

    def start(self) -> None:
        """Start runners (warm them up) and recover records a previous server left."""

    def stop(self) -> None:
        """Stop accepting work and shut the runners down."""

    def submit(self, scene_id: str, spec_json: dict[str, Any], request: PlanRequest) -> Job:
        """Queue a plan of a stored scene; returns the queued job record."""

    def build_robot(self, robot: str, chunk_size: int, n_chunks: int) -> Job:
        """Queue the build of a stored robot's reachability space in ``n_chunks`` chunks of ``chunk_size`` poses
        (finished chunks in the data directory's chunk cache are reused); returns the ``robot`` job."""

    def get(self, job_id: str, with_result: bool = True) -> Job | None:
        """The job's record with its current progress (and, ``with_result``, its result once succeeded), or None."""

    def list(self, cursor: str | None, limit: int, status: str | None = None) -> tuple[list[Job], str | None]:
        """Jobs newest first, after ``cursor`` (a job id); returns the page and the next cursor."""

    def cancel(self, job_id: str) -> Job | None:
        """Cancel a queued job now, or ask a running one to stop at its next check. None if unknown."""

    def progress(self, job_id: str) -> Progress | None:
        """Phase and fraction of a job, or None if unknown."""

    def result(self, job_id: str) -> dict[str, Any] | None:
        """The PlanResult (JSON) of a succeeded job, else None."""

    async def call(self, fn: str, *args: Any) -> Any:
        """Run a short synchronous task (``service.jobs.runner.<fn>``) on a runner and await its return value."""

    def prepare_mesh(self, mesh_id: str) -> None:
        """Start building an uploaded mesh's distance field (idempotent)."""

    def ready(self) -> dict[str, Any]:
        """``backend_reachable`` (bool) and ``runners_warm`` (int)."""
