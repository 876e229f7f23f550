"""Cost of the evaluation harness's per-run components on a shipped scene with really planned grasps.

    python bench/eval_components.py [--robot fetch] [--scene 0] [--steps 2000] [--planner sa-ours] [--motions 5] [--lifts 2] [--json]

Plans grasps once (SA-Ours by default, not timed here), then times: grasp_ik (us per grasp, ground-truth effort), plan_arm_motion
(ms per plan, home -> each reachable grasp's IK solution, 1 s limit) and simulate_lift (s per simulation).
With --json the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fetch")
    ap.add_argument("--scenes", default=None, help="scene file (default scenes/<robot>.toml)")
    ap.add_argument("--scene", type=int, default=0, help="index of the scene in the file")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--planner", default="sa-ours", choices=["sa-ours", "sa-cp"])
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--motions", type=int, default=5)
    ap.add_argument("--lifts", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    from reachgrasp.kinematics.robot_world import object_pieces
    from reachgrasp.evaluation.ground_truth import grasp_ik
    from reachgrasp.evaluation.lift import simulate_lift, ycb_mass
    from reachgrasp.evaluation.motion import plan_arm_motion
    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.grasping.planner import plan

    specs = load_scene_file(a.scenes or ROOT / "scenes" / f"{a.robot}.toml")
    spec = specs[a.scene]
    scene = build_scene(spec) if a.planner == "sa-ours" else build_scene(spec, sdf=None)
    grasps = plan(scene, a.planner, steps=a.steps, n_grasps=a.grasps, seed=0).grasps

    grasp_ik(scene, grasps[:1])  # warm-up (numba, geometry models)
    t = time.perf_counter()
    gt = grasp_ik(scene, grasps)
    ik_us = (time.perf_counter() - t) / max(len(grasps), 1) * 1e6
    ok = [i for i, r in enumerate(gt) if r.success]

    obj = object_pieces(scene)
    ms, n_ok = [], 0
    for i in ok[: a.motions]:
        m = plan_arm_motion(scene.robot, scene.robot.home, gt[i].q, scene.obstacles, obj, time_limit=1.0, seed=i,
                            goal_hand_dofs=grasps[i].dofs, hand=scene.hand)
        ms.append(m.seconds * 1e3)
        n_ok += m.success

    mass = ycb_mass(spec.mesh_path)
    lift_s, lifted = [], 0
    for i in (ok or list(range(len(grasps))))[: a.lifts]:
        t = time.perf_counter()
        lr = simulate_lift(scene, grasps[i], mass)
        lift_s.append(time.perf_counter() - t)
        lifted += lr.success

    out = {
        "robot": a.robot, "scene": getattr(spec, "name", a.scene), "n_grasps": len(grasps), "n_reachable": len(ok),
        "grasp_ik_us_per_grasp": ik_us,
        "motion_ms_per_plan": float(np.mean(ms)) if ms else None, "motion_plans": len(ms), "motion_success": int(n_ok),
        "lift_s_per_sim": float(np.mean(lift_s)) if lift_s else None, "lifts": len(lift_s), "lift_success": int(lifted),
        "mass_kg": mass, "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus",
    }
    if not a.json:
        print(f"{a.robot} scene {out['scene']}: {len(grasps)} grasps, {len(ok)} reachable")
        print(f"  grasp_ik        {ik_us:10.0f} us / grasp")
        if ms:
            print(f"  plan_arm_motion {out['motion_ms_per_plan']:10.1f} ms / plan ({n_ok}/{len(ms)} found)")
        if lift_s:
            print(f"  simulate_lift   {out['lift_s_per_sim']:10.2f} s / simulation ({lifted}/{len(lift_s)} lifted)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
