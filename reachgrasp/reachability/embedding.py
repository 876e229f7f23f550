"""Embedding obstacles into a 6-D reachability mask: cells whose pose is blocked by an obstacle become unreachable.

Obstacles are shapes from :mod:`reachgrasp.obstacles` in the robot base frame; distances in metres. Three modes (see
:func:`embed_obstacles`): the paper's (grid POSITION inside an obstacle grown by the hand radius), the hand's
collision geometry at each cell's full pose, or a re-check of each cell's stored arm solution.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Literal, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.reachability.grid import GridSpec
from reachgrasp.reachability.hand_sweep import HandPoints, hand_points_from_geometry, posed_hand_hits

__all__ = ["embed_obstacles", "obstacle_cells", "cell_offsets", "CELL_SAMPLE_FRACTION"]

CELL_SAMPLE_FRACTION = 0.25
"""``mode="hand"`` with ``within_cell``: besides a cell's centre, the hand is tested at the 12 poses this fraction of
a grid step away along each of the six axes (x, y, z, roll, pitch, yaw), and the cell is blocked only when all 13
touch an obstacle (a cell stands for the poses around its centre)."""


def _check_mask(mask: Any, grid: GridSpec) -> NDArray[np.bool_]:
    """``mask`` as a C-contiguous bool array of ``grid.shape``; ValueError naming the mismatch otherwise."""
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array, got dtype {m.dtype}")
    if m.shape != tuple(grid.shape):
        raise ValueError(f"mask shape {m.shape} does not match the grid shape {tuple(grid.shape)}")
    return np.ascontiguousarray(m)


def _grid_positions(grid: GridSpec) -> NDArray[np.float64]:
    """(nx*ny*nz, 3) sample positions in C order of the first three axes."""
    xs, ys, zs = grid.axes()[:3]
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def _grid_rotations(grid: GridSpec) -> NDArray[np.float64]:
    """(nr*np*nyaw, 3, 3) ``R_base_ee`` of the grid's orientations in C order of the last three axes."""
    from reachgrasp.rotations import rpy_to_matrix

    return np.asarray(rpy_to_matrix(_grid_rpy(grid)), dtype=np.float64)


def _grid_rpy(grid: GridSpec) -> NDArray[np.float64]:
    """(nr*np*nyaw, 3) roll, pitch, yaw of the grid's orientations in C order of the last three axes (rad)."""
    r, p, y = grid.axes()[3:]
    R_, P_, Y_ = np.meshgrid(r, p, y, indexing="ij")
    return np.stack([R_.ravel(), P_.ravel(), Y_.ravel()], axis=1)


def obstacle_cells(grid: GridSpec, obstacles: Sequence[Any], inflate: float = 0.0) -> NDArray[np.bool_]:
    """(nx, ny, nz) True where the grid POSITION lies inside any obstacle grown by ``inflate`` metres."""
    pts = _grid_positions(grid)
    hit = np.zeros(len(pts), dtype=bool)
    for ob in obstacles:
        hit |= ob.contains(pts, inflate=inflate)
    return hit.reshape(grid.shape[:3])


def _hand_reach(hand_geometry: Sequence[tuple[Any, NDArray[np.float64]]]) -> float:
    """Radius (m) of a ball about the end-effector origin that encloses all hand geometry."""
    reach = 0.0
    for geom, T in hand_geometry:
        geom.computeLocalAABB()
        c = 0.5 * (np.asarray(geom.aabb_local.min_) + np.asarray(geom.aabb_local.max_))
        centre = np.asarray(T)[:3, :3] @ c + np.asarray(T)[:3, 3]
        reach = max(reach, float(np.linalg.norm(centre) + geom.aabb_radius))
    return reach


def _coal_hand_collides(
    hand_geometry: Sequence[tuple[Any, NDArray[np.float64]]], obstacles: Sequence[Any]
) -> Callable[[NDArray[np.float64]], NDArray[np.bool_]]:
    """Callable: (M, 4, 4) T_base_ee -> (M,) True where any hand geometry touches any obstacle (coal.collide)."""
    import coal

    obs = [ob.to_coal() for ob in obstacles]
    hand = [(g, np.asarray(T, dtype=np.float64)) for g, T in hand_geometry]
    req = coal.CollisionRequest()

    def collides(T_base_ee: NDArray[np.float64]) -> NDArray[np.bool_]:
        out = np.zeros(len(T_base_ee), dtype=bool)
        for i, Tee in enumerate(T_base_ee):
            for g, T_ee_g in hand:
                Tg = Tee @ T_ee_g
                tf = coal.Transform3s(np.ascontiguousarray(Tg[:3, :3]), np.ascontiguousarray(Tg[:3, 3]))
                for og, otf in obs:
                    res = coal.CollisionResult()
                    if coal.collide(g, tf, og, otf, req, res):
                        out[i] = True
                        break
                if out[i]:
                    break
        return out

    return collides


def embed_obstacles(
    space_or_mask: Any,
    grid: GridSpec | None,
    obstacles: Sequence[Any],
    hand_radius: float = 0.0,
    mode: Literal["paper", "hand", "arm"] = "paper",
    *,
    hand_geometry: Sequence[tuple[Any, NDArray[np.float64]]] | None = None,
    hand_collides: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
    hand_points: HandPoints | None = None,
    arm_collides: Callable[[NDArray[np.int64]], NDArray[np.bool_]] | None = None,
    reach: float | None = None,
    chunk: int = 65536,
    within_cell: bool = False,
) -> NDArray[np.bool_]:
    """Return a NEW reachability mask with cells blocked by obstacles set False (the input is not modified).

    ``space_or_mask``: a bool array of ``grid.shape`` or an object with ``.mask`` and ``.grid`` (then ``grid`` may be
    None). ``obstacles``: shapes from :mod:`reachgrasp.obstacles` in the robot base frame. Distances in metres.

    * ``mode="paper"``: every cell whose POSITION lies inside an obstacle grown by ``hand_radius`` becomes
      unreachable, for all orientations (tested once per unique xyz, then broadcast).
    * ``mode="hand"``: the hand's collision geometry is tested at each reachable cell's full 6-D pose. Give
      ``hand_points`` (:class:`~reachgrasp.reachability.hand_sweep.HandPoints`), ``hand_geometry`` = list of
      ``(coal.CollisionGeometry, T_ee_geom 4x4)`` in the end-effector frame (sampled into points; coal is used
      pose by pose only for shapes the point model lacks), or ``hand_collides(T_base_ee (M,4,4)) -> (M,) bool``.
      Only cells whose position is within ``reach`` (m) of an obstacle are tested; ``reach`` defaults to the
      enclosing radius of the hand (required with a callable). Cells whose position is inside an obstacle are
      blocked without a test. ``hand_radius`` is ignored. A cell is blocked when the hand touches at its centre;
      with ``within_cell``, only when it also touches at the 12 poses :data:`CELL_SAMPLE_FRACTION` of a step away
      along each axis (keeps more cells; not the scenes' default, see the README's obstacle section).
    * ``mode="arm"``: ``arm_collides(flat_cell_indices (M,) int64) -> (M,) bool`` re-checks the stored joint
      solution of each given reachable cell against the obstacles (supplied by the robot/IK side). Cells passed:
      reachable cells whose position is within ``reach`` (m) of an obstacle, or all reachable cells if ``reach``
      is None. Called in chunks of at most ``chunk`` cells.
    """
    if grid is None:
        if not hasattr(space_or_mask, "grid"):
            raise ValueError("grid is None and the first argument has no .grid")
        grid = space_or_mask.grid
    mask = space_or_mask.mask if hasattr(space_or_mask, "mask") else space_or_mask
    mask = _check_mask(mask, grid).copy()
    obstacles = list(obstacles)
    hand_radius = float(hand_radius)
    if not math.isfinite(hand_radius) or hand_radius < 0:
        raise ValueError(f"hand_radius must be finite and >= 0 (m), got {hand_radius!r}")
    if not obstacles:
        return mask
    if mode == "paper":
        blocked = obstacle_cells(grid, obstacles, inflate=hand_radius)
        mask &= ~blocked[:, :, :, None, None, None]
        return mask
    if mode == "hand":
        if hand_collides is None and hand_points is None:
            if hand_geometry is None:
                raise ValueError("mode='hand' needs hand_points=, hand_geometry=[(coal geometry, T_ee_geom), ...] "
                                 "or hand_collides=callable")  # fmt: skip
            hand_points = hand_points_from_geometry(hand_geometry)
            if hand_points is None:  # a shape the point model does not cover: coal, one pose at a time
                hand_collides = _coal_hand_collides(hand_geometry, obstacles)
                if reach is None:
                    reach = _hand_reach(hand_geometry)
        if hand_collides is None and hand_points is not None:
            reach = hand_points.reach if reach is None else reach
        if reach is None:
            raise ValueError("mode='hand' with a hand_collides callable needs reach= (m), the hand's enclosing radius")
        # The end-effector origin lies on the hand: a position inside an obstacle always collides (this also
        # covers mesh obstacles, which coal treats as surfaces, swallowing the whole hand).
        mask &= ~obstacle_cells(grid, obstacles)[:, :, :, None, None, None]
        cand = _candidates(mask, grid, obstacles, reach)
        offsets = cell_offsets(grid) if within_cell else np.zeros((1, 6))
        if hand_collides is None and hand_points is not None:
            n_rot = int(np.prod(grid.shape[3:]))
            from reachgrasp.rotations import rpy_to_matrix

            positions, rpy = _grid_positions(grid), _grid_rpy(grid)
            R0 = np.asarray(rpy_to_matrix(rpy), dtype=np.float64)  # the grid's own orientations, once

            def point_hits(idx: NDArray[np.int64], off: NDArray[np.float64]) -> NDArray[np.bool_]:
                R = R0 if not off[3:].any() else np.asarray(rpy_to_matrix(rpy + off[3:]), dtype=np.float64)
                return posed_hand_hits(hand_points, positions + off[:3], R, idx // n_rot, idx % n_rot, obstacles)

            _apply(mask, cand, _hits_within_cell(cand, offsets, point_hits), "hand")
            return mask
        from reachgrasp.rotations import pose6_to_matrix

        collides = hand_collides
        assert collides is not None

        def callable_hits(idx: NDArray[np.int64], off: NDArray[np.float64]) -> NDArray[np.bool_]:
            out = np.zeros(len(idx), dtype=bool)
            for s in range(0, len(idx), chunk):
                out[s : s + chunk] = np.asarray(collides(pose6_to_matrix(grid.poses(idx[s : s + chunk]) + off)), dtype=bool)
            return out

        hit = _hits_within_cell(cand, offsets, callable_hits)
        _apply(mask, cand, hit, "hand_collides")
        return mask
    if mode == "arm":
        if arm_collides is None:
            raise ValueError("mode='arm' needs arm_collides=callable(flat_cell_indices) -> bool array")
        cand = _candidates(mask, grid, obstacles, reach) if reach is not None else np.flatnonzero(mask.ravel())
        for s in range(0, len(cand), chunk):
            idx = cand[s : s + chunk]
            _apply(mask, idx, np.asarray(arm_collides(idx), dtype=bool), "arm_collides")
        return mask
    raise ValueError(f"mode must be 'paper', 'hand' or 'arm', got {mode!r}")


def cell_offsets(grid: GridSpec, fraction: float = CELL_SAMPLE_FRACTION) -> NDArray[np.float64]:
    """(13, 6) pose offsets (m, rad) of the within-cell samples: zero, then +- ``fraction`` x step on each axis."""
    st = np.asarray(grid.steps, dtype=np.float64)
    off = np.zeros((13, 6))
    for a in range(6):
        off[1 + 2 * a, a], off[2 + 2 * a, a] = fraction * st[a], -fraction * st[a]
    return off


def _hits_within_cell(cand: NDArray[np.int64], offsets: NDArray[np.float64],
                      hits: Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.bool_]]) -> NDArray[np.bool_]:  # fmt: skip
    """(M,) True where ``hits(cells, offset)`` is True at every offset (tested only where all earlier ones hit)."""
    hit = np.ones(len(cand), dtype=bool)
    for off in offsets:
        live = np.flatnonzero(hit)
        if not len(live):
            break
        hit[live] = np.asarray(hits(cand[live], off), dtype=bool)
    return hit


def _candidates(mask: NDArray[np.bool_], grid: GridSpec, obstacles: Sequence[Any], reach: float) -> NDArray[np.int64]:
    """Flat indices of reachable cells whose position is within ``reach`` metres of an obstacle."""
    near = obstacle_cells(grid, obstacles, inflate=float(reach))
    sel = mask & near[:, :, :, None, None, None]
    return np.flatnonzero(sel.ravel())


def _apply(mask: NDArray[np.bool_], idx: NDArray[np.int64], hit: NDArray[np.bool_], name: str) -> None:
    if hit.shape != idx.shape:
        raise ValueError(f"{name} returned shape {hit.shape}, expected {idx.shape}")
    mask.reshape(-1)[idx[hit]] = False
