"""Job backends: the :class:`JobBackend` interface and its embedded process-pool implementation."""

from .backend import JobBackend, new_job_id

__all__ = ["JobBackend", "new_job_id"]
