"""Re-simulate the lift of evaluation records after a change of the lift simulation, without planning again.

Every record with a stored ``lift_grasp`` (the grasp the evaluation lifted) is lifted again with today's
``LiftSettings``; its ``lift_success``, ``lift_rise_m`` and ``lift_slip_m`` are replaced and the values they had
are kept under ``lift_previous``. Records without a stored grasp are left as they are (and counted).

Usage: ``python scripts/relift_runs.py --robot fetch --scenes scenes/fetch_report.toml results/fetch_report/``
(then ``reachgrasp eval`` with the same arguments regenerates the summary from the records).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--scenes", required=True)
    ap.add_argument("out", help="the evaluation directory (its runs.jsonl is rewritten)")
    ap.add_argument("--planners", default="", help="only these planners (comma-separated; default all)")
    a = ap.parse_args()

    from reachgrasp.evaluation.lift import simulate_lift
    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.models import Grasp

    path = Path(a.out) / "runs.jsonl"
    entries = {e.name: e for e in load_scene_file(a.scenes, a.robot)}
    only = {p for p in a.planners.split(",") if p}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    scenes: dict[str, Any] = {}
    done = changed = skipped = 0
    for r in rows:
        if (only and r.get("planner") not in only) or r.get("robot") != a.robot:
            continue
        g = r.get("lift_grasp")
        if not g:
            skipped += r.get("lift_success") is not None
            continue
        if r["scene"] not in scenes:
            scenes[r["scene"]] = build_scene(entries[r["scene"]])
        lr = simulate_lift(scenes[r["scene"]], Grasp.model_validate(g), float(r["mass_kg"]), seed=int(r["seed"]))
        prev = {k: r.get(k) for k in ("lift_success", "lift_rise_m", "lift_slip_m")}
        r.setdefault("lift_previous", prev)
        r.update(lift_success=bool(lr.success), lift_rise_m=float(lr.object_rise_m), lift_slip_m=float(lr.slip_m))
        done += 1
        changed += prev["lift_success"] != r["lift_success"]
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".runs.", suffix=".jsonl")
    with os.fdopen(fd, "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, path)  # all or nothing: the records are never half rewritten
    print(f"{path}: {done} lifts re-simulated, {changed} changed outcome; {skipped} lifted records have no stored grasp")


if __name__ == "__main__":
    sys.exit(main())
