"""Exact closest points on a triangle mesh through a uniform grid of its triangles (numba).

:func:`build_triangle_grid` bins every triangle into the cells its bounding box touches; :func:`closest_points_on_mesh`
searches the cells around each query point ring by ring and stops once no unvisited triangle can be closer. The
answer is the global nearest triangle, the one ``trimesh.proximity.closest_point`` finds, without its per-call
KD-tree, R-tree and numpy passes. Where two faces give the same closest point (an edge or a vertex), the face whose
normal points most toward the query point is taken (as trimesh does for the two nearest faces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["TriangleGrid", "build_triangle_grid", "closest_points_on_mesh"]

F64 = NDArray[np.float64]

MAX_CELLS = 1 << 21
"""Most cells a grid may have (the cell grows until the grid fits)."""

TIE_TOL = 1e-9
"""Distances (m) closer than this count as the same closest point (then the face normal decides)."""


@dataclass(frozen=True)
class TriangleGrid:
    """Triangles binned in a uniform grid (mesh frame, metres).

    ``A``, ``B``, ``C`` (F, 3) are the corners, ``normals`` (F, 3) the unit face normals; cell ``(i, j, k)`` holds
    the triangles ``tris[start[c]:start[c + 1]]`` with ``c = (i * ny + j) * nz + k``.
    """

    origin: F64  # (3,) lower corner of cell (0, 0, 0)
    cell: float  # edge length of a cell, m
    dims: NDArray[np.int64]  # (3,) cells per axis
    start: NDArray[np.int64]  # (nx * ny * nz + 1,)
    tris: NDArray[np.int64]  # (sum of cells per triangle,)
    A: F64
    B: F64
    C: F64
    normals: F64


def build_triangle_grid(vertices: ArrayLike, faces: ArrayLike, face_normals: ArrayLike,
                        cell: float | None = None) -> TriangleGrid:
    """Bin the triangles of a mesh.

    Args:
        vertices: (V, 3) float, m.
        faces: (F, 3) int, vertex indices.
        face_normals: (F, 3) float, unit normals.
        cell: cell edge (m); default twice the mean edge length, grown until the grid has at most
            :data:`MAX_CELLS` cells.
    """
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    Fc = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(Fc) == 0:
        raise ValueError("faces: the mesh has no triangles")
    T = V[Fc]  # (F, 3, 3)
    lo, hi = T.min(axis=(0, 1)), T.max(axis=(0, 1))
    ext = np.maximum(hi - lo, 1e-9)
    if cell is None:
        edges = np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2)
        cell = 2.0 * float(np.mean(edges))
    cell = max(float(cell), float(ext.max()) / 512.0, 1e-6)
    while np.prod(np.floor(ext / cell) + 1) > MAX_CELLS:
        cell *= 1.25
    dims = (np.floor(ext / cell).astype(np.int64) + 1)
    tlo = np.clip(np.floor((T.min(axis=1) - lo) / cell).astype(np.int64), 0, dims - 1)
    thi = np.clip(np.floor((T.max(axis=1) - lo) / cell).astype(np.int64), 0, dims - 1)
    counts = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
    tris = np.empty(0, dtype=np.int64)
    _bin_cells(tlo, thi, dims, counts, tris, False)
    start = np.concatenate([[0], np.cumsum(counts[:-1])]).astype(np.int64)
    tris = np.empty(int(start[-1]), dtype=np.int64)
    _bin_cells(tlo, thi, dims, start.copy(), tris, True)
    N = np.asarray(face_normals, dtype=np.float64).reshape(-1, 3)
    return TriangleGrid(origin=lo, cell=cell, dims=dims, start=start, tris=tris, A=np.ascontiguousarray(T[:, 0]),
                        B=np.ascontiguousarray(T[:, 1]), C=np.ascontiguousarray(T[:, 2]), normals=np.ascontiguousarray(N))


@nb.njit(cache=True)
def _bin_cells(tlo, thi, dims, cursor, tris, fill):
    """Each triangle into the cells of its box: counts per cell into ``cursor`` (``fill`` False), or the triangle
    ids into ``tris`` at ``cursor`` (the cells' starts, advanced as they fill)."""
    ny, nz = dims[1], dims[2]
    for f in range(tlo.shape[0]):
        for i in range(tlo[f, 0], thi[f, 0] + 1):
            for j in range(tlo[f, 1], thi[f, 1] + 1):
                for k in range(tlo[f, 2], thi[f, 2] + 1):
                    c = (i * ny + j) * nz + k
                    if fill:
                        tris[cursor[c]] = f
                    cursor[c] += 1


@nb.njit(cache=True, inline="always")
def closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point to p on triangle abc (Ericson, Real-Time Collision Detection 5.1.5), scalars only."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3) if d1 != d3 else 0.0
        return ax + t * abx, ay + t * aby, az + t * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6) if d2 != d6 else 0.0
        return ax + t * acx, ay + t * acy, az + t * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        den = (d4 - d3) + (d5 - d6)
        t = (d4 - d3) / den if den > 0.0 else 0.0
        return bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
    tot = va + vb + vc
    if tot == 0.0:  # degenerate triangle
        return ax, ay, az
    v, w = vb / tot, vc / tot
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@nb.njit(cache=True)
def _query(origin, h, dims, start, tris, A, B, C, N, P, out_c, out_d, out_f, seen):
    nx, ny, nz = dims[0], dims[1], dims[2]
    for m in range(P.shape[0]):
        px, py, pz = P[m, 0], P[m, 1], P[m, 2]
        ci = min(max(int(math.floor((px - origin[0]) / h)), 0), nx - 1)
        cj = min(max(int(math.floor((py - origin[1]) / h)), 0), ny - 1)
        ck = min(max(int(math.floor((pz - origin[2]) / h)), 0), nz - 1)
        stamp = m + 1
        d1 = math.inf  # the closest distance so far, its face, point and the face normal's alignment
        f1 = -1
        a1 = -math.inf
        q1x = q1y = q1z = 0.0
        r = 0
        while True:
            i0, i1 = max(ci - r, 0), min(ci + r, nx - 1)
            j0, j1 = max(cj - r, 0), min(cj + r, ny - 1)
            k0, k1 = max(ck - r, 0), min(ck + r, nz - 1)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    side = abs(i - ci) == r or abs(j - cj) == r
                    kstep = 1 if side or r == 0 else 2 * r  # inside the ring's i-j square only its two k faces
                    for k in range(ck - r if not side else k0, k1 + 1, kstep):
                        if k < k0:
                            continue
                        c = (i * ny + j) * nz + k
                        for t in range(start[c], start[c + 1]):
                            f = tris[t]
                            if seen[f] == stamp:
                                continue
                            seen[f] = stamp
                            qx, qy, qz = closest_on_triangle(px, py, pz, A[f, 0], A[f, 1], A[f, 2], B[f, 0], B[f, 1],
                                                             B[f, 2], C[f, 0], C[f, 1], C[f, 2])
                            vx, vy, vz = px - qx, py - qy, pz - qz
                            d = math.sqrt(vx * vx + vy * vy + vz * vz)
                            if d > d1 + TIE_TOL:
                                continue
                            al = (vx * N[f, 0] + vy * N[f, 1] + vz * N[f, 2]) / d if d > TIE_TOL else -math.inf
                            if d < d1 - TIE_TOL or al > a1 or (al == a1 and d < d1):
                                d1, f1, a1, q1x, q1y, q1z = d, f, al, qx, qy, qz
            # every unvisited triangle lies outside the searched block: bound its distance from below
            bound = math.inf
            if i0 > 0:
                bound = min(bound, px - (origin[0] + i0 * h))
            if i1 < nx - 1:
                bound = min(bound, origin[0] + (i1 + 1) * h - px)
            if j0 > 0:
                bound = min(bound, py - (origin[1] + j0 * h))
            if j1 < ny - 1:
                bound = min(bound, origin[1] + (j1 + 1) * h - py)
            if k0 > 0:
                bound = min(bound, pz - (origin[2] + k0 * h))
            if k1 < nz - 1:
                bound = min(bound, origin[2] + (k1 + 1) * h - pz)
            if bound > d1 + TIE_TOL:
                break
            r += 1
        out_c[m, 0], out_c[m, 1], out_c[m, 2] = q1x, q1y, q1z
        out_d[m] = d1
        out_f[m] = f1


def closest_points_on_mesh(grid: TriangleGrid, points: ArrayLike) -> tuple[F64, F64, NDArray[np.int64]]:
    """Exact closest points on the mesh.

    Args:
        grid: the mesh's :class:`TriangleGrid`.
        points: (N, 3) float, finite, in the mesh frame (m).

    Returns:
        closest (N, 3) points on the surface, unsigned distances (N,) (m) and the face of each (N,).
    """
    P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    if not np.all(np.isfinite(P)):
        raise ValueError("points: every coordinate must be finite")
    out_c = np.empty_like(P)
    out_d = np.empty(len(P))
    out_f = np.empty(len(P), dtype=np.int64)
    if len(P):
        seen = np.zeros(len(grid.A), dtype=np.int64)
        _query(grid.origin, grid.cell, grid.dims, grid.start, grid.tris, grid.A, grid.B, grid.C, grid.normals, P,
               out_c, out_d, out_f, seen)
    return out_c, out_d, out_f
