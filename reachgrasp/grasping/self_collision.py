"""Hand self-collision: which link pairs of a hand can touch each other, and whether a posture makes them touch.

The pairs checked are those the robot's SRDF does **not** disable (MoveIt's ``disable_collisions``: adjacent links
and pairs that never meet within the joint limits), on different links that are not parent and child, and apart at
the hand's open posture (a pair already touching there is a modelling artefact of the convex hulls, not a
collision the closing could avoid). Without an SRDF nothing is checked: the links are convex hulls, which overlap
where the links do not (the Barrett palm's hull overlaps its proximal finger links at full spread), and only the
SRDF says which overlaps are real.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.grasping.hand import Hand

__all__ = ["HandSelfCollision", "checked_pairs"]

F64 = NDArray[np.float64]


def _adjacent(hand: "Hand", a: int, b: int) -> bool:
    """Links ``a`` and ``b`` (indices into ``hand.link_names``) move with the same joint or are parent and child."""
    k = hand.kin
    ja, jb = int(k.link_joint[a]), int(k.link_joint[b])
    return ja == jb or (jb >= 0 and int(k.parent[jb]) == ja) or (ja >= 0 and int(k.parent[ja]) == jb)


def checked_pairs(hand: "Hand", disabled: Sequence[tuple[str, str]]) -> NDArray[np.int64]:
    """Geometry index pairs (P, 2) of ``hand.geometries`` to check for self-collision (module docstring).

    Args:
        hand: the hand.
        disabled: the SRDF's disabled link pairs (names; pairs naming other links are ignored).
    """
    off = {frozenset(p) for p in disabled}
    gl = hand.geom_link
    out = []
    for i in range(len(gl)):
        for j in range(i + 1, len(gl)):
            a, b = int(gl[i]), int(gl[j])
            if a == b or _adjacent(hand, a, b):
                continue
            if frozenset((hand.link_names[a], hand.link_names[b])) in off:
                continue
            out.append((i, j))
    pairs = np.asarray(out, dtype=np.int64).reshape(-1, 2)
    if len(pairs):
        T = hand.geometry_transforms(hand.open_dofs[None])[0]
        pairs = pairs[~_colliding(hand, T, pairs)]
    return pairs


def _tf(T: F64):  # noqa: ANN202 - coal.Transform3s
    import coal

    t = coal.Transform3s()
    t.setRotation(np.ascontiguousarray(T[:3, :3]))
    t.setTranslation(np.ascontiguousarray(T[:3, 3]))
    return t


def _colliding(hand: "Hand", T: F64, pairs: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Per pair of ``pairs`` (P, 2): do the geometries intersect with geometry poses ``T`` (G, 4, 4)."""
    import coal

    lo, hi = hand.geom_aabb_local[:, 0], hand.geom_aabb_local[:, 1]
    c_local, h_local = 0.5 * (lo + hi), 0.5 * (hi - lo)
    R = T[:, :3, :3]
    c = np.einsum("gij,gj->gi", R, c_local) + T[:, :3, 3]
    h = np.einsum("gij,gj->gi", np.abs(R), h_local)
    a, b = pairs[:, 0], pairs[:, 1]
    near = np.all(np.abs(c[a] - c[b]) <= h[a] + h[b], axis=1)
    out = np.zeros(len(pairs), dtype=bool)
    G = hand.geometries
    for k in np.flatnonzero(near):
        i, j = int(a[k]), int(b[k])
        res = coal.CollisionResult()
        out[k] = coal.collide(G[i], _tf(T[i]), G[j], _tf(T[j]), coal.CollisionRequest(), res) > 0
    return out


class HandSelfCollision:
    """Self-collision test of one hand over its checked pairs (:func:`checked_pairs`); immutable, thread-safe."""

    def __init__(self, hand: "Hand", disabled: Sequence[tuple[str, str]] | None) -> None:
        self.hand = hand
        self.pairs = checked_pairs(hand, disabled) if disabled is not None else np.zeros((0, 2), dtype=np.int64)

    def __bool__(self) -> bool:
        return len(self.pairs) > 0

    def collides_joints(self, joint_values: ArrayLike) -> bool:
        """True if two links of a checked pair intersect at URDF hand joint values (J,) (order ``Hand.joint_names``)."""
        if not len(self.pairs):
            return False
        T = self.hand._geometry_transforms_q(np.asarray(joint_values, dtype=np.float64).reshape(-1))
        return bool(_colliding(self.hand, T, self.pairs).any())

    def collides(self, dofs: ArrayLike) -> bool:
        """As :meth:`collides_joints`, at hand DOF values (n_dof,)."""
        return self.collides_joints(self.hand.joint_values(np.asarray(dofs, dtype=np.float64).reshape(1, -1))[0])
