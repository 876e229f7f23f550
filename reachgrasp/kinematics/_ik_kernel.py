"""Compiled (numba) per-target Levenberg-Marquardt loop: the same algorithm as ``IKSolver.lm_numpy``.

Per target and iteration: FK + geometric Jacobian of the aligned chain (see :mod:`reachgrasp.kinematics.chain`),
error ``[p_t - p; log3(R_t R^T)]`` in the base frame, ``dq = J^T (J J^T + lambda I)^-1 e`` by a 6x6
Cholesky solve, limit-aware step (joints pushed past a limit stop there, the others re-solve the
rest), step acceptance with adaptive ``mu``. Loops over targets serially (processes give parallelism).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _fkj(F_R, F_p, pris, order, tip_R, tip_p, q, Ree, pee, J, want_j, R, p, zs, os, Rn):
    n = F_R.shape[0]
    for i in range(3):
        p[i] = 0.0
        for j in range(3):
            R[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        qk = q[order[k]]
        for i in range(3):
            p[i] += R[i, 0] * F_p[k, 0] + R[i, 1] * F_p[k, 1] + R[i, 2] * F_p[k, 2]
        for i in range(3):
            for j in range(3):
                Rn[i, j] = R[i, 0] * F_R[k, 0, j] + R[i, 1] * F_R[k, 1, j] + R[i, 2] * F_R[k, 2, j]
        if pris[k]:
            for i in range(3):
                R[i, 0], R[i, 1], R[i, 2] = Rn[i, 0], Rn[i, 1], Rn[i, 2]
                p[i] += Rn[i, 2] * qk
        else:
            c, s = math.cos(qk), math.sin(qk)
            for i in range(3):
                x, y = Rn[i, 0], Rn[i, 1]
                R[i, 0] = c * x + s * y
                R[i, 1] = c * y - s * x
                R[i, 2] = Rn[i, 2]
        for i in range(3):
            zs[k, i] = R[i, 2]
            os[k, i] = p[i]
    for i in range(3):
        pee[i] = p[i] + R[i, 0] * tip_p[0] + R[i, 1] * tip_p[1] + R[i, 2] * tip_p[2]
        for j in range(3):
            Ree[i, j] = R[i, 0] * tip_R[0, j] + R[i, 1] * tip_R[1, j] + R[i, 2] * tip_R[2, j]
    if want_j:
        for k in range(n):
            c = order[k]
            z0, z1, z2 = zs[k, 0], zs[k, 1], zs[k, 2]
            if pris[k]:
                J[0, c], J[1, c], J[2, c] = z0, z1, z2
                J[3, c] = 0.0
                J[4, c] = 0.0
                J[5, c] = 0.0
            else:
                d0, d1, d2 = pee[0] - os[k, 0], pee[1] - os[k, 1], pee[2] - os[k, 2]
                J[0, c] = z1 * d2 - z2 * d1
                J[1, c] = z2 * d0 - z0 * d2
                J[2, c] = z0 * d1 - z1 * d0
                J[3, c], J[4, c], J[5, c] = z0, z1, z2


@njit(cache=True)
def _err(Rt, pt, R, p, e, M, a):
    """e = [pt - p; log3(Rt R^T)]; returns 0.5 |e|^2."""
    for i in range(3):
        e[i] = pt[i] - p[i]
    for i in range(3):
        for j in range(3):
            M[i, j] = Rt[i, 0] * R[j, 0] + Rt[i, 1] * R[j, 1] + Rt[i, 2] * R[j, 2]
    w0 = 0.5 * (M[2, 1] - M[1, 2])
    w1 = 0.5 * (M[0, 2] - M[2, 0])
    w2 = 0.5 * (M[1, 0] - M[0, 1])
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    s = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    th = math.atan2(s, c)
    if c < -0.999:
        # Near pi: axis from the diagonal, signs from the symmetric part, orientation from w.
        for i in range(3):
            a[i] = math.sqrt(max((M[i, i] - c) / (1.0 - c), 0.0))
        im = 0
        for i in range(1, 3):
            if a[i] > a[im]:
                im = i
        for j in range(3):
            if j != im and M[im, j] + M[j, im] < 0:
                a[j] = -a[j]
        if a[0] * w0 + a[1] * w1 + a[2] * w2 < 0:
            a[0], a[1], a[2] = -a[0], -a[1], -a[2]
        e[3], e[4], e[5] = a[0] * th, a[1] * th, a[2] * th
    else:
        k = th / s if s > 1e-9 else 1.0 + th * th / 6.0
        e[3], e[4], e[5] = w0 * k, w1 * k, w2 * k
    E = 0.0
    for i in range(6):
        E += e[i] * e[i]
    return 0.5 * E


@njit(cache=True)
def _dls(J, e, lam, free, dq, A, L, y):
    """dq = Jf^T (Jf Jf^T + lam I)^-1 e with Jf = J restricted to columns where free; 6x6 Cholesky."""
    n = J.shape[1]
    for i in range(6):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                if free[k]:
                    s += J[i, k] * J[j, k]
            A[i, j] = s
    for i in range(6):
        A[i, i] += lam
    for i in range(6):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(max(s, 1e-300))
            else:
                L[i, j] = s / L[j, j]
    for i in range(6):
        s = e[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    for k in range(n):
        if free[k]:
            s = 0.0
            for i in range(6):
                s += J[i, k] * y[i]
            dq[k] = s
        else:
            dq[k] = 0.0


@njit(cache=True)
def lm_batch(F_R, F_p, pris, order, tip_R, tip_p, lo, hi, limited, cont, Rt, pt, q0,
             max_iter, tol_pos, tol_rot, damping, stall_every, stall_ratio):
    """LM from q0 (N, n) to targets (Rt (N,3,3), pt (N,3)). Returns (q, converged, pose-iterations)."""
    N, n = q0.shape
    q_out = q0.copy()
    conv = np.zeros(N, np.bool_)
    total = 0
    J = np.empty((6, n))
    Jn = np.empty((6, n))
    e = np.empty(6)
    en = np.empty(6)
    e2 = np.empty(6)
    R = np.empty((3, 3))
    p = np.empty(3)
    q = np.empty(n)
    qn = np.empty(n)
    dq = np.empty(n)
    free = np.ones(n, np.bool_)
    allfree = np.ones(n, np.bool_)
    Rw, pw, zs, os, Rn = np.empty((3, 3)), np.empty(3), np.empty((n, 3)), np.empty((n, 3)), np.empty((3, 3))
    M, av = np.empty((3, 3)), np.empty(3)
    A, L, y = np.empty((6, 6)), np.zeros((6, 6)), np.empty(6)
    tp2, tr2 = tol_pos * tol_pos, tol_rot * tol_rot
    two_pi = 2.0 * math.pi
    for t in range(N):
        for k in range(n):
            v = q0[t, k]
            if limited[k]:
                v = min(hi[k], max(lo[k], v))
            q[k] = v
        _fkj(F_R, F_p, pris, order, tip_R, tip_p, q, R, p, J, True, Rw, pw, zs, os, Rn)
        E = _err(Rt[t], pt[t], R, p, e, M, av)
        E_check = E
        mu = 1.0
        done = False
        for it in range(max_iter + 1):
            if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < tp2 and e[3] * e[3] + e[4] * e[4] + e[5] * e[5] < tr2:
                done = True
                break
            if it == max_iter:
                break
            if it > 0 and it % stall_every == 0:
                if E > stall_ratio * E_check:
                    break
                E_check = E
            total += 1
            lam = mu * E + damping
            _dls(J, e, lam, allfree, dq, A, L, y)
            over = False
            for k in range(n):
                qn[k] = q[k] + dq[k]
                free[k] = True
                if limited[k] and (qn[k] > hi[k] or qn[k] < lo[k]):
                    over = True
                    free[k] = False
            if over:
                # Joints past a limit stop at it; the free joints solve the remaining error.
                for i in range(6):
                    e2[i] = e[i]
                for k in range(n):
                    if not free[k]:
                        fixed = min(hi[k], max(lo[k], qn[k])) - q[k]
                        for i in range(6):
                            e2[i] -= J[i, k] * fixed
                        qn[k] = q[k] + fixed
                _dls(J, e2, lam, free, dq, A, L, y)
                for k in range(n):
                    if free[k]:
                        qn[k] = q[k] + dq[k]
                        if limited[k]:
                            qn[k] = min(hi[k], max(lo[k], qn[k]))
            for k in range(n):
                if cont[k]:
                    qn[k] = (qn[k] + math.pi) % two_pi - math.pi
            _fkj(F_R, F_p, pris, order, tip_R, tip_p, qn, R, p, Jn, True, Rw, pw, zs, os, Rn)
            En = _err(Rt[t], pt[t], R, p, en, M, av)
            if En < E:
                E = En
                for k in range(n):
                    q[k] = qn[k]
                for i in range(6):
                    e[i] = en[i]
                    for k in range(n):
                        J[i, k] = Jn[i, k]
                mu = max(mu * 0.3, 1e-3)
            else:
                mu = min(mu * 4.0, 1e4)
        for k in range(n):
            q_out[t, k] = q[k]
        conv[t] = done
    return q_out, conv, total
