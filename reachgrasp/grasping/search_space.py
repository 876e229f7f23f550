"""GraspIt!'s SA search state: axis-angle position space relative to the object + eigengrasp amplitudes.

A state ``x`` is a float vector ``(Tx, Ty, Tz, theta, phi, alpha, a_0 .. a_{n-1})`` (spec §1.1–1.2):

* ``(Tx, Ty, Tz)`` (mm) is the position of the hand's *approach frame* origin in the object frame;
* the approach frame's rotation is ``Rot(alpha about u)`` with ``u = (sin th cos ph, sin th sin ph, cos th)``;
* ``a_i`` are eigengrasp amplitudes (``dofs = clamp(origin + E^T a)``).

So ``T_object_palm = Trans(T / 1000) . Rot(alpha, u) . A^-1`` (metres), with ``A = T_palm_approach`` the hand's
approach frame in its palm frame. Distances between states (for the best list) follow GraspIt's
``HandObjectState::distance`` (spec §1.4): ``max(|dt| / R_obj, 0.5 * angle / pi)``; posture is ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SearchSpace",
    "N_POSITION",
    "state_to_pose",
    "states_to_poses",
    "pose_to_state",
    "state_distance",
    "amplitudes_to_dofs",
]

N_POSITION = 6
"""Number of position variables (Tx, Ty, Tz, theta, phi, alpha)."""


@dataclass(frozen=True)
class SearchSpace:
    """Per-variable ``lower``, ``upper``, ``default``, ``max_jump`` and ``circular`` flags (length 6 + n_eigen)."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    default: NDArray[np.float64]
    max_jump: NDArray[np.float64]
    circular: NDArray[np.bool_]
    names: tuple[str, ...]

    @property
    def n_vars(self) -> int:
        return len(self.lower)

    @property
    def n_eigen(self) -> int:
        return self.n_vars - N_POSITION

    @classmethod
    def axis_angle(cls, amp_lower: ArrayLike, amp_upper: ArrayLike) -> "SearchSpace":
        """GraspIt's SPACE_AXIS_ANGLE + POSE_EIGEN (spec §1.1, §1.2): amplitude default = min, jump = range / 4."""
        alo = np.asarray(amp_lower, dtype=np.float64).ravel()
        ahi = np.asarray(amp_upper, dtype=np.float64).ravel()
        if alo.shape != ahi.shape or not np.all(ahi > alo):
            raise ValueError(f"amplitude range must satisfy lower < upper, got {alo} .. {ahi}")
        pi = math.pi
        lower = np.r_[-250.0, -250.0, -250.0, 0.0, -pi, 0.0, alo]
        upper = np.r_[250.0, 250.0, 350.0, pi, pi, pi, ahi]
        default = np.r_[0.0, 0.0, 350.0, 0.0, 0.0, pi / 2, alo]
        jump = np.r_[150.0, 150.0, 150.0, pi / 5, pi / 2, pi / 2, (ahi - alo) / 4.0]
        circ = np.zeros(len(lower), dtype=np.bool_)
        circ[4] = True  # phi
        names = ("Tx", "Ty", "Tz", "theta", "phi", "alpha") + tuple(f"EG{i}" for i in range(len(alo)))
        return cls(lower, upper, default, jump, circ, names)


@nb.njit(cache=True)
def _axis_angle_matrix(theta: float, phi: float, alpha: float, R: NDArray[np.float64]) -> None:
    st = math.sin(theta)
    ux = st * math.cos(phi)
    uy = st * math.sin(phi)
    uz = math.cos(theta)
    c = math.cos(alpha)
    s = math.sin(alpha)
    C = 1.0 - c
    R[0, 0] = c + ux * ux * C
    R[0, 1] = ux * uy * C - uz * s
    R[0, 2] = ux * uz * C + uy * s
    R[1, 0] = uy * ux * C + uz * s
    R[1, 1] = c + uy * uy * C
    R[1, 2] = uy * uz * C - ux * s
    R[2, 0] = uz * ux * C - uy * s
    R[2, 1] = uz * uy * C + ux * s
    R[2, 2] = c + uz * uz * C


@nb.njit(cache=True)
def state_to_pose_into(x: NDArray[np.float64], A_inv: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Write ``T_object_palm`` (4x4, metres) of state ``x`` into ``out``. ``A_inv`` = inverse approach transform."""
    R = np.empty((3, 3))
    _axis_angle_matrix(x[3], x[4], x[5], R)
    for i in range(3):
        for j in range(4):
            out[i, j] = R[i, 0] * A_inv[0, j] + R[i, 1] * A_inv[1, j] + R[i, 2] * A_inv[2, j]
        out[i, 3] += x[i] * 1e-3  # mm -> m
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@nb.njit(cache=True)
def _states_to_poses(X, A_inv, out):
    for n in range(X.shape[0]):
        state_to_pose_into(X[n], A_inv, out[n])


def state_to_pose(x: ArrayLike, T_palm_approach: ArrayLike) -> NDArray[np.float64]:
    """State (6 + n_eigen,) -> ``T_object_palm`` (4, 4) in metres."""
    return states_to_poses(np.atleast_2d(x), T_palm_approach)[0]


def states_to_poses(X: ArrayLike, T_palm_approach: ArrayLike) -> NDArray[np.float64]:
    """States (N, 6 + n_eigen) -> ``T_object_palm`` (N, 4, 4) in metres."""
    X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
    A_inv = np.ascontiguousarray(np.linalg.inv(np.asarray(T_palm_approach, dtype=np.float64)))
    out = np.empty((len(X), 4, 4))
    _states_to_poses(X, A_inv, out)
    return out


def pose_to_state(
    T_object_palm: ArrayLike, T_palm_approach: ArrayLike, amplitudes: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Inverse of :func:`state_to_pose` for (N, 4, 4) or (4, 4) poses -> (N, 6 [+ n_eigen]) states.

    The axis-angle is canonical: ``alpha`` in [0, pi], ``theta`` in [0, pi], ``phi`` in [-pi, pi].
    """
    T = np.asarray(T_object_palm, dtype=np.float64)
    single = T.ndim == 2
    T = T.reshape(-1, 4, 4)
    Ta = T @ np.asarray(T_palm_approach, dtype=np.float64)
    R = Ta[:, :3, :3]
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(R).as_rotvec()
    alpha = np.linalg.norm(rv, axis=1)
    u = np.where(alpha[:, None] > 1e-12, rv / np.maximum(alpha, 1e-300)[:, None], np.array([0.0, 0.0, 1.0]))
    theta = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    phi = np.arctan2(u[:, 1], u[:, 0])
    X = np.column_stack([Ta[:, :3, 3] * 1e3, theta, phi, alpha])
    if amplitudes is not None:
        a = np.asarray(amplitudes, dtype=np.float64).reshape(len(X), -1)
        X = np.column_stack([X, a])
    return X[0] if single else X


@nb.njit(cache=True)
def _quat_of_state(x, q):
    st = math.sin(x[3])
    h = 0.5 * x[5]
    s = math.sin(h)
    q[0] = math.cos(h)
    q[1] = s * st * math.cos(x[4])
    q[2] = s * st * math.sin(x[4])
    q[3] = s * math.cos(x[3])


@nb.njit(cache=True)
def state_distance_kernel(x1, x2, r_obj_mm: float) -> float:
    """GraspIt's state distance (spec §1.4) between two states; ``r_obj_mm`` = object max radius (mm)."""
    dx = x1[0] - x2[0]
    dy = x1[1] - x2[1]
    dz = x1[2] - x2[2]
    d_pos = math.sqrt(dx * dx + dy * dy + dz * dz) / r_obj_mm
    q1 = np.empty(4)
    q2 = np.empty(4)
    _quat_of_state(x1, q1)
    _quat_of_state(x2, q2)
    dot = abs(q1[0] * q2[0] + q1[1] * q2[1] + q1[2] * q2[2] + q1[3] * q2[3])
    if dot > 1.0:
        dot = 1.0
    angle = 2.0 * math.acos(dot)  # in [0, pi]
    d_rot = 0.5 * angle / math.pi
    return d_pos if d_pos > d_rot else d_rot


def state_distance(x1: ArrayLike, x2: ArrayLike, r_obj_mm: float) -> float:
    """Distance of §1.4: ``max(|t1 - t2| / R_obj, 0.5 |angle(R1 R2^-1)| / pi)``, approach frames, mm."""
    return float(
        state_distance_kernel(np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64), float(r_obj_mm))
    )


@nb.njit(cache=True)
def amplitudes_to_dofs_into(a, E, origin, lo, hi, out) -> None:
    """``out = clamp(origin + E^T a, lo, hi)``; ``a`` (n_eigen,), ``E`` (n_eigen, n_dof)."""
    for j in range(out.shape[0]):
        v = origin[j]
        for i in range(a.shape[0]):
            v += E[i, j] * a[i]
        if v < lo[j]:
            v = lo[j]
        elif v > hi[j]:
            v = hi[j]
        out[j] = v


def amplitudes_to_dofs(a: ArrayLike, E: ArrayLike, origin: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> NDArray[np.float64]:
    """(N, n_eigen) amplitudes -> (N, n_dof) dofs, clamped to [lo, hi]."""
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    d = np.asarray(origin, dtype=np.float64) + a @ np.asarray(E, dtype=np.float64)
    return np.clip(d, lo, hi)
