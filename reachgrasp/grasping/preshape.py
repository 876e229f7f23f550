"""A pre-grasp posture from which the touching fingers reach the object together.

The hand closes every finger at the same speed. From the annealer's pre-shape the finger nearest its contact
touches first and, force-limited, pushes a light object before the opposing fingers arrive. Starting each touching
finger equally far (in its DOF) from where it stops on the object makes them arrive together.
:func:`synchronized_preshape` computes that posture; :func:`approach_is_free` checks that the hand, held in it, can
travel the approach from the pre-grasp pose to the grasp without touching anything (it is tighter than the
annealer's, so it may not).

Frames: palm poses ``T_base_palm`` (4, 4) in the scene's base frame, metres; DOFs in URDF units.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.grasping.hand import Hand

__all__ = ["APPROACH_STEP", "synchronized_preshape", "approach_is_free"]

F64 = NDArray[np.float64]

APPROACH_STEP = 5e-3
"""Spacing (m) of the hand poses checked along the approach."""


def synchronized_preshape(hand: "Hand", pre_dofs: ArrayLike, closed_dofs: ArrayLike, contact_links: Any) -> F64 | None:
    """Pre-grasp DOFs (n_dof,) from which every closing DOF that ends touching the object travels as far as the one
    that travelled least, the others as in ``pre_dofs``; None when that changes nothing (one touching DOF, or all
    equally far already).

    Args:
        hand: the hand (``close_velocity`` says which DOFs close, and in which direction).
        pre_dofs: (n_dof,) the pre-grasp the grasp was closed from.
        closed_dofs: (n_dof,) where the DOFs stopped.
        contact_links: the hand link of each contact with the object.
    """
    pre = np.asarray(pre_dofs, dtype=np.float64).ravel()
    done = np.asarray(closed_dofs, dtype=np.float64).ravel()
    k = hand.kin
    dof_of = hand.joint_dof
    touching = set()
    for name in contact_links:
        j = int(k.link_joint[k.link_index(str(name))])
        if j >= 0:
            touching.add(int(dof_of[j]))
    v = np.asarray(hand.close_velocity, dtype=np.float64)
    dofs = sorted(d for d in touching if v[d] != 0)
    if len(dofs) < 2:
        return None
    travel = np.abs(done[dofs] - pre[dofs])
    t = float(travel.min())
    if np.allclose(travel, t, atol=1e-6):
        return None
    out = pre.copy()
    for d in dofs:
        out[d] = done[d] - np.sign(v[d]) * t
    return hand.clamp(out)


def approach_is_free(hand: "Hand", T_base_palm: ArrayLike, dofs: ArrayLike, world: Any, approach_base: ArrayLike,
                     distance: float) -> bool:  # fmt: skip
    """True if the hand at ``dofs`` touches nothing in ``world`` at the grasp pose nor anywhere along the straight
    approach ``distance`` (m) back along ``approach_base`` (unit, base frame), checked every :data:`APPROACH_STEP`."""
    T = np.asarray(T_base_palm, dtype=np.float64)
    a = np.asarray(approach_base, dtype=np.float64)
    n = max(1, int(np.ceil(distance / APPROACH_STEP)))
    for s in np.linspace(0.0, distance, n + 1):
        Ts = T.copy()
        Ts[:3, 3] -= s * a
        if hand.in_collision(Ts, dofs, world):
            return False
    return True
