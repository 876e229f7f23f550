"""Lift every grasp the ``reachgrasp`` planner returns on a scene set, with per-grasp features, to study which
features predict a lift (for choosing the returned order on a *tuning* set only).

Usage: ``python scripts/lift_study.py --robot fetch --scenes scenes/fetch_tuning.toml --out results/lift_study/fetch_tuning.jsonl``
(10K steps, seed 0, 20 grasps by default). One JSON line per grasp: scene, kind, rank, lift success and rise (m),
epsilon, n_contacts, energy, R, the approach direction's z (base frame), and the centre of mass in the palm frame
relative to the hand's approach point (m). Resumes: scenes already in ``--out`` are skipped.

Each line also stores the grasp itself (``grasp``, the ``Grasp`` model as JSON), so that a change of the lift
simulation can be measured on the same grasps: ``--relift IN --out OUT [--no-srdf-excludes]`` re-simulates every
stored grasp and writes the rows again with the new outcome.

``python scripts/lift_study.py --analyse results/lift_study/*.jsonl`` prints, per file, the lift success of the
first grasp under each candidate order (over the scenes with grasps) and the best any order could do.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


ORDERS = {
    "search (SA-Ours order)": lambda r: (r["rank"],),
    "epsilon, largest first": lambda r: (-(r["epsilon"] or 0.0),),
    "real contacts, most first": lambda r: (-r["n_contacts"], r["rank"]),
    "contacts, then epsilon": lambda r: (-r["n_contacts"], -(r["epsilon"] or 0.0)),
    "centre of mass nearest the grasp point": lambda r: (float(np.linalg.norm(r["com_palm_m"])),),
    "contacts, then centre of mass": lambda r: (-r["n_contacts"], float(np.linalg.norm(r["com_palm_m"]))),
    "epsilon x contacts": lambda r: (-(r["epsilon"] or 0.0) * r["n_contacts"],),
}


def analyse(paths: list[str]) -> None:
    for path in paths:
        by: dict[str, list[dict]] = {}
        for line in Path(path).read_text().splitlines():
            r = json.loads(line)
            if r.get("rank") is not None:
                by.setdefault(r["scene"], []).append(r)
        best = np.mean([any(r["lift"] for r in v) for v in by.values()])
        print(f"{path}: {len(by)} scenes with grasps; some grasp lifts in {best:.3f}")
        for name, key in ORDERS.items():
            print(f"  {name:42s} first grasp lifts: {np.mean([min(v, key=key)['lift'] for v in by.values()]):.3f}")


def relift(a: argparse.Namespace) -> None:
    from reachgrasp.evaluation.lift import LiftSettings, simulate_lift, ycb_mass
    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.models import Grasp

    settings = LiftSettings(srdf_excludes=not a.no_srdf_excludes, velocity_limited_closing=not a.step_closing,
                            breakaway_fingers=not a.rigid_fingers)
    entries = {e.name: e for e in load_scene_file(a.scenes, a.robot)}
    rows = [json.loads(l) for l in _read_text(a.relift).splitlines()]
    scenes: dict[str, object] = {}
    with Path(a.out).open("w") as f:
        for r in rows:
            if r.get("rank") is not None:
                if "grasp" not in r:
                    raise SystemExit(f"{a.relift}: rows without a stored grasp (written before grasps were kept)")
                e = entries[r["scene"]]
                scene = scenes.setdefault(r["scene"], build_scene(e))
                lr = simulate_lift(scene, Grasp.model_validate(r["grasp"]), float(ycb_mass(e.mesh_path)),
                                   seed=a.seed, settings=settings)
                r.update(lift=bool(lr.success), rise_m=float(lr.object_rise_m), slip_m=float(lr.slip_m))
            f.write(json.dumps(r) + "\n")


def _read_text(path: str) -> str:
    """A study file's text (``.gz`` files decompressed)."""
    import gzip

    p = Path(path)
    return gzip.decompress(p.read_bytes()).decode() if p.suffix == ".gz" else p.read_text()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--analyse", nargs="+", metavar="JSONL", help="print the order comparison of study files")
    ap.add_argument("--robot")
    ap.add_argument("--scenes")
    ap.add_argument("--out")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-grasps", type=int, default=20)
    ap.add_argument("--relift", metavar="JSONL", help="re-simulate the grasps stored in a study file into --out")
    ap.add_argument("--rigid-fingers", action="store_true",
                    help="couple breakaway fingers rigidly (the earlier simulation)")
    ap.add_argument("--step-closing", action="store_true",
                    help="close with step targets, not at the joints' URDF speed limits (the earlier simulation)")
    ap.add_argument("--no-srdf-excludes", action="store_true",
                    help="let the hand's SRDF-disabled link pairs collide in the lift (the earlier simulation)")
    a = ap.parse_args()
    if a.analyse:
        return analyse(a.analyse)
    if a.relift:
        if not (a.robot and a.scenes and a.out):
            ap.error("--relift needs --robot, --scenes and --out")
        return relift(a)
    if not (a.robot and a.scenes and a.out):
        ap.error("--robot, --scenes and --out are required (or --analyse FILES)")

    from reachgrasp.evaluation.lift import simulate_lift, ycb_mass
    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.grasping.planner import plan

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {json.loads(l)["scene"] for l in out.read_text().splitlines()} if out.is_file() else set()
    entries = load_scene_file(a.scenes, a.robot)
    for e in entries:
        if e.name in done:
            continue
        t0 = time.perf_counter()
        scene = build_scene(e)
        res = plan(scene, planner="reachgrasp", steps=a.steps, n_grasps=a.n_grasps, seed=a.seed, order="search",
                   rescue_rounds=0)  # the order and the rescue as the study measured them
        mass = float(ycb_mass(e.mesh_path))
        hand = scene.robot.config.raw.get("hand") or {}
        q = np.asarray(hand.get("approach_point", [0.0, 0.0, 0.0]), dtype=np.float64)
        com_obj = np.asarray(getattr(scene.object, "center_of_mass", np.zeros(3)), dtype=np.float64)
        rows = []
        for g in res.grasps:
            lr = simulate_lift(scene, g, mass, seed=a.seed)
            T_op = g.pose_in_object.matrix()
            com_palm = np.linalg.inv(T_op)[:3, :3] @ com_obj + np.linalg.inv(T_op)[:3, 3]
            rows.append({
                "scene": e.name, "kind": e.kind, "object": e.object_id, "mass_kg": mass, "rank": g.rank,
                "lift": bool(lr.success), "rise_m": float(lr.object_rise_m), "slip_m": float(lr.slip_m),
                "epsilon": g.epsilon, "n_contacts": g.n_contacts, "energy": g.energy, "R": g.R,
                "approach_z": float(g.approach_direction[2]), "com_palm_m": (com_palm - q).tolist(),
                "dofs": list(g.dofs), "grasp": g.model_dump(mode="json"),
            })
        if not rows:
            rows.append({"scene": e.name, "kind": e.kind, "object": e.object_id, "rank": None})
        with out.open("a") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
        n_lift = sum(bool(r.get("lift")) for r in rows)
        print(f"{e.name}: {len(res.grasps)} grasps, {n_lift} lift, {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    sys.exit(main())
