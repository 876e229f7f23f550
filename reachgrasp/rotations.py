"""Rotation and pose conventions, written down once.

* RPY is fixed-axis XYZ, as in ROS: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* A 6-vector pose is ``(x, y, z, roll, pitch, yaw)``: metres and radians.
* Quaternions are ``(x, y, z, w)`` (scalar last), as in ROS and scipy.
* A 4x4 homogeneous transform ``T_a_b`` maps points in frame ``b`` to frame ``a``.

Every function is batch-first: leading dimensions are carried through.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "rpy_to_matrix",
    "matrix_to_rpy",
    "pose6_to_matrix",
    "matrix_to_pose6",
    "quat_to_matrix",
    "matrix_to_quat",
    "as_transforms",
    "as_pose6",
    "wrap_angle",
    "pose7_to_matrix",
    "matrix_to_pose7",
    "invert_transform",
]


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (rad) into [-pi, pi)."""
    a = np.asarray(a, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """(..., 3) roll, pitch, yaw (rad) -> (..., 3, 3) rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    rpy = np.asarray(rpy, dtype=np.float64)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr = np.cos(r), np.sin(r)
    cp, sp = np.cos(p), np.sin(p)
    cy, sy = np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_rpy(R: ArrayLike) -> NDArray[np.float64]:
    """(..., 3, 3) rotation -> (..., 3) roll, pitch, yaw (rad), pitch in [-pi/2, pi/2].

    At the gimbal lock (|pitch| = pi/2) roll is set to 0 and yaw carries the rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    sp = np.clip(-R[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    cp = np.sqrt(R[..., 2, 1] ** 2 + R[..., 2, 2] ** 2)
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(
        lock,
        np.arctan2(-R[..., 0, 1], R[..., 1, 1]),
        np.arctan2(R[..., 1, 0], R[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """(..., 4) quaternion (x, y, z, w), normalised here -> (..., 3, 3) rotation."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(q)):
        raise ValueError("quaternion must be finite and non-zero (x, y, z, w)")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """(..., 3, 3) rotation -> (..., 4) unit quaternion (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape == (3, 3) and np.isfinite(R).all():
        return np.array(_matrix_to_quat_one(R.tolist()))
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Four candidate magnitudes; pick the best-conditioned branch per element.
    t = np.stack(
        [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22],
        axis=-1,
    )
    k = np.argmax(t, axis=-1)
    s = 0.5 / np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300))
    q = np.empty(R.shape[:-2] + (4,))
    m = lambda i, j: R[..., i, j]  # noqa: E731
    cand = [
        np.stack([0.25 / s, (m(0, 1) + m(1, 0)) * s, (m(0, 2) + m(2, 0)) * s, (m(2, 1) - m(1, 2)) * s], -1),
        np.stack([(m(0, 1) + m(1, 0)) * s, 0.25 / s, (m(1, 2) + m(2, 1)) * s, (m(0, 2) - m(2, 0)) * s], -1),
        np.stack([(m(0, 2) + m(2, 0)) * s, (m(1, 2) + m(2, 1)) * s, 0.25 / s, (m(1, 0) - m(0, 1)) * s], -1),
        np.stack([(m(2, 1) - m(1, 2)) * s, (m(0, 2) - m(2, 0)) * s, (m(1, 0) - m(0, 1)) * s, 0.25 / s], -1),
    ]
    for i in range(4):
        sel = k == i
        q[sel] = cand[i][sel]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q *= np.where(q[..., 3:4] < 0, -1.0, 1.0)
    return q


def _matrix_to_quat_one(R: list[list[float]]) -> list[float]:
    """:func:`matrix_to_quat` of one finite rotation in Python floats: the same operations in the same order (the
    same bits), without numpy's per-call cost."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R
    t = (1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22)
    k = max(range(4), key=lambda i: (t[i], -i))  # np.argmax: the first of equal maxima
    s = 0.5 / math.sqrt(max(t[k], 1e-300))
    if k == 0:
        q = [0.25 / s, (m01 + m10) * s, (m02 + m20) * s, (m21 - m12) * s]
    elif k == 1:
        q = [(m01 + m10) * s, 0.25 / s, (m12 + m21) * s, (m02 - m20) * s]
    elif k == 2:
        q = [(m02 + m20) * s, (m12 + m21) * s, 0.25 / s, (m10 - m01) * s]
    else:
        q = [(m21 - m12) * s, (m02 - m20) * s, (m10 - m01) * s, 0.25 / s]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q = [v / n for v in q]
    return [-v for v in q] if q[3] < 0 else q


def pose6_to_matrix(pose: ArrayLike) -> NDArray[np.float64]:
    """(..., 6) (x, y, z, roll, pitch, yaw) -> (..., 4, 4) homogeneous transform."""
    pose = np.asarray(pose, dtype=np.float64)
    T = np.zeros(pose.shape[:-1] + (4, 4))
    T[..., :3, :3] = rpy_to_matrix(pose[..., 3:6])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose6(T: ArrayLike) -> NDArray[np.float64]:
    """(..., 4, 4) homogeneous transform -> (..., 6) (x, y, z, roll, pitch, yaw)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], matrix_to_rpy(T[..., :3, :3])], axis=-1)


def pose7_to_matrix(pose: ArrayLike) -> NDArray[np.float64]:
    """(..., 7) (x, y, z, qx, qy, qz, qw) -> (..., 4, 4)."""
    pose = np.asarray(pose, dtype=np.float64)
    T = np.zeros(pose.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_to_matrix(pose[..., 3:7])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose7(T: ArrayLike) -> NDArray[np.float64]:
    """(..., 4, 4) -> (..., 7) (x, y, z, qx, qy, qz, qw)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], matrix_to_quat(T[..., :3, :3])], axis=-1)


def invert_transform(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of (..., 4, 4) rigid transforms."""
    T = np.asarray(T, dtype=np.float64)
    Ti = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Ti[..., 3, 3] = 1.0
    return Ti


def as_transforms(poses: ArrayLike) -> NDArray[np.float64]:
    """Accept N x 6 (xyz + rpy), N x 7 (xyz + quat xyzw) or N x 4 x 4; return N x 4 x 4."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1:
        p = p[None]
    if p.ndim == 3 and p.shape[1:] == (4, 4):
        return p
    if p.ndim == 2 and p.shape[1] == 6:
        return pose6_to_matrix(p)
    if p.ndim == 2 and p.shape[1] == 7:
        return pose7_to_matrix(p)
    raise ValueError(f"poses must be N x 6 (xyz rpy), N x 7 (xyz quat) or N x 4 x 4, got shape {p.shape}")


def as_pose6(poses: ArrayLike) -> NDArray[np.float64]:
    """Accept N x 6, N x 7 or N x 4 x 4; return N x 6 (x, y, z, roll, pitch, yaw)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1:
        p = p[None]
    if p.ndim == 2 and p.shape[1] == 6:
        return p
    return matrix_to_pose6(as_transforms(p))
