"""Compare two evaluations of the same scenes run for run: the metrics over the runs both have, on the feasible
scenes, and which runs changed (a grasp found or lost, a lift won or lost).

Usage: ``python scripts/compare_runs.py --robot R --scenes scenes/R_S.toml BEFORE/ AFTER/ [--planner reachgrasp]
[--feasibility BEFORE/feasibility.json] [--seeds 0,1]`` (labels: BEFORE's by default). Both directories are evaluation
outputs (``runs.jsonl``); runs are matched by scene, steps and seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from statistics import median


def _runs(d: Path, planner: str) -> dict[tuple[str, int, int], dict]:
    rows = [json.loads(x) for x in (d / "runs.jsonl").read_text().splitlines() if x.strip()]
    return {(r["scene"], int(r["steps"]), int(r["seed"])): r for r in rows if r["planner"] == planner}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--scenes", required=True)
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--planner", default="reachgrasp")
    ap.add_argument("--feasibility", type=Path, default=None)
    ap.add_argument("--seeds", default=None, help="only these seeds (comma-separated; default: all)")
    a = ap.parse_args()

    from reachgrasp.evaluation.feasibility import read_labels
    from reachgrasp.evaluation.report import cell_metrics
    from reachgrasp.evaluation.scenes import load_scene_file

    specs = load_scene_file(a.scenes, a.robot)
    labels = read_labels(a.feasibility or a.before, specs) or {}
    b, c = _runs(a.before, a.planner), _runs(a.after, a.planner)
    seeds = None if a.seeds is None else {int(x) for x in a.seeds.split(",") if x.strip()}
    keys = sorted(k for k in b.keys() & c.keys() if labels.get(k[0]) and (seeds is None or k[2] in seeds))
    print(f"{len(keys)} runs on feasible scenes in both ({len(c)} in {a.after})")
    for name, d in (("before", b), ("after", c)):
        m = cell_metrics([d[k] for k in keys])
        ps = median(d[k].get("plan_seconds") or 0.0 for k in keys) if keys else float("nan")
        print(f"  {name:6s} reachable {m['reachable_pct']:.1f} %  any grasp {m['plan_success']:.2f}  lift "
              f"{m['lift_success']:.2f} ({m['lift_trials']})  attempts {m['plan_attempts']:.2f}  plan median {ps:.1f} s")
    for k in keys:
        x, y = b[k], c[k]
        fx, fy = bool(x.get("plan_found")), bool(y.get("plan_found"))
        lx, ly = x.get("lift_success"), y.get("lift_success")
        if fx != fy or lx != ly:
            print(f"  {k[0]:40s} seed {k[2]}: found {fx} -> {fy}, lift {lx} -> {ly}")


if __name__ == "__main__":
    main()
