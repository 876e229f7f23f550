"""Benchmark an object's distance grid (the preparation a mesh upload triggers): build time and node count.

Run:  python bench/object_field.py [--sizes 0.2,0.5,1.0,2.0] [--baseline 0.5] [--json]

Each object is a cube of the given edge (m), prepared as the planner prepares any target (``GraspObject``'s
spacing, coarsened where the grid would exceed ``MAX_FIELD_NODES``) and built without the on-disk cache.
``--baseline EDGES`` also builds those cubes as before the caps (the 2.5 mm default spacing whatever the size, far
nodes among every coarse sample) and prints the ratio; it takes minutes from 0.5 m on (and GBs from 1 m on). Every
number printed is measured in this run; with ``--json`` the LAST line is one JSON object (keys carry units).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reachgrasp.grasping import objects  # noqa: E402
from reachgrasp.grasping.objects import MAX_FIELD_NODES, GraspObject, build_distance_field  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="0.2,0.5,1.0,2.0", help="cube edges (m), comma-separated")
    ap.add_argument("--baseline", default="", help="cube edges (m) also built without the caps (slow)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    import trimesh

    rows = []
    for edge in (float(x) for x in a.sizes.split(",") if x.strip()):
        obj = GraspObject(trimesh.creation.box((edge, edge, edge)), name=f"cube_{edge:g}m")
        t = time.perf_counter()
        f = build_distance_field(obj.mesh, obj.sdf_spacing, obj.sdf_margin)
        dt = time.perf_counter() - t
        rows.append({"edge_m": edge, "spacing_m": obj.sdf_spacing, "nodes": int(np.prod(f.values.shape)),
                     "build_seconds": dt})
        print(f"cube {edge:g} m: spacing {1000 * obj.sdf_spacing:.1f} mm, {np.prod(f.values.shape) / 1e6:.2f}M nodes "
              f"(cap {MAX_FIELD_NODES / 1e6:.1f}M), built in {dt:.1f} s", flush=True)
        if edge in {float(x) for x in a.baseline.split(",") if x.strip()}:
            far, objects.FAR_SAMPLES = objects.FAR_SAMPLES, 10**12
            try:
                t = time.perf_counter()
                fb = build_distance_field(obj.mesh, 0.0025, obj.sdf_margin)
                db = time.perf_counter() - t
            finally:
                objects.FAR_SAMPLES = far
            rows[-1].update(baseline_nodes=int(np.prod(fb.values.shape)), baseline_build_seconds=db)
            print(f"  before the caps: 2.5 mm, {np.prod(fb.values.shape) / 1e6:.2f}M nodes, built in {db:.1f} s "
                  f"({db / dt:.1f}x the capped build)", flush=True)
    if a.json:
        print(json.dumps({"max_field_nodes": MAX_FIELD_NODES, "objects": rows,
                          "build_seconds_max": max(r["build_seconds"] for r in rows)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
