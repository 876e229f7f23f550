"""A static set of coal collision bodies (target object, obstacles) queried by moving hand geometry.

Frames: every body is posed in one ``world`` frame (the planner uses the robot base frame), as 4x4
``T_world_body``. Queries pass geometries with their world poses; the broadphase compares world AABBs
(vectorised numpy), the narrowphase is coal's GJK/BVH test through cached ``coal.ComputeCollision`` functors.

Usage::

    world = CollisionWorld()
    world.add("table", *table.to_coal())           # an obstacle from reachgrasp.obstacles
    world.add_object(obj)                          # a GraspObject at obj.T_base_object
    hit = world.collides([(geom, T_world_geom), ...])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.kinematics.obb import obb_filter, world_box

__all__ = ["CollisionWorld", "to_transform3s", "from_transform3s", "local_aabb"]

F64 = NDArray[np.float64]


def to_transform3s(T: ArrayLike) -> Any:
    """4x4 homogeneous transform -> coal.Transform3s."""
    import coal

    T = np.asarray(T, dtype=np.float64)
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def from_transform3s(tf: Any) -> F64:
    T = np.eye(4)
    T[:3, :3] = tf.getRotation()
    T[:3, 3] = tf.getTranslation()
    return T


def local_aabb(geometry: Any) -> F64:
    """(2, 3) min/max corners of a coal geometry's AABB in its own frame."""
    geometry.computeLocalAABB()
    return np.array([geometry.aabb_local.min_, geometry.aabb_local.max_], dtype=np.float64)


def _world_boxes(aabb_local: F64, T: F64) -> tuple[F64, F64]:
    """(G, 2, 3) local AABBs and (G, 4, 4) poses -> world AABB centres and half extents (G, 3)."""
    c = 0.5 * (aabb_local[:, 0] + aabb_local[:, 1])
    h = 0.5 * (aabb_local[:, 1] - aabb_local[:, 0])
    R = T[:, :3, :3]
    cw = np.einsum("gij,gj->gi", R, c) + T[:, :3, 3]
    hw = np.einsum("gij,gj->gi", np.abs(R), h)
    return cw, hw


@nb.njit(cache=True)
def _overlap_pairs(aabb_local: F64, T: F64, centers: F64, halves: F64, lo: F64, hi: F64) -> NDArray[np.int64]:
    """(P, 2) (query, body) pairs whose world AABBs overlap; a query outside the world's bounds skips the bodies.

    A query whose pose or box is not finite (NaN / inf) is treated as far away: it overlaps nothing, so coal
    never sees a non-finite transform.
    """
    G, M = T.shape[0], centers.shape[0]
    out = np.empty((G * M, 2), dtype=np.int64)
    n = 0
    cw = np.empty(3)
    hw = np.empty(3)
    for g in range(G):
        world_box(aabb_local[g], T[g], cw, hw)
        if not (np.isfinite(cw[0]) and np.isfinite(cw[1]) and np.isfinite(cw[2]) and np.isfinite(hw[0])
                and np.isfinite(hw[1]) and np.isfinite(hw[2])):
            continue
        if (cw[0] + hw[0] < lo[0] or cw[0] - hw[0] > hi[0] or cw[1] + hw[1] < lo[1] or cw[1] - hw[1] > hi[1]
                or cw[2] + hw[2] < lo[2] or cw[2] - hw[2] > hi[2]):
            continue
        for m in range(M):
            if (abs(cw[0] - centers[m, 0]) <= hw[0] + halves[m, 0] and abs(cw[1] - centers[m, 1]) <= hw[1] + halves[m, 1]
                    and abs(cw[2] - centers[m, 2]) <= hw[2] + halves[m, 2]):
                out[n, 0] = g
                out[n, 1] = m
                n += 1
    return out[:n]


@nb.njit(cache=True)
def _box_distances(aabb_local: F64, T: F64, centers: F64, halves: F64) -> F64:
    """(G, B) distances (m) between the world AABBs of G posed local boxes ((G, 2, 3), poses (G, 4, 4)) and B boxes
    (centres, half extents (B, 3)); 0 where they overlap."""
    G, B = T.shape[0], centers.shape[0]
    out = np.zeros((G, B))
    cw = np.empty(3)
    hw = np.empty(3)
    for g in range(G):
        world_box(aabb_local[g], T[g], cw, hw)
        for m in range(B):
            s = 0.0
            for a in range(3):
                e = abs(cw[a] - centers[m, a]) - hw[a] - halves[m, a]
                if e > 0.0:
                    s += e * e
            out[g, m] = math.sqrt(s)
    return out


@dataclass
class _Body:
    name: str
    geometry: Any
    T_world: F64
    tf: Any  # coal.Transform3s
    center: F64
    half: F64


class CollisionWorld:
    """Named static coal bodies with an AABB broadphase. Not thread-safe (shared request/result buffers)."""

    def __init__(self) -> None:
        import coal

        self._bodies: list[_Body] = []
        self._req = coal.CollisionRequest()
        self._req.num_max_contacts = 1
        self._res = coal.CollisionResult()
        self._dreq, self._dres = coal.DistanceRequest(), coal.DistanceResult()
        self._functors: dict[tuple[int, int], Any] = {}
        self._keepalive: dict[int, Any] = {}  # geometries whose id() keys the functor cache
        self._centers = np.zeros((0, 3))
        self._halves = np.zeros((0, 3))
        self._obbs: tuple[F64, F64, F64] | None = None  # oriented_boxes(), built on first use

    # -- building -------------------------------------------------------------------------------------
    def add(self, name: str, geometry: Any, T_world: ArrayLike | Any | None = None) -> None:
        """Add a body: a coal geometry posed by a 4x4 ``T_world`` or a coal.Transform3s (default identity)."""
        import coal

        if any(b.name == name for b in self._bodies):
            raise ValueError(f"collision world already has a body named {name!r}")
        if T_world is None:
            T = np.eye(4)
        elif isinstance(T_world, coal.Transform3s):
            T = from_transform3s(T_world)
        else:
            T = np.asarray(T_world, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError(f"T_world for {name!r} must be a finite 4x4 transform")
        c, h = _world_boxes(local_aabb(geometry)[None], T[None])
        self._bodies.append(_Body(name, geometry, T, to_transform3s(T), c[0], h[0]))
        self._refresh()

    def add_obstacle(self, obstacle: Any, name: str | None = None, T_world_base: ArrayLike | None = None) -> None:
        """Add a ``reachgrasp.obstacles`` object (``to_coal() -> (geometry, Transform3s)`` in the base frame)."""
        g, tf = obstacle.to_coal()
        T = from_transform3s(tf)
        if T_world_base is not None:
            T = np.asarray(T_world_base, dtype=np.float64) @ T
        self.add(name or getattr(obstacle, "name", None) or f"obstacle{len(self._bodies)}", g, T)

    def add_object(self, obj: Any, name: str = "object", T_world_object: ArrayLike | None = None) -> None:
        """Add a :class:`reachgrasp.grasping.objects.GraspObject` at ``T_world_object`` (default ``obj.T_base_object``)."""
        T = obj.T_base_object if T_world_object is None else np.asarray(T_world_object, dtype=np.float64)
        for i, g in enumerate(obj.collision_geometries):
            self.add(name if i == 0 else f"{name}#{i}", g, T)

    def remove(self, name: str) -> None:
        """Remove a body (and the convex pieces ``name#i`` added with it)."""
        keep = [b for b in self._bodies if b.name != name and not b.name.startswith(name + "#")]
        if len(keep) == len(self._bodies):
            raise KeyError(name)
        self._bodies = keep
        self._functors.clear()
        self._refresh()

    def _refresh(self) -> None:
        self._obbs = None
        self._centers = np.array([b.center for b in self._bodies]).reshape(-1, 3)
        self._halves = np.array([b.half for b in self._bodies]).reshape(-1, 3)
        if len(self._bodies):
            self._lo = (self._centers - self._halves).min(0)
            self._hi = (self._centers + self._halves).max(0)
        else:
            self._lo, self._hi = np.full(3, np.inf), np.full(3, -np.inf)

    def broadphase_boxes(self) -> tuple[F64, F64, F64, F64]:
        """The bodies' world AABBs as the broadphase sees them: centres (B, 3), half extents (B, 3) and the
        bounds of all of them, ``lo`` (3,) and ``hi`` (3,) (+inf / -inf for an empty world)."""
        return self._centers, self._halves, self._lo, self._hi

    def oriented_boxes(self) -> tuple[F64, F64, F64]:
        """The bodies' local AABBs posed in the world: rotations (B, 3, 3), centres (B, 3), half extents (B, 3)."""
        if self._obbs is None:
            self._obbs = self._oriented_boxes()
        return self._obbs

    def _oriented_boxes(self) -> tuple[F64, F64, F64]:
        R, c, h = [], [], []
        for b in self._bodies:
            a = local_aabb(b.geometry)
            R.append(b.T_world[:3, :3])
            c.append(b.T_world[:3, :3] @ (0.5 * (a[0] + a[1])) + b.T_world[:3, 3])
            h.append(0.5 * (a[1] - a[0]))
        return (np.ascontiguousarray(np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)),
                np.asarray(c, dtype=np.float64).reshape(-1, 3), np.asarray(h, dtype=np.float64).reshape(-1, 3))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self._bodies)

    def __len__(self) -> int:
        return len(self._bodies)

    # -- queries --------------------------------------------------------------------------------------
    def _candidates(self, aabb_local: F64, T: F64) -> NDArray[np.int64]:
        """(P, 2) pairs (query index, body index) whose world AABBs overlap and whose oriented boxes (the local
        AABBs posed) overlap too."""
        if not self._bodies:
            return np.zeros((0, 2), dtype=np.int64)
        A, Tc = np.ascontiguousarray(aabb_local, dtype=np.float64), np.ascontiguousarray(T, dtype=np.float64)
        pairs = _overlap_pairs(A, Tc, self._centers, self._halves, self._lo, self._hi)
        if len(pairs) == 0:
            return pairs
        return pairs[: obb_filter(Tc, A, *self.oriented_boxes(), pairs, len(pairs))]

    def _hit(self, g: Any, tf: Any, bi: int) -> bool:
        key = (id(g), bi)
        f = self._functors.get(key)
        if f is None:
            import coal

            f = self._functors[key] = coal.ComputeCollision(g, self._bodies[bi].geometry)
            self._keepalive[id(g)] = g
        self._res.clear()
        return f(tf, self._bodies[bi].tf, self._req, self._res)

    def colliding_pairs(self, geometries: Sequence[Any], T_world: ArrayLike, aabb_local: ArrayLike | None = None,
                        first_only: bool = False) -> list[tuple[int, int]]:
        """[(query index, body index)] of intersecting pairs. ``T_world`` is (G, 4, 4) T_world_geom."""
        T = np.asarray(T_world, dtype=np.float64).reshape(-1, 4, 4)
        A = np.asarray(aabb_local, dtype=np.float64) if aabb_local is not None else np.array([local_aabb(g) for g in geometries])
        out = []
        tfs: dict[int, Any] = {}
        pairs = self._candidates(A, T).tolist()
        if not pairs:
            return out
        import coal

        for gi, bi in pairs:
            tf = tfs.get(gi)
            if tf is None:
                tf = tfs[gi] = coal.Transform3s(T[gi, :3, :3], T[gi, :3, 3])
            if self._hit(geometries[gi], tf, bi):
                out.append((gi, bi))
                if first_only:
                    break
        return out

    def collides_arrays(self, geometries: Sequence[Any], T_world: ArrayLike, aabb_local: ArrayLike | None = None) -> bool:
        """Fast path: True if any geometry (poses (G, 4, 4), optional cached local AABBs (G, 2, 3)) hits a body."""
        return bool(self.colliding_pairs(geometries, T_world, aabb_local, first_only=True))

    def colliding_geometries(self, geometries: Sequence[Any], T_world: ArrayLike, aabb_local: ArrayLike | None = None) -> set[int]:
        """Indices of the query geometries that intersect any body."""
        return {gi for gi, _ in self.colliding_pairs(geometries, T_world, aabb_local)}

    def clearance(self, geometries: Sequence[Any], T_world: ArrayLike, aabb_local: ArrayLike | None = None,
                  exact_within: float = 0.02) -> F64:  # fmt: skip
        """Lower bounds of each query geometry's distance to the nearest body (m).

        Args:
            geometries: G coal geometries.
            T_world: (G, 4, 4) T_world_geom.
            aabb_local: (G, 2, 3) the geometries' local AABBs (computed when None).
            exact_within: pairs whose world AABBs are nearer than this (m) get coal's exact distance; farther
                pairs count the distance between the boxes, which no point of either can be nearer than.

        Returns:
            (G,) distances, 0 for a geometry touching or intersecting a body or posed by a non-finite transform
            (coal never sees one), +inf in an empty world.
        """
        import coal

        T = np.asarray(T_world, dtype=np.float64).reshape(-1, 4, 4)
        A = np.asarray(aabb_local, dtype=np.float64) if aabb_local is not None else np.array([local_aabb(g) for g in geometries])
        box_d = _box_distances(np.ascontiguousarray(A.reshape(-1, 2, 3)), np.ascontiguousarray(T), self._centers, self._halves)
        out = np.full(len(T), np.inf)
        req, res = self._dreq, self._dres
        finite = np.isfinite(T).all(axis=(1, 2))
        for gi in range(len(T)):
            if not finite[gi]:
                out[gi] = 0.0
                continue
            tf = None
            row = box_d[gi].tolist()
            for bi in sorted(range(len(row)), key=row.__getitem__):  # nearest boxes first
                lb = row[bi]
                if lb >= out[gi]:
                    break
                if lb < exact_within:
                    if tf is None:
                        tf = coal.Transform3s(T[gi, :3, :3], T[gi, :3, 3])
                    b = self._bodies[bi]
                    res.clear()
                    lb = max(float(coal.distance(geometries[gi], tf, b.geometry, b.tf, req, res)), 0.0)
                out[gi] = min(out[gi], lb)
        return out

    def geometries_near(self, geometries: Sequence[Any], T_world: ArrayLike, margin: float, prefix: str,
                        aabb_local: ArrayLike | None = None, other_than: bool = False) -> set[int]:  # fmt: skip
        """Indices of the query geometries within ``margin`` (m) of a body named ``prefix`` or ``prefix#i``
        (``other_than``: of any body not so named).

        Exact coal distances on the pairs whose boxes, grown by ``margin``, overlap (not the hot path)."""
        import coal

        T = np.asarray(T_world, dtype=np.float64).reshape(-1, 4, 4)
        A = np.asarray(aabb_local, dtype=np.float64) if aabb_local is not None else np.array([local_aabb(g) for g in geometries])
        A = A.reshape(-1, 2, 3) + np.array([[-margin], [margin]])
        out: set[int] = set()
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        for gi, bi in self._candidates(A, T).tolist():
            b = self._bodies[bi]
            if gi in out or (b.name.split("#")[0] != prefix) != other_than:
                continue
            res.clear()
            tf = coal.Transform3s(T[gi, :3, :3], T[gi, :3, 3])
            if coal.distance(geometries[gi], tf, b.geometry, b.tf, req, res) <= margin:
                out.add(gi)
        return out

    @staticmethod
    def _split(geoms_with_T: Iterable[tuple[Any, ArrayLike]]) -> tuple[list[Any], F64]:
        gs, Ts = [], []
        for g, T in geoms_with_T:
            gs.append(g)
            Ts.append(from_transform3s(T) if not isinstance(T, np.ndarray) and hasattr(T, "getRotation") else np.asarray(T, float))
        return gs, np.array(Ts).reshape(-1, 4, 4)

    def collides(self, geoms_with_T: Iterable[tuple[Any, ArrayLike]]) -> bool:
        """True if any (coal geometry, T_world_geom) intersects any body."""
        gs, T = self._split(geoms_with_T)
        return self.collides_arrays(gs, T)

    def collides_named(self, geoms_with_T: Iterable[tuple[Any, ArrayLike]]) -> set[str]:
        """Names of the bodies hit by any of the (geometry, T_world_geom); convex pieces report their base name."""
        gs, T = self._split(geoms_with_T)
        return {self._bodies[bi].name.split("#")[0] for _, bi in self.colliding_pairs(gs, T)}
