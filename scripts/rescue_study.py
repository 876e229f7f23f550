"""How many rescue rounds would the empty runs on feasible scenes have needed? (tuning sets only)

For every recorded ``reachgrasp`` run of a tuning set that returned no grasp on a scene labelled feasible, plan the
same scene and seed again with ``--rescue-rounds`` rounds and record how many annealing rounds the plan used and
whether it found a grasp. The planner stops at the first round that gives a verified grasp that holds, and the
rounds' seeds do not depend on how many may follow, so "found in round k" means any ``rescue_rounds >= k - 3``
(three regular rounds first) finds the same grasp.

Usage::

    python scripts/rescue_study.py results/fetch_tuning results/staubli_barrett_tuning --rescue-rounds 24 \\
        --out results/rescue_study/rounds.jsonl
    python scripts/rescue_study.py --analyse results/rescue_study/rounds.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _empty_feasible_runs(result_dir: Path) -> list[tuple[str, str, int]]:
    labels = json.loads((result_dir / "feasibility.json").read_text())["scenes"]
    out = []
    for line in (result_dir / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["planner"] == "reachgrasp" and not r["n_grasps"] and (labels.get(r["scene"]) or {}).get("feasible"):
            out.append((r["robot"], r["scene"], int(r["seed"])))
    return sorted(set(out))


def run(dirs: list[Path], rescue_rounds: int, out: Path, steps: int) -> None:
    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.grasping.planner import plan

    out.parent.mkdir(parents=True, exist_ok=True)
    done = {(r["robot"], r["scene"], r["seed"]) for r in map(json.loads, out.read_text().splitlines())} if out.exists() else set()
    for d in dirs:
        scene_file = Path("scenes") / f"{d.name}.toml"  # results/<set>/ holds the runs of scenes/<set>.toml
        todo = [t for t in _empty_feasible_runs(d) if t not in done]
        for robot, name, seed in todo:
            entry = {e.name: e for e in load_scene_file(scene_file, robot=robot)}[name]
            t0 = time.perf_counter()
            res = plan(build_scene(entry), "reachgrasp", steps=steps, seed=seed, rescue_rounds=rescue_rounds)
            rec = {"robot": robot, "scene": name, "seed": seed, "rescue_rounds": rescue_rounds, "n_grasps": res.n_returned,
                   "rounds": len(res.stats), "seconds": time.perf_counter() - t0}  # fmt: skip
            print(json.dumps(rec), flush=True)
            with out.open("a") as f:
                f.write(json.dumps(rec) + "\n")


def analyse(path: Path) -> None:
    recs = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    print(f"{path}: {len(recs)} empty runs on feasible scenes re-planned")
    for n in (8, 12, 16, 20, 24):
        found = sum(1 for r in recs if r["n_grasps"] and r["rounds"] <= 3 + n)
        print(f"  rescue_rounds = {n:2d}: {found} of {len(recs)} find a grasp")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="*", type=Path, help="tuning-set result directories (runs.jsonl, feasibility.json)")
    ap.add_argument("--rescue-rounds", type=int, default=24)
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--out", type=Path, default=Path("results/rescue_study/rounds.jsonl"))
    ap.add_argument("--analyse", type=Path, help="print the summary of a rounds file")
    a = ap.parse_args(argv)
    if a.analyse:
        analyse(a.analyse)
        return 0
    if not a.dirs:
        ap.error("give the result directories, or --analyse FILE")
    run(a.dirs, a.rescue_rounds, a.out, a.steps)
    analyse(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
