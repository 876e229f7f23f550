"""Ranking given grasps for an arm without a hand model: a parallel gripper known only by its tool centre point.

A grasp is the pose of the TCP in the object frame (``pose_in_object``, as the ``rank`` grasp files). With the
object at ``T_base_object`` and the TCP at ``T_ee_tcp`` (robot.toml ``[tcp] pose``, in ``ee_frame``), the arm
must reach ``T_base_ee = T_base_object @ T_object_tcp @ inv(T_ee_tcp)``. Grasps are ranked by the reachability
SDF at that pose (R, SDF units; R > 0 = reachable), highest first. There are no contacts, so no grasp quality.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.rotations import matrix_to_pose7, pose7_to_matrix

__all__ = ["TcpRankedGrasp", "tcp_grasp_poses", "rank_tcp_grasps"]


@dataclass(frozen=True)
class TcpRankedGrasp:
    """One ranked grasp: ``index`` into the input, ``R`` (SDF units), ``ee_pose`` (x y z qx qy qz qw, base frame)."""

    index: int
    R: float
    reachable: bool
    ee_pose: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "R": self.R, "reachable": self.reachable,
                "ee_pose": {"position": list(self.ee_pose[:3]), "quaternion": list(self.ee_pose[3:])}}  # fmt: skip


def tcp_grasp_poses(grasps: Sequence[Any]) -> NDArray[np.float64]:
    """Grasp dicts with ``pose_in_object`` (7 values or ``{"position", "quaternion"}``) -> (N, 4, 4) T_object_tcp."""
    out = np.empty((len(grasps), 4, 4))
    for i, g in enumerate(grasps):
        if not isinstance(g, dict) or "pose_in_object" not in g:
            raise ReachgraspError(f"grasps[{i}].pose_in_object", "required field is missing")
        p = g["pose_in_object"]
        try:
            v = (list(p["position"]) + list(p["quaternion"])) if isinstance(p, dict) else list(p)
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError, KeyError):
            raise ReachgraspError(f"grasps[{i}].pose_in_object", "expected 7 numbers x y z qx qy qz qw") from None
        if a.shape != (7,) or not np.all(np.isfinite(a)) or np.linalg.norm(a[3:]) < 1e-9:
            raise ReachgraspError(f"grasps[{i}].pose_in_object", "expected finite x y z qx qy qz qw, quaternion non-zero")
        out[i] = pose7_to_matrix(a)
    return out


def rank_tcp_grasps(
    sdf: Any, T_base_object: NDArray[np.float64], T_ee_tcp: NDArray[np.float64], grasps: Sequence[Any],
    reachable_only: bool = False,
) -> list[TcpRankedGrasp]:
    """Rank TCP grasps by the reachability SDF of the ee pose they need (highest R first; stable for ties)."""
    T_ot = tcp_grasp_poses(grasps)
    if len(T_ot) == 0:
        return []
    T_be = T_base_object @ T_ot @ np.linalg.inv(T_ee_tcp)
    R = np.asarray(sdf.query(T_be), dtype=np.float64)
    order = np.argsort(-R, kind="stable")
    if reachable_only:
        order = order[R[order] > 0]
    p7 = matrix_to_pose7(T_be)
    return [TcpRankedGrasp(int(i), float(R[i]), bool(R[i] > 0), tuple(float(x) for x in p7[i])) for i in order]
