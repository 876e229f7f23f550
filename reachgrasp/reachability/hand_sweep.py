"""Does the open hand, posed at a grid cell, touch an obstacle? A batched point-sample test for embedding.

The hand's collision geometry (convex pieces in the end-effector frame) is replaced by points on the surface of
each piece, about ``spacing`` metres apart, grouped by piece with the piece's enclosing ball. A posed hand touches
an obstacle when any of its points lies inside the obstacle grown by ``margin`` metres (``margin`` about half the
point spacing, so a sample gap cannot hide a contact); a piece whose enclosing ball clears the grown obstacle is
skipped without testing its points. Obstacles are tested by their exact signed distance (box, sphere, cylinder);
a mesh obstacle stands in as its local bounding box (conservative).

All positions in metres in the robot base frame; the hand's points in the end-effector frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

try:
    from numba import njit
except ImportError:  # plain Python, slow but correct (as the SDF kernels without numba)

    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]
        return args[0] if args and callable(args[0]) else (lambda f: f)

__all__ = ["HandPoints", "hand_points_from_geometry", "posed_hand_hits", "DEFAULT_SPACING"]

DEFAULT_SPACING = 0.01
"""Metres between neighbouring surface points of the hand model (the grid it serves is 5-10 cm)."""

_BOX, _SPHERE, _CYLINDER = 0, 1, 2


@dataclass(frozen=True)
class HandPoints:
    """Surface points of the hand's convex pieces in the end-effector frame.

    Attributes:
        points: (N, 3) metres, the points of piece ``h`` at ``points[start[h]:start[h + 1]]``.
        start: (H + 1,) int64 offsets into ``points``.
        centre: (H, 3) centre of each piece's enclosing ball.
        radius: (H,) radius (m) of each piece's enclosing ball.
        margin: metres by which obstacles are grown for the point test.
    """

    points: NDArray[np.float64]
    start: NDArray[np.int64]
    centre: NDArray[np.float64]
    radius: NDArray[np.float64]
    margin: float

    @property
    def reach(self) -> float:
        """Radius (m) of a ball about the end-effector origin enclosing every piece (plus the margin)."""
        if len(self.radius) == 0:
            return 0.0
        return float(np.max(np.linalg.norm(self.centre, axis=1) + self.radius) + self.margin)


def _piece_mesh(geom: Any) -> Any:
    """A trimesh of one coal geometry in its own frame; None for shapes this module does not model."""
    import coal
    import trimesh

    if isinstance(geom, coal.ConvexBase):
        pts = np.asarray(geom.points(), dtype=np.float64).reshape(-1, 3)
        return trimesh.convex.convex_hull(pts)
    if isinstance(geom, coal.Box):
        return trimesh.creation.box(extents=2.0 * np.asarray(geom.halfSide, dtype=np.float64))
    if isinstance(geom, coal.Sphere):
        return trimesh.creation.icosphere(subdivisions=2, radius=float(geom.radius))
    if isinstance(geom, coal.Cylinder):
        return trimesh.creation.cylinder(radius=float(geom.radius), height=2.0 * float(geom.halfLength), sections=24)
    return None


def hand_points_from_geometry(
    hand_geometry: Sequence[tuple[Any, NDArray[np.float64]]], spacing: float = DEFAULT_SPACING
) -> HandPoints | None:
    """Sample ``[(coal geometry, T_ee_geom 4x4)]`` into :class:`HandPoints`; None if a piece's shape is not modelled.

    Deterministic: the surface samples are seeded.
    """
    import trimesh

    pts, start, centres, radii = [], [0], [], []
    for i, (geom, T) in enumerate(hand_geometry):
        mesh = _piece_mesh(geom)
        if mesh is None:
            return None
        n = int(min(20000, max(16, np.ceil(2.0 * mesh.area / spacing**2))))
        S, _ = trimesh.sample.sample_surface(mesh, n, seed=i)
        P = np.concatenate([np.asarray(S, dtype=np.float64), np.asarray(mesh.vertices, dtype=np.float64)])
        T = np.asarray(T, dtype=np.float64)
        P = P @ T[:3, :3].T + T[:3, 3]
        c = 0.5 * (P.min(axis=0) + P.max(axis=0))
        pts.append(P)
        start.append(start[-1] + len(P))
        centres.append(c)
        radii.append(float(np.max(np.linalg.norm(P - c, axis=1))))
    return HandPoints(
        np.ascontiguousarray(np.concatenate(pts) if pts else np.zeros((0, 3))), np.asarray(start, dtype=np.int64),
        np.asarray(centres, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64), 0.5 * spacing,
    )  # fmt: skip


def _obstacle_arrays(obstacles: Sequence[Any]) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """(K,) shape codes, (K, 3, 4) T_obstacle_base, (K, 3) shape parameters (box half extents; sphere radius;
    cylinder radius and half length)."""
    from reachgrasp.obstacles import Box, Cylinder, Sphere
    from reachgrasp.rotations import invert_transform

    kinds, Ti, par = [], [], []
    for ob in obstacles:
        T = np.asarray(ob.T_base_obstacle, dtype=np.float64)
        if isinstance(ob, Box):
            kind, p = _BOX, 0.5 * np.asarray(ob.size, dtype=np.float64)
        elif isinstance(ob, Sphere):
            kind, p = _SPHERE, np.array([ob.radius, 0.0, 0.0])
        elif isinstance(ob, Cylinder):
            kind, p = _CYLINDER, np.array([ob.radius, 0.5 * ob.length, 0.0])
        else:  # a mesh (or any other shape): its bounding box in its own frame
            corners = np.asarray(ob._local_corners(), dtype=np.float64)
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            T = T @ np.block([[np.eye(3), (0.5 * (lo + hi))[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
            kind, p = _BOX, 0.5 * (hi - lo)
        kinds.append(kind)
        par.append(p)
        Ti.append(invert_transform(T)[:3, :4])
    return (np.asarray(kinds, dtype=np.int64), np.asarray(Ti, dtype=np.float64).reshape(-1, 3, 4),
            np.asarray(par, dtype=np.float64).reshape(-1, 3))  # fmt: skip


@njit(cache=True, inline="always")
def _sd(kind: int, Ti: Any, par: Any, x: float, y: float, z: float) -> float:
    """Signed distance (m, negative inside) of a base-frame point to one obstacle."""
    lx = Ti[0, 0] * x + Ti[0, 1] * y + Ti[0, 2] * z + Ti[0, 3]
    ly = Ti[1, 0] * x + Ti[1, 1] * y + Ti[1, 2] * z + Ti[1, 3]
    lz = Ti[2, 0] * x + Ti[2, 1] * y + Ti[2, 2] * z + Ti[2, 3]
    if kind == 1:
        return np.sqrt(lx * lx + ly * ly + lz * lz) - par[0]
    if kind == 2:
        qx = np.sqrt(lx * lx + ly * ly) - par[0]
        qz = abs(lz) - par[1]
        out = np.sqrt(max(qx, 0.0) ** 2 + max(qz, 0.0) ** 2)
        return out + min(max(qx, qz), 0.0)
    qx = abs(lx) - par[0]
    qy = abs(ly) - par[1]
    qz = abs(lz) - par[2]
    out = np.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
    return out + min(max(qx, max(qy, qz)), 0.0)


@njit(cache=True)
def _hits_kernel(pos: Any, rot: Any, cand_p: Any, cand_o: Any, pts: Any, start: Any, centre: Any, radius: Any,
                 kinds: Any, Ti: Any, par: Any, margin: float) -> Any:  # fmt: skip
    M = cand_p.shape[0]
    out = np.zeros(M, dtype=np.bool_)
    for m in range(M):
        p = pos[cand_p[m]]
        R = rot[cand_o[m]]
        hit = False
        for k in range(kinds.shape[0]):
            for h in range(radius.shape[0]):
                c = centre[h]
                cx = R[0, 0] * c[0] + R[0, 1] * c[1] + R[0, 2] * c[2] + p[0]
                cy = R[1, 0] * c[0] + R[1, 1] * c[1] + R[1, 2] * c[2] + p[1]
                cz = R[2, 0] * c[0] + R[2, 1] * c[1] + R[2, 2] * c[2] + p[2]
                d = _sd(kinds[k], Ti[k], par[k], cx, cy, cz)
                if d > radius[h] + margin:
                    continue  # the piece's ball clears the grown obstacle
                if d <= -radius[h]:
                    hit = True  # the whole ball is inside
                    break
                for i in range(start[h], start[h + 1]):
                    q = pts[i]
                    x = R[0, 0] * q[0] + R[0, 1] * q[1] + R[0, 2] * q[2] + p[0]
                    y = R[1, 0] * q[0] + R[1, 1] * q[1] + R[1, 2] * q[2] + p[1]
                    z = R[2, 0] * q[0] + R[2, 1] * q[1] + R[2, 2] * q[2] + p[2]
                    if _sd(kinds[k], Ti[k], par[k], x, y, z) <= margin:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[m] = hit
    return out


def posed_hand_hits(
    hand: HandPoints,
    positions: NDArray[np.float64],
    rotations: NDArray[np.float64],
    cand_position: NDArray[np.int64],
    cand_rotation: NDArray[np.int64],
    obstacles: Sequence[Any],
) -> NDArray[np.bool_]:
    """(M,) True where the hand at ``positions[cand_position[m]]``, rotated by ``rotations[cand_rotation[m]]``, touches
    any obstacle.

    Args:
        hand: the hand's points (end-effector frame).
        positions: (P, 3) end-effector positions, base frame, metres.
        rotations: (O, 3, 3) end-effector orientations ``R_base_ee``.
        cand_position: (M,) indices into ``positions``.
        cand_rotation: (M,) indices into ``rotations``.
        obstacles: :mod:`reachgrasp.obstacles` shapes in the base frame.
    """
    cp = np.ascontiguousarray(cand_position, dtype=np.int64)
    co = np.ascontiguousarray(cand_rotation, dtype=np.int64)
    if len(cp) == 0 or not len(obstacles):
        return np.zeros(len(cp), dtype=bool)
    kinds, Ti, par = _obstacle_arrays(obstacles)
    return np.asarray(_hits_kernel(np.ascontiguousarray(positions, dtype=np.float64),
                                   np.ascontiguousarray(rotations, dtype=np.float64), cp, co, hand.points, hand.start,
                                   hand.centre, hand.radius, kinds, Ti, par, float(hand.margin)), dtype=bool)  # fmt: skip
