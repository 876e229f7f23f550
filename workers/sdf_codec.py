"""Bytes of a reachability field for the Redis cache: the core's ``ReachabilitySDF.to_bytes`` / ``from_bytes``
(JSON header with a payload digest + one zstd frame of float32 values and packed mask bits).

Never pickle: a cache entry is data another process (or anyone with Redis access) wrote, so it is parsed, checked
and rebuilt when anything is off (:class:`CorruptField`).
"""

from __future__ import annotations

from typing import Any

__all__ = ["encode", "decode", "CorruptField"]


class CorruptField(ValueError):
    """A cache entry that is not a field this code can trust (corrupt, truncated, wrong format version, another
    robot's field)."""


def encode(sdf: Any) -> bytes:
    """The field as bytes."""
    return bytes(sdf.to_bytes())


def decode(data: bytes, robot: Any = None) -> Any:
    """The field encoded in ``data``; :class:`CorruptField` when it cannot be trusted.

    Args:
        data: bytes from :func:`encode`.
        robot: the robot the field must belong to (the core refuses a field recorded for another robot).
    """
    from reachgrasp.reachability.sdf import ReachabilitySDF

    try:
        return ReachabilitySDF.from_bytes(data, robot=robot)
    except Exception as e:  # noqa: BLE001 - any parse failure means: do not trust it, rebuild
        raise CorruptField(f"cached field unreadable ({type(e).__name__}: {e})") from None
