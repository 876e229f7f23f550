"""The one error type of the core: every invalid input is a :class:`ReachgraspError` naming a field and a reason.

Callers map it in one place: the CLI prints ``str(err)`` and exits with code 2, the service answers 422 with a
problem body whose ``field`` and ``detail`` are ``err.field`` and ``err.reason``. It subclasses ``ValueError``
so existing ``except ValueError`` handlers keep working.
"""

from __future__ import annotations

__all__ = ["ReachgraspError"]


class ReachgraspError(ValueError):
    """Invalid input. ``field`` names the offending entry (dotted path, e.g. ``object.pose``), ``reason`` says why.

    Args:
        field: dotted path of the offending input ("" when the input as a whole is wrong).
        reason: one sentence, no trailing period.
        message: the full message (default ``"{field}: {reason}"``).
    """

    def __init__(self, field: str, reason: str, message: str | None = None) -> None:
        self.field, self.reason = field, reason
        super().__init__(message if message is not None else (f"{field}: {reason}" if field else reason))
