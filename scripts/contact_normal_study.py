"""Does closed-hand force closure predict the lift, with the object's mesh normals or the hand faces' normals at
the contacts? Re-closes every grasp a lift study stored (``scripts/lift_study.py``) under both contact-normal
rules and prints, per object and overall, how many grasps each rule calls force closure and how many of those
lift (the rule's precision) and how many lifting grasps it rejects.

Usage: ``python scripts/contact_normal_study.py --robot fetch --scenes scenes/fetch_tuning.toml results/lift_study/fetch_tuning.jsonl``
(tuning sets only: the rule is chosen here).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _read_text(path: str) -> str:
    """A study file's text (``.gz`` files decompressed)."""
    import gzip

    p = Path(path)
    return gzip.decompress(p.read_bytes()).decode() if p.suffix == ".gz" else p.read_text()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--scenes", required=True)
    ap.add_argument("study", help="a lift study file with stored grasps")
    ap.add_argument("--json", action="store_true", help="last line: one JSON object of the totals")
    ap.add_argument("--crease-angles", default="", help="also the face rule with these crease angles (degrees, comma-separated)")
    a = ap.parse_args()

    from reachgrasp.evaluation.scenes import build_scene, load_scene_file
    from reachgrasp.grasping import autograsp as ag
    from reachgrasp.grasping.closing import GridClosest, close_one, finish_quality
    from reachgrasp.models import Grasp

    entries = {e.name: e for e in load_scene_file(a.scenes, a.robot)}
    rows = [json.loads(l) for l in _read_text(a.study).splitlines()]
    rows = [r for r in rows if r.get("rank") is not None and "grasp" in r]
    import math

    from reachgrasp.grasping import hand as H

    face_rule = ag._patch_normals
    crease0 = H.CREASE_ANGLE
    angles = [float(x) for x in a.crease_angles.split(",") if x.strip()]
    rules = {"object normals": (lambda n_object, *_: n_object, crease0),
             f"patch normals {math.degrees(crease0):g} deg": (face_rule, crease0)}
    for deg in angles:
        rules[f"patch normals {deg:g} deg"] = (face_rule, math.radians(deg))
    stats: dict[tuple[str, str], list[int]] = collections.defaultdict(lambda: [0, 0, 0])  # fc, fc & lift, rejected lifts
    scenes: dict[str, Any] = {}
    try:
        for name, (rule, crease) in rules.items():
            ag._patch_normals = rule
            H.CREASE_ANGLE = crease
            for scene in scenes.values():
                scene.hand.__dict__.pop("_link_surface", None)  # the link normals at this crease angle
            for r in rows:
                if r["scene"] not in scenes:
                    scenes[r["scene"]] = build_scene(entries[r["scene"]])
                    scenes[r["scene"]].hand.__dict__.pop("_link_surface", None)
                scene = scenes[r["scene"]]
                g = Grasp.model_validate(r["grasp"])
                c = finish_quality(close_one(scene, g.pose_in_base.matrix(), np.asarray(g.pregrasp_dofs), GridClosest(scene.object)))
                fc = c.epsilon > 0.0
                for key in (r["object"], "all"):
                    s = stats[(key, name)]
                    s[0] += fc
                    s[1] += fc and r["lift"]
                    s[2] += (not fc) and r["lift"]
    finally:
        ag._patch_normals = face_rule
        H.CREASE_ANGLE = crease0
    n_lift = collections.Counter(r["object"] for r in rows if r["lift"])
    n_all = collections.Counter(r["object"] for r in rows)
    print(f"{a.study}: {len(rows)} grasps, {sum(n_lift.values())} lift (simulation as stored)")
    for key in sorted(n_all) + ["all"]:
        print(f"  {key:22s} n={n_all[key] if key != 'all' else len(rows):4d}")
        for name in rules:
            fc, ok, rej = stats[(key, name)]
            print(f"      {name:24s} FC {fc:4d}, of them lift {ok / fc if fc else float('nan'):.2f}, lifting rejected {rej:3d}")
    if a.json:
        out = {}
        for name in rules:
            fc, ok, rej = stats[("all", name)]
            out[name.replace(" ", "_")] = {"force_closure": fc, "force_closure_and_lift": ok, "lift_rejected": rej}
        print(json.dumps(out))


if __name__ == "__main__":
    sys.exit(main())
