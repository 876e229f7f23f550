"""The 6-D grid of end-effector poses that a reachability space samples.

Axes are ``(x, y, z, roll, pitch, yaw)`` in the robot base frame (metres, radians; RPY as in
:mod:`reachgrasp.rotations`). Points along each axis follow ``numpy.arange(min, max, step)``: the
max is excluded. An angle axis whose span is a full turn (2*pi) is periodic.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["GridSpec", "AXIS_NAMES", "GRID_PRESETS"]

AXIS_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
_TWO_PI = 2.0 * math.pi


def _axis_len(lo: float, hi: float, step: float) -> int:
    # numpy.arange semantics, robust to float noise such as (1.1 - -1.1) / 0.1 = 22.000000000000004.
    return int(math.ceil((hi - lo) / step - 1e-9))


@dataclass(frozen=True)
class GridSpec:
    """Per-axis ``min``, ``max`` (excluded) and ``step`` of a 6-D pose grid.

    Lengths in metres, angles in radians, all in the robot base frame.
    """

    mins: tuple[float, float, float, float, float, float]
    maxs: tuple[float, float, float, float, float, float]
    steps: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        for name, v in (("mins", self.mins), ("maxs", self.maxs), ("steps", self.steps)):
            if len(v) != 6:
                raise ValueError(f"GridSpec.{name} needs 6 values (x y z roll pitch yaw), got {len(v)}")
            if not all(math.isfinite(float(a)) for a in v):
                raise ValueError(f"GridSpec.{name} must be finite, got {v}")
        object.__setattr__(self, "mins", tuple(float(a) for a in self.mins))
        object.__setattr__(self, "maxs", tuple(float(a) for a in self.maxs))
        object.__setattr__(self, "steps", tuple(float(a) for a in self.steps))
        for i, name in enumerate(AXIS_NAMES):
            if self.steps[i] <= 0:
                raise ValueError(f"GridSpec.steps[{name}] must be > 0, got {self.steps[i]}")
            if self.maxs[i] <= self.mins[i]:
                raise ValueError(
                    f"GridSpec {name}: max ({self.maxs[i]}) must be greater than min ({self.mins[i]})"
                )
            if i >= 3 and self.maxs[i] - self.mins[i] > _TWO_PI + 1e-9:
                raise ValueError(f"GridSpec {name}: angle span exceeds 2*pi")

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GridSpec":
        """From ``{"mins": [...], "maxs": [...], "steps": [...]}`` or per-axis ``{"x": [min, max, step], ...}``."""
        if "mins" in d:
            return cls(tuple(d["mins"]), tuple(d["maxs"]), tuple(d["steps"]))
        missing = [a for a in AXIS_NAMES if a not in d]
        if missing:
            raise ValueError(f"grid is missing axes {missing}; give [min, max, step] for each of {AXIS_NAMES}")
        rows = []
        for a in AXIS_NAMES:
            v = d[a]
            if len(v) != 3:
                raise ValueError(f"grid.{a} must be [min, max, step], got {v}")
            rows.append([_parse_number(x, f"grid.{a}") for x in v])
        mins, maxs, steps = zip(*rows)
        return cls(tuple(mins), tuple(maxs), tuple(steps))

    def to_dict(self) -> dict[str, list[float]]:
        return {"mins": list(self.mins), "maxs": list(self.maxs), "steps": list(self.steps)}

    # -- derived ------------------------------------------------------------------------------
    @cached_property
    def shape(self) -> tuple[int, ...]:
        return tuple(_axis_len(lo, hi, s) for lo, hi, s in zip(self.mins, self.maxs, self.steps))

    @property
    def n_poses(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @cached_property
    def periodic(self) -> tuple[bool, ...]:
        """True on angle axes whose samples cover a full turn (``n * step == 2*pi``)."""
        return tuple(
            i >= 3 and abs(n * s - _TWO_PI) < 1e-6 for i, (n, s) in enumerate(zip(self.shape, self.steps))
        )

    @cached_property
    def hash(self) -> str:
        """Stable short hash of the spec (rounded to 1e-9), used to key cached work."""
        payload = json.dumps([[round(v, 9) for v in t] for t in (self.mins, self.maxs, self.steps)])
        return hashlib.sha256(payload.encode()).hexdigest()[:16]

    def axes(self) -> list[NDArray[np.float64]]:
        """Sample values along each axis."""
        return [lo + s * np.arange(n) for lo, s, n in zip(self.mins, self.steps, self.shape)]

    # -- index <-> pose ---------------------------------------------------------------------
    def poses(self, flat_index: ArrayLike | None = None) -> NDArray[np.float64]:
        """(N, 6) poses of the given flat (C-order) cell indices; all cells if None."""
        if flat_index is None:
            flat_index = np.arange(self.n_poses)
        idx = np.unravel_index(np.asarray(flat_index, dtype=np.int64), self.shape)
        mins = np.asarray(self.mins)
        steps = np.asarray(self.steps)
        return mins + steps * np.stack(idx, axis=-1).astype(np.float64)

    def continuous_index(self, poses6: ArrayLike) -> NDArray[np.float64]:
        """(N, 6) poses -> (N, 6) fractional grid coordinates; periodic axes wrapped into [0, n)."""
        p = np.atleast_2d(np.asarray(poses6, dtype=np.float64))
        u = (p - np.asarray(self.mins)) / np.asarray(self.steps)
        for i, per in enumerate(self.periodic):
            if per:
                u[:, i] = np.mod(u[:, i], self.shape[i])
        return u

    def nearest_index(self, poses6: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Nearest cell of each pose: (flat index, inside). Outside cells get index -1."""
        u = np.rint(self.continuous_index(poses6)).astype(np.int64)
        inside = np.ones(len(u), dtype=bool)
        for i, (n, per) in enumerate(zip(self.shape, self.periodic)):
            if per:
                u[:, i] %= n
            else:
                inside &= (u[:, i] >= 0) & (u[:, i] < n)
        flat = np.full(len(u), -1, dtype=np.int64)
        flat[inside] = np.ravel_multi_index(tuple(u[inside].T), self.shape)
        return flat, inside

    def chunks(self, chunk_size: int) -> Iterator[tuple[int, int, int]]:
        """Yield ``(chunk_index, start, stop)`` flat ranges covering the grid."""
        for k, start in enumerate(range(0, self.n_poses, chunk_size)):
            yield k, start, min(start + chunk_size, self.n_poses)


def _parse_number(x: Any, field: str) -> float:
    """Numbers or simple expressions of pi in config files (:func:`reachgrasp.numbers.parse_number`)."""
    from reachgrasp.numbers import parse_number

    return parse_number(x, field)


_PI = math.pi
GRID_PRESETS: dict[str, GridSpec] = {
    # The paper's Fetch grid: 12 x 22 x 20 x 2 x 8 x 8 = 675,840 poses.
    "paper": GridSpec(
        (0.0, -1.1, 0.0, -_PI, -_PI, -_PI), (1.2, 1.1, 2.0, _PI, _PI, _PI), (0.1, 0.1, 0.1, _PI, _PI / 4, _PI / 4)
    ),
    # The authors' own dense configuration: 24 x 44 x 40 x 2 x 16 x 16 = 21,626,880 poses.
    "dense": GridSpec(
        (0.0, -1.1, 0.0, -_PI, -_PI, -_PI), (1.2, 1.1, 2.0, _PI, _PI, _PI), (0.05, 0.05, 0.05, _PI, _PI / 8, _PI / 8)
    ),
}
