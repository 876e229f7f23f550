"""Batched collision-free inverse kinematics for the planning chain (numpy, many targets at once).

Targets are ee poses in the robot base frame (``T_base_ee``): N x 4 x 4, N x 6 (x y z roll pitch
yaw, RPY as in :mod:`reachgrasp.rotations`) or N x 7 (x y z qx qy qz qw). Metres and radians.

Method (per round, all unsolved targets at once):

* reach test: the wrist point (the last joint's origin, fixed in the ee frame) must lie within
  the triangle-inequality reach of the first joint, else ``OUT_OF_REACH`` with no iteration;
* Levenberg-Marquardt on the 6-D error ``[p_t - p; log3(R_t R^T)]`` (base frame) with batched
  6x6 solves ``dq = J^T (J J^T + lambda I)^-1 e``, ``lambda = mu * E + w`` (Sugihara), per-target
  step acceptance, and active-set compaction (converged / stalled targets leave the batch);
* joint limits are handled in the step, not by clipping afterwards: a joint the step would push
  past its limit is set to the limit and the other joints re-solve the remaining error;
  continuous joints have no limits and are wrapped into [-pi, pi);
* restarts only for unconverged or colliding targets: first the caller's seeds (e.g. an
  already-solved neighbouring grid cell), then random configurations (seeded, deterministic).

Every returned solution is re-checked: FK (within ``accept_pos`` m and ``accept_rot`` rad),
joint limits, self-collision and collision with the static environment (``robot.environment``).
"""

from __future__ import annotations

import hashlib
import json
import weakref
from dataclasses import asdict, dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.kinematics.collision import ENV, SELF, CollisionChecker, checker_for
from reachgrasp.kinematics.chain import Chain, chain_of, fk_jacobian, fk_rotation_position, reach_bounds
from reachgrasp.rotations import as_transforms

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot

__all__ = [
    "Reason",
    "IKSettings",
    "IKResult",
    "IKSolver",
    "solve_ik",
    "ik_one",
    "arm_collides",
    "pose_errors",
]


class Reason(IntEnum):
    """Why a target has (no) solution. Stored as int8."""

    OK = 0
    NO_IK = 1  # no converged solution from any start
    SELF_COLLISION = 2  # converged solutions all collide with the robot itself
    ENV_COLLISION = 3  # converged solutions all collide with the static environment
    OUT_OF_REACH = 4  # rejected by the reach test (no iteration spent)


@dataclass(frozen=True)
class IKSettings:
    """Solver settings (m, rad). ``hash`` keys cached reachability chunks."""

    max_iter: int = 40  # LM iterations per start
    restarts: int = 6  # random starts after the deterministic ones (more add <0.1 % on the Fetch grid)
    tol_pos: float = 1e-7  # convergence (m)
    tol_rot: float = 1e-6  # convergence (rad)
    accept_pos: float = 1e-3  # a solution counts if FK is within this (m) ...
    accept_rot: float = 1e-2  # ... and this (rad) of the target
    damping: float = 1e-6  # w in lambda = mu * E + w
    stall_every: int = 8  # give up a start if E did not drop by stall_ratio over this many iterations
    stall_ratio: float = 0.5
    seed: int = 0
    backend: str = "numba"  # "numba" (compiled per-target loop) or "numpy" (vectorised across targets)

    def __post_init__(self) -> None:
        if self.backend not in ("numba", "numpy"):
            raise ValueError(f"IKSettings.backend must be 'numba' or 'numpy', got {self.backend!r}")
        if self.max_iter < 1 or self.restarts < 0 or self.stall_every < 1:
            raise ValueError("IKSettings: max_iter >= 1, restarts >= 0, stall_every >= 1 required")

    @property
    def hash(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class IKResult:
    """Per-target IK outcome. ``q`` holds joint values (config order; NaN where failed).

    ``pos_err`` (m) / ``rot_err`` (rad) are the FK errors of ``q`` (NaN where failed).
    """

    success: NDArray[np.bool_]
    q: NDArray[np.float64]
    reason: NDArray[np.int8]
    pos_err: NDArray[np.float64]
    rot_err: NDArray[np.float64]
    n_iterations: int = 0  # total pose-iterations spent (for benchmarks)

    def __len__(self) -> int:
        return len(self.success)

    @classmethod
    def empty(cls, n: int, n_dof: int) -> "IKResult":
        return cls(
            success=np.zeros(n, bool),
            q=np.full((n, n_dof), np.nan),
            reason=np.full(n, Reason.NO_IK, dtype=np.int8),
            pos_err=np.full(n, np.nan),
            rot_err=np.full(n, np.nan),
        )


@dataclass(frozen=True)
class OneIK:
    """Result of :func:`ik_one`: ``q`` is None unless ``success``."""

    success: bool
    q: NDArray[np.float64] | None
    reason: Reason
    pos_err: float
    rot_err: float


# -- small batched helpers -----------------------------------------------------------------------
def _log3(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3, 3) rotations -> (N, 3) rotation vectors (axis * angle), robust near 0 and pi."""
    w = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    c = np.clip(0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0), -1.0, 1.0)
    s = np.linalg.norm(w, axis=1)
    th = np.arctan2(s, c)
    k = np.where(s > 1e-9, th / np.maximum(s, 1e-300), 1.0 + th * th / 6.0)
    out = w * k[:, None]
    near_pi = c < -0.999
    if np.any(near_pi):
        Rn = R[near_pi]
        cn, thn = c[near_pi], th[near_pi]
        d = np.stack([Rn[:, 0, 0], Rn[:, 1, 1], Rn[:, 2, 2]], axis=1)
        a = np.sqrt(np.maximum((d - cn[:, None]) / (1.0 - cn[:, None]), 0.0))
        # Signs relative to the largest component, from the symmetric off-diagonal terms.
        i = np.argmax(a, axis=1)
        S = Rn + np.swapaxes(Rn, 1, 2)
        row = S[np.arange(len(i)), i]  # (n, 3): 2 * (1 - c) a_i a_j for j != i
        sign = np.where(row >= 0, 1.0, -1.0)
        sign[np.arange(len(i)), i] = 1.0
        a = a * sign
        wn = w[near_pi]
        # Orientation from the antisymmetric part where it is still informative.
        flip = np.einsum("ij,ij->i", a, wn) < 0
        a[flip] *= -1.0
        out[near_pi] = a * thn[:, None]
    return out


def _errors(
    Rt: NDArray[np.float64], pt: NDArray[np.float64], R: NDArray[np.float64], p: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, 6) error [p_t - p; log3(R_t R^T)] in the base frame."""
    e = np.empty((len(p), 6))
    e[:, :3] = pt - p
    e[:, 3:] = _log3(Rt @ np.swapaxes(R, 1, 2))
    return e


def pose_errors(robot: "Robot", theta: ArrayLike, targets: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """FK position (m) and rotation (rad) errors of joint values against target poses."""
    T = as_transforms(targets)
    R, p = fk_rotation_position(robot, theta)
    e = _errors(T[:, :3, :3], T[:, :3, 3], R, p)
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _dls(J: NDArray[np.float64], e: NDArray[np.float64], lam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched damped least squares: J^T (J J^T + lam I)^-1 e, J (n, 6, d), e (n, 6)."""
    A = J @ np.swapaxes(J, 1, 2)
    A[:, np.arange(6), np.arange(6)] += lam[:, None]
    y = np.linalg.solve(A, e[:, :, None])
    return (np.swapaxes(J, 1, 2) @ y)[:, :, 0]


# -- the solver --------------------------------------------------------------------------------
class IKSolver:
    """Collision-free batched IK for one robot (chain, limits, reach test and collision checker built once)."""

    def __init__(
        self, robot: "Robot", settings: IKSettings | None = None, obstacles: Sequence[Any] | None = None
    ) -> None:
        self.robot = robot
        self.settings = settings or IKSettings()
        self.chain: Chain = chain_of(robot)
        self.lower = robot.lower.copy()
        self.upper = robot.upper.copy()
        self.continuous = ~np.isfinite(self.lower) | ~np.isfinite(self.upper)
        self.limited = ~self.continuous
        self._reach = reach_bounds(robot)
        self.checker: CollisionChecker = checker_for(robot) if obstacles is None else CollisionChecker(robot, obstacles)
        self.n_dof = robot.n_dof

    # -- seeds ---------------------------------------------------------------------------------
    def random_seeds(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """(n, n_dof) uniform in the limits; continuous joints uniform in [-pi, pi)."""
        lo = np.where(self.continuous, -np.pi, self.lower)
        hi = np.where(self.continuous, np.pi, self.upper)
        return lo + (hi - lo) * rng.random((n, self.n_dof))

    def mid_seed(self) -> NDArray[np.float64]:
        """Middle of the joint ranges (0 for continuous joints)."""
        return np.where(self.continuous, 0.0, 0.5 * (np.nan_to_num(self.lower) + np.nan_to_num(self.upper)))

    # -- reach test ----------------------------------------------------------------------------
    def in_reach(self, T: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N, 4, 4) targets -> (N,) False where the wrist point is provably out of reach."""
        a, b, w_ee, radius = self._reach
        w = T[:, :3, 3] + T[:, :3, :3] @ w_ee
        ab = b - a
        L2 = float(ab @ ab)
        t = np.clip(((w - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(w))
        d = np.linalg.norm(w - (a + t[:, None] * ab), axis=1)
        return d <= radius + 1e-9

    # -- one LM run from given starts ----------------------------------------------------------
    def lm(
        self, T: NDArray[np.float64], q0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], int]:
        """Run LM from ``q0`` (N, n_dof) towards ``T`` (N, 4, 4). Returns (q, converged, pose-iterations)."""
        if self.settings.backend == "numpy":
            return self.lm_numpy(T, q0)
        from reachgrasp.kinematics._ik_kernel import lm_batch

        s, ch = self.settings, self.chain
        q, conv, n_it = lm_batch(
            ch.F_R, ch.F_p, ch.prismatic, ch.order, ch.tip_R, ch.tip_p,
            np.nan_to_num(self.lower), np.nan_to_num(self.upper), self.limited, self.continuous,
            np.ascontiguousarray(T[:, :3, :3]), np.ascontiguousarray(T[:, :3, 3]),
            np.ascontiguousarray(q0, dtype=np.float64),
            s.max_iter, s.tol_pos, s.tol_rot, s.damping, s.stall_every, s.stall_ratio,
        )  # fmt: skip
        return q, conv, int(n_it)

    def lm_numpy(
        self, T: NDArray[np.float64], q0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], int]:
        """The same LM, vectorised across targets in numpy (active-set compaction)."""
        s = self.settings
        ch = self.chain
        N = len(q0)
        q_out = q0.copy()
        conv_out = np.zeros(N, bool)
        if N == 0:
            return q_out, conv_out, 0
        lo, hi, lim, cont = self.lower, self.upper, self.limited, self.continuous
        idx = np.arange(N)
        Rt, pt = T[:, :3, :3], T[:, :3, 3]
        q = q0.copy()
        q[:, lim] = np.clip(q[:, lim], lo[lim], hi[lim])
        R, p, J = fk_jacobian(ch, q)
        e = _errors(Rt, pt, R, p)
        E = 0.5 * np.einsum("ij,ij->i", e, e)
        mu = np.ones(N)
        E_check = E.copy()
        tol_p2, tol_r2 = s.tol_pos**2, s.tol_rot**2
        n_it = 0
        for it in range(s.max_iter + 1):
            done = (np.einsum("ij,ij->i", e[:, :3], e[:, :3]) < tol_p2) & (
                np.einsum("ij,ij->i", e[:, 3:], e[:, 3:]) < tol_r2
            )
            leave = done.copy()
            if it and it % s.stall_every == 0:
                leave |= E > s.stall_ratio * E_check
                E_check = E.copy()
            if it == s.max_iter:
                leave[:] = True
            if leave.any():
                q_out[idx[leave]] = q[leave]
                conv_out[idx[done]] = True
                keep = ~leave
                if not keep.any():
                    break
                idx, q, e, E, J, mu, E_check = idx[keep], q[keep], e[keep], E[keep], J[keep], mu[keep], E_check[keep]
                Rt_a, pt_a = Rt[idx], pt[idx]
            elif it == 0:
                Rt_a, pt_a = Rt, pt
            n_it += len(idx)
            lam = mu * E + s.damping
            dq = _dls(J, e, lam)
            qn = q + dq
            over = lim & ((qn > hi) | (qn < lo))
            rows = np.flatnonzero(over.any(axis=1))
            if len(rows):
                # Joints pushed past a limit stop at it; the others solve the rest of the error.
                ov = over[rows]
                step_fixed = np.where(ov, np.clip(qn[rows], lo, hi) - q[rows], 0.0)
                Jr = J[rows]
                e2 = e[rows] - (Jr @ step_fixed[:, :, None])[:, :, 0]
                Jf = Jr * (~ov)[:, None, :]
                dq2 = _dls(Jf, e2, lam[rows]) + step_fixed
                qn[rows] = q[rows] + dq2
                qn[:, lim] = np.clip(qn[:, lim], lo[lim], hi[lim])
            qn[:, cont] = _wrap(qn[:, cont])
            Rn, pn, Jn = fk_jacobian(ch, qn)
            en = _errors(Rt_a, pt_a, Rn, pn)
            En = 0.5 * np.einsum("ij,ij->i", en, en)
            acc = En < E
            q[acc], e[acc], E[acc], J[acc] = qn[acc], en[acc], En[acc], Jn[acc]
            mu = np.where(acc, np.maximum(mu * 0.3, 1e-3), np.minimum(mu * 4.0, 1e4))
        return q_out, conv_out, n_it

    # -- verification --------------------------------------------------------------------------
    def verify(
        self, T: NDArray[np.float64], q: NDArray[np.float64]
    ) -> tuple[NDArray[np.int8], NDArray[np.float64], NDArray[np.float64]]:
        """Full check of candidate solutions: (reason, pos_err, rot_err). Reason OK only if all checks pass."""
        s = self.settings
        R, p = fk_rotation_position(self.chain, q)
        e = _errors(T[:, :3, :3], T[:, :3, 3], R, p)
        pe, re = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
        reason = np.full(len(q), Reason.NO_IK, dtype=np.int8)
        ok = (pe <= s.accept_pos) & (re <= s.accept_rot) & np.all(np.isfinite(q), axis=1)
        ok &= self.robot.within_limits(np.where(self.continuous, 0.0, q), tol=1e-9)
        cand = np.flatnonzero(ok)
        coll = self.checker.classify(q[cand])
        reason[cand] = np.where(coll == SELF, Reason.SELF_COLLISION, np.where(coll == ENV, Reason.ENV_COLLISION, Reason.OK))
        return reason, pe, re

    # -- rounds --------------------------------------------------------------------------------
    def attempt(self, T: NDArray[np.float64], seeds: NDArray[np.float64], res: IKResult, idx: NDArray[np.int64]) -> None:
        """One round for targets ``idx`` (unsolved ones) from ``seeds`` (len(idx), n_dof); updates ``res`` in place."""
        if len(idx) == 0:
            return
        q, conv, n_it = self.lm(T[idx], seeds)
        res.n_iterations += n_it
        ci = idx[conv]
        if len(ci) == 0:
            return
        reason, pe, re = self.verify(T[ci], q[conv])
        good = reason == Reason.OK
        g = ci[good]
        res.success[g] = True
        res.q[g] = q[conv][good]
        res.pos_err[g], res.rot_err[g] = pe[good], re[good]
        res.reason[g] = Reason.OK
        # A collision verdict is more informative than NO_IK: IK exists there.
        coll = np.isin(reason, (Reason.SELF_COLLISION, Reason.ENV_COLLISION))
        res.reason[ci[coll]] = reason[coll]

    def solve(
        self,
        targets: ArrayLike,
        seeds: ArrayLike | None = None,
        rng: np.random.Generator | None = None,
        restarts: int | None = None,
    ) -> IKResult:
        """Solve all targets. ``seeds``: (n_dof,), (N, n_dof) or (K, N, n_dof) starts tried first
        (NaN rows are skipped); then the mid-range start; then up to ``restarts`` random starts
        for targets still unsolved."""
        T = as_transforms(targets)
        N = len(T)
        res = IKResult.empty(N, self.n_dof)
        reach = self.in_reach(T)
        res.reason[~reach] = Reason.OUT_OF_REACH
        todo = np.flatnonzero(reach)
        starts: list[NDArray[np.float64]] = []
        if seeds is not None:
            sd = np.asarray(seeds, dtype=np.float64)
            if sd.ndim == 1:
                sd = np.broadcast_to(sd, (N, self.n_dof))
            if sd.ndim == 2:
                sd = sd[None]
            if sd.shape[1:] != (N, self.n_dof):
                raise ValueError(f"seeds must be (n_dof,), (N, n_dof) or (K, N, n_dof); got {sd.shape} for N={N}")
            starts.extend(sd)
        starts.append(np.broadcast_to(self.mid_seed(), (N, self.n_dof)))
        for st in starts:
            idx = todo[~res.success[todo] & np.all(np.isfinite(st[todo]), axis=1)]
            self.attempt(T, st[idx].copy(), res, idx)
        self.random_restarts(T, res, todo, rng, restarts)
        return res

    def random_restarts(
        self,
        T: NDArray[np.float64],
        res: IKResult,
        todo: NDArray[np.int64],
        rng: np.random.Generator | None = None,
        restarts: int | None = None,
    ) -> None:
        """Random starts for targets in ``todo`` that are still unsolved."""
        rng = rng if rng is not None else np.random.default_rng(self.settings.seed)
        n_restarts = self.settings.restarts if restarts is None else restarts
        for _ in range(n_restarts):
            idx = todo[~res.success[todo]]
            if len(idx) == 0:
                break
            self.attempt(T, self.random_seeds(len(idx), rng), res, idx)


# -- convenience -----------------------------------------------------------------------------------
_SOLVERS: "weakref.WeakKeyDictionary[Robot, dict[str, IKSolver]]" = weakref.WeakKeyDictionary()


def _solver(robot: "Robot", settings: IKSettings | None) -> IKSolver:
    s = settings or IKSettings()
    per_robot = _SOLVERS.setdefault(robot, {})
    if s.hash not in per_robot:
        per_robot[s.hash] = IKSolver(robot, s)
    return per_robot[s.hash]


def solve_ik(
    robot: "Robot",
    targets: ArrayLike,
    settings: IKSettings | None = None,
    seeds: ArrayLike | None = None,
    obstacles: Sequence[Any] | None = None,
    rng: np.random.Generator | None = None,
) -> IKResult:
    """Batched collision-free IK of ``targets`` (N x 4 x 4, N x 6 or N x 7, base frame).

    ``obstacles``: None for the robot's static environment, else this list (replacing it).
    """
    solver = _solver(robot, settings) if obstacles is None else IKSolver(robot, settings, obstacles)
    return solver.solve(targets, seeds=seeds, rng=rng)


def ik_one(robot: "Robot", pose: ArrayLike, settings: IKSettings | None = None, seed: ArrayLike | None = None) -> OneIK:
    """Solve one target pose (6, 7 or 4 x 4, base frame)."""
    p = np.asarray(pose, dtype=np.float64)
    if p.shape not in ((6,), (7,), (4, 4)):
        raise ValueError(f"pose must be 6 (xyz rpy), 7 (xyz quat) or 4 x 4, got shape {p.shape}")
    r = solve_ik(robot, p[None], settings, seeds=seed)
    ok = bool(r.success[0])
    return OneIK(ok, r.q[0].copy() if ok else None, Reason(int(r.reason[0])), float(r.pos_err[0]), float(r.rot_err[0]))


def arm_collides(robot: "Robot", q_batch: ArrayLike, obstacles: Sequence[Any]) -> NDArray[np.bool_]:
    """(N, n_dof) joint values -> (N,) True where a moving robot link collides with one of ``obstacles``.

    Obstacles are :mod:`reachgrasp.obstacles` objects in the base frame (anything with ``to_coal()``).
    Self-collision and the static environment are not checked here.
    """
    th = np.atleast_2d(np.asarray(q_batch, dtype=np.float64))
    if len(obstacles) == 0 or len(th) == 0:
        return np.zeros(len(th), bool)
    return CollisionChecker(robot, obstacles).env_collides(th)
