"""The grasp target: a triangle mesh with its centre of mass, radius, collision geometry and a distance field.

Frames: the mesh is in the OBJECT frame (metres). ``T_base_object`` (4x4, set by the scene) places it in the
robot base frame, which the planner uses as its world frame. All queries here take and return object-frame
points unless they say otherwise.

Closest points are what GraspIt's contact energy needs for every virtual contact at every step, so they are
served from a precomputed signed distance grid (``DistanceField``; default 2.5 mm cells, 6 cm margin):
trilinear SDF d and the interpolated node direction n of its gradient (exact at the nodes: (p - closest)/d)
give the normal; closest = p - trilinear(node-to-closest-point offsets). Points outside the grid
fall back to exact queries (:mod:`~reachgrasp.grasping.triangle_grid`). :func:`closest_points_kernel` is the ``@njit`` version for other numba
code (no Python overhead per call); it clamps outside points to the grid and adds the distance to the box.

Sign convention: d < 0 inside the object, > 0 outside, for watertight meshes. For open scans (several parts),
the sign comes from the nearest face's orientation, so d is "outside the nearest surface".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.triangle_grid import TriangleGrid, build_triangle_grid, closest_on_triangle, closest_points_on_mesh

__all__ = ["GraspObject", "DistanceField", "closest_points_kernel", "MAX_EXTENT", "MIN_EXTENT", "MAX_FACES",
           "MAX_FIELD_NODES", "field_spacing",
           "MESH_FORMATS", "MeshError", "MeshNotFoundError", "load_mesh", "mesh_id", "mesh_digest",
           "encode_distance_field", "decode_distance_field"]

F64 = NDArray[np.float64]
MAX_EXTENT = 2.0  # m; bigger meshes are almost certainly in mm or not a graspable object
AUTO_DECOMPOSE_FACES = 2000
"""A concave target with more faces than this and no collision mesh is checked for collisions as its convex
decomposition (V-HACD through ``vhacdx``, at most :data:`AUTO_DECOMPOSE_HULLS` hulls, computed once per object)
instead of its exact surface BVH: for a 16K-face YCB scan the BVH made 10K annealing steps 4x slower (4.2 s vs
1.1 s with the pieces)."""
AUTO_DECOMPOSE_HULLS = 16
MIN_EXTENT = 0.005  # m; a target thinner than this on some axis (e.g. one flat triangle) is not graspable
MAX_FACES = 500_000  # default face limit of a target mesh (the distance field build is O(faces))
MESH_FORMATS = ("stl", "obj", "ply", "glb")
FAR_SAMPLES = 20_000
"""Most surface samples the distance grid's far nodes (beyond its band) look among for their nearest faces."""
MAX_FIELD_NODES = 2_000_000
"""Most nodes of an object's distance grid: a bigger object's grid is coarsened until it fits (the 2.5 mm default
holds every shipped object, at most 1.42M nodes; a 50 cm box would need 10.3M, minutes and GBs to build)."""
EXACT_FALLBACK_LIMIT = 1e3  # m; farther points are answered from the distance grid (see closest_points)


# ----------------------------------------------------------------------------------------------------------
# Distance field
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DistanceField:
    """Signed distance samples ``values[i, j, k]`` at ``origin + (i, j, k) * spacing`` (object frame, m)."""

    origin: F64  # (3,)
    spacing: float
    values: F64  # (nx, ny, nz) signed distance, m
    normals: NDArray[np.float32]  # (nx, ny, nz, 3) outward unit direction of grad d (exact at the nodes)
    offsets: NDArray[np.float32]  # (nx, ny, nz, 3) node - its closest surface point (exact at the nodes)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.values.shape  # type: ignore[return-value]

    @property
    def upper(self) -> F64:
        return self.origin + (np.array(self.values.shape) - 1) * self.spacing

    def query(self, points: ArrayLike) -> tuple[F64, F64, F64, NDArray[np.bool_]]:
        """(N, 3) -> closest (N, 3), distance (N,), normal (N, 3), inside-grid mask (N,)."""
        P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        C = np.empty_like(P)
        D = np.empty(len(P))
        Nn = np.empty_like(P)
        ok = np.empty(len(P), dtype=np.bool_)
        closest_points_kernel(self.values, self.normals, self.offsets, self.origin, self.spacing, P, C, D, Nn, ok)
        return C, D, Nn, ok


@nb.njit(cache=True)
def closest_points_kernel(values: F64, normals: Any, offsets: Any, origin: F64, h: float, P: F64, closest: F64,
                          dist: F64, normal: F64, inside: NDArray[np.bool_]) -> None:
    """Closest surface points from the distance grid (object frame), written into the output arrays.

    At q = P clamped to the grid: d = trilinear SDF, n = normalised trilinear blend of the node directions,
    closest = q - trilinear(node offsets) (the node-to-closest-point vector field is piecewise affine, so this
    is accurate near faces and convex edges). Outside the grid the distance adds |P - q|, ``inside`` is False.
    A point with a NaN or infinite coordinate has no closest point: distance +inf, closest and normal NaN,
    ``inside`` False (never an array index derived from it). The grid needs at least 2 nodes per axis.
    """
    nx, ny, nz = values.shape
    for m in range(P.shape[0]):
        x, y, z = P[m, 0], P[m, 1], P[m, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            closest[m, 0] = closest[m, 1] = closest[m, 2] = math.nan
            normal[m, 0] = normal[m, 1] = normal[m, 2] = math.nan
            dist[m] = math.inf
            inside[m] = False
            continue
        rx, ry, rz = (x - origin[0]) / h, (y - origin[1]) / h, (z - origin[2]) / h
        # clamp to the grid (rx may still be +-inf for a huge finite x; the clamp makes it finite)
        fx = min(max(rx, 0.0), nx - 1.0)
        fy = min(max(ry, 0.0), ny - 1.0)
        fz = min(max(rz, 0.0), nz - 1.0)
        i = max(min(int(fx), nx - 2), 0)
        j = max(min(int(fy), ny - 2), 0)
        k = max(min(int(fz), nz - 2), 0)
        u, v, w = fx - i, fy - j, fz - k
        d = 0.0
        gx = gy = gz = 0.0
        ox = oy = oz = 0.0
        for a in range(2):
            wa = u if a else 1.0 - u
            for b in range(2):
                wb = v if b else 1.0 - v
                for c in range(2):
                    wt = wa * wb * (w if c else 1.0 - w)
                    d += wt * values[i + a, j + b, k + c]
                    gx += wt * normals[i + a, j + b, k + c, 0]
                    gy += wt * normals[i + a, j + b, k + c, 1]
                    gz += wt * normals[i + a, j + b, k + c, 2]
                    ox += wt * offsets[i + a, j + b, k + c, 0]
                    oy += wt * offsets[i + a, j + b, k + c, 1]
                    oz += wt * offsets[i + a, j + b, k + c, 2]
        g = math.sqrt(gx * gx + gy * gy + gz * gz)
        if g > 1e-12:
            gx, gy, gz = gx / g, gy / g, gz / g
        else:
            gx, gy, gz = 0.0, 0.0, 1.0
        qx, qy, qz = origin[0] + fx * h, origin[1] + fy * h, origin[2] + fz * h
        closest[m, 0], closest[m, 1], closest[m, 2] = qx - ox, qy - oy, qz - oz
        normal[m, 0], normal[m, 1], normal[m, 2] = gx, gy, gz
        inside[m] = rx == fx and ry == fy and rz == fz
        if inside[m]:
            dist[m] = d
        else:
            ex, ey, ez = x - qx, y - qy, z - qz
            e = math.sqrt(ex * ex + ey * ey + ez * ez)
            dist[m] = d + e if d >= 0 else d - e


@nb.njit(cache=True)
def _point_triangle_distance(P: F64, A: F64, B: F64, C: F64, cand: NDArray[np.int64], out_d: F64,
                             out_cp: F64, out_f: NDArray[np.int64]) -> None:
    """Exact unsigned distance from P[n] to the nearest of the candidate triangles cand[n, :]."""
    for n in range(P.shape[0]):
        best = 1e300
        px, py, pz = P[n, 0], P[n, 1], P[n, 2]
        for m in range(cand.shape[1]):
            f = cand[n, m]
            if f < 0:
                continue
            qx, qy, qz = closest_on_triangle(px, py, pz, A[f, 0], A[f, 1], A[f, 2], B[f, 0], B[f, 1], B[f, 2],
                                              C[f, 0], C[f, 1], C[f, 2])
            dd = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
            if dd < best:
                best = dd
                out_cp[n, 0], out_cp[n, 1], out_cp[n, 2] = qx, qy, qz
                out_f[n] = f
        out_d[n] = math.sqrt(best)


def build_distance_field(mesh: Any, spacing: float = 0.0025, margin: float = 0.06, band: float = 0.012,
                         k: int = 8) -> DistanceField:
    """Signed distance grid of a mesh (object frame) with the outward unit direction of its gradient per node.

    Distances are exact point-triangle distances: to the faces of the ``k`` nearest surface samples (KD-tree
    over ~spacing/2-spaced samples) within ``band`` of the surface, to the nearest sample's face beyond it.
    The sign comes from the closest face's orientation (vertex normal at vertices).
    """
    from scipy.spatial import cKDTree

    lo = mesh.bounds[0] - margin
    hi = mesh.bounds[1] + margin
    n = np.ceil((hi - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # surface samples carrying their face index (every face gets at least its centroid)
    area = mesh.area_faces
    step = 0.5 * spacing
    counts = np.ceil(area / step**2).astype(np.int64)
    if counts.sum() > 3_000_000:
        counts = np.ceil(counts * 3_000_000 / counts.sum()).astype(np.int64)
    fidx = np.repeat(np.arange(len(mesh.faces)), counts)
    rng = np.random.default_rng(0)
    r1, r2 = rng.random(len(fidx)), rng.random(len(fidx))
    s = np.sqrt(r1)
    tri = mesh.triangles
    S = (1 - s)[:, None] * tri[fidx, 0] + (s * (1 - r2))[:, None] * tri[fidx, 1] + (s * r2)[:, None] * tri[fidx, 2]
    S = np.concatenate([mesh.triangles_center, mesh.vertices, S])
    vf = np.zeros(len(mesh.vertices), dtype=np.int64)  # one face per vertex
    vf[mesh.faces.ravel()] = np.repeat(np.arange(len(mesh.faces)), 3)
    fidx = np.concatenate([np.arange(len(mesh.faces)), vf, fidx]).astype(np.int64)
    tree = cKDTree(S)
    A, B, C = (np.ascontiguousarray(tri[:, i]) for i in range(3))
    d = np.empty(len(G))
    cp = np.empty_like(G)
    f = np.empty(len(G), dtype=np.int64)
    # Candidate faces: those of the nearest samples plus their edge neighbours (long sliver faces)
    adj = np.full((len(mesh.faces), 3), -1, dtype=np.int64)
    fa = mesh.face_adjacency
    for a, b in ((0, 1), (1, 0)):
        order = np.argsort(fa[:, a], kind="stable")
        src, dst = fa[order, a], fa[order, b]
        first = np.searchsorted(src, src)
        slot = np.arange(len(src)) - first
        ok = slot < 3
        adj[src[ok], slot[ok]] = dst[ok]

    def with_neighbours(faces: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.concatenate([faces, adj[faces[:, 0]]], axis=1)

    # near the surface: exact distance to the faces of the k nearest fine samples
    d1, _ = tree.query(G, k=1, distance_upper_bound=band, workers=1)
    near = np.flatnonzero(np.isfinite(d1))
    far = np.flatnonzero(~np.isfinite(d1))
    if len(near):
        _, nnk = tree.query(G[near], k=k, workers=1)
        dn, cpn, fn = np.empty(len(near)), np.empty((len(near), 3)), np.empty(len(near), dtype=np.int64)
        _point_triangle_distance(np.ascontiguousarray(G[near]), A, B, C, with_neighbours(fidx[nnk]), dn, cpn, fn)
        d[near], cp[near], f[near] = dn, cpn, fn
    # far from it: the faces of the k nearest samples of a coarse (~4 band/12 spaced) subset
    if len(far):
        # a large object's subset is capped (deep nodes of a big grid make the k-NN query slow): unchanged up to
        # FAR_SAMPLES * (band / 3)^2 of surface (0.32 m^2; every shipped object is below 0.12 m^2)
        coarse_step = max(band / 3.0, math.sqrt(float(mesh.area) / FAR_SAMPLES))
        pick = np.unique(np.floor(S / coarse_step).astype(np.int64), axis=0, return_index=True)[1]
        ctree = cKDTree(S[pick])
        _, nnc = ctree.query(G[far], k=min(k, len(pick)), workers=1)
        nnc = nnc.reshape(len(far), -1)
        df, cpf, ff = np.empty(len(far)), np.empty((len(far), 3)), np.empty(len(far), dtype=np.int64)
        _point_triangle_distance(np.ascontiguousarray(G[far]), A, B, C, with_neighbours(fidx[pick][nnc]), df, cpf, ff)
        d[far], cp[far], f[far] = df, cpf, ff
    sign = _sign(mesh, G, cp, f, d)
    # Watertight meshes: away from the surface the sign is topological: nodes connected to the grid boundary
    # without passing within 0.75 cell of the surface are outside, the others inside (fixes pseudo-normal
    # slips at sharp edges). Open scans keep the local sign (a flood fill would leak through their holes).
    from scipy import ndimage

    free = (d > 0.75 * spacing).reshape(n) & bool(mesh.is_watertight)
    lab, _ = ndimage.label(free)
    border = np.unique(np.concatenate([lab[[0, -1]].ravel(), lab[:, [0, -1]].ravel(), lab[:, :, [0, -1]].ravel()]))
    outside = np.isin(lab, border[border > 0]).ravel()
    far = free.ravel()
    sign = np.where(far, np.where(outside, 1.0, -1.0), sign) if mesh.is_watertight else sign
    v = G - cp
    with np.errstate(invalid="ignore", divide="ignore"):
        dirn = np.where(d[:, None] > 1e-7, v / d[:, None] * sign[:, None], mesh.face_normals[f])
    return DistanceField(origin=lo, spacing=float(spacing), values=(sign * d).reshape(n),
                         normals=dirn.reshape(tuple(n) + (3,)).astype(np.float32),
                         offsets=v.reshape(tuple(n) + (3,)).astype(np.float32))


_SDF_VERSION = "6"  # 6: far nodes of a large object look among at most FAR_SAMPLES samples


def _mesh_cache_file(root: Any, sub: str, mesh: Any, params: str) -> Path:
    """``<root>/<sub>/<key>.npz``, the key a sha256 of the mesh's vertices and faces and ``params``."""
    import hashlib

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(params.encode())
    return Path(root) / sub / f"{h.hexdigest()[:24]}.npz"


def cached_distance_field(mesh: Any, spacing: float, margin: float) -> DistanceField:
    """:func:`build_distance_field` with an on-disk cache (float32 npz) under :func:`reachgrasp.data.cache_dir`
    ``/sdf``; set REACHGRASP_CACHE="" to disable."""
    import os

    from reachgrasp.data import cache_dir

    root = cache_dir()
    if root is None:
        return build_distance_field(mesh, spacing, margin)
    path = _mesh_cache_file(root, "sdf", mesh, f"{spacing:.9g}/{margin:.9g}/{_SDF_VERSION}")
    if path.is_file():
        try:
            z = np.load(path)
            return DistanceField(z["origin"], float(z["spacing"]), z["values"].astype(np.float64),
                                 z["normals"], z["offsets"])
        except (OSError, KeyError, ValueError):
            pass  # corrupt cache entry: rebuild
    f = build_distance_field(mesh, spacing, margin)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, origin=f.origin, spacing=f.spacing, values=f.values.astype(np.float32),
                 normals=f.normals, offsets=f.offsets)
        os.replace(tmp, path)
    except OSError:
        pass  # read-only home: no cache
    return f


_DF_MAGIC = b"RGDF"
DF_FORMAT_VERSION = 1
_DF_ARRAYS = ("values", "normals", "offsets")
_DF_MAX_HEADER = 65536  # bytes


def field_spacing(mesh: Any, spacing: float, margin: float, max_nodes: int | None = None) -> float:
    """The grid spacing (m) :func:`build_distance_field` gets for ``mesh``: ``spacing``, or the smallest larger one
    (to 1 %) whose grid over the mesh's bounds plus ``margin`` has at most ``max_nodes`` (default
    :data:`MAX_FIELD_NODES`) nodes."""
    max_nodes = MAX_FIELD_NODES if max_nodes is None else int(max_nodes)
    ext = np.asarray(mesh.bounds[1] - mesh.bounds[0], dtype=np.float64) + 2.0 * margin

    def nodes(h: float) -> float:
        return float(np.prod(np.ceil(ext / h) + 1))

    h = float(spacing)
    if nodes(h) > max_nodes:
        h = max(h, float(np.cbrt(np.prod(ext) / max_nodes)))
        while nodes(h) > max_nodes:
            h *= 1.01
    return h


def _grid_layout(mesh: Any, spacing: float, margin: float) -> tuple[F64, tuple[int, int, int]]:
    """Origin (3,) and shape of :func:`build_distance_field`'s grid for these parameters."""
    lo = mesh.bounds[0] - margin
    n = np.ceil((mesh.bounds[1] + margin - lo) / spacing).astype(int) + 1
    return np.asarray(lo, dtype=np.float64), (int(n[0]), int(n[1]), int(n[2]))


def encode_distance_field(f: DistanceField, digest: str, margin: float) -> bytes:
    """``b"RGDF"``, header length (uint32 LE), JSON header, zstd frame of the float32 arrays (C order, LE)."""
    import json

    import zstandard

    header = {"format": "reachgrasp.distance_field", "version": DF_FORMAT_VERSION, "sdf_version": _SDF_VERSION,
              "mesh_digest": digest, "shape": list(f.shape), "origin": [float(v) for v in f.origin],
              "spacing": float(f.spacing), "margin": float(margin), "dtype": "<f4", "arrays": list(_DF_ARRAYS)}
    head = json.dumps(header, sort_keys=True).encode()
    body = b"".join(np.ascontiguousarray(getattr(f, a), dtype="<f4").tobytes() for a in _DF_ARRAYS)
    return _DF_MAGIC + len(head).to_bytes(4, "little") + head + zstandard.ZstdCompressor(level=3).compress(body)


def decode_distance_field(data: bytes, mesh: Any, spacing: float, margin: float) -> DistanceField:
    """Inverse of :func:`encode_distance_field`; refuses data that was not built for this mesh and grid.

    Raises :class:`ReachgraspError` (field ``distance_field``) for anything malformed or mismatched.
    """
    import io
    import json

    import zstandard

    def bad(reason: str) -> ReachgraspError:
        return ReachgraspError("distance_field", reason)

    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise bad(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if data[:4] != _DF_MAGIC:
        raise bad("not a reachgrasp distance field (bad magic)")
    if len(data) < 8:
        raise bad(f"truncated ({len(data)} bytes)")
    hl = int.from_bytes(data[4:8], "little")
    if hl > _DF_MAX_HEADER or 8 + hl > len(data):
        raise bad("truncated or oversized header")
    try:
        h = json.loads(data[8:8 + hl].decode())
    except (UnicodeDecodeError, ValueError):
        raise bad("header is not valid JSON") from None
    if not isinstance(h, dict) or h.get("format") != "reachgrasp.distance_field":
        raise bad("header is not a reachgrasp distance field header")
    if h.get("version") != DF_FORMAT_VERSION or h.get("sdf_version") != _SDF_VERSION:
        raise bad(f"format version {h.get('version')!r}/{h.get('sdf_version')!r} is not "
                  f"{DF_FORMAT_VERSION}/{_SDF_VERSION} (rebuild the field)")
    if h.get("mesh_digest") != mesh_digest(mesh):
        raise bad("was built for a different mesh (mesh digest does not match)")
    if h.get("dtype") != "<f4" or h.get("arrays") != list(_DF_ARRAYS):
        raise bad("unexpected array layout")
    origin, shape = _grid_layout(mesh, spacing, margin)
    try:
        same_grid = (h["shape"] == list(shape) and math.isclose(float(h["spacing"]), spacing, rel_tol=1e-12)
                     and math.isclose(float(h["margin"]), margin, rel_tol=1e-12)
                     and np.allclose(np.asarray(h["origin"], dtype=np.float64), origin, rtol=0.0, atol=1e-12))
    except (KeyError, TypeError, ValueError):
        same_grid = False
    if not same_grid:
        raise bad(f"grid (shape, origin, spacing, margin) does not match this object's (spacing {spacing:g} m, "
                  f"margin {margin:g} m)")
    n = shape[0] * shape[1] * shape[2]
    size = n * 7 * 4  # values + normals (3) + offsets (3), float32
    try:
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data[8 + hl:]), read_across_frames=True)
        body = reader.read(size + 1)  # bounded: a frame claiming more is refused, not inflated
    except zstandard.ZstdError as e:
        raise bad(f"corrupt array data ({e})") from None
    if len(body) != size:
        raise bad(f"corrupt array data (more than the grid's {size} bytes)" if len(body) > size
                  else f"truncated or corrupt array data ({len(body)} of {size} bytes)")
    a = np.frombuffer(body, dtype="<f4")
    values = a[:n].astype(np.float64).reshape(shape)
    normals = a[n:4 * n].reshape(shape + (3,)).astype(np.float32)
    offsets = a[4 * n:].reshape(shape + (3,)).astype(np.float32)
    if not (np.all(np.isfinite(values)) and np.all(np.isfinite(normals)) and np.all(np.isfinite(offsets))):
        raise bad("array data has non-finite values")
    return DistanceField(origin=origin, spacing=float(spacing), values=values, normals=normals, offsets=offsets)


def _sign(mesh: Any, P: F64, cp: F64, f: NDArray[np.int64], d: F64) -> F64:
    """+1 outside / -1 inside, from the angle-weighted vertex/edge/face pseudo-normal at the closest point."""
    v = P - cp
    fn = mesh.face_normals[f]
    s = np.sign(np.einsum("ij,ij->i", v, fn))
    # near edges/vertices the face normal is ambiguous: use the vertex normal of the nearest vertex instead
    tri = mesh.faces[f]
    V = mesh.vertices[tri]  # (N, 3, 3)
    dv = np.linalg.norm(V - cp[:, None, :], axis=2)
    j = np.argmin(dv, axis=1)
    at_vertex = dv[np.arange(len(P)), j] < 1e-9
    if np.any(at_vertex):
        vn = mesh.vertex_normals[tri[np.arange(len(P)), j]]
        s[at_vertex] = np.sign(np.einsum("ij,ij->i", v[at_vertex], vn[at_vertex]))
    s[s == 0] = 1.0
    return s


# ----------------------------------------------------------------------------------------------------------
# GraspObject
# ----------------------------------------------------------------------------------------------------------
class MeshError(ReachgraspError):
    """A mesh file or mesh is unreadable or not a graspable object; ``str(err)`` is the reason alone."""

    def __init__(self, reason: str, field: str = "mesh") -> None:
        super().__init__(field, reason, reason)


class MeshNotFoundError(MeshError, FileNotFoundError):
    """The mesh file does not exist (also a ``FileNotFoundError``)."""


def mesh_id(data: bytes) -> str:
    """sha256 (hex) of a mesh file's bytes: a key for caching what is derived from it (e.g. the distance field)."""
    import hashlib

    return hashlib.sha256(data).hexdigest()


def mesh_digest(mesh: Any) -> str:
    """sha256 (hex) of a loaded mesh's vertices (float64) and faces (int64): what a distance field depends on."""
    import hashlib

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def _check_mesh(mesh: Any, source: str, max_faces: int = MAX_FACES, field: str = "mesh") -> None:
    """Raise :class:`MeshError` unless ``mesh`` is a plausible graspable object in metres."""
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{source}: expected a triangle mesh, got {type(mesh).__name__}", field)
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise MeshError(f"{source}: empty mesh (no vertices or faces)", field)
    if len(mesh.faces) > max_faces:
        raise MeshError(f"{source}: mesh has {len(mesh.faces)} faces, more than the limit of {max_faces}", field)
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{source}: mesh has non-finite vertex coordinates", field)
    ext = np.asarray(mesh.extents, dtype=np.float64)
    if float(ext.max()) > MAX_EXTENT:
        raise MeshError(f"{source}: mesh extent {ext.max():.3g} m exceeds {MAX_EXTENT} m (wrong units, e.g. mm?)", field)
    if float(ext.min()) < MIN_EXTENT:
        raise MeshError(f"{source}: mesh is flat: smallest extent {ext.min():.3g} m is below {MIN_EXTENT} m", field)
    if not float(mesh.area) > 0:
        raise MeshError(f"{source}: mesh has zero surface area (degenerate faces)", field)
    if not _hull_volume(mesh.vertices) >= MIN_EXTENT**3:
        raise MeshError(f"{source}: mesh is flat: its convex hull is smaller than a {MIN_EXTENT * 1e3:.0f} mm cube",
                        field)


def _hull_volume(V: F64) -> float:
    """Volume (m^3) of the convex hull of the points, 0 when they are coplanar."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(np.unique(np.asarray(V, dtype=np.float64), axis=0)).volume)
    except (QhullError, ValueError):
        return 0.0


def load_mesh(source: str | Path | bytes, file_type: str | None = None, scale: float = 1.0,
              field: str = "mesh") -> Any:
    """Read a mesh file (a path, or a file's bytes with its ``file_type``) into a ``trimesh.Trimesh`` (metres after
    ``scale``); scenes are concatenated. Only reading is checked here; :class:`GraspObject` validates the shape.

    Args:
        source: path of an STL / OBJ / PLY / GLB file, or the contents of one.
        file_type: one of :data:`MESH_FORMATS`; default from the path's suffix (required for bytes).
        scale: multiplies the vertices (e.g. 0.001 for a mesh in mm), finite and > 0.
        field: the ``field`` of the raised errors.

    Raises:
        MeshNotFoundError: the path does not exist.
        MeshError: anything else ("cannot read mesh: ..."), one short line, no traceback.
    """
    import io

    if isinstance(source, (bytes, bytearray, memoryview)):
        if file_type is None:
            raise MeshError("cannot read mesh: file_type is required for mesh bytes", field)
        ft = str(file_type).lower().lstrip(".")
        return _load_mesh(io.BytesIO(bytes(source)), ft, f"<{ft} data>", scale, field)
    if not isinstance(source, (str, Path)):
        raise MeshError(f"cannot read mesh: expected a path or bytes, got {type(source).__name__}", field)
    p = Path(source)
    if not p.is_file():
        raise MeshNotFoundError(f"{'object' if field == 'mesh' else 'collision'} mesh not found: {p}", field)
    ft = p.suffix.lower().lstrip(".") if file_type is None else str(file_type).lower().lstrip(".")
    return _load_mesh(p, ft, p.name, scale, field)


def _load_mesh(source: Any, file_type: str, label: str, scale: float, field: str = "mesh") -> Any:
    """Read one mesh (a path or a file object) with trimesh; every failure is a short :class:`MeshError`."""
    import trimesh

    if file_type not in MESH_FORMATS:
        raise MeshError(f"cannot read mesh: {label}: unsupported format {file_type!r}; use one of {list(MESH_FORMATS)}",
                        field)
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise MeshError(f"scale must be a finite number > 0, got {scale!r}", field)
    try:
        # process=False first: trimesh's processing silently drops non-finite vertices, which must be refused
        m = trimesh.load(source, file_type=file_type, force="mesh", process=False)
    except (ImportError, UnicodeError):  # text loaders fall back to optional charset detection on binary junk
        raise MeshError(f"cannot read mesh: {label} is not a valid {file_type.upper()} file", field) from None
    except Exception as e:  # trimesh raises many types for bad files
        why = (str(e).strip().splitlines() or [type(e).__name__])[0][:120]
        raise MeshError(f"cannot read mesh: {label} is not a valid {file_type.upper()} file ({why})", field) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise MeshError(f"cannot read mesh: {label}: empty mesh (no triangles)", field)
    if not np.all(np.isfinite(np.asarray(m.vertices))):
        raise MeshError(f"cannot read mesh: {label}: non-finite vertex coordinates (NaN or inf)", field)
    m.process(validate=False)  # merge duplicate vertices, drop unreferenced ones (what process=True does)
    if scale != 1.0:
        m.apply_scale(scale)
    return m


@dataclass
class GraspObject:
    """A target object: ``mesh`` in the object frame (m), posed in the base frame by ``T_base_object``.

    ``collision_mesh`` (optional) is used for collision instead of ``mesh`` (e.g. a convex decomposition);
    it is split into connected pieces and each piece is a coal convex hull.
    """

    mesh: Any
    name: str = "object"
    T_base_object: F64 = field(default_factory=lambda: np.eye(4))
    collision_mesh: Any = None
    sdf_spacing: float = 0.0025  # m; coarsened where the grid would exceed MAX_FIELD_NODES (field_spacing)
    sdf_margin: float = 0.06
    max_faces: int = field(default=MAX_FACES, repr=False)
    """Meshes (target and collision) with more faces are refused."""

    def __post_init__(self) -> None:
        _check_mesh(self.mesh, self.name, self.max_faces)
        if self.collision_mesh is not None:
            _check_mesh(self.collision_mesh, f"{self.name} (collision)", self.max_faces, "collision_mesh")
        self.sdf_spacing = field_spacing(self.mesh, self.sdf_spacing, self.sdf_margin)  # a big object: coarser
        T = np.asarray(self.T_base_object, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ReachgraspError("pose", f"{self.name}: T_base_object must be a finite 4x4 transform")
        self.T_base_object = T

    @classmethod
    def from_file(cls, path: str | Path, T_base_object: ArrayLike | None = None, scale: float = 1.0,
                  collision_path: str | Path | None = None, name: str | None = None, **kw: Any) -> "GraspObject":
        """Load STL / OBJ / PLY / GLB (scenes are concatenated). ``scale`` multiplies the vertices (e.g. 0.001).

        Raises :class:`MeshNotFoundError` for a missing file, :class:`MeshError` for an unreadable or degenerate one.
        """
        path = Path(path)
        mesh = load_mesh(path, scale=scale)
        coll = load_mesh(Path(collision_path), scale=scale, field="collision_mesh") if collision_path is not None else None
        return cls(mesh=mesh, name=name or path.parent.name if path.stem in ("mesh", "textured") else (name or path.stem),
                   T_base_object=np.eye(4) if T_base_object is None else np.asarray(T_base_object, float),
                   collision_mesh=coll, **kw)

    @classmethod
    def from_bytes(cls, data: bytes, file_type: str, scale: float = 1.0, name: str = "object",
                   T_base_object: ArrayLike | None = None, **kw: Any) -> "GraspObject":
        """Load a mesh file's contents (``file_type`` one of stl, obj, ply, glb), validated as :meth:`from_file`.

        OBJ material and texture references are ignored (there is no directory to resolve them in).
        """
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise MeshError(f"cannot read mesh: expected bytes, got {type(data).__name__}")
        mesh = load_mesh(data, file_type, scale)
        T = np.eye(4) if T_base_object is None else np.asarray(T_base_object, float)
        return cls(mesh=mesh, name=name, T_base_object=T, **kw)

    @classmethod
    def from_trimesh(cls, mesh: Any, name: str = "object", T_base_object: ArrayLike | None = None,
                     **kw: Any) -> "GraspObject":
        """Wrap a ``trimesh.Trimesh`` (or a ``trimesh.Scene``, concatenated) in metres, validated as :meth:`from_file`."""
        import trimesh

        if isinstance(mesh, trimesh.Scene):
            mesh = mesh.to_geometry() if len(mesh.geometry) else trimesh.Trimesh()
        T = np.eye(4) if T_base_object is None else np.asarray(T_base_object, float)
        return cls(mesh=mesh, name=name, T_base_object=T, **kw)

    # -- aliases ---------------------------------------------------------------------------------------
    @property
    def T_world_object(self) -> F64:
        """The planner's world frame is the robot base frame."""
        return self.T_base_object

    # -- mass properties -------------------------------------------------------------------------------
    @cached_property
    def center_of_mass(self) -> F64:
        """CoG (m, object frame): volume centroid if watertight, else the area-weighted surface centroid."""
        m = self.mesh
        if m.is_watertight and m.volume > 0:
            return np.asarray(m.center_mass, dtype=np.float64)
        w = m.area_faces
        return (m.triangles_center * w[:, None]).sum(0) / w.sum()

    @property
    def cog(self) -> F64:
        return self.center_of_mass

    @cached_property
    def max_radius(self) -> float:
        """Largest CoG-to-vertex distance (m), GraspIt's ``maxRadius`` (torque scale of the GWS)."""
        return float(np.max(np.linalg.norm(self.mesh.vertices - self.center_of_mass, axis=1)))

    # -- collision -------------------------------------------------------------------------------------
    @cached_property
    def coal_bvh(self) -> Any:
        """coal BVH (OBBRSS) of ``mesh`` in the object frame (exact, concave)."""
        return _coal_bvh(self.mesh)

    @cached_property
    def collision_geometries(self) -> tuple[Any, ...]:
        """Geometries for collision checks: convex hulls of the pieces of ``collision_mesh``; else the mesh's hull
        if it is convex; else the mesh BVH (a surface: a body entirely inside a concave mesh is not a hit)."""
        import coal

        if self.collision_mesh is None:
            m = self.mesh
            if m.is_watertight and m.volume > 0 and m.convex_hull.volume <= 1.001 * m.volume:
                b = _coal_bvh(m.convex_hull)  # convex: a solid (a BVH is only a surface: no hit deep inside)
                b.buildConvexHull(True, "Qt")
                return (b.convex,)
            if len(m.faces) > AUTO_DECOMPOSE_FACES:
                hulls = _decomposition_hulls(m)
                if hulls:
                    return hulls
            return (self.coal_bvh,)
        out = []
        for piece in _split_components(self.collision_mesh):
            if len(piece.faces) < 4:
                continue
            b = _coal_bvh(piece)
            b.buildConvexHull(True, "Qt")
            out.append(b.convex)
        return tuple(out) if out else (self.coal_bvh,)

    # -- distances -------------------------------------------------------------------------------------
    @cached_property
    def distance_field(self) -> DistanceField:
        """Signed distance grid: built on first use (~5-10 s for a 16k-face scan on one core), then cached on
        disk under :func:`reachgrasp.data.cache_dir` keyed by mesh and grid parameters."""
        return cached_distance_field(self.mesh, self.sdf_spacing, self.sdf_margin)

    def distance_field_bytes(self) -> bytes:
        """The distance field (built if needed) as bytes for :meth:`with_distance_field_bytes` (no pickle).

        Layout: ``b"RGDF"``, a uint32 LE header length, a JSON header (format version, shape, origin, spacing,
        margin, mesh digest) and one zstd frame of the float32 values, normals and offsets.
        """
        return encode_distance_field(self.distance_field, mesh_digest(self.mesh), self.sdf_margin)

    def with_distance_field_bytes(self, data: bytes) -> "GraspObject":
        """A copy of this object whose distance field is ``data`` (from :meth:`distance_field_bytes`), not rebuilt.

        Raises :class:`ReachgraspError` (field ``distance_field``) when ``data`` is malformed or was built for
        another mesh or grid (spacing, margin).
        """
        f = decode_distance_field(data, self.mesh, self.sdf_spacing, self.sdf_margin)
        obj = dataclasses.replace(self)
        obj.__dict__["distance_field"] = f  # fills the cached_property
        return obj

    def closest_points(self, points_object: ArrayLike) -> tuple[F64, F64, F64]:
        """(N, 3) object-frame points -> closest surface points (N, 3), signed distance (N,), outward normal (N, 3).

        From the distance grid; points beyond its margin use :meth:`closest_points_exact`, except points more
        than :data:`EXACT_FALLBACK_LIMIT` from the object frame's origin (there the exact query loses all precision;
        the grid answer, nearest grid point plus the distance to it, is accurate). A point with a non-finite
        coordinate gets distance +inf and NaN closest point and normal.
        """
        P = np.asarray(points_object, dtype=np.float64).reshape(-1, 3)
        C, D, Nn, ok = self.distance_field.query(P)
        if not np.all(ok):
            bad = ~ok & np.all(np.abs(P) <= EXACT_FALLBACK_LIMIT, axis=1)  # False for NaN
            if np.any(bad):
                C[bad], D[bad], Nn[bad] = self.closest_points_exact(P[bad])
        return C, D, Nn

    @cached_property
    def triangle_grid(self) -> TriangleGrid:
        """The mesh's triangles binned for exact closest-point queries (object frame)."""
        m = self.mesh
        return build_triangle_grid(m.vertices, m.faces, m.face_normals)

    def closest_points_exact(self, points_object: ArrayLike) -> tuple[F64, F64, F64]:
        """Exact closest points (N, 3), distance (N,) signed by the closest face's normal, that face normal (N, 3).

        ``points_object`` (N, 3) finite points in the object frame (m). Where the closest point lies on an edge or a
        vertex, the face whose normal points most toward the query point is taken.
        """
        P = np.asarray(points_object, dtype=np.float64).reshape(-1, 3)
        C, d, f = closest_points_on_mesh(self.triangle_grid, P)
        n = self.mesh.face_normals[f]
        s = np.sign(np.einsum("ij,ij->i", P - C, n))
        s[s == 0] = 1.0
        return C, s * d, n

    @property
    def kernel_args(self) -> tuple[Any, ...]:
        """(values, normals, offsets, origin, spacing) for :func:`closest_points_kernel` in other numba code."""
        f = self.distance_field
        return f.values, f.normals, f.offsets, f.origin, f.spacing

    def to_world(self, points_object: ArrayLike) -> F64:
        P = np.asarray(points_object, dtype=np.float64)
        return P @ self.T_base_object[:3, :3].T + self.T_base_object[:3, 3]


def _split_components(mesh: Any) -> list[Any]:
    """Connected pieces of a mesh (faces joined by shared edges; scipy, no networkx)."""
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    F = mesh.faces
    adj = mesh.face_adjacency  # faces sharing an edge
    nf = len(F)
    ncomp, flab = connected_components(coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])), shape=(nf, nf)),
                                       directed=False)
    out = []
    for c in range(ncomp):
        sel = np.flatnonzero(flab == c)
        if len(sel):
            out.append(trimesh.Trimesh(mesh.vertices, F[sel], process=False).copy())
    for m in out:
        m.remove_unreferenced_vertices()
    return out


_VHACD_VERSION = "1"


VHACD_TIMEOUT_S = 600.0
"""Longest a convex decomposition may run (its child process is then killed and the exact BVH is used)."""

_VHACD_CHILD = """
import sys
import numpy as np
import trimesh
d = sys.argv[1]
z = np.load(d + "/mesh.npz")
mesh = trimesh.Trimesh(z["v"], z["f"], process=False)
parts = trimesh.decomposition.convex_decomposition(mesh, maxConvexHulls=int(z["n"]))
out = {}
for i, part in enumerate(parts if isinstance(parts, list) else [parts]):
    piece = trimesh.Trimesh(part["vertices"], part["faces"]) if isinstance(part, dict) else part
    out[f"v{i}"] = np.asarray(piece.vertices, dtype=np.float64)
    out[f"f{i}"] = np.asarray(piece.faces, dtype=np.int64)
np.savez(d + "/pieces.npz", n=len(out) // 2, **out)
"""


def _load_pieces(path: Path) -> list[tuple[F64, Any]]:
    """Pieces from an npz of ``n`` and ``v<i>`` / ``f<i>`` arrays (the child's output and the cache's format)."""
    with np.load(path) as z:
        return [(z[f"v{i}"].astype(np.float64), z[f"f{i}"].astype(np.int64)) for i in range(int(z["n"]))]


def _decomposition_pieces(mesh: Any) -> list[tuple[F64, Any]]:
    """V-HACD (``vhacdx``) pieces of a mesh as [(vertices (n, 3) float, faces (m, 3) int)]; [] when vhacdx is
    missing, fails or times out.

    Runs in a child interpreter: V-HACD holds the GIL for seconds (a worker's heartbeat thread would stall and its
    job be given away as dead), and a hostile mesh that crashes it then costs that child, not the process."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="reachgrasp-vhacd-") as d:
        np.savez(Path(d) / "mesh.npz", v=np.asarray(mesh.vertices, dtype=np.float64),
                 f=np.asarray(mesh.faces, dtype=np.int64), n=AUTO_DECOMPOSE_HULLS)  # fmt: skip
        try:
            r = subprocess.run([sys.executable, "-c", _VHACD_CHILD, d], capture_output=True, timeout=VHACD_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            return []
        if r.returncode != 0:
            return []  # the exact BVH stays the (slower) fallback
        try:
            return _load_pieces(Path(d) / "pieces.npz")
        except (OSError, KeyError, ValueError):
            return []


def cached_decomposition_pieces(mesh: Any) -> list[tuple[F64, Any]]:
    """:func:`_decomposition_pieces` with an on-disk cache (npz) under :func:`reachgrasp.data.cache_dir`
    ``/vhacd``, keyed by the mesh and the decomposition's parameters: V-HACD takes seconds for a scan, and every
    process (every worker of a service) then uses the same pieces. Set REACHGRASP_CACHE="" to disable."""
    import os

    from reachgrasp.data import cache_dir

    root = cache_dir()
    if root is None:
        return _decomposition_pieces(mesh)
    path = _mesh_cache_file(root, "vhacd", mesh, f"{AUTO_DECOMPOSE_HULLS}/{_VHACD_VERSION}")
    if path.is_file():
        try:
            return _load_pieces(path)
        except (OSError, KeyError, ValueError):
            pass  # corrupt cache entry: recompute
    pieces = _decomposition_pieces(mesh)
    if not pieces:
        return pieces  # a failure is not cached (vhacdx may be installed later)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        arrays = {f"v{i}": v for i, (v, _) in enumerate(pieces)} | {f"f{i}": f for i, (_, f) in enumerate(pieces)}
        np.savez(tmp, n=len(pieces), **arrays)
        os.replace(tmp, path)
    except OSError:
        pass  # read-only cache: recomputed next time
    return pieces


def _decomposition_hulls(mesh: Any) -> tuple[Any, ...]:
    """Convex pieces of a mesh by V-HACD (:func:`cached_decomposition_pieces`) as coal convex hulls; () when
    vhacdx is missing or fails."""
    import trimesh

    out = []
    for v, f in cached_decomposition_pieces(mesh):
        if len(v) < 4 or np.linalg.matrix_rank(v - v.mean(0), tol=1e-9) < 3:
            continue
        b = _coal_bvh(trimesh.Trimesh(v, f, process=False))
        b.buildConvexHull(True, "Qt")
        out.append(b.convex)
    return tuple(out)


def _coal_bvh(mesh: Any) -> Any:
    import coal

    b = coal.BVHModelOBBRSS()
    b.beginModel(len(mesh.faces), len(mesh.vertices))
    b.addVertices(np.asarray(mesh.vertices, dtype=np.float64))
    b.addTriangles(np.asarray(mesh.faces, dtype=np.int64))
    b.endModel()
    return b
