"""Micro-benchmark of the grasp planner's inner-loop queries: hand contacts, hand collision, object closest points.

    python bench/hand.py [--robot fetch] [--object objects/006_mustard_bottle/mesh.obj] [--n 20000] [--json]

Prints microseconds per call; with --json the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from reachgrasp.kinematics.collision_world import CollisionWorld
from reachgrasp.grasping.hand import Hand
from reachgrasp.grasping.objects import GraspObject, closest_points_kernel

ROOT = Path(__file__).resolve().parents[1]


def per_call_us(fn, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fetch")
    ap.add_argument("--object", default=str(ROOT / "objects/006_mustard_bottle/mesh.obj"))
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    hand = Hand.load(a.robot)
    obj = GraspObject.from_file(a.object, collision_path=Path(a.object).with_name("collision_vhacd.stl")
                                if Path(a.object).with_name("collision_vhacd.stl").is_file() else None)
    t0 = time.perf_counter()
    obj.distance_field
    sdf_s = time.perf_counter() - t0
    world = CollisionWorld()
    world.add_object(obj)
    rng = np.random.default_rng(0)
    d = hand.dofs_from_amplitudes(np.zeros((1, hand.n_eigen)))
    out = {"robot": a.robot, "object": Path(a.object).parent.name, "n_contacts": hand.n_contacts,
           "n_hand_geometries": len(hand.geometries), "n_object_pieces": len(obj.collision_geometries),
           "sdf_build_or_load_s": round(sdf_s, 3)}
    out["contacts_us"] = per_call_us(lambda: hand.contacts(d), a.n)
    # hand poses: near the object (broadphase overlaps, narrowphase runs) and far away (broadphase rejects)
    T_near = np.eye(4)
    T_near[:3, 3] = obj.center_of_mass - hand.T_palm_approach[:3, 3] - 0.05 * hand.T_palm_approach[:3, 2]
    T_far = np.eye(4)
    T_far[:3, 3] = [2.0, 2.0, 2.0]
    out["in_collision_near_us"] = per_call_us(lambda: hand.in_collision(T_near, d[0], world), a.n // 4)
    out["in_collision_far_us"] = per_call_us(lambda: hand.in_collision(T_far, d[0], world), a.n // 4)
    out["near_pose_in_collision"] = bool(hand.in_collision(T_near, d[0], world))
    for K in (5, 19):
        P = obj.center_of_mass + rng.uniform(-0.08, 0.08, (K, 3))
        out[f"closest_points_K{K}_us"] = per_call_us(lambda: obj.closest_points(P), a.n)
        args = obj.kernel_args
        C, D, N, ok = np.empty_like(P), np.empty(K), np.empty_like(P), np.empty(K, dtype=np.bool_)
        out[f"closest_points_kernel_K{K}_us"] = per_call_us(lambda: closest_points_kernel(*args, P, C, D, N, ok), a.n)
    out = {k: (round(v, 2) if isinstance(v, float) else v) for k, v in out.items()}
    if not a.json:
        for k, v in out.items():
            print(f"{k:32s} {v}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
