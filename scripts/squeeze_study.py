"""Which squeeze model of the closed hand predicts the lifts: the study behind the holding check's self-locking fingers.

``bounded`` (the holding check before): every hand joint carries any load up to its drive limit,
``|tau_j| <= effort``. In the lift simulation a finger that stalled on the object keeps pushing with its drive's
limit, and the breakaway fingers' joints are self-locking (a load cannot open them). Two squeeze models of that, each
a variant of the same linear program (:func:`reachgrasp.grasping.gravity.holding_weight`):

* ``equal``: each stalled drive's load *equals* its limit (one row per DOF by virtual work,
  ``sum_j sign(v r_j) |r_j| tau_j = -effort``; once a breakaway DOF's proximal link touches, its driving joint is held
  where it stopped and each other loaded joint pushes at the limit alone); the other joints stay bounded;
* ``self_locking``: the same rows as lower bounds (the opening load is at least the push), and the joints of the
  breakaway DOFs unbounded (a load cannot open them).

Here every breakaway DOF is taken as self-locking, as the lift simulation does; the planner's check
(:func:`~reachgrasp.grasping.gravity.grasp_holding_weight`) applies ``self_locking`` to the DOFs the hand config
declares self-locking (the Barrett's fingers) and ``bounded`` to the others.

Each stored ``reachgrasp`` lift grasp of an evaluation is closed again from its pre-grasp and taken to its lifted
state (the planner's ``_lifted``); the table counts the lift outcome against "holds the object's weight" by
``bounded`` and by the variant. A model that predicts the lifts better rejects failed lifts without rejecting
successful ones.

Usage: ``python scripts/squeeze_study.py --robot staubli_barrett --scenes scenes/staubli_barrett_tuning.toml
results/staubli_barrett_tuning/ --variant equal [--json]`` (``--json``: one JSON object as the last line).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

VARIANTS = ("bounded", "equal", "self_locking")


def squeeze_rows(hand: Any, q: np.ndarray, on_joint: np.ndarray, touching: np.ndarray,
                 variant: str) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(S, J) rows with ``rows @ tau == -1`` (``equal``) or ``<= -1`` (``self_locking``) and the (J,) joints held."""
    J = len(q)
    if variant == "bounded":
        return np.zeros((0, J)), np.zeros(J, dtype=bool)
    dof_of = hand.joint_dof
    ratio = hand.coupling[np.arange(J), dof_of]
    loaded = on_joint.any(axis=1) & ~np.isclose(q, ratio * hand.closed_dofs[dof_of], rtol=0.0, atol=1e-9)
    rows: list[np.ndarray] = []
    held = np.zeros(J, dtype=bool)
    for k in np.flatnonzero(hand.close_velocity != 0):
        js = np.flatnonzero(dof_of == k)
        sign = np.sign(hand.close_velocity[k] * ratio)
        e = float(hand.dof_effort[k])
        drive = int(hand.drive_index[k])
        if hand.breakaway[k] and variant == "self_locking":
            held[js] = True
        if hand.breakaway[k] and touching[drive]:
            held[drive] = True
            for j in js[loaded[js] & (js != drive)]:
                row = np.zeros(J)
                row[j] = sign[j] / e
                rows.append(row)
        elif loaded[js].any():
            row = np.zeros(J)
            row[js] = sign[js] * np.abs(ratio[js]) / e
            rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, J), held


def squeeze_weight(hand: Any, T_bp: np.ndarray, joint_values: np.ndarray, points: np.ndarray, normals: np.ndarray,
                   links: Any, com: np.ndarray, variant: str) -> float:  # fmt: skip
    """Largest weight (N) the closed grasp holds in the variant's squeeze model (base frame, gravity -z)."""
    from scipy.optimize import linprog

    from reachgrasp.grasping.gravity import W_CAP, _cone_edges, _joint_frames, _unit, contact_joints, joint_loads

    k = hand.kin
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return 0.0
    q = np.asarray(joint_values, dtype=np.float64)
    Tj = np.asarray(T_bp, dtype=np.float64) @ _joint_frames(hand, q)
    axes = np.einsum("jab,jb->ja", Tj[:, :3, :3], k.axis)
    on_joint, touching = contact_joints(hand, links)
    edges = _cone_edges(_unit(normals), float(hand.config.mu))
    L_all = joint_loads(P, edges, on_joint, axes, Tj[:, :3, 3], k.prismatic)
    K = edges.shape[0] * edges.shape[1]
    A_eq = np.zeros((6, K + 1))
    A_eq[:3, :K] = edges.reshape(K, 3).T
    A_eq[3:, :K] = np.cross((P - np.asarray(com))[:, None, :], edges).reshape(K, 3).T
    A_eq[:3, K] = (0.0, 0.0, -1.0)
    b_eq = np.zeros(6)
    rows, held = squeeze_rows(hand, q, on_joint, touching, variant)
    keep = (np.abs(L_all).max(axis=1) > 0) & ~held
    effort = np.asarray(hand.dof_effort, dtype=np.float64)[hand.joint_dof][keep]
    A_ub = [np.c_[L_all[keep], np.zeros(keep.sum())], np.c_[-L_all[keep], np.zeros(keep.sum())]]
    b_ub = [effort, effort]
    if len(rows):
        R = np.c_[rows @ L_all, np.zeros(len(rows))]
        if variant == "equal":
            A_eq, b_eq = np.vstack([A_eq, R]), np.r_[b_eq, -np.ones(len(rows))]
        else:
            A_ub.append(R)
            b_ub.append(-np.ones(len(rows)))
    c = np.zeros(K + 1)
    c[K] = -1.0
    res = linprog(c, A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, None)] * K + [(0.0, W_CAP)], method="highs")  # fmt: skip
    return 0.0 if res.status != 0 or res.x is None else float(res.x[K])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--scenes", required=True)
    ap.add_argument("out", help="the evaluation directory (its runs.jsonl is read)")
    ap.add_argument("--variant", choices=VARIANTS, default="equal")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    path = Path(a.out) / "runs.jsonl"
    if not path.is_file():
        print(f"out: no runs.jsonl in {a.out}", file=sys.stderr)
        return 2

    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.grasping.closing import GridClosest, close_one, finish_quality
    from reachgrasp.grasping.gravity import GRAVITY
    from reachgrasp.grasping.planner import _lifted
    from reachgrasp.models import Grasp

    entries = {e.name: e for e in load_scene_file(a.scenes, a.robot)}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r.get("planner") == "reachgrasp" and r.get("lift_grasp") and r.get("scene") in entries
            and r.get("scene_hash") == entries[r["scene"]].hash]  # fmt: skip
    scenes: dict[str, Any] = {}
    table: collections.Counter[tuple[str, str, str]] = collections.Counter()
    for r in rows:
        if r["scene"] not in scenes:
            scenes[r["scene"]] = build_scene(entries[r["scene"]])
        scene = scenes[r["scene"]]
        g = Grasp.model_validate(r["lift_grasp"])
        T_bp = g.pose_in_base.matrix()
        pre = np.asarray(g.pregrasp_dofs, dtype=np.float64)
        obj = GridClosest(scene.object)
        closed = finish_quality(close_one(scene, T_bp, pre, obj))
        held = _lifted(scene, T_bp, pre, closed, obj, False)
        T_bo = np.asarray(scene.T_base_object)
        com = T_bo[:3, :3] @ np.asarray(scene.object.center_of_mass, dtype=np.float64) + T_bo[:3, 3]
        args = (scene.hand, T_bp, held.joint_values, held.contact_points, held.contact_normals, held.contact_links, com)
        weight = float(r["mass_kg"]) * GRAVITY
        table[("lifted" if r.get("lift_success") else "failed",
               "holds" if squeeze_weight(*args, variant="bounded") >= weight else "too weak",
               "holds" if squeeze_weight(*args, variant=a.variant) >= weight else "too weak")] += 1  # fmt: skip
    print(f"{len(rows)} reachgrasp lift grasps, variant {a.variant}: lift outcome / bounded / squeeze model")
    print("| lift | bounded | squeeze model | grasps |")
    print("|---|---|---|---|")
    for key, n in sorted(table.items()):
        print(f"| {' | '.join(key)} | {n} |")
    if a.json:
        print(json.dumps({"variant": a.variant, "lifts": len(rows),
                          "counts": [{"lift": k[0], "check": k[1], "squeeze": k[2], "grasps": n} for k, n in sorted(table.items())]}))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
