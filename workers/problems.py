"""Problem details (RFC 9457) for job outcomes, shared by the workers and the API's embedded runner."""

from __future__ import annotations

import logging
import traceback
from typing import Any

__all__ = ["PROBLEM_TYPE", "problem", "core_problem", "internal_problem"]

PROBLEM_TYPE = "https://reachgrasp.dev/problems/"
"""Prefix of every problem ``type`` (the API's too: ``service.problems`` re-exports it)."""


def problem(status: int, detail: str, field: str | None = None, slug: str = "error",
            title: str = "Error") -> dict[str, Any]:
    """A problem body; ``field`` names the request field at fault when there is one."""
    d: dict[str, Any] = {"type": PROBLEM_TYPE + slug, "title": title, "status": status, "detail": detail}
    if field:
        d["field"] = field
    return d


def core_problem(e: Exception) -> dict[str, Any]:
    """A 422 from a core error (``ReachgraspError`` and the like carry ``field`` and ``reason``)."""
    field = getattr(e, "field", "") or None
    reason = getattr(e, "reason", None) or str(e)
    return problem(422, f"{field}: {reason}" if field else reason, field, "validation", "Invalid input")


def internal_problem(e: BaseException, where: str, log: logging.Logger) -> dict[str, Any]:
    """A 500 for an unexpected failure in ``where`` (``"runner"``, ``"worker"``); the traceback goes to ``log``."""
    log.error("%s task failed:\n%s", where, "".join(traceback.format_exception(e)))
    return problem(500, f"internal error in the {where} ({type(e).__name__}: {e})", None, "internal",
                   "Internal server error")
