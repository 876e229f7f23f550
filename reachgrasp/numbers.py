"""Numbers in configs and on the command line: plain numbers and short products/quotients of them and ``pi``.

``parse_number`` accepts e.g. ``0.1``, ``-3.5e-2``, ``pi``, ``-pi``, ``pi/4``, ``2*pi``, ``-3*pi/4``: an optional
sign, then up to four factors (a decimal number or ``pi``) joined by ``*`` or ``/``. Nothing is evaluated as code,
so no input can run long or reach anything (``9**9**9`` is rejected, not computed).
"""

from __future__ import annotations

import math
import re
from typing import Any

from reachgrasp.errors import ReachgraspError

__all__ = ["parse_number", "parse_numbers"]

_FACTOR = r"(?:pi|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,3})?)"
_EXPR = re.compile(rf"^([+-]?)({_FACTOR})((?:[*/]{_FACTOR}){{0,3}})$")
_TAIL = re.compile(rf"([*/])({_FACTOR})")
_MAX_LEN = 64


def _factor(tok: str) -> float:
    return math.pi if tok == "pi" else float(tok)


def parse_number(x: Any, field: str) -> float:
    """A finite float from a number or a short expression of ``pi`` (module docstring).

    Args:
        x: an int/float, or a string such as ``"pi/4"``.
        field: the name of the input, for the error message.

    Raises:
        ReachgraspError: ``field`` with the reason (not a number, not finite, division by zero).
    """
    if isinstance(x, bool):
        raise ReachgraspError(field, f"expected a number, got {x!r}")
    if isinstance(x, (int, float)):
        try:
            v = float(x)
        except OverflowError:
            raise ReachgraspError(field, f"number out of range: {x!r}") from None
        if not math.isfinite(v):
            raise ReachgraspError(field, f"must be finite, got {x!r}")
        return v
    if not isinstance(x, str):
        raise ReachgraspError(field, f"expected a number, got {type(x).__name__}")
    s = x.strip().replace(" ", "").lower()
    if s.lstrip("+-") in ("nan", "inf", "infinity"):
        raise ReachgraspError(field, f"must be finite, got {x!r}")
    m = _EXPR.match(s) if len(s) <= _MAX_LEN else None
    if m is None:
        shown = x if len(x) <= _MAX_LEN else x[:_MAX_LEN] + "..."
        raise ReachgraspError(field, f"expected a number or an expression of pi such as 'pi/4' or '-3*pi/4', got {shown!r}")
    v = _factor(m.group(2))
    for op, tok in _TAIL.findall(m.group(3)):
        f = _factor(tok)
        if op == "/":
            if f == 0.0:
                raise ReachgraspError(field, f"division by zero in {x!r}")
            v /= f
        else:
            v *= f
    if m.group(1) == "-":
        v = -v
    if not math.isfinite(v):
        raise ReachgraspError(field, f"must be finite, got {x!r}")
    return v


def parse_numbers(text: str, field: str, count: int | tuple[int, ...] | None = None) -> list[float]:
    """Whitespace- or comma-separated numbers (each as :func:`parse_number`); ``count`` = allowed lengths."""
    if not isinstance(text, str):
        raise ReachgraspError(field, f"expected a string of numbers, got {type(text).__name__}")
    parts = text.replace(",", " ").split()
    if len(parts) > 64:
        raise ReachgraspError(field, f"expected at most 64 numbers, got {len(parts)}")
    vals = [parse_number(p, field) for p in parts]
    allowed = (count,) if isinstance(count, int) else count
    if allowed is not None and len(vals) not in allowed:
        want = " or ".join(str(n) for n in allowed)
        raise ReachgraspError(field, f"expected {want} numbers, got {len(vals)}")
    return vals
