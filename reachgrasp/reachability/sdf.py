"""Reachability signed distance field (SDF) on the 6-D pose grid, and embedding of obstacles into the mask.

Metric (the paper's): a pose difference ``(dxyz, drpy)`` has length
``sqrt(|dxyz / res_lin|^2 + r * |drpy / res_rot|^2)``, so the field is dimensionless: 1.0 is one ``res_lin`` of
translation, or one ``res_rot / sqrt(r)`` of rotation. One grid step along axis ``i`` is ``metric_steps[i]`` units
(``step / res_lin`` in position, ``sqrt(r) * step / res_rot`` in angle). Angle axes that cover a full turn are
periodic (``GridSpec.periodic``).

Sign: POSITIVE inside the reachable region, negative outside, zero on the boundary half-way between a reachable
and an unreachable cell.

Half-cell conventions of the two generators:

* ``method="edt"`` (default): exact. Each cell is a voxel (a box one step wide, centred on its sample); the value at
  a cell centre is the exact metric distance to the nearest voxel of the opposite class, i.e. to the boundary of
  the union of reachable voxels. For the nearest opposite cell ``k`` steps away along one axis this is the
  centre-to-centre distance minus half a step, ``(k - 1/2) * metric_step``; diagonally it is the distance to the
  nearest face/corner of that voxel. Computed by a separable Felzenszwalb-Huttenlocher lower envelope per axis:
  the 1-D kernel ``step^2 * max(|k| - 1/2, 0)^2`` equals the min of the parabola envelope evaluated at ``p - 1/2``
  and ``p + 1/2`` (and the cell itself), so every pass is exact; periodic lines are padded with n/2 + 1 wrapped
  samples per side (exact: the nearest periodic image is at most n/2 away). Lines of <= 8 cells use a direct
  O(n^2) minimum instead of the envelope (same result, less overhead). This equals the simpler
  "centre-to-centre EDT minus half a cell" only for axis-aligned neighbours on unit steps; it stays right for
  unequal steps (the paper grid's roll step is 4 units, so a roll neighbour's boundary is 2 units away, not 0.5).
* ``method="fmm"`` (the paper's, scikit-fmm): ``phi = +0.5`` on reachable and ``-0.5`` on unreachable cells, so the
  zero level sits half-way between neighbours, ``dx = metric_steps``. First/second-order fast marching
  over-estimates distances in 6-D (median 1.2-1.35x for order 1); it is kept as the reference method.

Degenerate masks (no reachable cell, or all reachable) have no boundary; the field is then the constant
``-cap`` / ``+cap`` with ``cap`` the metric length of the grid box diagonal, and a warning is issued.

Lookup (:meth:`ReachabilitySDF.query`) is 6-D multilinear interpolation over the 64 corners of the cell; angles
wrap on periodic axes. Outside the grid box (beyond the first/last sample of a non-periodic axis) the value is
``min(v_edge, 0) - d_box`` where ``v_edge`` is the value at the nearest point of the box and ``d_box > 0`` its metric
distance: strictly negative and decreasing away from the grid, so no pose outside the grid looks reachable.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.reachability.grid import GridSpec

try:  # numba is optional: without it the numpy routes below are used (slower, same results).
    import numba
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None
    HAVE_NUMBA = False

__all__ = [
    "ReachabilitySDF",
    "metric_steps",
    "signed_distance_grid",
    "embed_obstacles",
    "obstacle_cells",
    "classify",
    "HAVE_NUMBA",
]

Method = Literal["edt", "fmm"]
_BIG = 1e30  # "no feature yet" in squared-distance arrays
_BRUTE_MAX_N = 8  # lines this short use a direct O(n^2) minimum (less overhead than the envelope)
_EDGE_TOL = 1e-9  # grid-index units: a pose this close to the box counts as on it (float noise in poses())
_FORMAT = "reachgrasp.reachability.sdf/1"
_warned_no_numba = False


def _warn_no_numba(what: str) -> None:
    global _warned_no_numba
    if not _warned_no_numba:
        warnings.warn(f"numba is not installed: {what} uses the numpy fallback (same result, much slower)", stacklevel=3)
        _warned_no_numba = True


# =============================================================================================================
# metric
# =============================================================================================================
def metric_steps(grid: GridSpec, res_lin: float = 0.10, res_rot: float = math.pi / 4, r: float = 1.0) -> NDArray[np.float64]:
    """(6,) length of one grid step along each axis in SDF units: ``step/res_lin`` or ``sqrt(r)*step/res_rot``."""
    for name, v in (("res_lin", res_lin), ("res_rot", res_rot), ("r", r)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    s = np.asarray(grid.steps, dtype=np.float64)
    a = np.empty(6)
    a[:3] = s[:3] / res_lin
    a[3:] = math.sqrt(r) * s[3:] / res_rot
    return a


def _degenerate_cap(grid: GridSpec, a: NDArray[np.float64]) -> float:
    """Metric length of the grid box diagonal (the constant used for degenerate masks)."""
    return float(np.sqrt(np.sum((np.asarray(grid.shape) * a) ** 2)))


# =============================================================================================================
# exact EDT: numba kernels
# =============================================================================================================
if HAVE_NUMBA:

    @njit(cache=True, nogil=True)
    def _line_half_edt(line, n, periodic, h2, g, v, z, e):  # pragma: no cover - compiled
        """In place: line[p] <- h2 * min_q (line[q]/h2 + max(|p-q| - 1/2, 0)^2).

        Periodic lines are padded by ``n//2 + 1`` wrapped samples on each side: the nearest periodic image of
        any site is at most n/2 away, so this is exact (and cheaper than tiling the line three times).
        """
        pad = n // 2 + 1 if periodic else 0
        m = n + 2 * pad
        inv = 1.0 / h2
        for i in range(m):
            x = line[(i - pad) % n]
            g[i] = _BIG if x >= _BIG else x * inv
        # Felzenszwalb-Huttenlocher lower envelope of parabolas (x - q)^2 + g[q] over finite sites.
        k = -1
        for q in range(m):
            gq = g[q]
            if gq >= _BIG:
                continue
            s = -np.inf
            while k >= 0:
                vk = v[k]
                s = ((gq + q * q) - (g[vk] + vk * vk)) / (2.0 * (q - vk))
                if s <= z[k]:
                    k -= 1
                else:
                    break
            if k < 0:
                s = -np.inf
            k += 1
            v[k] = q
            z[k] = s
        if k < 0:
            return  # no feature on this line yet: stays BIG
        z[k + 1] = np.inf
        p0 = pad
        kk = 0
        for j in range(n + 1):  # envelope at x = p0 - 1/2 + j (both half-step neighbours of each cell)
            x = p0 - 0.5 + j
            while z[kk + 1] < x:
                kk += 1
            d = x - v[kk]
            e[j] = d * d + g[v[kk]]
        for j in range(n):
            best = g[p0 + j]
            if e[j] < best:
                best = e[j]
            if e[j + 1] < best:
                best = e[j + 1]
            line[j] = _BIG if best >= _BIG else best * h2

    @njit(cache=True, nogil=True)
    def _line_half_brute(line, n, kw, tmp):  # pragma: no cover - compiled
        """Same as :func:`_line_half_edt` by direct O(n^2) minimum; faster for short lines. kw[p*n+q] = kernel."""
        for j in range(n):
            tmp[j] = line[j]
        for p in range(n):
            best = tmp[p]
            for q in range(n):
                x = tmp[q]
                if x < _BIG:
                    val = x + kw[p * n + q]
                    if val < best:
                        best = val
            line[p] = best

    @njit(parallel=True, cache=True)
    def _axis_pass_numba(A, B, pre, n, post, periodic, h2):  # pragma: no cover - compiled
        """One separable pass along the middle axis of A and B viewed as (pre, n, post), flat C order, in place."""
        nlines = pre * post
        nchunks = min(nlines, 512)
        m = n + 2 * (n // 2 + 1) if periodic else n
        for c in prange(nchunks):
            lo = c * nlines // nchunks
            hi = (c + 1) * nlines // nchunks
            la = np.empty(n)
            lb = np.empty(n)
            g = np.empty(m)
            v = np.empty(m, dtype=np.int64)
            z = np.empty(m + 1)
            e = np.empty(n + 1)
            brute = n <= _BRUTE_MAX_N
            kw = np.empty(n * n)
            for p in range(n):  # kernel table for the short-line route
                for q in range(n):
                    d = abs(p - q)
                    if periodic:
                        d = min(d, n - d)
                    kw[p * n + q] = 0.0 if d == 0 else h2 * (d - 0.5) * (d - 0.5)
            for li in range(lo, hi):
                i = li // post
                kq = li - i * post
                base = i * n * post + kq
                for j in range(n):
                    la[j] = A[base + j * post]
                    lb[j] = B[base + j * post]
                if brute:
                    _line_half_brute(la, n, kw, e)
                    _line_half_brute(lb, n, kw, e)
                else:
                    _line_half_edt(la, n, periodic, h2, g, v, z, e)
                    _line_half_edt(lb, n, periodic, h2, g, v, z, e)
                for j in range(n):
                    A[base + j * post] = la[j]
                    B[base + j * post] = lb[j]


def _sq_edt_numba(
    features: NDArray[np.bool_], a: NDArray[np.float64], periodic: Sequence[bool]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Squared metric distance from every cell centre to the nearest voxel of ``features`` and of ``~features``."""
    A = np.where(features, 0.0, _BIG).ravel()
    B = np.where(features, _BIG, 0.0).ravel()
    shape = features.shape
    for ax in range(features.ndim):
        n = shape[ax]
        if n == 1:
            continue
        pre = int(np.prod(shape[:ax], dtype=np.int64))
        post = int(np.prod(shape[ax + 1 :], dtype=np.int64))
        _axis_pass_numba(A, B, pre, n, post, bool(periodic[ax]), float(a[ax]) ** 2)
    return A.reshape(shape), B.reshape(shape)


def _sq_edt_numpy(features: NDArray[np.bool_], a: NDArray[np.float64], periodic: Sequence[bool]) -> NDArray[np.float64]:
    """Same result as :func:`_sq_edt_numba` by brute-force 1-D min-convolution per axis (O(cells * sum(n)))."""
    D = np.where(features, 0.0, _BIG)
    for ax in range(D.ndim):
        n = D.shape[ax]
        if n == 1:
            continue
        h2 = float(a[ax]) ** 2
        src = np.moveaxis(D, ax, 0)
        out = src.copy()
        for k in range(1, n):
            if periodic[ax]:
                kk = min(k, n - k)
                np.minimum(out, np.roll(src, k, axis=0) + h2 * (kk - 0.5) ** 2, out=out)
            else:
                w = h2 * (k - 0.5) ** 2
                np.minimum(out[k:], src[:-k] + w, out=out[k:])
                np.minimum(out[:-k], src[k:] + w, out=out[:-k])
        D = np.moveaxis(out, 0, ax)
    return np.minimum(D, _BIG)


def _edt_signed(mask: NDArray[np.bool_], a: NDArray[np.float64], periodic: Sequence[bool], use_numba: bool) -> NDArray[np.float64]:
    # d_in: reachable cells' distance to the nearest unreachable voxel; d_out: the reverse.
    if use_numba:
        d_in, d_out = _sq_edt_numba(~mask, a, periodic)
    else:
        d_in, d_out = _sq_edt_numpy(~mask, a, periodic), _sq_edt_numpy(mask, a, periodic)
    return np.where(mask, np.sqrt(d_in), -np.sqrt(d_out))


def _fmm_signed(mask: NDArray[np.bool_], a: NDArray[np.float64], periodic: Sequence[bool], order: int) -> NDArray[np.float64]:
    import skfmm

    phi = np.where(mask, 0.5, -0.5)
    return np.asarray(skfmm.distance(phi, dx=tuple(float(x) for x in a), periodic=tuple(periodic), order=order))


def signed_distance_grid(
    mask: NDArray[np.bool_],
    grid: GridSpec,
    res_lin: float = 0.10,
    res_rot: float = math.pi / 4,
    r: float = 1.0,
    method: Method = "edt",
    order: int = 1,
) -> NDArray[np.float64]:
    """Signed distance (SDF units, positive reachable) at every cell of a boolean 6-D mask; float64."""
    mask = _check_mask(mask, grid)
    a = metric_steps(grid, res_lin, res_rot, r)
    if method not in ("edt", "fmm"):
        raise ValueError(f"method must be 'edt' or 'fmm', got {method!r}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    n_in = int(np.count_nonzero(mask))
    if n_in == 0 or n_in == mask.size:
        cap = _degenerate_cap(grid, a)
        what = "no reachable cell" if n_in == 0 else "every cell reachable"
        warnings.warn(
            f"reachability mask is degenerate ({what}): there is no boundary, the SDF is the constant "
            f"{'-' if n_in == 0 else '+'}{cap:.3g} (grid diagonal in SDF units)",
            stacklevel=2,
        )
        return np.full(mask.shape, cap if n_in else -cap)
    if method == "fmm":
        return _fmm_signed(mask, a, grid.periodic, order)
    if not HAVE_NUMBA:
        _warn_no_numba("the EDT")
    return _edt_signed(mask, a, grid.periodic, HAVE_NUMBA)


def _check_mask(mask: Any, grid: GridSpec) -> NDArray[np.bool_]:
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array, got dtype {m.dtype}")
    if m.shape != tuple(grid.shape):
        raise ValueError(f"mask shape {m.shape} does not match the grid shape {tuple(grid.shape)}")
    return np.ascontiguousarray(m)


# =============================================================================================================
# lookup: multilinear interpolation
# =============================================================================================================
if HAVE_NUMBA:

    @njit(parallel=True, cache=True, fastmath=False)
    def _query_numba(vals, shape, mins, steps, a, periodic, poses, want_grad, out, grad):  # pragma: no cover
        N = poses.shape[0]
        strides = np.empty(6, dtype=np.int64)
        s = 1
        for ax in range(5, -1, -1):
            strides[ax] = s
            s *= shape[ax]
        chunk = 2048
        nchunks = (N + chunk - 1) // chunk
        for c in prange(nchunks):
            lo_i = np.empty(6, dtype=np.int64)
            hi_i = np.empty(6, dtype=np.int64)
            t = np.empty(6)
            ex = np.empty(6)
            gv = np.empty(6)
            dw = np.empty((4, 4))
            for q in range(c * chunk, min((c + 1) * chunk, N)):
                d2 = 0.0
                for ax in range(6):
                    n = shape[ax]
                    x = (poses[q, ax] - mins[ax]) / steps[ax]
                    if periodic[ax]:
                        x = x - math.floor(x / n) * n
                        f = math.floor(x)
                        i0 = int(f)
                        tt = x - f
                        if i0 >= n:
                            i0 -= n
                        i1 = i0 + 1
                        if i1 >= n:
                            i1 -= n
                        ex[ax] = 0.0
                    elif n == 1:
                        i0 = 0
                        i1 = 0
                        tt = 0.0
                        ex[ax] = x * a[ax] if abs(x) > _EDGE_TOL else 0.0
                    else:
                        xc = min(max(x, 0.0), n - 1.0)
                        i0 = min(int(math.floor(xc)), n - 2)
                        tt = xc - i0
                        i1 = i0 + 1
                        dx = x - xc
                        ex[ax] = dx * a[ax] if abs(dx) > _EDGE_TOL else 0.0
                    d2 += ex[ax] * ex[ax]
                    lo_i[ax] = i0 * strides[ax]
                    hi_i[ax] = i1 * strides[ax]
                    t[ax] = tt
                v = 0.0
                if want_grad:
                    # Same nesting as below, carrying d(weight)/du_j for the axes already fixed (dw[level, j]).
                    l5 = lo_i[5]
                    h5 = hi_i[5]
                    t5 = t[5]
                    for ax in range(6):
                        gv[ax] = 0.0
                    for b0 in range(2):
                        j0 = hi_i[0] if b0 else lo_i[0]
                        w0 = t[0] if b0 else 1.0 - t[0]
                        dw[0, 0] = 1.0 if b0 else -1.0
                        for b1 in range(2):
                            j1 = j0 + (hi_i[1] if b1 else lo_i[1])
                            f1 = t[1] if b1 else 1.0 - t[1]
                            w1 = w0 * f1
                            dw[1, 0] = dw[0, 0] * f1
                            dw[1, 1] = w0 if b1 else -w0
                            for b2 in range(2):
                                j2 = j1 + (hi_i[2] if b2 else lo_i[2])
                                f2 = t[2] if b2 else 1.0 - t[2]
                                w2 = w1 * f2
                                for j in range(2):
                                    dw[2, j] = dw[1, j] * f2
                                dw[2, 2] = w1 if b2 else -w1
                                for b3 in range(2):
                                    j3 = j2 + (hi_i[3] if b3 else lo_i[3])
                                    f3 = t[3] if b3 else 1.0 - t[3]
                                    w3 = w2 * f3
                                    for j in range(3):
                                        dw[3, j] = dw[2, j] * f3
                                    dw[3, 3] = w2 if b3 else -w2
                                    for b4 in range(2):
                                        j4 = j3 + (hi_i[4] if b4 else lo_i[4])
                                        f4 = t[4] if b4 else 1.0 - t[4]
                                        w4 = w3 * f4
                                        va = float(vals[j4 + l5])
                                        vb = float(vals[j4 + h5])
                                        lerp = (1.0 - t5) * va + t5 * vb
                                        v += w4 * lerp
                                        for j in range(4):
                                            gv[j] += dw[3, j] * f4 * lerp
                                        gv[4] += (w3 if b4 else -w3) * lerp
                                        gv[5] += w4 * (vb - va)
                else:
                    # Nested over the first five axes, the last (contiguous) axis as one lerp.
                    l5 = lo_i[5]
                    h5 = hi_i[5]
                    t5 = t[5]
                    for b0 in range(2):
                        j0 = hi_i[0] if b0 else lo_i[0]
                        w0 = t[0] if b0 else 1.0 - t[0]
                        for b1 in range(2):
                            j1 = j0 + (hi_i[1] if b1 else lo_i[1])
                            w1 = w0 * (t[1] if b1 else 1.0 - t[1])
                            for b2 in range(2):
                                j2 = j1 + (hi_i[2] if b2 else lo_i[2])
                                w2 = w1 * (t[2] if b2 else 1.0 - t[2])
                                for b3 in range(2):
                                    j3 = j2 + (hi_i[3] if b3 else lo_i[3])
                                    w3 = w2 * (t[3] if b3 else 1.0 - t[3])
                                    for b4 in range(2):
                                        j4 = j3 + (hi_i[4] if b4 else lo_i[4])
                                        w4 = w3 * (t[4] if b4 else 1.0 - t[4])
                                        v += w4 * ((1.0 - t5) * vals[j4 + l5] + t5 * vals[j4 + h5])
                if d2 > 0.0:
                    db = math.sqrt(d2)
                    out[q] = min(v, 0.0) - db
                    if want_grad:
                        for ax in range(6):
                            gu = gv[ax] if (v < 0.0 and ex[ax] == 0.0) else 0.0
                            grad[q, ax] = (gu - ex[ax] * a[ax] / db) / steps[ax]
                else:
                    out[q] = v
                    if want_grad:
                        for ax in range(6):
                            grad[q, ax] = gv[ax] / steps[ax]

    @njit(cache=True)
    def _xyz_bucket_order(poses, mins, steps, shape):  # pragma: no cover
        """Permutation grouping poses by their (x, y, z) grid cell (counting sort, O(N))."""
        N = poses.shape[0]
        key = np.empty(N, dtype=np.int64)
        nk = shape[0] * shape[1] * shape[2]
        cnt = np.zeros(nk + 1, dtype=np.int64)
        for i in range(N):
            k = 0
            for ax in range(3):
                x = (poses[i, ax] - mins[ax]) / steps[ax]
                j = int(math.floor(x)) if x > 0.0 else 0
                if j > shape[ax] - 1:
                    j = shape[ax] - 1
                k = k * shape[ax] + j
            key[i] = k
            cnt[k + 1] += 1
        for j in range(nk):
            cnt[j + 1] += cnt[j]
        order = np.empty(N, dtype=np.int64)
        for i in range(N):
            order[cnt[key[i]]] = i
            cnt[key[i]] += 1
        return order

    @njit(parallel=True, cache=True)
    def _gather_rows(x, order):  # pragma: no cover
        out = np.empty((order.shape[0], x.shape[1]))
        for i in prange(order.shape[0]):
            for j in range(x.shape[1]):
                out[i, j] = x[order[i], j]
        return out

    @njit(parallel=True, cache=True)
    def _scatter_rows(src, order, dst):  # pragma: no cover
        for i in prange(order.shape[0]):
            for j in range(src.shape[1]):
                dst[order[i], j] = src[i, j]


SORT_MIN_QUERIES = 16384
"""Batched lookups of at least this many poses on a field larger than ``SORT_MIN_FIELD_BYTES`` are evaluated in
(x, y, z)-cell order: the 64 corners of neighbouring queries then share cache lines. On the 21.6 M-cell dense grid
(86 MB) this turned random-pose lookups from cache-miss bound (~2 M/s) into ~4-8 M/s; small fields fit in cache and
skip the sort."""
SORT_MIN_FIELD_BYTES = 16 * 2**20


def _query_numpy(vals, shape, mins, steps, a, periodic, poses, want_grad):
    """Vectorised twin of :func:`_query_numba` (loop over the 64 corners)."""
    shape = np.asarray(shape)
    N = len(poses)
    strides = np.array([int(np.prod(shape[ax + 1 :])) for ax in range(6)], dtype=np.int64)
    x = (poses - mins) / steps
    lo = np.empty((N, 6), np.int64)
    hi = np.empty((N, 6), np.int64)
    t = np.zeros((N, 6))
    ex = np.zeros((N, 6))
    for ax in range(6):
        n = int(shape[ax])
        xa = x[:, ax]
        if periodic[ax]:
            xa = np.mod(xa, n)
            f = np.floor(xa)
            i0 = f.astype(np.int64) % n
            t[:, ax] = xa - f
            i1 = (i0 + 1) % n
        elif n == 1:
            i0 = i1 = np.zeros(N, np.int64)
            ex[:, ax] = np.where(np.abs(xa) > _EDGE_TOL, xa * a[ax], 0.0)
        else:
            xc = np.clip(xa, 0.0, n - 1.0)
            i0 = np.minimum(np.floor(xc).astype(np.int64), n - 2)
            t[:, ax] = xc - i0
            i1 = i0 + 1
            ex[:, ax] = np.where(np.abs(xa - xc) > _EDGE_TOL, (xa - xc) * a[ax], 0.0)
        lo[:, ax] = i0 * strides[ax]
        hi[:, ax] = i1 * strides[ax]
    v = np.zeros(N)
    gv = np.zeros((N, 6))
    for corner in range(64):
        bits = [(corner >> ax) & 1 for ax in range(6)]
        idx = np.zeros(N, np.int64)
        wc = np.empty((N, 6))
        for ax, b in enumerate(bits):
            idx += hi[:, ax] if b else lo[:, ax]
            wc[:, ax] = t[:, ax] if b else 1.0 - t[:, ax]
        val = vals[idx].astype(np.float64)
        v += np.prod(wc, axis=1) * val
        if want_grad:
            for ax, b in enumerate(bits):
                others = np.prod(np.delete(wc, ax, axis=1), axis=1)
                gv[:, ax] += (1.0 if b else -1.0) * others * val
    d = np.sqrt(np.sum(ex * ex, axis=1))
    outside = d > 0
    out = np.where(outside, np.minimum(v, 0.0) - d, v)
    grad = None
    if want_grad:
        keep = ~outside[:, None] | ((v < 0)[:, None] & (ex == 0))
        safe = np.where(outside, d, 1.0)[:, None]
        grad = (np.where(keep, gv, 0.0) - np.where(outside[:, None], ex * a / safe, 0.0)) / steps
    return out, grad


# =============================================================================================================
# the field
# =============================================================================================================
@dataclass(frozen=True)
class SDFParams:
    """Metric and generator settings of a field (see the module docstring)."""

    res_lin: float = 0.10
    res_rot: float = math.pi / 4
    r: float = 1.0
    method: str = "edt"
    order: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"res_lin": self.res_lin, "res_rot": self.res_rot, "r": self.r, "method": self.method, "order": self.order}


class ReachabilitySDF:
    """Signed distance (SDF units, positive = reachable) on a :class:`GridSpec`, with fast 6-D lookup.

    ``values`` has ``grid.shape``; stored as float32 by default (halves memory; ~1e-6 relative rounding), the
    interpolation always accumulates in float64. ``mask`` is the boolean reachability the field was built from
    (kept so obstacles can be embedded again with :meth:`with_obstacles`).
    """

    def __init__(
        self,
        values: NDArray[np.floating],
        grid: GridSpec,
        mask: NDArray[np.bool_],
        params: SDFParams = SDFParams(),
        dtype: type = np.float32,
    ) -> None:
        v = np.ascontiguousarray(values, dtype=dtype)
        if v.shape != tuple(grid.shape):
            raise ValueError(f"values shape {v.shape} does not match the grid shape {tuple(grid.shape)}")
        if not np.all(np.isfinite(v)):
            raise ValueError("values contain non-finite entries")
        self._values = v
        self._values.setflags(write=False)
        self._flat = self._values.reshape(-1)
        self.grid = grid
        self.mask = _check_mask(mask, grid)
        self.params = params
        self._a = metric_steps(grid, params.res_lin, params.res_rot, params.r)

    # -- construction ------------------------------------------------------------------------------------
    @classmethod
    def from_mask(
        cls,
        mask: NDArray[np.bool_],
        grid: GridSpec,
        res_lin: float = 0.10,
        res_rot: float = math.pi / 4,
        r: float = 1.0,
        method: Method = "edt",
        order: int = 1,
        dtype: type = np.float32,
    ) -> "ReachabilitySDF":
        """Build from a boolean mask of ``grid.shape`` (True = reachable)."""
        values = signed_distance_grid(mask, grid, res_lin, res_rot, r, method, order)
        return cls(values, grid, mask, SDFParams(float(res_lin), float(res_rot), float(r), method, int(order)), dtype)

    @classmethod
    def from_space(cls, space: Any, **kwargs: Any) -> "ReachabilitySDF":
        """Build from any object with ``.mask`` (bool, ``grid.shape``) and ``.grid`` (GridSpec), e.g. a ReachabilitySpace."""
        for attr in ("mask", "grid"):
            if not hasattr(space, attr):
                raise ValueError(f"space has no '{attr}' attribute (need .mask and .grid)")
        return cls.from_mask(np.asarray(space.mask), space.grid, **kwargs)

    # -- properties ------------------------------------------------------------------------------------
    @property
    def values(self) -> NDArray[np.floating]:
        """Read-only field at the grid cells, shape ``grid.shape``."""
        return self._values

    @property
    def metric_steps(self) -> NDArray[np.float64]:
        return self._a.copy()

    def __repr__(self) -> str:
        p = self.params
        return (
            f"ReachabilitySDF(shape={tuple(self.grid.shape)}, method={p.method!r}, res_lin={p.res_lin}, "
            f"res_rot={p.res_rot:.4g}, r={p.r}, reachable={int(self.mask.sum())}/{self.mask.size})"
        )

    # -- lookup ---------------------------------------------------------------------------------------
    def query(
        self, poses: ArrayLike, return_gradient: bool = False, backend: Literal["auto", "numba", "numpy"] = "auto"
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed distance of poses in the robot base frame.

        ``poses``: N x 6 (x y z roll pitch yaw; m, rad), N x 7 (xyz + quaternion xyzw) or N x 4 x 4. Returns (N,)
        float64 in SDF units; with ``return_gradient`` also the (N, 6) gradient in SDF units per metre (x, y, z)
        and per radian (roll, pitch, yaw). 4x4 / quaternion inputs are converted to RPY with pitch in
        [-pi/2, pi/2].
        """
        from reachgrasp.rotations import as_pose6

        p = np.ascontiguousarray(as_pose6(poses), dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 6:
            raise ValueError(f"poses must be N x 6, N x 7 or N x 4 x 4, got shape {np.shape(poses)}")
        if not np.all(np.isfinite(p)):
            raise ValueError("poses contain non-finite values")
        use_numba = backend == "numba" or (backend == "auto" and HAVE_NUMBA)
        if backend == "numba" and not HAVE_NUMBA:
            raise RuntimeError("backend='numba' requested but numba is not installed")
        if backend == "auto" and not HAVE_NUMBA:
            _warn_no_numba("SDF lookup")
        shape = np.asarray(self.grid.shape, dtype=np.int64)
        mins = np.asarray(self.grid.mins, dtype=np.float64)
        steps = np.asarray(self.grid.steps, dtype=np.float64)
        per = np.asarray(self.grid.periodic, dtype=np.bool_)
        if use_numba:
            out = np.empty(len(p))
            grad = np.empty((len(p), 6)) if return_gradient else np.empty((0, 6))
            if len(p) >= SORT_MIN_QUERIES and self._flat.nbytes >= SORT_MIN_FIELD_BYTES:
                order = _xyz_bucket_order(p, mins, steps, shape)
                o_out, o_grad = np.empty(len(p)), np.empty_like(grad)
                _query_numba(self._flat, shape, mins, steps, self._a, per, _gather_rows(p, order), return_gradient, o_out, o_grad)
                _scatter_rows(o_out[:, None], order, out[:, None])
                if return_gradient:
                    _scatter_rows(o_grad, order, grad)
            else:
                _query_numba(self._flat, shape, mins, steps, self._a, per, p, return_gradient, out, grad)
        else:
            out, grad = _query_numpy(self._flat, shape, mins, steps, self._a, per, p, return_gradient)
        return (out, grad) if return_gradient else out

    def __call__(self, poses: ArrayLike) -> NDArray[np.float64]:
        return self.query(poses)  # type: ignore[return-value]

    # -- obstacles ------------------------------------------------------------------------------------
    def with_obstacles(self, obstacles: Sequence[Any], hand_radius: float = 0.0, mode: str = "paper", **kwargs: Any) -> "ReachabilitySDF":
        """New field from this field's mask with obstacles embedded (see :func:`embed_obstacles`), same settings."""
        mask = embed_obstacles(self.mask, self.grid, obstacles, hand_radius, mode, **kwargs)
        p = self.params
        return ReachabilitySDF.from_mask(mask, self.grid, p.res_lin, p.res_rot, p.r, p.method, p.order, self._values.dtype.type)  # type: ignore[arg-type]

    # -- persistence ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write a compressed .npz (values, packed mask, grid, params)."""
        path = Path(path)
        meta = {"format": _FORMAT, "grid": self.grid.to_dict(), "params": self.params.to_dict()}
        np.savez_compressed(
            path,
            values=self._values,
            mask_bits=np.packbits(self.mask.ravel()),
            meta=np.array(json.dumps(meta)),
        )
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> "ReachabilitySDF":
        """Read a file written by :meth:`save`; errors say what is wrong with the file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"SDF file not found: {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as e:
            raise ValueError(f"{path}: not a readable .npz file ({type(e).__name__})") from None
        with z:
            missing = [k for k in ("values", "mask_bits", "meta") if k not in z.files]
            if missing:
                raise ValueError(f"{path}: not a reachability SDF file (missing {missing})")
            try:
                meta = json.loads(str(z["meta"]))
                values = z["values"]
                bits = z["mask_bits"]
            except Exception as e:
                raise ValueError(f"{path}: corrupt SDF file ({e})") from None
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path}: unknown format {meta.get('format')!r}, expected {_FORMAT!r}")
        try:
            grid = GridSpec.from_dict(meta["grid"])
            mask = np.unpackbits(bits, count=grid.n_poses).astype(bool).reshape(grid.shape)
            params = SDFParams(**meta["params"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: corrupt SDF metadata ({e})") from None
        return cls(values, grid, mask, params, values.dtype.type)

    def info(self) -> dict[str, Any]:
        """Summary numbers (JSON-friendly)."""
        v = self._values
        return {
            "shape": list(self.grid.shape),
            "cells": int(v.size),
            "reachable_cells": int(self.mask.sum()),
            "grid": self.grid.to_dict(),
            "periodic": list(self.grid.periodic),
            "params": self.params.to_dict(),
            "metric_steps": self._a.tolist(),
            "dtype": str(v.dtype),
            "min": float(v.min()),
            "max": float(v.max()),
            "positive_cells": int(np.count_nonzero(v > 0)),
            "bytes": int(v.nbytes),
        }


def classify(sdf: ReachabilitySDF, poses: ArrayLike) -> NDArray[np.bool_]:
    """(N,) True where the field says reachable (value > 0)."""
    return sdf.query(poses) > 0.0  # type: ignore[operator]


# =============================================================================================================
# obstacle embedding
# =============================================================================================================
def _grid_positions(grid: GridSpec) -> NDArray[np.float64]:
    """(nx*ny*nz, 3) sample positions in C order of the first three axes."""
    xs, ys, zs = grid.axes()[:3]
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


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
    arm_collides: Callable[[NDArray[np.int64]], NDArray[np.bool_]] | None = None,
    reach: float | None = None,
    chunk: int = 65536,
) -> NDArray[np.bool_]:
    """Return a NEW reachability mask with cells blocked by obstacles set False (the input is not modified).

    ``space_or_mask``: a bool array of ``grid.shape`` or an object with ``.mask`` and ``.grid`` (then ``grid`` may be
    None). ``obstacles``: shapes from :mod:`reachgrasp.obstacles` in the robot base frame. Distances in metres.

    * ``mode="paper"``: every cell whose POSITION lies inside an obstacle grown by ``hand_radius`` becomes
      unreachable, for all orientations (tested once per unique xyz, then broadcast).
    * ``mode="hand"``: the hand's collision geometry is tested at each reachable cell's full 6-D pose. Give either
      ``hand_geometry`` = list of ``(coal.CollisionGeometry, T_ee_geom 4x4)`` in the end-effector frame, or
      ``hand_collides(T_base_ee (M,4,4)) -> (M,) bool``. Only cells whose position is within ``reach`` (m) of an
      obstacle are tested; ``reach`` defaults to the enclosing radius of ``hand_geometry`` (required with a
      callable). Cells whose position is inside an obstacle are blocked without a test. ``hand_radius`` is
      ignored.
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
        if hand_collides is None:
            if hand_geometry is None:
                raise ValueError("mode='hand' needs hand_geometry=[(coal geometry, T_ee_geom), ...] or hand_collides=callable")
            hand_collides = _coal_hand_collides(hand_geometry, obstacles)
            if reach is None:
                reach = _hand_reach(hand_geometry)
        if reach is None:
            raise ValueError("mode='hand' with a hand_collides callable needs reach= (m), the hand's enclosing radius")
        # The end-effector origin lies on the hand: a position inside an obstacle always collides (this also
        # covers mesh obstacles, which coal treats as surfaces, swallowing the whole hand).
        mask &= ~obstacle_cells(grid, obstacles)[:, :, :, None, None, None]
        cand = _candidates(mask, grid, obstacles, reach)
        from reachgrasp.rotations import pose6_to_matrix

        for s in range(0, len(cand), chunk):
            idx = cand[s : s + chunk]
            hit = np.asarray(hand_collides(pose6_to_matrix(grid.poses(idx))), dtype=bool)
            _apply(mask, idx, hit, "hand_collides")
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


def _candidates(mask: NDArray[np.bool_], grid: GridSpec, obstacles: Sequence[Any], reach: float) -> NDArray[np.int64]:
    """Flat indices of reachable cells whose position is within ``reach`` metres of an obstacle."""
    near = obstacle_cells(grid, obstacles, inflate=float(reach))
    sel = mask & near[:, :, :, None, None, None]
    return np.flatnonzero(sel.ravel())


def _apply(mask: NDArray[np.bool_], idx: NDArray[np.int64], hit: NDArray[np.bool_], name: str) -> None:
    if hit.shape != idx.shape:
        raise ValueError(f"{name} returned shape {hit.shape}, expected {idx.shape}")
    mask.reshape(-1)[idx[hit]] = False


if HAVE_NUMBA:

    @njit(cache=True)
    def sdf_value_at_transform(vals, shape, mins, steps, a, periodic, T) -> float:
        """Value of the field at one 4x4 pose ``T_base_ee``, for callers inside numba code (the planner's inner loop).

        Same result as :meth:`ReachabilitySDF.query` (value only); ``vals`` is the flat field, ``a`` the metric steps.
        """
        # RPY as reachgrasp.rotations.matrix_to_rpy (pitch in [-pi/2, pi/2], roll = 0 at gimbal lock).
        sp = -T[2, 0]
        if sp > 1.0:
            sp = 1.0
        elif sp < -1.0:
            sp = -1.0
        pitch = math.asin(sp)
        cp = math.sqrt(T[2, 1] * T[2, 1] + T[2, 2] * T[2, 2])
        if cp < 1e-9:
            roll = 0.0
            yaw = math.atan2(-T[0, 1], T[1, 1])
        else:
            roll = math.atan2(T[2, 1], T[2, 2])
            yaw = math.atan2(T[1, 0], T[0, 0])
        pose = (T[0, 3], T[1, 3], T[2, 3], roll, pitch, yaw)
        lo_i = np.empty(6, dtype=np.int64)
        hi_i = np.empty(6, dtype=np.int64)
        t = np.empty(6)
        s = 1
        strides = np.empty(6, dtype=np.int64)
        for ax in range(5, -1, -1):
            strides[ax] = s
            s *= shape[ax]
        d2 = 0.0
        for ax in range(6):
            n = shape[ax]
            x = (pose[ax] - mins[ax]) / steps[ax]
            if periodic[ax]:
                x = x - math.floor(x / n) * n
                f = math.floor(x)
                i0 = int(f)
                tt = x - f
                if i0 >= n:
                    i0 -= n
                i1 = i0 + 1
                if i1 >= n:
                    i1 -= n
                e = 0.0
            elif n == 1:
                i0 = 0
                i1 = 0
                tt = 0.0
                e = x * a[ax] if abs(x) > _EDGE_TOL else 0.0
            else:
                xc = min(max(x, 0.0), n - 1.0)
                i0 = min(int(math.floor(xc)), n - 2)
                tt = xc - i0
                i1 = i0 + 1
                dx = x - xc
                e = dx * a[ax] if abs(dx) > _EDGE_TOL else 0.0
            d2 += e * e
            lo_i[ax] = i0 * strides[ax]
            hi_i[ax] = i1 * strides[ax]
            t[ax] = tt
        v = 0.0
        l5 = lo_i[5]
        h5 = hi_i[5]
        t5 = t[5]
        for b0 in range(2):
            j0 = hi_i[0] if b0 else lo_i[0]
            w0 = t[0] if b0 else 1.0 - t[0]
            for b1 in range(2):
                j1 = j0 + (hi_i[1] if b1 else lo_i[1])
                w1 = w0 * (t[1] if b1 else 1.0 - t[1])
                for b2 in range(2):
                    j2 = j1 + (hi_i[2] if b2 else lo_i[2])
                    w2 = w1 * (t[2] if b2 else 1.0 - t[2])
                    for b3 in range(2):
                        j3 = j2 + (hi_i[3] if b3 else lo_i[3])
                        w3 = w2 * (t[3] if b3 else 1.0 - t[3])
                        for b4 in range(2):
                            j4 = j3 + (hi_i[4] if b4 else lo_i[4])
                            w4 = w3 * (t[4] if b4 else 1.0 - t[4])
                            v += w4 * ((1.0 - t5) * vals[j4 + l5] + t5 * vals[j4 + h5])
        if d2 > 0.0:
            return min(v, 0.0) - math.sqrt(d2)
        return v
