"""Numba kernels (with numpy twins) behind :mod:`reachgrasp.reachability.sdf`: exact EDT, 6-D lookup, cell order.

Conventions (metric, sign, half-cell rule, outside-the-grid value) are documented in
:mod:`reachgrasp.reachability.sdf`; this module holds only the array code. Kernels take plain arrays: ``vals`` the
flat C-order field, ``shape`` (6,) int64, ``mins``/``steps`` (6,) float64 (grid box, m / rad), ``a`` (6,) float64
the metric step of each axis (SDF units per step), ``periodic`` (6,) bool.

Non-finite input: every kernel that turns a float into an array index checks ``isfinite`` first and clips the
index into range. A pose with a NaN/inf coordinate reads ``-inf`` (the limit of the outside-the-grid rule),
with gradient 0; finite poses however far away stay in range (huge angles wrap to a valid cell).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

try:  # numba is optional: without it the numpy routes below are used (slower, same results).
    import numba
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None
    HAVE_NUMBA = False

_BIG = 1e30  # "no feature yet" in squared-distance arrays
_BRUTE_MAX_N = 8  # lines this short use a direct O(n^2) minimum (less overhead than the envelope)
_EDGE_TOL = 1e-9  # grid-index units: a pose this close to the box counts as on it (float noise in poses())


# =============================================================================================================
# exact EDT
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
    """Exact signed distance at every cell of a non-degenerate mask (positive reachable), float64, mask.shape."""
    # d_in: reachable cells' distance to the nearest unreachable voxel; d_out: the reverse.
    if use_numba:
        d_in, d_out = _sq_edt_numba(~mask, a, periodic)
    else:
        d_in, d_out = _sq_edt_numpy(~mask, a, periodic), _sq_edt_numpy(mask, a, periodic)
    return np.where(mask, np.sqrt(d_in), -np.sqrt(d_out))



# =============================================================================================================
# lookup: 6-D multilinear interpolation
# =============================================================================================================
if HAVE_NUMBA:

    @njit(inline="always")
    def _axis_cell(x, n, periodic, a_ax):  # pragma: no cover - compiled
        """Corner indices along one axis for the grid-index coordinate ``x = (u - min) / step``.

        Returns ``(i0, i1, t, e)``: the two corner indices, the weight ``t`` of ``i1``, and the signed metric distance
        ``e`` (SDF units) of ``x`` beyond the box on a non-periodic axis (0 inside). The indices are in ``[0, n)``
        for ANY float ``x``, NaN and inf included (the comparisons are written so NaN falls to index 0); the
        value for a non-finite ``x`` is meaningless, so callers flag those themselves.
        """
        if periodic:
            x = x - math.floor(x / n) * n
            if not (x >= 0.0 and x < n):  # NaN/inf; rounding to n or to a subnormal below 0; huge angles
                x = 0.0
            f = math.floor(x)
            i0 = int(f)
            tt = x - f
            i1 = i0 + 1
            if i1 >= n:
                i1 -= n
            e = 0.0
        elif n == 1:
            i0 = 0
            i1 = 0
            tt = 0.0
            e = x * a_ax if abs(x) > _EDGE_TOL else 0.0
        else:
            xc = x if x > 0.0 else 0.0  # clamp into [0, n - 1]; NaN -> 0
            if xc > n - 1.0:
                xc = n - 1.0
            i0 = min(int(math.floor(xc)), n - 2)
            tt = xc - i0
            i1 = i0 + 1
            dx = x - xc
            e = dx * a_ax if abs(dx) > _EDGE_TOL else 0.0
        return i0, i1, tt, e

    @njit(inline="always")
    def _corners(vals, lo_i, hi_i, t):  # pragma: no cover - compiled
        """Multilinear value over the 64 corners: ``lo_i``/``hi_i`` (6,) flat offsets of the corners, ``t`` (6,) weights.

        Nested over the first five axes, the last (contiguous) axis as one lerp; accumulates in float64.
        """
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
        return v

    @njit(inline="always")
    def _corners_grad(vals, lo_i, hi_i, t, gv, dw):  # pragma: no cover - compiled
        """As :func:`_corners`, also writing d(value)/d(t_ax) into ``gv`` (6,); ``dw`` is (4, 4) scratch."""
        # Same nesting, carrying d(weight)/dt_j for the axes already fixed (dw[level, j]).
        v = 0.0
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
        return v

    @njit(parallel=True, cache=True, fastmath=False)
    def _query_numba(vals, shape, mins, steps, a, periodic, poses, want_grad, out, grad):  # pragma: no cover
        """Values (and gradients, per m / rad) of (N, 6) poses into ``out`` (N,) and ``grad`` (N, 6), in parallel."""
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
                nonfinite = False
                for ax in range(6):
                    x = (poses[q, ax] - mins[ax]) / steps[ax]
                    nonfinite |= (x - x) != 0.0  # NaN for NaN/inf (no fastmath); no branch in the axis loop
                    i0, i1, tt, e = _axis_cell(x, shape[ax], periodic[ax], a[ax])
                    ex[ax] = e
                    d2 += e * e
                    lo_i[ax] = i0 * strides[ax]
                    hi_i[ax] = i1 * strides[ax]
                    t[ax] = tt
                if nonfinite:
                    out[q] = -np.inf
                    if want_grad:
                        for ax in range(6):
                            grad[q, ax] = 0.0
                    continue
                if want_grad:
                    v = _corners_grad(vals, lo_i, hi_i, t, gv, dw)
                else:
                    v = _corners(vals, lo_i, hi_i, t)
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
    def sdf_value_at_transform(vals, shape, mins, steps, a, periodic, T) -> float:  # pragma: no cover - compiled
        """Value of the field at one 4x4 pose ``T_base_ee``, for callers inside numba code (the planner's inner loop).

        Same result as :meth:`ReachabilitySDF.query` (value only); ``vals`` is the flat field, ``a`` the metric steps.
        A non-finite entry in ``T[:3, :4]`` gives ``-inf``.
        """
        z = 0.0
        for r in range(3):
            for c in range(4):
                z += T[r, c] * 0.0  # NaN once any entry is NaN/inf
        if z != 0.0:
            return -np.inf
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
        nonfinite = False
        for ax in range(6):
            x = (pose[ax] - mins[ax]) / steps[ax]
            nonfinite |= (x - x) != 0.0  # overflow of a huge coordinate
            i0, i1, tt, e = _axis_cell(x, shape[ax], periodic[ax], a[ax])
            d2 += e * e
            lo_i[ax] = i0 * strides[ax]
            hi_i[ax] = i1 * strides[ax]
            t[ax] = tt
        if nonfinite:
            return -np.inf
        v = _corners(vals, lo_i, hi_i, t)
        if d2 > 0.0:
            return min(v, 0.0) - math.sqrt(d2)
        return v

    @njit(cache=True)
    def _xyz_bucket_order(poses, mins, steps, shape):  # pragma: no cover
        """Permutation grouping poses by their (x, y, z) grid cell (counting sort, O(N)); NaN counts as cell 0."""
        N = poses.shape[0]
        key = np.empty(N, dtype=np.int64)
        nk = shape[0] * shape[1] * shape[2]
        cnt = np.zeros(nk + 1, dtype=np.int64)
        for i in range(N):
            k = 0
            for ax in range(3):
                x = (poses[i, ax] - mins[ax]) / steps[ax]
                j = 0  # below the box and NaN
                if x >= shape[ax] - 1:  # also +inf
                    j = shape[ax] - 1
                elif x > 0.0:
                    j = int(math.floor(x))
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


def _query_numpy(vals, shape, mins, steps, a, periodic, poses, want_grad):
    """Vectorised twin of :func:`_query_numba` (loop over the 64 corners); returns ``(out (N,), grad (N, 6) | None)``."""
    shape = np.asarray(shape)
    N = len(poses)
    strides = np.array([int(np.prod(shape[ax + 1 :])) for ax in range(6)], dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        x = (poses - mins) / steps
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.any():
        x = np.where(bad[:, None], 0.0, x)  # any in-range cell; the rows are overwritten below
    lo = np.empty((N, 6), np.int64)
    hi = np.empty((N, 6), np.int64)
    t = np.zeros((N, 6))
    ex = np.zeros((N, 6))
    for ax in range(6):
        n = int(shape[ax])
        xa = x[:, ax]
        if periodic[ax]:
            xa = np.mod(xa, n)  # in [0, n]: fmod is exact, only the +n of a tiny negative rounds to n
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
    with np.errstate(over="ignore"):
        d = np.sqrt(np.sum(ex * ex, axis=1))
    outside = d > 0
    out = np.where(outside, np.minimum(v, 0.0) - d, v)
    out[bad] = -np.inf
    grad = None
    if want_grad:
        keep = ~outside[:, None] | ((v < 0)[:, None] & (ex == 0))
        safe = np.where(outside, d, 1.0)[:, None]
        with np.errstate(invalid="ignore"):
            grad = (np.where(keep, gv, 0.0) - np.where(outside[:, None], ex * a / safe, 0.0)) / steps
        grad[bad] = 0.0
    return out, grad
