"""Benchmark: base placement (inverse reachability) for the Fetch.

* **scoring**: 10,000 candidate bases x 20 grasps in one batch: the grasps' end-effector poses moved into every
  candidate base frame, then one batched SDF lookup (target: <= 50 ms, i.e. >= 4 M candidate-grasp pairs/s);
* **request**: a whole :func:`reachgrasp.base_placement.plan_base_placement` call on a table scene (candidate
  grid, footprint test, scoring, obstacles embedded for the top 20 candidates, suppression; target <= 0.5 s).

The grasps are 20 side (10 cm above the object frame) and top grasps of an object on a 0.76 m table (palm poses in the object frame); each
figure is the median of ``--repeat`` runs after one untimed warm-up run (numba, robot and SDF loading).

Usage: ``python bench/base_placement.py [--candidates 10000] [--grasps 20] [--repeat 5] [--json]``; ``--json``
prints one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np


def grasps(n: int) -> list[dict]:
    """``n`` palm poses (object frame): horizontal approaches around the object, every 4th from the top."""
    from reachgrasp.models import Pose
    from reachgrasp.rotations import rpy_to_matrix

    out = []
    for k in range(n):
        th = 2 * math.pi * k / n
        T = np.eye(4)
        if k % 4 == 3:
            T[:3, :3] = rpy_to_matrix(np.array([0.0, math.pi / 2, th]))
            T[:3, 3] = (0.0, 0.0, 0.30)
        else:
            T[:3, :3] = rpy_to_matrix(np.array([0.0, 0.0, th]))
            T[:3, 3] = (-0.17 * math.cos(th), -0.17 * math.sin(th), 0.10)
        out.append({"pose_in_object": Pose.from_matrix(T).model_dump()})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=10_000)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    from reachgrasp.base_placement import PlacementContext, _ee_world, _poses_in_bases, plan_base_placement, validate, PlacementGrasp

    t = time.perf_counter()
    ctx = PlacementContext.load("fetch")
    load_s = time.perf_counter() - t
    T_wo = np.eye(4)
    T_wo[:3, 3] = (2.0, 1.0, 0.8)
    gs = [validate(PlacementGrasp, g) for g in grasps(a.grasps)]
    rng = np.random.default_rng(0)
    r = 1.2 * np.sqrt(rng.random(a.candidates))
    phi = 2 * math.pi * rng.random(a.candidates)
    xy = np.stack([2.0 + r * np.cos(phi), 1.0 + r * np.sin(phi)], axis=1)
    yaw = rng.uniform(-math.pi, math.pi, a.candidates)

    def score() -> tuple[float, float]:
        t0 = time.perf_counter()
        p_w, rpy_w = _ee_world(ctx, T_wo, gs)
        poses = _poses_in_bases(xy, yaw, p_w, rpy_w)
        t1 = time.perf_counter()
        R = ctx.sdf.query(poses).reshape(a.candidates, a.grasps)
        (R > 0).sum(axis=1)
        return t1 - t0, time.perf_counter() - t1

    score()
    runs = [score() for _ in range(a.repeat)]
    build = statistics.median(x for x, _ in runs)
    lookup = statistics.median(y for _, y in runs)
    pairs = a.candidates * a.grasps

    req = {
        "object_pose": [2.0, 1.0, 0.8, 0, 0, 0, 1],
        "grasps": grasps(a.grasps),
        "obstacles": [
            {"type": "box", "size": [0.8, 1.2, 0.04], "pose": [2.1, 1.0, 0.74, 0, 0, 0, 1], "name": "table top"},
            {"type": "box", "size": [0.7, 1.1, 0.72], "pose": [2.1, 1.0, 0.36, 0, 0, 0, 1], "name": "table body"},
            {"type": "cylinder", "radius": 0.04, "length": 0.2, "pose": [1.95, 1.3, 0.86, 0, 0, 0, 1], "name": "can"},
        ],
        "step": 0.085,  # ~10,000 candidates inside the 1.2 m disc (16 yaws)
    }
    plan_base_placement(req, context=ctx)
    reqs = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        res = plan_base_placement(req, context=ctx)
        reqs.append((time.perf_counter() - t0, res))
    req_s = statistics.median(x for x, _ in reqs)
    res = reqs[-1][1]
    out = {
        "candidates": a.candidates,
        "grasps": a.grasps,
        "pairs": pairs,
        "score_ms": 1e3 * (build + lookup),
        "build_poses_ms": 1e3 * build,
        "lookup_ms": 1e3 * lookup,
        "pairs_per_s": pairs / (build + lookup),
        "target_score_ms": 50.0,
        "request_s": req_s,
        "request_candidates": res.n_candidates,
        "request_free": res.n_free,
        "request_embedded": res.n_embedded,
        "request_timings": res.timings,
        "target_request_s": 0.5,
        "load_s": load_s,
        "top_base": res.bases[0].model_dump(mode="json", include={"x", "y", "yaw", "n_reachable", "mean_margin"}) if res.bases else None,
    }
    print(f"scoring {a.candidates:,} candidates x {a.grasps} grasps: {out['score_ms']:.1f} ms "
          f"(poses {out['build_poses_ms']:.1f} ms + SDF lookup {out['lookup_ms']:.1f} ms; {out['pairs_per_s'] / 1e6:.1f} M pairs/s; target <= 50 ms)")
    print(f"whole request ({res.n_candidates:,} candidates, {res.n_free:,} free, {res.n_embedded} embedded, table scene): "
          f"{req_s * 1e3:.0f} ms (target <= 500 ms); split " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in res.timings.items()))
    if a.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
