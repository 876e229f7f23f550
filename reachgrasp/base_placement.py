"""Base placement (inverse reachability) for a mobile manipulator: where on the floor to stand to grasp an object.

Frames (metres, radians): a **world** frame whose z = 0 plane is the floor; the object (``T_world_object``) and the
obstacles are given in it. A candidate base is ``(x, y, yaw)``: ``T_world_base = Trans(x, y, 0) Rz(yaw)``, the
robot's base frame on the floor (Fetch: ``base_link``, whose origin is on the floor between the wheels).

Method, vectorised over candidates x grasps:

1. **Candidates**: an (x, y) grid of ``step`` around the object's (x, y) out to ``radius`` (optionally cut by a
   ``region`` box), times yaws every ``yaw_step`` (optionally only those in ``yaw_range``, world frame).
2. **Footprint**: a base is kept only if the disc of ``footprint_radius`` about (x, y) is free of every obstacle
   (and of the object) whose height range meets the robot's ``[0, footprint_height]``; obstacles are their convex
   hulls projected on the floor. The defaults come from the robot's links fixed to the base (Fetch: base, torso,
   head: a 0.39 m disc up to 1.09 m).
3. **Score** against the robot's reachability SDF (the base field, no obstacles): each grasp's end-effector pose
   ``T_world_object @ T_object_palm @ inv(T_ee_palm)`` moved into the candidate's base frame (a rotation about z
   only subtracts the yaw from the pose's RPY yaw, so the batch is built without matrix products), one batched
   :meth:`~reachgrasp.reachability.sdf.ReachabilitySDF.query` of candidates x grasps.
4. **Obstacles for the top candidates**: the best ``embed_top`` (after suppression) are re-scored with the
   obstacles embedded at the grasps' cells: a grasp with SDF value > 0 stays reachable only if its wrist is
   outside every obstacle grown by the hand radius (the paper's embedding, ``robot.toml`` ``hand.radius``) and
   the stored arm solution of its nearest reachable grid cell does not hit an obstacle (the ``arm`` embedding,
   evaluated at that cell instead of regenerating the whole field; 3-5 ms per candidate instead of 0.1-0.4 s).
5. **Ranking** by the number of reachable grasps (SDF value > 0), then the mean SDF value over the grasps (the
   margin); ``score = n_reachable + (1 + tanh(mean_margin)) / 2`` orders exactly so.
6. **Spread**: greedy non-maximum suppression: a base is dropped if a better one lies within ``nms_radius``
   (default 0.3 m, about the Fetch's base radius) in (x, y), whatever the yaws, so the returned bases are
   distinct places, not one spot in several headings.

Torso height: the reachability space of a robot is built for one torso height (the Fetch's shipped space:
``torso_lift_joint = 0.0`` m, the arm group). ``torso_height`` is checked against the robot's configuration; any
other value needs a space built for it (a robot directory whose ``robot.toml`` fixes ``torso_lift_joint`` at that
height and whose ``reachability/paper.npz`` was built with ``reachgrasp reachability build``), passed as ``robot``.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from reachgrasp.errors import ReachgraspError
from reachgrasp.models import UNITS, ObstacleSpec, Pose, validate

__all__ = [
    "TORSO_JOINT",
    "DEFAULT_NMS_RADIUS",
    "PlacementGrasp",
    "Region",
    "BasePlacementRequest",
    "BaseCandidate",
    "Heatmap",
    "BasePlacementResult",
    "PlacementContext",
    "plan_base_placement",
    "score_bases",
    "base_transform",
    "heatmap_png",
]

TORSO_JOINT = "torso_lift_joint"
"""The joint ``torso_height`` refers to (Fetch)."""
DEFAULT_NMS_RADIUS = 0.3
"""Returned bases are at least this far apart in (x, y) (m): about the Fetch's base radius."""
_EXAMPLE_POSE: dict[str, Any] = {"position": [2.0, 1.0, 0.8], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}


class PlacementGrasp(BaseModel):
    """A grasp as base placement needs it: the palm pose in the object frame (``T_object_palm``). Other fields
    (a :class:`~reachgrasp.models.Grasp` or :class:`~reachgrasp.models.GraspInput` as given) are ignored."""

    model_config = ConfigDict(extra="ignore", json_schema_extra={"examples": [{"pose_in_object": {"position": [-0.17, 0.0, 0.05], "quaternion_xyzw": [0, 0, 0, 1]}}]})

    pose_in_object: Pose


class Region(BaseModel):
    """An axis-aligned box of the floor (world frame, m) the base must stand in."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"x": [0.5, 2.5], "y": [-0.5, 1.0]}]})

    x: tuple[float, float]
    y: tuple[float, float]

    @field_validator("x", "y")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not all(math.isfinite(a) and abs(a) <= 1e3 for a in v) or not v[0] < v[1]:
            raise ValueError(f"expected [min, max] with min < max (finite, m), got {list(v)}")
        return v


class BasePlacementRequest(BaseModel):
    """Where should a mobile robot stand to grasp an object? Object, obstacles and grasps in a world frame."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "robot": "fetch",
                    "object_pose": _EXAMPLE_POSE,
                    "obstacles": [{"type": "box", "size": [0.8, 1.2, 0.04], "pose": {"position": [2.1, 1.0, 0.7], "quaternion_xyzw": [0, 0, 0, 1]}, "name": "table"}],
                    "grasps": [{"pose_in_object": {"position": [-0.17, 0.0, 0.05], "quaternion_xyzw": [0, 0, 0, 1]}}],
                    "n_bases": 5,
                }
            ]
        },
    )

    robot: str = Field(default="fetch", min_length=1, max_length=200, description="mobile robot: name or robot.toml path")
    torso_height: float | None = Field(default=None, allow_inf_nan=False, description="torso_lift_joint (m); default: the value the robot's space was built with")
    object_pose: Pose = Field(description="T_world_object (world frame, floor at z = 0)")
    obstacles: list[ObstacleSpec] = Field(default_factory=list, max_length=1000, description="world frame; mesh obstacles need a resolver")
    grasps: list[PlacementGrasp] = Field(min_length=1, max_length=1000, description="palm poses in the object frame")
    radius: float = Field(default=1.2, gt=0, le=5.0, allow_inf_nan=False, description="candidates within this (x, y) distance of the object (m)")
    step: float = Field(default=0.1, ge=0.01, le=1.0, allow_inf_nan=False, description="candidate grid step in x and y (m)")
    yaw_step: float = Field(default=math.pi / 8, ge=math.pi / 180, le=math.pi, allow_inf_nan=False, description="candidate yaw step (rad)")
    region: Region | None = Field(default=None, description="optional box (world frame) the base must stand in")
    yaw_range: tuple[float, float] | None = Field(default=None, description="optional [min, max] base yaw (rad, world frame)")
    n_bases: int = Field(default=5, ge=1, le=100, description="bases returned")
    nms_radius: float = Field(default=DEFAULT_NMS_RADIUS, ge=0, le=5.0, allow_inf_nan=False, description="returned bases are at least this far apart in (x, y) (m)")
    embed_top: int = Field(default=20, ge=0, le=1000, description="candidates re-scored with the obstacles embedded")
    footprint_radius: float | None = Field(default=None, gt=0, le=5.0, allow_inf_nan=False, description="base disc kept free of obstacles (m); default from the robot")
    max_candidates: int = Field(default=200_000, ge=1, le=2_000_000, description="refuse grids larger than this")

    @field_validator("yaw_range")
    @classmethod
    def _yaws(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and (not all(math.isfinite(a) for a in v) or not v[0] <= v[1] or v[1] - v[0] > 2 * math.pi):
            raise ValueError(f"expected [min, max] rad with min <= max and max - min <= 2 pi, got {list(v)}")
        return v

    @model_validator(mode="after")
    def _size(self) -> "BasePlacementRequest":
        n_xy = (2 * self.radius / self.step + 1) ** 2
        n_yaw = 2 * math.pi / self.yaw_step
        if n_xy * n_yaw > 4 * self.max_candidates:
            raise ValueError(f"the grid would hold ~{int(n_xy * n_yaw):,} candidates (> {self.max_candidates:,}): increase step or yaw_step")
        return self


class BaseCandidate(BaseModel):
    """One returned base: pose on the floor, how many grasps it reaches and by how much."""

    model_config = ConfigDict(extra="forbid")

    rank: int
    x: float = Field(description="m, world frame")
    y: float = Field(description="m, world frame")
    yaw: float = Field(description="rad, world frame, in [-pi, pi)")
    pose: Pose = Field(description="T_world_base (z = 0)")
    n_reachable: int = Field(description="grasps reachable from here (SDF value > 0; obstacles embedded if 'embedded')")
    n_reachable_free_space: int = Field(description="grasps with SDF value > 0 in the base field (no obstacles)")
    mean_margin: float = Field(description="mean SDF value over the grasps (SDF units)")
    score: float = Field(description="n_reachable + (1 + tanh(mean_margin)) / 2")
    reachable: list[bool] = Field(description="per grasp, in the request's order")
    embedded: bool = Field(description="obstacles embedded in this base's score")
    distance: float = Field(description="(x, y) distance to the object (m)")


class Heatmap(BaseModel):
    """Reachable-grasp count per (x, y) cell, best over the yaws (base field); -1 where the footprint is blocked,
    -2 outside the candidate disc or region. ``counts[j][i]`` is the cell at ``x0 + i step``, ``y0 + j step``."""

    model_config = ConfigDict(extra="forbid")

    x0: float
    y0: float
    step: float
    nx: int
    ny: int
    extent: tuple[float, float, float, float] = Field(description="xmin, xmax, ymin, ymax of the cells' edges (m, world)")
    counts: list[list[int]]
    footprints: list[list[tuple[float, float]]] = Field(description="obstacles' floor polygons (world, m) that block the base")


_RESULT_EXAMPLE: dict[str, Any] = {
    "robot": "fetch", "base_frame": "base_link", "world_frame": "world", "units": dict(UNITS), "torso_height": 0.0,
    "object_pose": {"position": [0.8, 0.0, 0.8], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}, "n_grasps": 1,
    "n_candidates": 52, "n_free": 32, "n_embedded": 0, "nms_radius": 0.3, "footprint_radius": 0.39, "footprint_height": 1.09,
    "bases": [{"rank": 0, "x": 0.0, "y": 0.0, "yaw": 1.5707963, "pose": {"position": [0.0, 0.0, 0.0], "quaternion_xyzw": [0.0, 0.0, 0.7071068, 0.7071068]},
               "n_reachable": 1, "n_reachable_free_space": 1, "mean_margin": 0.7975, "score": 1.8313, "reachable": [True],
               "embedded": False, "distance": 0.8}],
    "heatmap": {"x0": 0.0, "y0": -0.8, "step": 0.4, "nx": 5, "ny": 5, "extent": [-0.2, 1.8, -1.0, 1.0],
                "counts": [[-2, -2, 0, -2, -2], [-2, 1, -1, 0, -2], [1, -1, -1, -1, 0], [-2, 1, -1, 0, -2], [-2, -2, 0, -2, -2]],
                "footprints": [[[0.75, -0.05], [0.85, -0.05], [0.85, 0.05], [0.75, 0.05]]]},
    "timings": {"candidates": 0.004, "score": 0.001, "embed": 0.0, "total": 0.006}, "shortfall_reason": None,
}  # fmt: skip


class BasePlacementResult(BaseModel):
    """Ranked, spread-out base poses for a request, with the floor heat map."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [_RESULT_EXAMPLE]})

    robot: str
    base_frame: str
    world_frame: str = "world"
    units: dict[str, str] = Field(default_factory=lambda: dict(UNITS))
    torso_height: float | None
    object_pose: Pose
    n_grasps: int
    n_candidates: int = Field(description="candidate bases scored (grid x yaws, inside the disc and region)")
    n_free: int = Field(description="candidates whose footprint is free of obstacles")
    n_embedded: int = Field(description="candidates re-scored with the obstacles embedded")
    nms_radius: float
    footprint_radius: float
    footprint_height: float
    bases: list[BaseCandidate]
    heatmap: Heatmap
    timings: dict[str, float] = Field(default_factory=dict, description="seconds: candidates, score, embed, total")
    shortfall_reason: str | None = None


# -- robot-dependent constants -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlacementContext:
    """What scoring needs from the robot, loaded once: its base SDF and space, ee-palm offset, footprint."""

    robot: Any
    sdf: Any
    space: Any
    T_palm_ee: NDArray[np.float64]
    footprint_radius: float
    footprint_height: float
    hand_radius: float
    torso_height: float | None

    @classmethod
    def load(cls, robot: str = "fetch", torso_height: float | None = None, resources: Any = None) -> "PlacementContext":
        """Robot, its shipped reachability space and SDF (``resources`` caches them); checks ``torso_height``."""
        from reachgrasp.resources import default_resources

        res = resources if resources is not None else default_resources()
        try:
            rb = res.robot(robot)
        except FileNotFoundError as e:
            raise ReachgraspError("robot", str(e)) from None
        torso = _check_torso(rb, torso_height)
        space = res.space(rb)
        sdf = res.base_sdf(rb)
        r, h = _footprint(rb)
        return cls(rb, sdf, space, np.linalg.inv(rb.T_ee_palm), r, h, float(rb.config.hand_radius), torso)


def _check_torso(robot: Any, torso_height: float | None) -> float | None:
    cfg = robot.config
    if TORSO_JOINT in robot.joint_names:
        if torso_height is not None:
            raise ReachgraspError("torso_height", f"the planning group {cfg.group!r} moves {TORSO_JOINT}: its space covers every torso height, leave torso_height out")
        return None
    built = cfg.fixed_joints.get(TORSO_JOINT)
    if built is None:
        if torso_height is not None:
            raise ReachgraspError("torso_height", f"robot {cfg.name!r} has no {TORSO_JOINT}")
        return None
    if torso_height is not None and abs(torso_height - built) > 1e-6:
        raise ReachgraspError(
            "torso_height",
            f"robot {cfg.name!r}'s reachability space was built with {TORSO_JOINT} = {built:g} m, not {torso_height:g} m; "
            f"build a space for that height (a robot.toml with fixed_joints.{TORSO_JOINT} = {torso_height:g} and "
            "`reachgrasp reachability build`) and pass that robot",
        )
    return float(built)


@lru_cache(maxsize=8)
def _footprint(robot: Any) -> tuple[float, float]:
    """(radius, height) (m) of the robot's links fixed to the base (collision geometry), base frame."""
    import coal

    pts = []
    for o in robot.collision_model.geometryObjects:
        if o.parentJoint != 0:
            continue
        g = o.geometry
        T = robot.T_base_world @ o.placement.homogeneous
        if isinstance(g, coal.ConvexBase):
            V = np.asarray(g.points())
        else:
            g.computeLocalAABB()
            lo, hi = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
            V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        pts.append(V @ T[:3, :3].T + T[:3, 3])
    if not pts:
        return 0.3, 1.0
    P = np.concatenate(pts)
    return float(np.max(np.hypot(P[:, 0], P[:, 1]))), float(P[:, 2].max())


# -- geometry helpers -------------------------------------------------------------------------------------------
def base_transform(x: float, y: float, yaw: float) -> NDArray[np.float64]:
    """``T_world_base`` (4, 4) of a base at (x, y) on the floor with heading ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def _wrap(a: ArrayLike) -> NDArray[np.float64]:
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def _ee_world(ctx: PlacementContext, T_world_object: NDArray[np.float64], grasps: Sequence[PlacementGrasp]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Grasps' end-effector poses in the world: (G, 3) positions, (G, 3) RPY."""
    from reachgrasp.rotations import matrix_to_rpy

    T = np.stack([T_world_object @ g.pose_in_object.matrix() @ ctx.T_palm_ee for g in grasps])
    return T[:, :3, 3].copy(), matrix_to_rpy(T[:, :3, :3]).reshape(-1, 3)


@lru_cache(maxsize=1)
def _poses_kernel() -> Callable[..., None]:
    import numba as nb

    @nb.njit(cache=True, parallel=True)
    def kernel(xy, yaw, p_w, rpy_w, out):  # pragma: no cover - compiled
        G = p_w.shape[0]
        for i in nb.prange(xy.shape[0]):
            c, s = math.cos(yaw[i]), math.sin(yaw[i])
            for g in range(G):
                dx, dy = p_w[g, 0] - xy[i, 0], p_w[g, 1] - xy[i, 1]
                k = i * G + g
                out[k, 0] = c * dx + s * dy
                out[k, 1] = -s * dx + c * dy
                out[k, 2] = p_w[g, 2]
                out[k, 3] = rpy_w[g, 0]
                out[k, 4] = rpy_w[g, 1]
                a = rpy_w[g, 2] - yaw[i] + math.pi
                out[k, 5] = a - 2.0 * math.pi * math.floor(a / (2.0 * math.pi)) - math.pi

    return kernel  # type: ignore[no-any-return]


def _poses_in_bases(xy: NDArray[np.float64], yaw: NDArray[np.float64], p_w: NDArray[np.float64], rpy_w: NDArray[np.float64]) -> NDArray[np.float64]:
    """(C*G, 6) grasp ee poses (x y z roll pitch yaw) in each candidate base frame, candidate-major.

    ``xy`` (C, 2) and ``yaw`` (C,) are the bases (world); ``p_w`` (G, 3) and ``rpy_w`` (G, 3) the grasps' ee poses
    in the world. ``Rz(-yaw) @ R`` has the RPY of ``R`` with ``yaw`` subtracted from its yaw (wrapped to [-pi, pi)).
    """
    out = np.empty((len(xy) * len(p_w), 6))
    if len(out):
        _poses_kernel()(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(yaw, dtype=np.float64),
                        np.ascontiguousarray(p_w, dtype=np.float64), np.ascontiguousarray(rpy_w, dtype=np.float64), out)  # fmt: skip
    return out


def _floor_polygon(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex hull (counter-clockwise, (k, 2)) of points projected on the floor."""
    from scipy.spatial import ConvexHull, QhullError

    P = np.unique(np.round(points[:, :2], 9), axis=0)
    if len(P) < 3:
        return P
    try:
        h = ConvexHull(P)
    except QhullError:  # collinear: a segment
        return P[[np.argmin(P[:, 0] + P[:, 1]), np.argmax(P[:, 0] + P[:, 1])]]
    return P[h.vertices]


def _polygon_distance(xy: NDArray[np.float64], poly: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) distance of points to a convex polygon (0 inside)."""
    n = len(poly)
    if n == 1:
        return np.linalg.norm(xy - poly[0], axis=1)
    d = np.full(len(xy), np.inf)
    inside = np.ones(len(xy), bool) if n >= 3 else np.zeros(len(xy), bool)
    for i in range(n if n >= 3 else 1):
        a, b = poly[i], poly[(i + 1) % n]
        ab = b - a
        t = np.clip(((xy - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(xy - (a + t[:, None] * ab), axis=1))
        inside &= (ab[0] * (xy[:, 1] - a[1]) - ab[1] * (xy[:, 0] - a[0])) >= 0
    return np.where(inside, 0.0, d)


def _footprints(meshes: Sequence[Any], height: float) -> list[NDArray[np.float64]]:
    """Floor polygons of the meshes (world frame) whose z-range meets [0, height]."""
    out = []
    for m in meshes:
        V = np.asarray(m.vertices)
        if V[:, 2].min() > height or V[:, 2].max() < 0.0:
            continue
        out.append(_floor_polygon(V))
    return out


# -- obstacles --------------------------------------------------------------------------------------------------
def _obstacles(specs: Sequence[Any], meshes: Callable[[str], Any] | None) -> list[Any]:
    """Obstacle specs (world frame) -> :mod:`reachgrasp.obstacles` shapes."""
    from reachgrasp.models import SceneSpec
    from reachgrasp.scene import _build_obstacles, path_resolver

    if not specs:
        return []
    spec = SceneSpec.model_construct(obstacles=list(specs))
    return _build_obstacles(spec, meshes if meshes is not None else path_resolver(None))


def _moved(obstacles: Sequence[Any], T_base_world: ArrayLike) -> list[Any]:
    """World-frame obstacles re-posed in a base frame (``T_base_world @ T_world_obstacle``)."""
    import dataclasses

    T = np.asarray(T_base_world, dtype=np.float64)
    return [dataclasses.replace(ob, T_base_obstacle=T @ np.asarray(ob.T_base_obstacle)) for ob in obstacles]


def _corner_solutions(space: Any, poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M, n_dof) stored arm solution of each pose's nearest *reachable* corner of its interpolation cell (NaN if
    none of the 64 corners is reachable)."""
    g = space.grid
    u = g.continuous_index(poses)
    shape = np.asarray(g.shape)
    per = np.asarray(g.periodic)
    lo = np.floor(u).astype(np.int64)
    best_d = np.full(len(u), np.inf)
    best = np.full(len(u), -1, dtype=np.int64)
    flat_mask = space.mask.reshape(-1)
    for corner in range(64):
        off = np.array([(corner >> k) & 1 for k in range(6)])
        idx = lo + off
        ok = np.ones(len(u), bool)
        for ax in range(6):
            if per[ax]:
                idx[:, ax] %= shape[ax]
            else:
                ok &= (idx[:, ax] >= 0) & (idx[:, ax] < shape[ax])
        flat = np.full(len(u), -1, dtype=np.int64)
        flat[ok] = np.ravel_multi_index(tuple(idx[ok].T), tuple(shape))
        ok &= flat >= 0
        ok[ok] = flat_mask[flat[ok]]
        d = np.sum((lo + off - u) ** 2, axis=1)
        take = ok & (d < best_d)
        best_d[take], best[take] = d[take], flat[take]
    return space.solution_of_cells(best)


def _embedded_reachable(ctx: PlacementContext, obstacles: Sequence[Any], base: tuple[float, float, float],
                        poses: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.bool_]:  # fmt: skip
    """(G,) R > 0 and the grasp survives the obstacles from this base (module docstring, step 4)."""
    from reachgrasp.kinematics.collision import CollisionChecker

    ok = R > 0
    if not obstacles or not ok.any():
        return ok
    T_bw = np.linalg.inv(base_transform(*base))
    obs = _moved(obstacles, T_bw)
    P = poses[ok, :3]
    clear = np.ones(len(P), bool)
    for ob in obs:
        clear &= ~ob.contains(P, inflate=ctx.hand_radius)
    q = _corner_solutions(ctx.space, poses[ok])
    has = np.all(np.isfinite(q), axis=1) & clear
    if has.any():
        hit = CollisionChecker(ctx.robot, obs).env_collides(q[has])
        clear[np.flatnonzero(has)[hit]] = False
    clear &= np.all(np.isfinite(q), axis=1)
    out = ok.copy()
    out[np.flatnonzero(ok)] = clear
    return out


# -- scoring ----------------------------------------------------------------------------------------------------
def _score(n: NDArray[np.int64], margin: NDArray[np.float64]) -> NDArray[np.float64]:
    return n + 0.5 * (1.0 + np.tanh(margin))


def score_bases(ctx: PlacementContext, T_world_object: NDArray[np.float64], grasps: Sequence[PlacementGrasp],
                bases: NDArray[np.float64], obstacles: Sequence[Any] = (), embed: bool = True
                ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:  # fmt: skip
    """Score given bases (no footprint test, no suppression).

    Args:
        ctx: the robot's :class:`PlacementContext`.
        T_world_object: (4, 4) object pose, world frame.
        grasps: palm poses in the object frame.
        bases: (B, 3) x, y, yaw (world frame, m / rad).
        obstacles: :mod:`reachgrasp.obstacles` shapes in the world frame.
        embed: embed the obstacles (module docstring, step 4) in every base's verdict.

    Returns:
        (score (B,), n_reachable (B,), reachable (B, G) bool).
    """
    b = np.asarray(bases, dtype=np.float64).reshape(-1, 3)
    p_w, rpy_w = _ee_world(ctx, np.asarray(T_world_object, dtype=np.float64), grasps)
    G = len(p_w)
    poses = _poses_in_bases(b[:, :2], b[:, 2], p_w, rpy_w)
    R = np.asarray(ctx.sdf.query(poses)).reshape(len(b), G)
    reach = R > 0
    if embed and obstacles:
        P = poses.reshape(len(b), G, 6)
        for i in range(len(b)):
            reach[i] = _embedded_reachable(ctx, obstacles, tuple(b[i]), P[i], R[i])
    n = reach.sum(axis=1)
    return _score(n, R.mean(axis=1)), n, reach


def _nms(order: NDArray[np.int64], xy: NDArray[np.float64], radius: float, limit: int) -> list[int]:
    keep: list[int] = []
    r2 = radius * radius
    for i in order:
        if all(float(np.sum((xy[i] - xy[j]) ** 2)) >= r2 for j in keep) or radius == 0:
            keep.append(int(i))
            if len(keep) >= limit:
                break
    return keep


def plan_base_placement(request: Any, resources: Any = None, meshes: Callable[[str], Any] | None = None,
                        context: PlacementContext | None = None) -> BasePlacementResult:  # fmt: skip
    """Rank candidate base poses for grasping the request's object (module docstring).

    Args:
        request: a :class:`BasePlacementRequest` or its dict form.
        resources: :class:`~reachgrasp.resources.Resources` the robot, space and SDF come from.
        meshes: resolver of mesh obstacles' references (default: file paths).
        context: a prepared :class:`PlacementContext` (skips the robot look-up).

    Raises:
        ReachgraspError: naming the field (``torso_height``, ``obstacles[i]``, ``grasps``, ...).
    """
    t0 = time.perf_counter()
    req = validate(BasePlacementRequest, request)
    ctx = context if context is not None else PlacementContext.load(req.robot, req.torso_height, resources)
    if context is not None:
        _check_torso(ctx.robot, req.torso_height)
    fr = req.footprint_radius if req.footprint_radius is not None else ctx.footprint_radius
    T_wo = req.object_pose.matrix()
    obstacles = _obstacles(req.obstacles, meshes)
    ox, oy = float(T_wo[0, 3]), float(T_wo[1, 3])

    # candidates: (x, y) cells x yaws
    k = int(math.floor(req.radius / req.step + 1e-9))
    offs = np.arange(-k, k + 1) * req.step
    X, Y = np.meshgrid(ox + offs, oy + offs, indexing="xy")  # (ny, nx)
    cell_xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    in_disc = np.hypot(cell_xy[:, 0] - ox, cell_xy[:, 1] - oy) <= req.radius + 1e-9
    if req.region is not None:
        in_disc &= (cell_xy[:, 0] >= req.region.x[0]) & (cell_xy[:, 0] <= req.region.x[1])
        in_disc &= (cell_xy[:, 1] >= req.region.y[0]) & (cell_xy[:, 1] <= req.region.y[1])
    n_yaw = max(1, int(round(2 * math.pi / req.yaw_step)))
    yaws = -math.pi + np.arange(n_yaw) * (2 * math.pi / n_yaw)
    if req.yaw_range is not None:
        lo, hi = req.yaw_range
        yaws = yaws[_wrap(yaws - lo) <= (hi - lo) + 1e-9] if hi - lo < 2 * math.pi - 1e-9 else yaws
        if len(yaws) == 0:  # a range narrower than the step: its middle
            yaws = np.array([float(_wrap(np.array(0.5 * (lo + hi))))])
    meshes_w = [ob.to_trimesh() for ob in obstacles]
    obj_mesh = _object_box(req, T_wo)
    polys = _footprints(meshes_w + [obj_mesh], ctx.footprint_height)
    clear = np.full(len(cell_xy), np.inf)
    for poly in polys:
        clear = np.minimum(clear, _polygon_distance(cell_xy, poly))
    free_cell = in_disc & (clear >= fr)
    cells = np.flatnonzero(free_cell)
    n_candidates = int(in_disc.sum()) * len(yaws)
    if n_candidates > req.max_candidates:
        raise ReachgraspError("step", f"{n_candidates:,} candidates exceed max_candidates ({req.max_candidates:,}): increase step or yaw_step")
    cxy = np.repeat(cell_xy[cells], len(yaws), axis=0)
    cyaw = np.tile(yaws, len(cells))
    t1 = time.perf_counter()

    # score in the base field, all candidates x grasps at once
    p_w, rpy_w = _ee_world(ctx, T_wo, req.grasps)
    G = len(p_w)
    R = np.asarray(ctx.sdf.query(_poses_in_bases(cxy, cyaw, p_w, rpy_w))).reshape(len(cxy), G) if len(cxy) else np.zeros((0, G))
    reach0 = R > 0
    n0 = reach0.sum(axis=1)
    margin = R.mean(axis=1) if G else np.zeros(len(cxy))
    score = _score(n0, margin)
    t2 = time.perf_counter()

    # heat map: best count over the yaws per cell
    counts = np.full(len(cell_xy), -2, dtype=np.int64)
    counts[in_disc & ~free_cell] = -1
    if len(cells):
        counts[cells] = n0.reshape(len(cells), len(yaws)).max(axis=1)

    # obstacles for the top candidates, then suppression
    order = np.lexsort((-margin, -n0))
    n_emb = 0
    reach = reach0.copy()
    n = n0.copy()
    if obstacles and req.embed_top > 0 and len(order):
        top = _nms(order, cxy, req.nms_radius, req.embed_top)
        poses_top = _poses_in_bases(cxy[top], cyaw[top], p_w, rpy_w).reshape(len(top), G, 6)
        for j, i in enumerate(top):
            reach[i] = _embedded_reachable(ctx, obstacles, (cxy[i, 0], cxy[i, 1], cyaw[i]), poses_top[j], R[i])
        n[top] = reach[top].sum(axis=1)
        score[top] = _score(n[top], margin[top])
        n_emb = len(top)
        # embedded candidates first (their verdict is the stricter one), then the rest in base-field order
        emb = np.zeros(len(cxy), bool)
        emb[top] = True
        top_sorted = sorted(top, key=lambda i: (-n[i], -margin[i]))
        order = np.array(top_sorted + [int(i) for i in order if not emb[i]], dtype=np.int64)
    else:
        emb = np.zeros(len(cxy), bool)
    keep = _nms(order, cxy, req.nms_radius, req.n_bases)
    t3 = time.perf_counter()

    bases = []
    for r, i in enumerate(keep):
        x, y, yaw = float(cxy[i, 0]), float(cxy[i, 1]), float(cyaw[i])
        bases.append(BaseCandidate(
            rank=r, x=x, y=y, yaw=yaw, pose=Pose.from_matrix(base_transform(x, y, yaw)), n_reachable=int(n[i]),
            n_reachable_free_space=int(n0[i]), mean_margin=float(margin[i]), score=float(score[i]),
            reachable=[bool(v) for v in reach[i]], embedded=bool(emb[i]), distance=float(math.hypot(x - ox, y - oy)),
        ))  # fmt: skip
    shortfall = None
    if not len(cxy):
        shortfall = "no candidate base has a footprint free of the obstacles inside the radius / region"
    elif len(bases) < req.n_bases:
        shortfall = f"only {len(bases)} bases at least {req.nms_radius:g} m apart"
    elif bases and bases[0].n_reachable == 0:
        shortfall = "no candidate base reaches any grasp"
    half = req.step / 2
    heat = Heatmap(
        x0=float(ox + offs[0]), y0=float(oy + offs[0]), step=req.step, nx=len(offs), ny=len(offs),
        extent=(float(ox + offs[0] - half), float(ox + offs[-1] + half), float(oy + offs[0] - half), float(oy + offs[-1] + half)),
        counts=counts.reshape(len(offs), len(offs)).tolist(),
        footprints=[[(float(a), float(b)) for a, b in p] for p in polys],
    )  # fmt: skip
    return BasePlacementResult(
        robot=ctx.robot.name, base_frame=ctx.robot.config.base_frame, torso_height=ctx.torso_height,
        object_pose=req.object_pose, n_grasps=G, n_candidates=n_candidates, n_free=len(cxy), n_embedded=n_emb,
        nms_radius=req.nms_radius, footprint_radius=fr, footprint_height=ctx.footprint_height, bases=bases,
        heatmap=heat, shortfall_reason=shortfall,
        timings={"candidates": t1 - t0, "score": t2 - t1, "embed": t3 - t2, "total": time.perf_counter() - t0},
    )  # fmt: skip


def _object_box(req: BasePlacementRequest, T_wo: NDArray[np.float64]) -> Any:
    """A small stand-in for the object's footprint: a 10 cm cube at its pose (the mesh is not part of the request)."""
    import trimesh

    m = trimesh.creation.box((0.1, 0.1, 0.1))
    m.apply_transform(T_wo)
    return m


# -- heat map ---------------------------------------------------------------------------------------------------
def heatmap_png(result: BasePlacementResult, overlay: bool = False, dpi: int = 110) -> bytes:
    """PNG of the floor: reachable-grasp count per base cell (best yaw), blocked cells grey, obstacles' floor
    polygons, the object and the returned bases (arrows = heading, labels = rank), world frame.

    ``overlay=True``: only the coloured cells on a transparent background, exactly covering ``heatmap.extent``
    with no axes (for a floor texture, e.g. the viewer's).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h = result.heatmap
    C = np.asarray(h.counts, dtype=float)
    G = max(result.n_grasps, 1)
    rgba = np.zeros(C.shape + (4,))
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    pos = C >= 0
    rgba[pos] = cmap(C[pos] / G)
    rgba[pos & (C == 0)] = (0.25, 0.25, 0.3, 0.3 if overlay else 1.0)
    rgba[C == -1] = (0.55, 0.55, 0.55, 0.25 if overlay else 1.0)
    if overlay:
        rgba[pos & (C > 0), 3] = 0.85
    if overlay:
        fig = Figure(figsize=(h.nx / 10, h.ny / 10), dpi=max(40, dpi))
        ax = fig.add_axes((0, 0, 1, 1))
        ax.imshow(rgba, origin="lower", extent=h.extent, interpolation="nearest")
        ax.set_axis_off()
        FigureCanvasAgg(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", transparent=True)
        return buf.getvalue()
    fig = Figure(figsize=(6.4, 5.6), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.where(C >= 0, C, np.nan), origin="lower", extent=h.extent, cmap=cmap, vmin=0, vmax=G, interpolation="nearest")
    grey = np.zeros(C.shape + (4,))
    grey[C == -1] = (0.6, 0.6, 0.6, 1.0)
    ax.imshow(grey, origin="lower", extent=h.extent, interpolation="nearest")
    for poly in h.footprints:
        P = np.asarray(poly)
        if len(P) >= 3:
            ax.fill(P[:, 0], P[:, 1], facecolor="none", edgecolor="black", lw=1.2, hatch="//")
    o = result.object_pose.position
    ax.plot([o[0]], [o[1]], marker="*", ms=14, color="orange", mec="black")
    for b in result.bases:
        ax.arrow(b.x, b.y, 0.15 * math.cos(b.yaw), 0.15 * math.sin(b.yaw), width=0.015, color="white", ec="black")
        ax.annotate(str(b.rank), (b.x, b.y), xytext=(4, 4), textcoords="offset points", color="white", fontsize=8, weight="bold")
    fig.colorbar(im, ax=ax, label=f"reachable grasps (of {result.n_grasps}), best yaw")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_aspect("equal")
    ax.set_title(f"{result.robot}: base placement ({result.n_free:,} free candidates)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
