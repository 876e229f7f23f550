"""Benchmark: 10K annealing steps of SA-Ours and SA-C&P, Fetch gripper and Barrett hand, one core.

Targets (issue 4): SA-Ours 10K steps <= 1.0 s (Fetch) and <= 2.0 s (Barrett); the paper's GraspIt! took 8.7 s and
11.4 s. Each configuration runs once untimed (numba warm-up, scene caches), then timed without instrumentation
(the headline), then once more with per-stage perf_counter accumulators for the time split:

* prepare: state -> palm/ee poses + eigengrasp -> dofs (numba)
* collision: hand vs object/obstacles/environment (coal)
* contacts: hand virtual contacts (FK) + palm -> object frame
* closest: closest object points of the contacts
* sdf: reachability lookup (SA-Ours only)
* quality: contact energy + potential epsilon (numba hull)
* loop: the annealer itself (neighbours, acceptance, best list) = total - the above

``plan_seconds`` is the full ``plan()`` call (annealing + closing the 20 listed hands + 6-D quality), timed after
one untimed warm-up call of the same ``plan()`` (a server warms up at start, see ``reachgrasp.warmup``). Its split
comes from one more call with wrappers around the stages:

* annealing: the SA chain(s) (``run_chain``)
* closing: autograsp of the candidates (``Hand.autograsp``)
* quality: 6-D epsilon and volume of the closed grasps (force-closure test + qhull)
* ik: collision-free IK of the closed grasps (``reachgrasp`` only, ``GraspVerifier.verify``)
* other: the rest (candidate energies, result models) = total - the above

Usage: ``python bench/plan.py [--steps 10000] [--seed 0] [--hands fetch,staubli_barrett] [--repeats 5] [--mass KG]
[--preshape search|synchronized] [--closing-baseline] [--json]``
(the reachgrasp ``plan()`` headline is the median of ``--repeats`` timed calls);
``--json`` prints one JSON object as the last line.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PAPER_SECONDS = {"fetch": 8.7, "staubli_barrett": 11.4}
TARGET_SECONDS = {"fetch": 1.0, "staubli_barrett": 2.0}
SHORT = {"fetch": "fetch", "staubli_barrett": "barrett"}

# Object on a table in front of each robot (base frame, metres): a 7 cm x 12 cm cylinder standing upright.
SCENES = {
    "fetch": {"object": [0.70, 0.0, 0.75], "table": {"type": "box", "size": [0.6, 1.0, 0.04], "pose": [0.75, 0.0, 0.67, 0, 0, 0]}},
    "staubli_barrett": {"object": [-0.60, 0.0, -0.365], "table": None},  # the cell's own table (robot environment)
}


def _mesh_file(tmp: Path) -> Path:
    import trimesh

    p = tmp / "cylinder_7x12cm.stl"
    trimesh.creation.cylinder(radius=0.035, height=0.12, sections=32).export(p)
    return p


def _scene(robot: str, mesh: Path):
    from reachgrasp.scene import Scene

    spec = SCENES[robot]
    d = {"robot": robot, "object": {"mesh": str(mesh), "pose": spec["object"] + [0, 0, 0, 1]}}
    if spec["table"] is not None:
        d["obstacles"] = [spec["table"]]
    return Scene.from_dict(d, sdf="default")


PLAN_TARGET_SECONDS = {"fetch": 1.0, "staubli_barrett": 2.0}
"""Targets for the whole reachgrasp plan() call (annealing, closing, quality, IK verification) on one core."""


PLAN_STAGES = ("annealing", "closing", "quality", "ik", "other")


def _plan_split(scene, planner: str, steps: int, seed: int, **opts) -> tuple[object, float, dict[str, float]]:
    """One ``plan()`` call with perf_counter wrappers around its stages -> (result, seconds, split seconds)."""
    from reachgrasp.grasping import closing, planner as planner_mod, verify
    from reachgrasp.grasping.hand import Hand

    acc = dict.fromkeys(PLAN_STAGES, 0.0)
    patches = [(planner_mod, "run_chain", "annealing"), (Hand, "autograsp", "closing")]
    patches += [(verify.GraspVerifier, name, "ik") for name in ("verify", "verify_pose") if hasattr(verify.GraspVerifier, name)]
    patches += [(closing, name, "quality") for name in ("grasp_quality", "grasp_wrenches", "gws_prefilter", "gws_quality", "gws_quality_no_volume", "origin_in_hull")
                if hasattr(closing, name)]  # fmt: skip
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    depth = dict.fromkeys(PLAN_STAGES, 0)  # nested calls of one stage count once

    def wrap(fn, stage):
        def inner(*a, **k):
            if depth[stage]:
                return fn(*a, **k)
            depth[stage] += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                acc[stage] += time.perf_counter() - t0
                depth[stage] -= 1
        return inner

    for obj, name, stage in patches:
        setattr(obj, name, wrap(getattr(obj, name), stage))
    try:
        t0 = time.perf_counter()
        res = planner_mod.plan(scene, planner, steps=steps, seed=seed, **opts)
        total = time.perf_counter() - t0
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)
    acc["other"] = max(total - sum(v for k, v in acc.items() if k != "other"), 0.0)
    return res, total, acc


def _timed_plan(scene, planner: str, steps: int, seed: int, repeats: int = 1, **opts) -> tuple[object, float, dict[str, float], list[float]]:
    """Warm-up ``plan()``, then ``repeats`` timed calls (the headline is their median), then the instrumented one
    (the split). ``opts``: further PlanRequest fields. Returns (result, median seconds, split, every timed call's
    seconds)."""
    from reachgrasp.grasping.planner import plan

    plan(scene, planner, steps=steps, seed=seed, **opts)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        res = plan(scene, planner, steps=steps, seed=seed, **opts)
        times.append(time.perf_counter() - t0)
    _, _, split = _plan_split(scene, planner, steps, seed, **opts)
    return res, float(np.median(times)), split, times


def _closing_baseline(scene, steps: int, seed: int, repeats: int, **opts) -> dict:
    """``reachgrasp`` plan() with and without the closing's conservative advancement (every closing step checked, as
    before it), interleaved call by call so that the machine's drift hits both alike: medians, their ratio, and
    whether the grasps are the same (they must be, bit for bit)."""
    from reachgrasp.grasping import autograsp
    from reachgrasp.grasping.planner import plan

    def step_by_step():
        of = autograsp._Clearance.of
        autograsp._Clearance.of = classmethod(lambda cls, *a: None)
        try:
            return plan(scene, "reachgrasp", steps=steps, seed=seed, **opts)
        finally:
            autograsp._Clearance.of = of

    with_cl = plan(scene, "reachgrasp", steps=steps, seed=seed, **opts)
    without = step_by_step()
    same = [g.model_dump(mode="json") for g in with_cl.grasps] == [g.model_dump(mode="json") for g in without.grasps]
    t_with, t_without = [], []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        plan(scene, "reachgrasp", steps=steps, seed=seed, **opts)
        t_with.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        step_by_step()
        t_without.append(time.perf_counter() - t0)
    a, b = float(np.median(t_with)), float(np.median(t_without))
    return {"seconds": a, "step_by_step_seconds": b, "ratio": a / b, "same_grasps": same}


def _bench_one(scene, planner: str, steps: int, seed: int) -> dict:
    from reachgrasp.grasping.energy import GraspEnergy
    from reachgrasp.grasping.planner import run_chain

    en = GraspEnergy.for_planner(planner)
    run_chain(scene, en, min(steps, 500), seed, 20)  # warm-up
    t0 = time.perf_counter()
    res, _ = run_chain(scene, en, steps, seed, 20)
    seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_p, ev = run_chain(scene, en, steps, seed, 20, profile=True)
    prof_total = time.perf_counter() - t0
    split = dict(ev.timers)
    split["loop"] = max(prof_total - sum(split.values()), 0.0)
    pr, plan_seconds, plan_split, _ = _timed_plan(scene, planner, steps, seed)
    st = res.stats
    return {
        "seconds": seconds,
        "plan_seconds": plan_seconds,
        "evaluations": st.evaluations,
        "legal": st.legal,
        "jumps": st.jumps,
        "fails": st.fails,
        "best_energy": float(res.energies[0]) if len(res.energies) else None,
        "n_grasps": len(pr.grasps),
        "reachable_fraction": float(np.mean([g.R > 0 for g in pr.grasps])) if pr.grasps and pr.grasps[0].R is not None else None,
        "force_closure_fraction": float(np.mean([g.force_closure for g in pr.grasps])) if pr.grasps else None,
        "profiled_seconds": prof_total,
        "split_seconds": split,
        "plan_split_seconds": plan_split,
    }


def _print_split(split: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in split.items())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hands", default="fetch,staubli_barrett")
    ap.add_argument("--repeats", type=int, default=5, help="timed reachgrasp plan() calls (the median is reported)")
    ap.add_argument("--mass", type=float, default=None, help="reachgrasp: the object's mass (kg, object_mass_kg)")
    ap.add_argument("--preshape", default=None, help="reachgrasp: 'search' or 'synchronized' (default: PlanRequest's)")
    ap.add_argument("--closing-baseline", action="store_true",
                    help="also time reachgrasp plan() with every closing step checked (the closing before conservative "
                    "advancement), interleaved, and print the ratio")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    robots = [r.strip() for r in args.hands.split(",") if r.strip()]
    out: dict = {"steps": args.steps, "seed": args.seed, "numba_threads": os.environ.get("NUMBA_NUM_THREADS"),
                 "object_mass_kg": args.mass, "preshape": args.preshape}
    with tempfile.TemporaryDirectory() as tmp:
        mesh = _mesh_file(Path(tmp))
        for robot in robots:
            t0 = time.perf_counter()
            try:
                scene = _scene(robot, mesh)
            except Exception as e:  # noqa: BLE001 - report and continue with the other hand
                print(f"{robot}: cannot build the scene: {e}", file=sys.stderr)
                continue
            load = time.perf_counter() - t0
            rows = {p: _bench_one(scene, p, args.steps, args.seed) for p in ("sa-ours", "sa-cp")}
            short = SHORT.get(robot, robot)
            print(f"\n== {robot} (K = {scene.hand.n_contacts} contacts; scene load {load:.2f} s) ==")
            print(f"{'':22s}{'SA-Ours':>12s}{'SA-C&P':>12s}")
            for key, fmt in (("seconds", "{:12.3f}"), ("plan_seconds", "{:12.3f}"), ("evaluations", "{:12d}"),
                             ("legal", "{:12d}"), ("fails", "{:12d}"), ("reachable_fraction", "{:12.2f}"),
                             ("force_closure_fraction", "{:12.2f}")):
                vals = [rows[p][key] for p in ("sa-ours", "sa-cp")]
                print(f"{key:22s}" + "".join(fmt.format(v) if v is not None else f"{'-':>12s}" for v in vals))
            for stage in rows["sa-ours"]["split_seconds"]:
                vals = [rows[p]["split_seconds"][stage] for p in ("sa-ours", "sa-cp")]
                print(f"  {stage:20s}" + "".join(f"{v:12.3f}" for v in vals))
            for p in ("sa-ours", "sa-cp"):
                print(f"  {p} plan() split (s): {_print_split(rows[p]['plan_split_seconds'])}")
            opts = {k: v for k, v in (("object_mass_kg", args.mass), ("preshape", args.preshape)) if v is not None}
            rg_res, rg_s, rg_split, rg_times = _timed_plan(scene, "reachgrasp", args.steps, args.seed, args.repeats, **opts)
            rg_fc = float(np.mean([g.force_closure for g in rg_res.grasps])) if rg_res.grasps else None
            print(f"reachgrasp (IK-verified) plan(): {rg_s:.3f} s (median of {len(rg_times)}: "
                  f"{', '.join(f'{t:.3f}' for t in rg_times)}) for {rg_res.n_returned} grasps, force closure "
                  f"{'-' if rg_fc is None else f'{rg_fc:.2f}'}, {len(rg_res.stats)} annealing round(s) "
                  f"(target {PLAN_TARGET_SECONDS.get(robot, float('nan'))} s for the whole call)")
            print(f"  reachgrasp plan() split (s): {_print_split(rg_split)}")
            out[f"reachgrasp_{short}_plan_split_seconds"] = rg_split
            out[f"reachgrasp_{short}_plan_seconds"] = rg_s
            out[f"reachgrasp_{short}_plan_seconds_each"] = rg_times
            out[f"reachgrasp_{short}_force_closure_fraction"] = rg_fc
            out[f"reachgrasp_{short}_rounds"] = len(rg_res.stats)
            if args.closing_baseline:
                cb = _closing_baseline(scene, args.steps, args.seed, args.repeats, **opts)
                print(f"  closing baseline (every closing step checked), interleaved medians of {args.repeats}: "
                      f"{cb['seconds']:.3f} s with conservative advancement, {cb['step_by_step_seconds']:.3f} s "
                      f"without (ratio {cb['ratio']:.2f}); same grasps: {cb['same_grasps']}")
                out[f"reachgrasp_{short}_plan_seconds_interleaved"] = cb["seconds"]
                out[f"reachgrasp_{short}_plan_seconds_step_by_step"] = cb["step_by_step_seconds"]
                out[f"reachgrasp_{short}_plan_ratio_to_step_by_step"] = cb["ratio"]
                out[f"reachgrasp_{short}_same_grasps_as_step_by_step"] = cb["same_grasps"]
            s = rows["sa-ours"]["seconds"]
            print(f"SA-Ours {args.steps} steps: {s:.3f} s (target {TARGET_SECONDS.get(robot, float('nan'))} s; "
                  f"paper GraspIt {PAPER_SECONDS.get(robot, float('nan'))} s -> {PAPER_SECONDS.get(robot, float('nan')) / s:.1f}x faster)")
            for p in ("sa-ours", "sa-cp"):
                key = f"{p.replace('-', '_')}_{short}"
                out[f"{key}_seconds"] = rows[p]["seconds"]
                out[f"{key}_plan_seconds"] = rows[p]["plan_seconds"]
                out[f"{key}_split"] = rows[p]["split_seconds"]
                out[f"{key}_plan_split_seconds"] = rows[p]["plan_split_seconds"]
                out[f"{key}_evaluations"] = rows[p]["evaluations"]
            out[f"sa_ours_{short}_speedup_vs_paper"] = PAPER_SECONDS[robot] / s if robot in PAPER_SECONDS else None
            out[f"sa_ours_{short}_meets_target"] = bool(s <= TARGET_SECONDS.get(robot, float("inf")))
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
