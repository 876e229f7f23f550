"""Benchmark the quality of the reachability SDF (the paper's Sec. III-A test) and the obstacle embeddings.

Run:  /work/venv/bin/python bench/sdf_eval.py [--robot fetch] [--full] [--out results/sdf_sweep] [--n 10000]
      [--seed 0] [--modes none,paper,hand,arm,arm_ik] [--workers 1] [--json]

1. Default evaluation: 10 cm / pi/4 / r = 1 (EDT) on the robot's shipped space, 10,000 random poses labelled by
   collision-free IK (reachgrasp.evaluation.sdf_eval.GT_SETTINGS).
2. The parameter sweep (reachgrasp.evaluation.sdf_eval.sweep): the grids of <= 1.5 M poses, or all nine with --full
   (missing reachability spaces are built and chunk-cached; the 5 cm / pi/8 grid is 21.6 M poses).
3. The obstacle comparison in scenes/sdf_obstacles_<robot>.toml (table + two boxes) for the embedding modes.

Every number printed is measured in this run (the ground truth is cached in --out and reused when its key matches).
With --json the LAST line is one JSON object: accuracy, precision, recall, sdf_generation_seconds (default cell),
sweep (one entry per combination), obstacles (one entry per mode), paper figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reachgrasp.evaluation import sdf_eval as ev  # noqa: E402
from reachgrasp.obstacles import load_obstacles  # noqa: E402
from reachgrasp.reachability.space import ReachabilitySpace  # noqa: E402
from reachgrasp.resources import load_robot  # noqa: E402


def _f(v: object) -> str:
    return "n/a" if v is None else f"{v:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="fetch")
    ap.add_argument("--full", action="store_true", help="all nine (res_lin, res_rot) grids (builds ~30 M poses once)")
    ap.add_argument("--out", type=Path, default=Path("results/sdf_sweep"))
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modes", default=",".join(ev.OBSTACLE_MODES))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    log = (lambda s: print(s, file=sys.stderr)) if a.json else print
    t_all = time.perf_counter()
    rb = load_robot(a.robot)
    space = ReachabilitySpace.load(Path(rb.config.root) / "reachability" / "paper.npz", robot=rb)
    a.out.mkdir(parents=True, exist_ok=True)

    log("== default evaluation (10 cm, pi/4, r = 1, EDT) ==")
    d = ev.evaluate(rb, space, n=a.n, seed=a.seed, gt_cache=a.out / "ground_truth.npz", log=log)
    log(f"ground truth: {d['ground_truth']['n_reachable']} / {a.n} reachable")
    log(f"accuracy {_f(d['accuracy'])}  precision {_f(d['precision'])}  recall {_f(d['recall'])}  F1 {_f(d['f1'])}  "
        f"SDF generation {d['sdf_generation_seconds']:.3f} s")  # fmt: skip
    log("paper: 0.979 / 0.92 at 10 cm, pi/4, r = 1; target accuracy >= 0.98, precision >= 0.95")

    log("== parameter sweep ==")
    sw = ev.sweep(rb, space, a.out, full=a.full, n=a.n, seed=a.seed, workers=a.workers, progress=not a.json, log=log)
    log(ev.sweep_markdown(sw))

    log("== obstacles (scenes/sdf_obstacles_%s.toml) ==" % rb.name)
    modes = [m for m in a.modes.split(",") if m]
    obs_res = None
    scene = ev.scene_path(rb.name, "obstacles")
    if scene.is_file():
        obs_res = ev.evaluate_obstacles(rb, space, load_obstacles(scene), n=a.n, seed=a.seed, modes=modes, gt_dir=a.out, log=log)
    else:
        log(f"no scene {scene}; skipped")

    R = {
        "robot": rb.name,
        "n": a.n,
        "seed": a.seed,
        "accuracy": d["accuracy"],
        "precision": d["precision"],
        "recall": d["recall"],
        "f1": d["f1"],
        "sdf_generation_seconds": d["sdf_generation_seconds"],
        "ground_truth_reachable": d["ground_truth"]["n_reachable"],
        "nearest_cell_label": {k: d["nearest_cell_label"][k] for k in ("accuracy", "precision", "recall")},
        "sweep_full": a.full,
        "sweep": [{k: row[k] for k in ("res_lin_cm", "res_rot", "r", "n_cells", "accuracy", "precision", "recall", "f1", "sdf_seconds")}
                  for row in sw["rows"]],  # fmt: skip
        "obstacles": None if obs_res is None else {
            "affected_poses": obs_res["affected"],
            "reachable_free": obs_res["ground_truth_free"]["n_reachable"],
            "reachable_with_obstacles": obs_res["ground_truth_obstacles"]["n_reachable"],
            "modes": {m: {k: v[k] for k in ("accuracy", "precision", "recall", "embed_seconds", "sdf_seconds", "cells_blocked",
                                          "affected_correct")} for m, v in obs_res["modes"].items()},
        },  # fmt: skip
        "paper": {"10cm_pi/4_r1": {"accuracy": 0.979, "precision": 0.92}, "5cm_pi/8": {"accuracy": 0.992, "precision": 0.973, "sdf_seconds": 177}},
        "total_seconds": time.perf_counter() - t_all,
    }
    if a.json:
        print(json.dumps(R, default=ev._json_default))
    else:
        print(f"total {R['total_seconds']:.1f} s")


if __name__ == "__main__":
    main()
