"""Oriented-box overlap tests (numba): a conservative filter in front of the exact collision checks (every geometry
lies inside its posed local AABB, so boxes that do not overlap rule the pair out)."""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["obb_filter", "obb_overlap", "world_box"]


@nb.njit(cache=True)
def world_box(box, T, cw, hw) -> None:
    """World AABB of a local box ``box`` (2, 3) (min, max corners) posed by ``T`` (4, 4): centre into ``cw`` (3,), half
    extents into ``hw`` (3,)."""
    for a in range(3):
        c = 0.0
        h = 0.0
        for b in range(3):
            lc = 0.5 * (box[0, b] + box[1, b])
            lh = 0.5 * (box[1, b] - box[0, b])
            c += T[a, b] * lc
            h += abs(T[a, b]) * lh
        cw[a] = c + T[a, 3]
        hw[a] = h


@nb.njit(cache=True)
def obb_overlap(Ra, ca, ha, Rb, cb, hb) -> bool:
    """Separating-axis test of two oriented boxes (rotation columns = box axes, centre, half extents)."""
    R = np.empty((3, 3))
    AR = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Ra[k, i] * Rb[k, j]
            R[i, j] = s
            AR[i, j] = abs(s) + 1e-9
    d0 = cb[0] - ca[0]
    d1 = cb[1] - ca[1]
    d2 = cb[2] - ca[2]
    t = np.empty(3)
    for i in range(3):
        t[i] = d0 * Ra[0, i] + d1 * Ra[1, i] + d2 * Ra[2, i]
    for i in range(3):  # axes of A
        if abs(t[i]) > ha[i] + hb[0] * AR[i, 0] + hb[1] * AR[i, 1] + hb[2] * AR[i, 2]:
            return False
    for j in range(3):  # axes of B
        tb = t[0] * R[0, j] + t[1] * R[1, j] + t[2] * R[2, j]
        if abs(tb) > ha[0] * AR[0, j] + ha[1] * AR[1, j] + ha[2] * AR[2, j] + hb[j]:
            return False
    for i in range(3):  # cross products A_i x B_j
        i1 = (i + 1) % 3
        i2 = (i + 2) % 3
        for j in range(3):
            j1 = (j + 1) % 3
            j2 = (j + 2) % 3
            ra = ha[i1] * AR[i2, j] + ha[i2] * AR[i1, j]
            rb = hb[j1] * AR[i, j2] + hb[j2] * AR[i, j1]
            if abs(t[i2] * R[i1, j] - t[i1] * R[i2, j]) > ra + rb:
                return False
    return True


@nb.njit(cache=True)
def obb_filter(T_wg, aabb, bR, bc, bh, pairs, n):
    """Keep the AABB-overlap pairs whose oriented boxes overlap too; returns the new count."""
    m = 0
    ca = np.empty(3)
    ha = np.empty(3)
    for k in range(n):
        g = pairs[k, 0]
        b = pairs[k, 1]
        for i in range(3):
            lc = 0.5 * (aabb[g, 0, i] + aabb[g, 1, i])
            ha[i] = 0.5 * (aabb[g, 1, i] - aabb[g, 0, i])
            ca[i] = lc
        cw = np.empty(3)
        for i in range(3):
            cw[i] = T_wg[g, i, 0] * ca[0] + T_wg[g, i, 1] * ca[1] + T_wg[g, i, 2] * ca[2] + T_wg[g, i, 3]
        if obb_overlap(T_wg[g, :3, :3], cw, ha, bR[b], bc[b], bh[b]):
            pairs[m, 0] = g
            pairs[m, 1] = b
            m += 1
    return m
