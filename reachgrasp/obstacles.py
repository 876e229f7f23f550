"""Static obstacles in the robot base frame: boxes, spheres, cylinders and triangle meshes.

Every obstacle is a frozen dataclass holding its shape parameters (metres) and ``T_base_obstacle``, the 4x4 rigid
transform that maps points in the obstacle's own frame to the robot base frame. Shapes are centred on their own
frame: a box spans ``+-size/2``, a cylinder's axis is its local z and spans ``+-length/2``.

Common API (all batch-first, points are ``(N, 3)`` in the base frame, metres):

* ``contains(points, inflate=0.0) -> (N,) bool``: inside the obstacle grown by ``inflate`` (a Minkowski sum with a
  ball of that radius, exact for every shape).
* ``signed_distance(points) -> (N,)``: Euclidean distance to the surface, NEGATIVE inside, positive outside
  (note: the opposite of trimesh's own convention, and of the reachability SDF, which is positive where reachable).
* ``to_coal() -> (coal.CollisionGeometry, coal.Transform3s)`` for collision checks.
* ``to_trimesh() -> trimesh.Trimesh`` in the base frame, for plotting and export.
* ``to_dict()`` / :func:`obstacle_from_dict` for JSON / TOML, e.g.
  ``{"type": "box", "size": [0.6, 1.2, 0.05], "pose": [x, y, z, qx, qy, qz, qw]}``; ``pose`` may also be 6 values
  ``x y z roll pitch yaw`` (rad, RPY as in :mod:`reachgrasp.rotations`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.rotations import invert_transform, matrix_to_pose7, pose6_to_matrix, pose7_to_matrix

try:  # optional: mesh containment/distance kernels (numpy fallback below)
    from numba import njit, prange

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    _HAVE_NUMBA = False

__all__ = [
    "Box",
    "Sphere",
    "Cylinder",
    "MeshObstacle",
    "Obstacle",
    "obstacle_from_dict",
    "obstacles_from_config",
    "load_obstacles",
    "MAX_MESH_FACES",
    "MAX_MESH_EXTENT_M",
]

MAX_MESH_FACES = 2_000_000
"""Meshes with more faces than this are rejected (far beyond what an obstacle needs)."""
MAX_MESH_EXTENT_M = 100.0
"""Meshes whose bounding box is larger than this (metres) are rejected; usually a millimetre-unit file."""


# -- validation helpers ---------------------------------------------------------------------------------------
def _as_transform(T: ArrayLike, name: str) -> NDArray[np.float64]:
    """Validate a 4x4 rigid transform; returns a read-only float64 copy."""
    try:
        M = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a 4x4 numeric matrix ({e})") from None
    if M.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name}: contains non-finite values")
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {M[3].tolist()}")
    R = M[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation part is not a proper rotation (orthonormal, det +1)")
    M.setflags(write=False)
    return M


def _positive(x: Any, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {x!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: must be finite and > 0, got {x!r}")
    return v


def _points(points: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3) in the base frame, got shape {p.shape}")
    return p


def _check_inflate(inflate: float) -> float:
    v = float(inflate)
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"inflate must be finite and >= 0 (metres), got {inflate!r}")
    return v


def _box_sdf(q: NDArray[np.float64], half: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact Euclidean signed distance of local points (N, k) to an axis-aligned box of half extents (k,)."""
    d = np.abs(q) - half
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    inside = np.minimum(d.max(axis=1), 0.0)
    return outside + inside


# -- shapes ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _ObstacleBase:
    """Shared behaviour; subclasses implement ``_local_sdf`` and shape specifics."""

    kind: ClassVar[str] = ""

    def _init_pose(self) -> None:
        T = _as_transform(self.T_base_obstacle, f"{self.kind}.T_base_obstacle")  # type: ignore[attr-defined]
        object.__setattr__(self, "T_base_obstacle", T)
        Ti = invert_transform(T)
        Ti.setflags(write=False)
        object.__setattr__(self, "_T_obstacle_base", Ti)

    def to_local(self, points_base: ArrayLike) -> NDArray[np.float64]:
        """(N, 3) base-frame points -> (N, 3) points in the obstacle frame."""
        p = _points(points_base)
        Ti = self._T_obstacle_base  # type: ignore[attr-defined]
        return p @ Ti[:3, :3].T + Ti[:3, 3]

    def _local_sdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError

    def signed_distance(self, points_base: ArrayLike) -> NDArray[np.float64]:
        """(N,) Euclidean distance (m) to the surface, negative inside."""
        return self._local_sdf(self.to_local(points_base))

    def contains(self, points_base: ArrayLike, inflate: float = 0.0) -> NDArray[np.bool_]:
        """(N,) True where a point lies inside the obstacle grown by ``inflate`` metres (surface counts as inside)."""
        return self.signed_distance(points_base) <= _check_inflate(inflate)

    def _coal_transform(self):  # -> coal.Transform3s
        import coal

        T = self.T_base_obstacle  # type: ignore[attr-defined]
        return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))

    def bounds(self, inflate: float = 0.0) -> NDArray[np.float64]:
        """(2, 3) axis-aligned bounding box ``[min, max]`` in the base frame, grown by ``inflate`` metres."""
        corners = self._local_corners()
        T = self.T_base_obstacle  # type: ignore[attr-defined]
        c = corners @ T[:3, :3].T + T[:3, 3]
        inf = _check_inflate(inflate)
        return np.stack([c.min(axis=0) - inf, c.max(axis=0) + inf])

    def _local_corners(self) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _pose_dict(self) -> list[float]:
        return [float(v) for v in matrix_to_pose7(self.T_base_obstacle)]  # type: ignore[attr-defined]

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        a, b = self.to_dict(), other.to_dict()  # type: ignore[attr-defined]
        if a.keys() != b.keys():
            return False
        for k in a:
            if isinstance(a[k], str) or isinstance(b[k], str):
                if a[k] != b[k]:
                    return False
            elif not np.allclose(np.asarray(a[k], float), np.asarray(b[k], float), atol=1e-9):
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


def _box_corners(half: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
    return s * half


@dataclass(frozen=True, eq=False)
class Box(_ObstacleBase):
    """Box of full extents ``size`` (m) along its local x, y, z, centred on its frame."""

    size: tuple[float, float, float]
    T_base_obstacle: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    kind: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        s = np.asarray(self.size, dtype=object).ravel() if not isinstance(self.size, str) else [self.size]
        if len(s) != 3:
            raise ValueError(f"box.size: expected 3 full extents (m), got {self.size!r}")
        object.__setattr__(self, "size", tuple(_positive(v, f"box.size[{i}]") for i, v in enumerate(s)))
        self._init_pose()

    def _local_sdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        return _box_sdf(q, 0.5 * np.asarray(self.size))

    def _local_corners(self) -> NDArray[np.float64]:
        return _box_corners(0.5 * np.asarray(self.size))

    def to_coal(self):
        import coal

        return coal.Box(*self.size), self._coal_transform()

    def to_trimesh(self):
        import trimesh

        return trimesh.creation.box(extents=self.size, transform=np.array(self.T_base_obstacle))

    def to_dict(self) -> dict[str, Any]:
        return {"type": "box", "size": list(self.size), "pose": self._pose_dict()}


@dataclass(frozen=True, eq=False)
class Sphere(_ObstacleBase):
    """Ball of ``radius`` (m) centred on its frame's origin."""

    radius: float
    T_base_obstacle: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    kind: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "sphere.radius"))
        self._init_pose()

    def _local_sdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.linalg.norm(q, axis=1) - self.radius

    def _local_corners(self) -> NDArray[np.float64]:
        return _box_corners(np.full(3, self.radius))

    def bounds(self, inflate: float = 0.0) -> NDArray[np.float64]:
        c = self.T_base_obstacle[:3, 3]
        r = self.radius + _check_inflate(inflate)
        return np.stack([c - r, c + r])

    def to_coal(self):
        import coal

        return coal.Sphere(self.radius), self._coal_transform()

    def to_trimesh(self):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=3, radius=self.radius)
        m.apply_transform(np.array(self.T_base_obstacle))
        return m

    def to_dict(self) -> dict[str, Any]:
        return {"type": "sphere", "radius": self.radius, "pose": self._pose_dict()}


@dataclass(frozen=True, eq=False)
class Cylinder(_ObstacleBase):
    """Solid cylinder of ``radius`` (m) and full ``length`` (m) along its local z, centred on its frame."""

    radius: float
    length: float
    T_base_obstacle: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    kind: ClassVar[str] = "cylinder"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "cylinder.radius"))
        object.__setattr__(self, "length", _positive(self.length, "cylinder.length"))
        self._init_pose()

    def _local_sdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        # Exact: a 2-D box SDF in (radial distance, axial distance).
        rz = np.stack([np.hypot(q[:, 0], q[:, 1]), q[:, 2]], axis=1)
        return _box_sdf(rz, np.array([self.radius, 0.5 * self.length]))

    def _local_corners(self) -> NDArray[np.float64]:
        return _box_corners(np.array([self.radius, self.radius, 0.5 * self.length]))

    def to_coal(self):
        import coal

        return coal.Cylinder(self.radius, self.length), self._coal_transform()

    def to_trimesh(self):
        import trimesh

        return trimesh.creation.cylinder(
            radius=self.radius, height=self.length, sections=48, transform=np.array(self.T_base_obstacle)
        )

    def to_dict(self) -> dict[str, Any]:
        return {"type": "cylinder", "radius": self.radius, "length": self.length, "pose": self._pose_dict()}


@dataclass(frozen=True, eq=False)
class MeshObstacle(_ObstacleBase):
    """Triangle mesh: ``vertices`` (V, 3) in metres in the obstacle frame, ``faces`` (F, 3) vertex indices.

    Containment is a generalised winding number (> 0.5 is inside) and distance is an exact point-triangle distance,
    both vectorised numpy without a spatial index (trimesh's own queries need the optional ``rtree``). Cost is
    O(points x faces), fine for obstacle meshes of a few thousand faces tested at a few thousand grid positions.
    An open mesh still gives a usable winding number near-closed, but "inside" is only well defined when it is
    closed. ``source`` (optional) is the file it came from; ``to_dict`` then writes the path instead of the arrays.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    T_base_obstacle: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    source: str | None = None
    scale: float = 1.0
    kind: ClassVar[str] = "mesh"

    def __post_init__(self) -> None:
        try:
            v = np.array(self.vertices, dtype=np.float64)
            f = np.array(self.faces)
        except (TypeError, ValueError) as e:
            raise ValueError(f"mesh: vertices/faces must be numeric arrays ({e})") from None
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise ValueError(f"mesh.vertices: expected a non-empty (V, 3) array, got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(f"mesh.faces: expected a non-empty (F, 3) array of vertex indices, got shape {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            if not np.all(np.isfinite(f)) or not np.all(f == np.round(f)):
                raise ValueError("mesh.faces: indices must be integers")
        f = f.astype(np.int64)
        if not np.all(np.isfinite(v)):
            raise ValueError("mesh.vertices: contains non-finite values")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"mesh.faces: indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
        if len(f) > MAX_MESH_FACES:
            raise ValueError(f"mesh.faces: {len(f)} faces exceeds the limit of {MAX_MESH_FACES}; simplify the mesh")
        extent = float((v.max(axis=0) - v.min(axis=0)).max())
        if extent > MAX_MESH_EXTENT_M:
            raise ValueError(
                f"mesh.vertices: bounding box of {extent:.3g} m exceeds {MAX_MESH_EXTENT_M} m "
                "(is the file in millimetres? pass scale=0.001)"
            )
        if extent <= 0.0:
            raise ValueError("mesh.vertices: all vertices coincide (zero extent)")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        self._init_pose()
        object.__setattr__(self, "_mesh_cache", {})

    @classmethod
    def from_file(cls, path: str | Path, T_base_obstacle: ArrayLike | None = None, scale: float = 1.0) -> "MeshObstacle":
        """Load any mesh format trimesh reads (.obj, .stl, .ply, ...); vertices are multiplied by ``scale``."""
        import trimesh

        p = Path(path)
        if not p.is_file():
            raise ValueError(f"mesh.path: file not found: {p}")
        scale = _positive(scale, "mesh.scale")
        try:
            m = trimesh.load(str(p), force="mesh")
        except Exception as e:  # trimesh raises many types on bad files
            raise ValueError(f"mesh.path: cannot read {p}: {e}") from None
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            raise ValueError(f"mesh.path: {p} contains no triangles")
        T = np.eye(4) if T_base_obstacle is None else T_base_obstacle
        return cls(np.asarray(m.vertices) * scale, np.asarray(m.faces), T, source=str(p), scale=scale)

    def _local_mesh(self):
        c = self._mesh_cache  # type: ignore[attr-defined]
        if "mesh" not in c:
            import trimesh

            c["mesh"] = trimesh.Trimesh(np.array(self.vertices), np.array(self.faces), process=False)
        return c["mesh"]

    @property
    def is_watertight(self) -> bool:
        return bool(self._local_mesh().is_watertight)

    def _triangles(self) -> NDArray[np.float64]:
        return self.vertices[self.faces]

    def _local_sdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        tri = self._triangles()
        dist = _point_triangle_distance(q, tri)
        inside = _winding_number(q, tri) > 0.5
        return np.where(inside, -dist, dist)

    def contains(self, points_base: ArrayLike, inflate: float = 0.0) -> NDArray[np.bool_]:
        q = self.to_local(points_base)
        inf = _check_inflate(inflate)
        out = np.zeros(len(q), dtype=bool)
        lo, hi = self.vertices.min(axis=0) - inf, self.vertices.max(axis=0) + inf
        cand = np.flatnonzero(np.all((q >= lo) & (q <= hi), axis=1))  # cheap AABB pre-filter
        if len(cand) == 0:
            return out
        tri = self._triangles()
        qc = q[cand]
        hit = _winding_number(qc, tri) > 0.5
        if inf > 0.0:
            rest = ~hit
            if np.any(rest):
                hit[rest] = _point_triangle_distance(qc[rest], tri) <= inf
        out[cand] = hit
        return out

    def _local_corners(self) -> NDArray[np.float64]:
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        return c + _box_corners(h)

    def to_coal(self):
        import coal

        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(self.faces), len(self.vertices))
        bvh.addVertices(np.ascontiguousarray(self.vertices))
        bvh.addTriangles(np.ascontiguousarray(self.faces))
        bvh.endModel()
        return bvh, self._coal_transform()

    def to_trimesh(self):
        m = self._local_mesh().copy()
        m.apply_transform(np.array(self.T_base_obstacle))
        return m

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"type": "mesh"}
        if self.source is not None:
            d["path"] = self.source
            if self.scale != 1.0:
                d["scale"] = self.scale
        else:
            d["vertices"] = self.vertices.tolist()
            d["faces"] = self.faces.tolist()
        d["pose"] = self._pose_dict()
        return d



# -- mesh geometry (pure numpy, no spatial index needed) --------------------------------------------------------
def _chunks(n_points: int, n_faces: int, budget: int = 2_000_000):
    step = max(1, budget // max(n_faces, 1))
    for s in range(0, n_points, step):
        yield slice(s, min(s + step, n_points))


def _winding_number(q: NDArray[np.float64], tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Generalised winding number (numba kernel when available, else :func:`_winding_number_numpy`)."""
    if _mesh_kernels() is not None:
        return _mesh_kernels()[0](np.ascontiguousarray(q), np.ascontiguousarray(tri))
    return _winding_number_numpy(q, tri)


def _point_triangle_distance(q: NDArray[np.float64], tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance to the nearest triangle (numba kernel when available, else :func:`_point_triangle_distance_numpy`)."""
    if _mesh_kernels() is not None:
        return _mesh_kernels()[1](np.ascontiguousarray(q), np.ascontiguousarray(tri))
    return _point_triangle_distance_numpy(q, tri)


def _mesh_kernels():
    """The numba mesh kernels, or None if numba is missing."""
    return (_winding_number_numba, _point_triangle_distance_numba) if _HAVE_NUMBA else None


def _winding_number_numpy(q: NDArray[np.float64], tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Generalised winding number of points (N, 3) w.r.t. triangles (F, 3, 3): ~1 inside a closed mesh, ~0 outside.

    Sum of signed solid angles (Van Oosterom & Strackee) / 4 pi; robust to small holes and to face orientation
    being consistent but either way round (the absolute value is used).
    """
    w = np.empty(len(q))
    for sl in _chunks(len(q), len(tri)):
        a = tri[None, :, 0, :] - q[sl, None, :]
        b = tri[None, :, 1, :] - q[sl, None, :]
        c = tri[None, :, 2, :] - q[sl, None, :]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        num = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("nfi,nfi->nf", a, b) * lc
            + np.einsum("nfi,nfi->nf", a, c) * lb
            + np.einsum("nfi,nfi->nf", b, c) * la
        )
        w[sl] = np.abs(np.arctan2(num, den).sum(axis=1) / (2.0 * np.pi))
    return w


def _point_triangle_distance_numpy(q: NDArray[np.float64], tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unsigned Euclidean distance (N,) from points (N, 3) to the nearest of triangles (F, 3, 3)."""
    out = np.empty(len(q))
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    AB, AC, BC = B - A, C - A, C - B
    n = np.cross(AB, AC)
    n2 = np.einsum("fi,fi->f", n, n)

    def seg(p, P0, D):  # squared distance to segments P0 + t D, t in [0, 1]
        dd = np.maximum(np.einsum("fi,fi->f", D, D), 1e-300)
        t = np.clip(np.einsum("nfi,fi->nf", p - P0, D) / dd, 0.0, 1.0)
        r = p - (P0 + t[..., None] * D)
        return np.einsum("nfi,nfi->nf", r, r)

    for sl in _chunks(len(q), len(tri), 1_000_000):
        p = q[sl, None, :]
        d2 = np.minimum(np.minimum(seg(p, A, AB), seg(p, A, AC)), seg(p, B, BC))
        # Projection onto the plane, kept when it falls inside the triangle (barycentric test).
        ap = p - A
        h = np.einsum("nfi,fi->nf", ap, n)
        proj = p - (h / np.maximum(n2, 1e-300))[..., None] * n
        u = np.einsum("nfi,fi->nf", np.cross(B - proj, C - proj), n)
        v = np.einsum("nfi,fi->nf", np.cross(C - proj, A - proj), n)
        w = np.einsum("nfi,fi->nf", np.cross(A - proj, B - proj), n)
        inside = (u >= 0) & (v >= 0) & (w >= 0) & (n2 > 1e-300)
        dplane = h * h / np.maximum(n2, 1e-300)
        d2 = np.where(inside, np.minimum(d2, dplane), d2)
        out[sl] = np.sqrt(d2.min(axis=1))
    return out


if _HAVE_NUMBA:

    @njit(parallel=True, cache=True)
    def _winding_number_numba(q, tri):  # pragma: no cover - compiled
        n, f = q.shape[0], tri.shape[0]
        out = np.empty(n)
        for i in prange(n):
            px, py, pz = q[i, 0], q[i, 1], q[i, 2]
            acc = 0.0
            for k in range(f):
                ax, ay, az = tri[k, 0, 0] - px, tri[k, 0, 1] - py, tri[k, 0, 2] - pz
                bx, by, bz = tri[k, 1, 0] - px, tri[k, 1, 1] - py, tri[k, 1, 2] - pz
                cx, cy, cz = tri[k, 2, 0] - px, tri[k, 2, 1] - py, tri[k, 2, 2] - pz
                la = math.sqrt(ax * ax + ay * ay + az * az)
                lb = math.sqrt(bx * bx + by * by + bz * bz)
                lc = math.sqrt(cx * cx + cy * cy + cz * cz)
                det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
                den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb \
                    + (bx * cx + by * cy + bz * cz) * la
                acc += math.atan2(det, den)
            out[i] = abs(acc / (2.0 * math.pi))
        return out

    @njit(cache=True, inline="always")
    def _closest_sq(px, py, pz, tri, k):  # pragma: no cover - compiled
        """Squared distance from p to triangle k (Ericson, Real-Time Collision Detection 5.1.5)."""
        ax, ay, az = tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2]
        abx, aby, abz = tri[k, 1, 0] - ax, tri[k, 1, 1] - ay, tri[k, 1, 2] - az
        acx, acy, acz = tri[k, 2, 0] - ax, tri[k, 2, 1] - ay, tri[k, 2, 2] - az
        apx, apy, apz = px - ax, py - ay, pz - az
        d1 = abx * apx + aby * apy + abz * apz
        d2 = acx * apx + acy * apy + acz * apz
        if d1 <= 0.0 and d2 <= 0.0:
            return apx * apx + apy * apy + apz * apz
        bpx, bpy, bpz = px - tri[k, 1, 0], py - tri[k, 1, 1], pz - tri[k, 1, 2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        if d3 >= 0.0 and d4 <= d3:
            return bpx * bpx + bpy * bpy + bpz * bpz
        vc = d1 * d4 - d3 * d2
        if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            rx, ry, rz = apx - v * abx, apy - v * aby, apz - v * abz
            return rx * rx + ry * ry + rz * rz
        cpx, cpy, cpz = px - tri[k, 2, 0], py - tri[k, 2, 1], pz - tri[k, 2, 2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        if d6 >= 0.0 and d5 <= d6:
            return cpx * cpx + cpy * cpy + cpz * cpz
        vb = d5 * d2 - d1 * d6
        if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            rx, ry, rz = apx - w * acx, apy - w * acy, apz - w * acz
            return rx * rx + ry * ry + rz * rz
        va = d3 * d6 - d5 * d4
        if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            bcx, bcy, bcz = tri[k, 2, 0] - tri[k, 1, 0], tri[k, 2, 1] - tri[k, 1, 1], tri[k, 2, 2] - tri[k, 1, 2]
            rx, ry, rz = bpx - w * bcx, bpy - w * bcy, bpz - w * bcz
            return rx * rx + ry * ry + rz * rz
        den = va + vb + vc
        if den == 0.0:  # degenerate (zero-area) triangle: its edges were handled above
            return apx * apx + apy * apy + apz * apz
        v = vb / den
        w = vc / den
        rx, ry, rz = apx - abx * v - acx * w, apy - aby * v - acy * w, apz - abz * v - acz * w
        return rx * rx + ry * ry + rz * rz

    @njit(parallel=True, cache=True)
    def _point_triangle_distance_numba(q, tri):  # pragma: no cover - compiled
        n, f = q.shape[0], tri.shape[0]
        # Bounding spheres of the triangles for an early out.
        cen = np.empty((f, 3))
        rad = np.empty(f)
        for k in range(f):
            for j in range(3):
                cen[k, j] = (tri[k, 0, j] + tri[k, 1, j] + tri[k, 2, j]) / 3.0
            r = 0.0
            for m in range(3):
                dx, dy, dz = tri[k, m, 0] - cen[k, 0], tri[k, m, 1] - cen[k, 1], tri[k, m, 2] - cen[k, 2]
                r = max(r, math.sqrt(dx * dx + dy * dy + dz * dz))
            rad[k] = r
        out = np.empty(n)
        for i in prange(n):
            px, py, pz = q[i, 0], q[i, 1], q[i, 2]
            best = np.inf
            for k in range(f):
                dx, dy, dz = px - cen[k, 0], py - cen[k, 1], pz - cen[k, 2]
                lb = math.sqrt(dx * dx + dy * dy + dz * dz) - rad[k]
                if lb > 0.0 and lb * lb >= best:
                    continue
                d = _closest_sq(px, py, pz, tri, k)
                if d < best:
                    best = d
            out[i] = math.sqrt(best)
        return out


Obstacle = Union[Box, Sphere, Cylinder, MeshObstacle]


# -- (de)serialisation ----------------------------------------------------------------------------------------
def _pose_from_value(v: Any, name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {v!r}") from None
    if a.shape == (4, 4):
        return _as_transform(a, name)
    if a.shape == (7,):
        if not np.all(np.isfinite(a)) or np.linalg.norm(a[3:]) < 1e-9:
            raise ValueError(f"{name}: quaternion (qx, qy, qz, qw) must be finite and non-zero, got {a[3:].tolist()}")
        return pose7_to_matrix(a)
    if a.shape == (6,):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains non-finite values")
        return pose6_to_matrix(a)
    raise ValueError(
        f"{name}: expected 7 values (x y z qx qy qz qw), 6 values (x y z roll pitch yaw) or a 4x4 matrix, "
        f"got shape {a.shape}"
    )


_KEYS = {
    "box": {"size"},
    "sphere": {"radius"},
    "cylinder": {"radius", "length"},
    "mesh": set(),
}


def obstacle_from_dict(d: dict[str, Any], base_dir: str | Path | None = None) -> Obstacle:
    """Build an obstacle from its dict form (see module docstring). Mesh paths are relative to ``base_dir``."""
    if not isinstance(d, dict):
        raise ValueError(f"obstacle: expected a table/dict, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in _KEYS:
        raise ValueError(f"obstacle.type: expected one of {sorted(_KEYS)}, got {kind!r}")
    allowed = _KEYS[kind] | {"type", "pose", "name"} | ({"path", "scale", "vertices", "faces"} if kind == "mesh" else set())
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise ValueError(f"obstacle[{kind}]: unknown field(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(_KEYS[kind] - set(d))
    if "pose" not in d:
        missing.append("pose")
    if missing:
        raise ValueError(f"obstacle[{kind}]: missing field(s) {missing}")
    T = _pose_from_value(d["pose"], f"obstacle[{kind}].pose")
    if kind == "box":
        return Box(tuple(np.atleast_1d(np.asarray(d["size"], dtype=object))), T)
    if kind == "sphere":
        return Sphere(d["radius"], T)
    if kind == "cylinder":
        return Cylinder(d["radius"], d["length"], T)
    if "path" in d:
        p = Path(d["path"])
        if base_dir is not None and not p.is_absolute():
            p = Path(base_dir) / p
        return MeshObstacle.from_file(p, T, scale=d.get("scale", 1.0))
    if "vertices" in d and "faces" in d:
        return MeshObstacle(d["vertices"], d["faces"], T)
    raise ValueError("obstacle[mesh]: give either 'path' or both 'vertices' and 'faces'")


def obstacles_from_config(items: Sequence[dict[str, Any]], base_dir: str | Path | None = None) -> list[Obstacle]:
    """A list of obstacle dicts -> obstacles; errors say which entry failed."""
    if not isinstance(items, (list, tuple)):
        raise ValueError(f"obstacles: expected a list of obstacle tables, got {type(items).__name__}")
    out = []
    for i, d in enumerate(items):
        try:
            out.append(obstacle_from_dict(d, base_dir))
        except ValueError as e:
            raise ValueError(f"obstacles[{i}]: {e}") from None
    return out


def load_obstacles(path: str | Path) -> list[Obstacle]:
    """Read a .json or .toml file holding ``{"obstacles": [...]}`` (or a bare JSON list)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"obstacles file not found: {p}")
    text = p.read_text()
    try:
        if p.suffix.lower() == ".toml":
            import tomllib

            data: Any = tomllib.loads(text)
        else:
            data = json.loads(text)
    except Exception as e:
        raise ValueError(f"{p}: cannot parse ({e})") from None
    if isinstance(data, dict):
        if "obstacles" not in data:
            raise ValueError(f"{p}: missing top-level 'obstacles' list")
        data = data["obstacles"]
    return obstacles_from_config(data, base_dir=p.parent)
