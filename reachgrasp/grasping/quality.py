"""Grasp quality: friction-cone wrenches, GraspIt!'s potential epsilon, Ferrari–Canny epsilon and GWS volume.

Conventions follow GraspIt! (``notes/graspit_spec.md`` §3.3, §6):

* A contact has a location ``r`` on the hand, a unit normal ``n`` pointing out of the hand (i.e. into the object:
  the direction of the force the hand applies), a friction coefficient ``mu`` and friction edges
  ``e = (e0, e1, 0, 0, 0, e5)``.
* Tangents: ``t_x = normalise(y_hat x n)`` (``x_hat`` if ``n`` is parallel to ``y_hat``), ``t_y = n x t_x``.
* Edge wrench: ``f = n + mu (e0 t_x + e1 t_y)``, ``tau = (r_rel x f + mu e5 n) / R_obj`` with ``r_rel = r - CoG``.
  Length units cancel in ``tau``; the frame is the caller's (the planner uses the object frame, so quality does not
  depend on where the object stands).
* L1 grasp wrench space (GWS) = convex hull of all edge wrenches; epsilon = radius of the largest origin-centred
  ball inside it, or -1 when the origin is not strictly inside (no force closure).

``potential_epsilon`` is the inner-loop quantity of the potential-quality energy: 3-D force space only, forces
scaled per contact by the distance/alignment factor ``sf``. It runs in a numba incremental convex hull (no scipy
call overhead) and agrees with ``scipy.spatial.ConvexHull`` to 1e-9 (tests). The 6-D Ferrari–Canny epsilon and
volume of a closed grasp use scipy/qhull: the volume needs the whole hull (~10-20 thousand facets for 16-24
contacts); the epsilon alone (:func:`gws_epsilon`) needs only the hull of a small subset of the wrenches whose
nearest facet is certified to be a facet of the whole hull.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FRICTION_EDGES_PCWF",
    "point_contact_edges",
    "contact_tangents",
    "edge_wrenches",
    "scale_factor",
    "ForceEdges",
    "force_edges",
    "potential_epsilon",
    "potential_epsilon_batch",
    "hull_epsilon_3d",
    "GWSQuality",
    "gws_quality",
    "origin_in_hull",
    "gws_prefilter",
    "gws_epsilon",
    "gws_quality_no_volume",
    "EPS_CERT_TOL",
    "grasp_wrenches",
    "grasp_quality",
    "SF_MAX_DISTANCE_MM",
    "SF_MIN_COS",
    "SF_CLOSE",
    "FC_TOL",
    "FC_TOL_6D",
]

SF_MAX_DISTANCE_MM = 50.0
"""Contacts farther than this (mm) from the object get scale factor 0 (GraspIt potentialQualityEnergy)."""
SF_MIN_COS = 0.7
"""Contacts whose normal makes cos < 0.7 with the direction to the object get scale factor 0."""
SF_CLOSE = 0.25
"""A contact with scale factor above this counts as close; potential epsilon needs >= 3 close contacts."""
FC_TOL = 1e-12
"""Relative tolerance: an epsilon below FC_TOL * (largest point norm) is reported as -1 (origin on the boundary).
GraspIt joggles the input (qhull QJ), which makes that case random; we call it "no force closure"."""
FC_TOL_6D = 1e-8
"""Same for the 6-D GWS, looser because qhull's joggle (QJ, ~1e-11 relative) inflates rank-deficient wrench sets
(e.g. two point contacts, which cannot resist torque about the line through them) to slivers with epsilon of
the joggle's size."""


def point_contact_edges(n_dirs: int = 8) -> NDArray[np.float64]:
    """(n_dirs, 6) friction edges of a point contact with friction (PCWF): unit circle, no torsion."""
    th = 2.0 * np.pi * np.arange(n_dirs) / n_dirs
    e = np.zeros((n_dirs, 6))
    e[:, 0] = np.cos(th)
    e[:, 1] = np.sin(th)
    return e


FRICTION_EDGES_PCWF = point_contact_edges(8)
"""GraspIt's real contacts: point contact with friction, 8 edges."""


def contact_tangents(normals: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(..., 3) unit normals -> (t_x, t_y), each (..., 3): ``t_x = normalise(y x n)``, ``t_y = n x t_x``.

    Guard: where ``n`` is (anti)parallel to y, ``x x n`` is used instead (any tangent works there).
    """
    n = np.asarray(normals, dtype=np.float64)
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), n.shape)
    tx = np.cross(y, n)
    norm = np.linalg.norm(tx, axis=-1, keepdims=True)
    bad = norm[..., 0] < 1e-9
    if np.any(bad):
        tx_alt = np.cross(np.broadcast_to(np.array([1.0, 0.0, 0.0]), n.shape), n)
        tx = np.where(bad[..., None], tx_alt, tx)
        norm = np.linalg.norm(tx, axis=-1, keepdims=True)
    tx = tx / norm
    ty = np.cross(n, tx)
    return tx, ty


def edge_wrenches(
    positions: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    edges: Sequence[ArrayLike] | ArrayLike,
    center: ArrayLike,
    radius: float,
) -> NDArray[np.float64]:
    """Friction-cone edge wrenches of K contacts -> (sum_k E_k, 6) rows ``(f, tau)``.

    ``positions`` (K, 3) contact locations and ``normals`` (K, 3) unit normals (out of the hand), ``mu`` (K,) or
    scalar, ``edges`` a list of K arrays (E_k, 6) or one (E, 6) array shared by all contacts, ``center`` (3,) the
    object's CoG and ``radius`` its max radius (same length unit as ``positions``).
    """
    p = np.atleast_2d(np.asarray(positions, dtype=np.float64))
    n = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    K = len(p)
    mu = np.broadcast_to(np.asarray(mu, dtype=np.float64), (K,))
    if isinstance(edges, np.ndarray) and edges.ndim == 2 and K and radius > 0 and n.shape == p.shape:
        # one edge set for all contacts: the loop below, batched (the same operations, element by element)
        tx, ty = contact_tangents(n)
        r = p - np.asarray(center, dtype=np.float64)
        e = np.asarray(edges, dtype=np.float64)[None]
        m = mu[:, None, None]
        f = n[:, None, :] + m * (e[:, :, 0:1] * tx[:, None, :] + e[:, :, 1:2] * ty[:, None, :])
        tau = (np.cross(r[:, None, :], f) + m * e[:, :, 5:6] * n[:, None, :]) / radius
        return np.concatenate([f, tau], axis=2).reshape(-1, 6)
    if isinstance(edges, np.ndarray) and edges.ndim == 2:
        edges = [edges] * K
    if len(edges) != K:
        raise ValueError(f"edges: expected {K} arrays (one per contact), got {len(edges)}")
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    tx, ty = contact_tangents(n)
    r = p - np.asarray(center, dtype=np.float64)
    out = []
    for k in range(K):
        e = np.asarray(edges[k], dtype=np.float64)
        f = n[k] + mu[k] * (e[:, 0:1] * tx[k] + e[:, 1:2] * ty[k])
        tau = (np.cross(r[k], f) + mu[k] * e[:, 5:6] * n[k]) / radius
        out.append(np.concatenate([f, tau], axis=1))
    return np.concatenate(out, axis=0) if out else np.zeros((0, 6))


@nb.njit(cache=True, fastmath=False)
def _scale_factor(d_mm: float, cos_t: float) -> float:
    if not (cos_t >= SF_MIN_COS and d_mm <= SF_MAX_DISTANCE_MM):  # written so that NaN gives no force
        return 0.0
    return np.cos(3.14 * d_mm / SF_MAX_DISTANCE_MM) + 1.0  # GraspIt uses 3.14, not pi


def scale_factor(distance_mm: ArrayLike, cos_theta: ArrayLike) -> NDArray[np.float64]:
    """GraspIt's virtual-contact scale factor: ``cos(3.14 d / 50) + 1`` if ``cos >= 0.7`` and ``d <= 50 mm``, else 0."""
    d = np.asarray(distance_mm, dtype=np.float64)
    c = np.asarray(cos_theta, dtype=np.float64)
    sf = np.cos(3.14 * d / SF_MAX_DISTANCE_MM) + 1.0
    return np.where((c >= SF_MIN_COS) & (d <= SF_MAX_DISTANCE_MM), sf, 0.0)  # NaN: 0, as the kernel


# -- precomputed per-hand force edges --------------------------------------------------------------------------------
@dataclass(frozen=True)
class ForceEdges:
    """Per-contact tangential edge coefficients that matter in 3-D force space, padded to a rectangle.

    All forces of one contact lie in the plane ``n . f = sf`` and are affine in ``(e0, e1)``, so only the vertices
    of the 2-D hull of its ``(e0, e1)`` set can be vertices of the force-space hull; interior edges are dropped
    once here. ``coef`` (K, E, 2) holds ``mu * (e0, e1)``, ``count`` (K,) how many rows of each are valid.
    """

    coef: NDArray[np.float64]
    count: NDArray[np.int64]

    @property
    def n_contacts(self) -> int:
        return int(self.coef.shape[0])


def _hull2d_indices(xy: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices of the 2-D convex hull vertices (all points if degenerate)."""
    if len(xy) < 3:
        return np.arange(len(xy))
    try:
        from scipy.spatial import ConvexHull, QhullError

        return np.asarray(ConvexHull(xy).vertices, dtype=np.int64)
    except (QhullError, ValueError):
        # Collinear or coincident: keep the extreme points along the principal direction.
        c = xy - xy.mean(0)
        if np.allclose(c, 0):
            return np.array([0], dtype=np.int64)
        d = np.linalg.svd(c, full_matrices=False)[2][0]
        s = c @ d
        return np.unique(np.array([np.argmin(s), np.argmax(s)], dtype=np.int64))


def force_edges(mu: ArrayLike, edges: Sequence[ArrayLike]) -> ForceEdges:
    """Precompute :class:`ForceEdges` from a hand's ``contact_mu`` (K,) and ``contact_edges`` (list of (E_k, 6))."""
    mu = np.asarray(mu, dtype=np.float64)
    K = len(edges)
    if mu.shape not in ((K,), ()):
        raise ValueError(f"mu: expected shape ({K},), got {mu.shape}")
    mu = np.broadcast_to(mu, (K,))
    keep = []
    for k in range(K):
        e = np.asarray(edges[k], dtype=np.float64).reshape(-1, 6)
        xy = e[:, :2]
        idx = _hull2d_indices(xy)
        keep.append(mu[k] * xy[idx])
    E = max((len(a) for a in keep), default=1)
    coef = np.zeros((K, max(E, 1), 2))
    count = np.zeros(K, dtype=np.int64)
    for k, a in enumerate(keep):
        coef[k, : len(a)] = a
        count[k] = len(a)
    return ForceEdges(coef=coef, count=count)


# -- numba 3-D convex hull -------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def _face(P, a, b, c, fa, fn, fo, alive, nf):
    fa[nf, 0] = a
    fa[nf, 1] = b
    fa[nf, 2] = c
    ux = P[b, 0] - P[a, 0]
    uy = P[b, 1] - P[a, 1]
    uz = P[b, 2] - P[a, 2]
    vx = P[c, 0] - P[a, 0]
    vy = P[c, 1] - P[a, 1]
    vz = P[c, 2] - P[a, 2]
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    L = np.sqrt(nx * nx + ny * ny + nz * nz)
    if L < 1e-300:
        L = 1e-300
    nx /= L
    ny /= L
    nz /= L
    fn[nf, 0] = nx
    fn[nf, 1] = ny
    fn[nf, 2] = nz
    fo[nf] = -(nx * P[a, 0] + ny * P[a, 1] + nz * P[a, 2])
    alive[nf] = True


@nb.njit(cache=True)
def hull_epsilon_3d(P: NDArray[np.float64], n: int) -> float:
    """L1 epsilon of the convex hull of the first ``n`` rows of ``P`` (3-D): ``min_f (-offset_f)``, or -1.

    -1 when the origin is not strictly inside the hull (with relative tolerance :data:`FC_TOL`), the points
    do not span 3-D or one is not finite. Incremental hull, O(n * faces); meant for n of a few hundred.
    """
    if n < 4:
        return -1.0
    scale = 0.0
    for i in range(n):
        s = P[i, 0] ** 2 + P[i, 1] ** 2 + P[i, 2] ** 2
        if not math.isfinite(s):
            return -1.0  # a NaN / inf force: no defined hull
        if s > scale:
            scale = s
    scale = np.sqrt(scale)
    if scale <= 0.0:
        return -1.0
    tol = 1e-11 * scale

    # Quick rejection: origin outside when every point has a positive projection on the mean direction.
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(n):
        mx += P[i, 0]
        my += P[i, 1]
        mz += P[i, 2]
    mind = 1e300
    for i in range(n):
        d = P[i, 0] * mx + P[i, 1] * my + P[i, 2] * mz
        if d < mind:
            mind = d
    if mind > 0.0:
        return -1.0

    # Initial tetrahedron from extreme points.
    i0 = 0
    for i in range(n):
        if P[i, 0] < P[i0, 0]:
            i0 = i
    i1 = i0
    best = -1.0
    for i in range(n):
        d = (P[i, 0] - P[i0, 0]) ** 2 + (P[i, 1] - P[i0, 1]) ** 2 + (P[i, 2] - P[i0, 2]) ** 2
        if d > best:
            best = d
            i1 = i
    if best <= tol * tol:
        return -1.0
    ex = P[i1, 0] - P[i0, 0]
    ey = P[i1, 1] - P[i0, 1]
    ez = P[i1, 2] - P[i0, 2]
    i2 = i0
    best = -1.0
    for i in range(n):
        wx = P[i, 0] - P[i0, 0]
        wy = P[i, 1] - P[i0, 1]
        wz = P[i, 2] - P[i0, 2]
        cx = ey * wz - ez * wy
        cy = ez * wx - ex * wz
        cz = ex * wy - ey * wx
        d = cx * cx + cy * cy + cz * cz
        if d > best:
            best = d
            i2 = i
    if best <= (tol * scale) ** 2:
        return -1.0
    fx = P[i2, 0] - P[i0, 0]
    fy = P[i2, 1] - P[i0, 1]
    fz = P[i2, 2] - P[i0, 2]
    nx = ey * fz - ez * fy
    ny = ez * fx - ex * fz
    nz = ex * fy - ey * fx
    L = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx /= L
    ny /= L
    nz /= L
    i3 = i0
    best = 0.0
    for i in range(n):
        d = (P[i, 0] - P[i0, 0]) * nx + (P[i, 1] - P[i0, 1]) * ny + (P[i, 2] - P[i0, 2]) * nz
        if abs(d) > abs(best):
            best = d
            i3 = i
    if abs(best) <= tol:
        return -1.0  # flat point set: qhull would fail too

    maxf = 8 * n + 16
    fa = np.empty((maxf, 3), dtype=np.int64)
    fn = np.empty((maxf, 3))
    fo = np.empty(maxf)
    alive = np.zeros(maxf, dtype=np.bool_)
    nf = 0
    # Orient so that normals point away from i3 for the base face.
    if best > 0.0:
        _face(P, i0, i2, i1, fa, fn, fo, alive, 0)
        _face(P, i0, i1, i3, fa, fn, fo, alive, 1)
        _face(P, i1, i2, i3, fa, fn, fo, alive, 2)
        _face(P, i2, i0, i3, fa, fn, fo, alive, 3)
    else:
        _face(P, i0, i1, i2, fa, fn, fo, alive, 0)
        _face(P, i1, i0, i3, fa, fn, fo, alive, 1)
        _face(P, i2, i1, i3, fa, fn, fo, alive, 2)
        _face(P, i0, i2, i3, fa, fn, fo, alive, 3)
    nf = 4

    vis = np.empty(maxf, dtype=np.int64)
    hz = np.empty((3 * maxf, 2), dtype=np.int64)
    for j in range(n):
        if j == i0 or j == i1 or j == i2 or j == i3:
            continue
        px = P[j, 0]
        py = P[j, 1]
        pz = P[j, 2]
        nv = 0
        for f in range(nf):
            if alive[f] and fn[f, 0] * px + fn[f, 1] * py + fn[f, 2] * pz + fo[f] > tol:
                vis[nv] = f
                nv += 1
        if nv == 0:
            continue
        # Horizon: directed edges of visible faces whose reverse is not in another visible face.
        nh = 0
        for a in range(nv):
            f = vis[a]
            for e in range(3):
                u = fa[f, e]
                w = fa[f, (e + 1) % 3]
                shared = False
                for b in range(nv):
                    if b == a:
                        continue
                    g = vis[b]
                    for e2 in range(3):
                        if fa[g, e2] == w and fa[g, (e2 + 1) % 3] == u:
                            shared = True
                            break
                    if shared:
                        break
                if not shared:
                    hz[nh, 0] = u
                    hz[nh, 1] = w
                    nh += 1
        for a in range(nv):
            alive[vis[a]] = False
        if nf + nh > maxf:
            # Compact live faces to the front.
            m = 0
            for f in range(nf):
                if alive[f]:
                    fa[m] = fa[f]
                    fn[m] = fn[f]
                    fo[m] = fo[f]
                    alive[m] = True
                    m += 1
            for f in range(m, nf):
                alive[f] = False
            nf = m
            if nf + nh > maxf:
                return -1.0  # cannot happen for a valid hull; be safe
        for h in range(nh):
            _face(P, hz[h, 0], hz[h, 1], j, fa, fn, fo, alive, nf)
            nf += 1

    eps = 1e300
    for f in range(nf):
        if alive[f] and -fo[f] < eps:
            eps = -fo[f]
    if eps <= FC_TOL * scale:
        return -1.0
    return eps


@nb.njit(cache=True)
def _potential_forces(
    normals, tx, ty, dist_mm, cos_t, coef, count, out
):  # -> (n_points, n_close)
    """Fill ``out`` with the sf-scaled force edges; returns (number of points, number of close contacts)."""
    K = normals.shape[0]
    m = 0
    close = 0
    zero = False
    for k in range(K):
        sf = _scale_factor(dist_mm[k], cos_t[k])
        if sf > SF_CLOSE:
            close += 1
        if sf == 0.0:
            zero = True
            continue
        for e in range(count[k]):
            c0 = coef[k, e, 0]
            c1 = coef[k, e, 1]
            for i in range(3):
                out[m, i] = sf * (normals[k, i] + c0 * tx[k, i] + c1 * ty[k, i])
            m += 1
    if zero:
        out[m, 0] = 0.0
        out[m, 1] = 0.0
        out[m, 2] = 0.0
        m += 1
    return m, close


@nb.njit(cache=True)
def _tangents_into(normals, tx, ty):
    K = normals.shape[0]
    for k in range(K):
        nx = normals[k, 0]
        ny = normals[k, 1]
        nz = normals[k, 2]
        # y x n = (nz, 0, -nx)
        ax = nz
        ay = 0.0
        az = -nx
        L = np.sqrt(ax * ax + az * az)
        if L < 1e-9:  # n parallel to y: use x x n = (0, -nz, ny)
            ax = 0.0
            ay = -nz
            az = ny
            L = np.sqrt(ay * ay + az * az)
        ax /= L
        ay /= L
        az /= L
        tx[k, 0] = ax
        tx[k, 1] = ay
        tx[k, 2] = az
        ty[k, 0] = ny * az - nz * ay
        ty[k, 1] = nz * ax - nx * az
        ty[k, 2] = nx * ay - ny * ax


@nb.njit(cache=True)
def potential_epsilon_kernel(normals, dist_mm, cos_t, coef, count, tx, ty, buf) -> float:
    """Numba core of :func:`potential_epsilon`; ``tx``, ``ty`` (K, 3) and ``buf`` (K*E+1, 3) are scratch."""
    _tangents_into(normals, tx, ty)
    m, close = _potential_forces(normals, tx, ty, dist_mm, cos_t, coef, count, buf)
    if close < 3:
        return -1.0
    return hull_epsilon_3d(buf, m)


@nb.njit(cache=True)
def potential_epsilon_batch_kernel(normals, dist_mm, cos_t, coef, count, out):
    N, K = normals.shape[0], normals.shape[1]
    tx = np.empty((K, 3))
    ty = np.empty((K, 3))
    buf = np.empty((K * coef.shape[1] + 1, 3))
    for i in range(N):
        out[i] = potential_epsilon_kernel(normals[i], dist_mm[i], cos_t[i], coef, count, tx, ty, buf)


def potential_epsilon(
    normals: ArrayLike, distance_mm: ArrayLike, cos_theta: ArrayLike, edges: ForceEdges
) -> float:
    """GraspIt's potential-quality epsilon of one hand posture (spec §3.3).

    ``normals`` (K, 3) contact normals (out of the hand) in the quality frame, ``distance_mm`` (K,) distance from
    each virtual contact to the object (mm), ``cos_theta`` (K,) ``n . p_hat``. Returns epsilon of the L1 GWS in
    3-D force space of the sf-scaled friction edges, or -1 (fewer than 3 close contacts / no force closure).
    """
    n = np.ascontiguousarray(normals, dtype=np.float64)
    K = len(n)
    tx = np.empty((K, 3))
    ty = np.empty((K, 3))
    buf = np.empty((K * edges.coef.shape[1] + 1, 3))
    return float(
        potential_epsilon_kernel(
            n,
            np.ascontiguousarray(distance_mm, dtype=np.float64),
            np.ascontiguousarray(cos_theta, dtype=np.float64),
            edges.coef,
            edges.count,
            tx,
            ty,
            buf,
        )
    )


def potential_epsilon_batch(
    normals: ArrayLike, distance_mm: ArrayLike, cos_theta: ArrayLike, edges: ForceEdges
) -> NDArray[np.float64]:
    """Batched :func:`potential_epsilon`: (N, K, 3), (N, K), (N, K) -> (N,)."""
    n = np.ascontiguousarray(normals, dtype=np.float64)
    out = np.empty(n.shape[0])
    potential_epsilon_batch_kernel(
        n,
        np.ascontiguousarray(distance_mm, dtype=np.float64),
        np.ascontiguousarray(cos_theta, dtype=np.float64),
        edges.coef,
        edges.count,
        out,
    )
    return out


# -- 6-D Ferrari–Canny epsilon and volume (closed grasps) -------------------------------------------------------------
@dataclass(frozen=True)
class GWSQuality:
    """Quality of a closed grasp's L1 grasp wrench space (6-D, torques divided by the object's max radius)."""

    epsilon: float
    """Ferrari–Canny epsilon (L1); -1 without force closure."""
    volume: float
    """Hull volume of the GWS (0 when qhull fails)."""

    @property
    def force_closure(self) -> bool:
        return self.epsilon > 0.0


def separated_from_origin(wrenches: ArrayLike, rel_tol: float = 1e-9) -> bool:
    """Whether a cheap direction separates the origin from (M, d) wrenches: every wrench has a positive component
    (beyond ``rel_tol`` x the largest norm) along one of the +-axes or the wrenches' mean direction. True proves
    the origin outside their hull (no convex combination can cancel a component that is positive for all)."""
    w = np.asarray(wrenches, dtype=np.float64)
    scale = float(np.abs(w).max()) if w.size else 0.0
    if scale == 0.0:
        return False
    tol = rel_tol * scale
    lo, hi = w.min(axis=0), w.max(axis=0)
    if bool(np.any(lo > tol)) or bool(np.any(hi < -tol)):
        return True
    u = (w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)).mean(axis=0)
    n = float(np.linalg.norm(u))
    return n > 0.0 and float((w @ (u / n)).min()) > tol


DESCENT_STEPS = 200
"""Most steps of the separating-direction descent in :func:`origin_in_hull`."""


@nb.njit(cache=True)
def _descent_separates(w: NDArray[np.float64], max_steps: int, rel_tol: float) -> bool:
    """Gilbert's descent toward the point of the (M, d) wrenches' hull nearest the origin (Frank-Wolfe with exact
    line search). True as soon as the current point ``x`` separates: every wrench has ``w . x > rel_tol * scale *
    |x|`` (a proof that the origin lies outside the hull); False when it does not within ``max_steps``."""
    m, d = w.shape
    scale = 0.0
    for i in range(m):
        for k in range(d):
            scale = max(scale, abs(w[i, k]))
    tol = rel_tol * scale
    x = np.empty(d)
    bi, bn = 0, math.inf
    for i in range(m):
        n = 0.0
        for k in range(d):
            n += w[i, k] * w[i, k]
        if n < bn:
            bi, bn = i, n
    for k in range(d):
        x[k] = w[bi, k]
    for _ in range(max_steps):
        xn = 0.0
        for k in range(d):
            xn += x[k] * x[k]
        xn = math.sqrt(xn)
        if xn == 0.0:
            return False
        best, si = math.inf, 0
        for i in range(m):
            v = 0.0
            for k in range(d):
                v += w[i, k] * x[k]
            if v < best:
                best, si = v, i
        if best > tol * xn:
            return True
        num = den = 0.0
        for k in range(d):
            dk = w[si, k] - x[k]
            num -= x[k] * dk
            den += dk * dk
        if den == 0.0:
            return False
        g = min(max(num / den, 0.0), 1.0)
        for k in range(d):
            x[k] += g * (w[si, k] - x[k])
    return False


def origin_in_hull(wrenches: ArrayLike) -> bool:
    """Whether the origin may lie in the closed convex hull of (M, d) wrenches. False is a proof that it does not
    (no force closure): a direction along which every wrench is positive, either a cheap one
    (:func:`separated_from_origin`) or the point a short descent toward the hull's point nearest the origin reaches
    (:data:`DESCENT_STEPS` steps, ~0.1 ms for M = 128, d = 6; the hull costs ~2-40 ms). True leaves it open (the
    hull decides)."""
    w = np.ascontiguousarray(wrenches, dtype=np.float64)
    if separated_from_origin(w):
        return False
    return not _descent_separates(w, DESCENT_STEPS, 1e-9)


def gws_prefilter(wrenches: NDArray[np.float64], volume: bool = False, separate: bool = True) -> GWSQuality | None:
    """The quality of (M, d) wrenches when it needs no hull, else None (the hull decides).

    No hull is needed for wrenches that cannot span the space (fewer than d + 1, not finite, all zero) and, unless
    ``volume`` is asked for (or ``separate`` is False), for those whose hull cannot contain the origin
    (:func:`origin_in_hull` is False: no force closure, volume NaN). :func:`gws_quality` is this test followed by
    the hull."""
    w = wrenches
    if w.ndim != 2 or len(w) <= w.shape[1] or not np.all(np.isfinite(w)):
        return GWSQuality(-1.0, 0.0)
    if float(np.linalg.norm(w, axis=1).max()) == 0.0:
        return GWSQuality(-1.0, 0.0)
    if separate and not volume and not origin_in_hull(w):
        return GWSQuality(-1.0, float("nan"))
    return None


EPS_CERT_TOL = 1e-10
"""Certificate tolerance of :func:`gws_epsilon`, relative to the largest wrench norm: a wrench beyond a facet by
less than this counts as on it (qhull's joggle moves points by ~1e-11 relative)."""

_CERT_MAX_ROUNDS = 40


def _cert_directions(d: int) -> NDArray[np.float64]:
    """(2 d + 4, d) fixed start directions of :func:`gws_epsilon`: the +-axes and 4 seeded random unit directions
    (a small start set: the rounds add what the nearest facets need)."""
    r = np.random.default_rng(0).normal(size=(4, d))
    return np.vstack([np.eye(d), -np.eye(d), r / np.linalg.norm(r, axis=1, keepdims=True)])


def gws_epsilon(wrenches: NDArray[np.float64]) -> float | None:
    """Epsilon (min facet offset, may be <= 0) of the hull of (M, d) wrenches without building the whole hull, or None
    when the subset hull fails (the caller then builds the whole hull).

    The hull of a subset S (the extreme wrenches along fixed directions, then the wrenches found beyond its facets)
    lies inside the whole hull, so its epsilon is a lower bound; when no wrench lies beyond the subset hull's nearest
    facet (by more than :data:`EPS_CERT_TOL`), that facet bounds the whole hull too and the two epsilons are equal.
    Each round adds, for the nearest facets, the wrench farthest beyond each; a few rounds and ~50 of the wrenches
    usually suffice, so this is several times cheaper than the whole hull (qhull, joggled as in :func:`gws_quality`;
    the two agree to the joggle's size)."""
    from scipy.spatial import ConvexHull, QhullError

    w = wrenches
    m, d = w.shape
    scale = float(np.linalg.norm(w, axis=1).max())
    tol = EPS_CERT_TOL * scale
    in_s = np.zeros(m, dtype=bool)
    in_s[np.argmax(w @ _cert_directions(d).T, axis=0)] = True
    for _ in range(_CERT_MAX_ROUNDS):
        idx = np.flatnonzero(in_s)
        if len(idx) <= d or len(idx) == m:
            return None
        try:
            eq = ConvexHull(w[idx], qhull_options="QJ").equations
        except (QhullError, ValueError):
            return None
        off = -eq[:, -1]
        near = np.argsort(off, kind="stable")[: max(8, len(off) // 20)]
        s = w @ eq[near, :-1].T  # (M, k) support of every wrench along the nearest facets' normals
        far = np.argmax(s, axis=0)
        beyond = s[far, np.arange(len(near))] > off[near] + tol
        if not beyond[0]:
            return float(off[near[0]])  # certified: the nearest facet bounds every wrench
        new = far[beyond & ~in_s[far]]
        if len(new) == 0:
            return None  # a wrench of S beyond its own hull: numerical trouble
        in_s[new] = True
    return None


def gws_quality(wrenches: ArrayLike, volume: bool = False, prefiltered: bool = False) -> GWSQuality:
    """Epsilon and volume of the convex hull of (M, d) wrenches (qhull with joggle, as GraspIt).

    Unless ``volume`` is asked for, wrenches whose hull cannot contain the origin (:func:`origin_in_hull` is
    False: no force closure) skip the hull; their volume is then NaN (not computed). The epsilon verdict is the
    same either way. ``prefiltered``: the caller already ran :func:`gws_prefilter` on these wrenches and it
    returned None, so only the hull is left."""
    from scipy.spatial import ConvexHull, QhullError

    w = np.asarray(wrenches, dtype=np.float64)
    if not prefiltered:
        q = gws_prefilter(w, volume)
        if q is not None:
            return q
    scale = float(np.linalg.norm(w, axis=1).max())
    try:
        hull = ConvexHull(w, qhull_options="QJ")
    except (QhullError, ValueError):
        return GWSQuality(-1.0, 0.0)
    off = -hull.equations[:, -1]
    eps = float(off.min())
    if eps <= FC_TOL_6D * scale:
        eps = -1.0
    return GWSQuality(eps, float(hull.volume))


def gws_quality_no_volume(wrenches: ArrayLike, prefiltered: bool = False) -> GWSQuality:
    """:func:`gws_quality`'s epsilon and verdict by :func:`gws_epsilon` (the whole hull only when that fails);
    volume NaN (not computed)."""
    w = np.asarray(wrenches, dtype=np.float64)
    if not prefiltered:
        q = gws_prefilter(w)
        if q is not None:
            return q
    eps = gws_epsilon(w)
    if eps is None:
        return GWSQuality(gws_quality(w, prefiltered=True).epsilon, float("nan"))
    if eps <= FC_TOL_6D * float(np.linalg.norm(w, axis=1).max()):
        eps = -1.0
    return GWSQuality(eps, float("nan"))


def grasp_wrenches(
    positions: ArrayLike,
    normals: ArrayLike,
    center: ArrayLike,
    radius: float,
    mu: float | ArrayLike = 0.4,
    edges: ArrayLike = FRICTION_EDGES_PCWF,
) -> NDArray[np.float64]:
    """(M, 3) real contacts of a closed grasp -> (M * E, 6) friction-cone edge wrenches (:func:`grasp_quality`'s
    inputs and defaults); (0, 6) without contacts."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros((0, 6))
    return edge_wrenches(p, normals, mu, np.asarray(edges, dtype=np.float64), center, radius)


def grasp_quality(
    positions: ArrayLike,
    normals: ArrayLike,
    center: ArrayLike,
    radius: float,
    mu: float | ArrayLike = 0.4,
    edges: ArrayLike = FRICTION_EDGES_PCWF,
    volume: bool = False,
) -> GWSQuality:
    """Ferrari–Canny epsilon (L1) and volume of a closed grasp from its real contacts.

    ``positions`` (M, 3), ``normals`` (M, 3) (out of the hand, into the object), ``center`` the object CoG and
    ``radius`` its max radius, all in one frame and length unit. Defaults follow GraspIt's real contacts: point
    contacts with friction (8 edges), mu = 0.4 (plastic or wood on an imported object, which defaults to wood).
    ``volume``: always compute the hull volume (else it is NaN for grasps without force closure, see
    :func:`gws_quality`).
    """
    w = grasp_wrenches(positions, normals, center, radius, mu, edges)
    if len(w) == 0:
        return GWSQuality(-1.0, 0.0)
    return gws_quality(w, volume=volume)
