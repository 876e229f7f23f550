#!/usr/bin/env python
"""Write the evaluation scene files scenes/fetch.toml and scenes/staubli_barrett.toml (the paper's table scenes).

The paper (Sec. V-B): three objects on a table, one the target and two distractors; 4 target meshes in 9
difficult-to-reach poses each, "either at the extent of the robot's workspace, or extremely close to the robot"
-> 36 scenes per robot. Here, per robot and target object (seeded, so the files are reproducible):

* 5 **far** poses: object centres where the robot's shipped reachability space (``robots/<robot>/reachability/
  paper.npz``, its ``mask``) still holds some grasping end-effector poses, but few: the *grasp score* of a
  position (reachable cells whose hand, ``reach`` metres along the approach axis, ends within 8 cm of the object
  centre, end-effector above the table) is between ``FAR_BAND`` of the best score on the table;
* 4 **near** poses: object centres on the table's robot-side edge (the arm must fold back over the table).

Each target stands upright on the table (random yaw); its z comes from the rotated mesh's lowest vertex, so it
rests on the table top (``CLEARANCE`` above it). Two distractors (a soup-can-sized cylinder and a juice-box-sized
box) are placed on the table 13-24 cm from the target, not overlapping it, each other or the table edge.

Fetch: the table is a scene obstacle in front of the robot (top at 0.72 m, x 0.42..1.22 m). Staubli-Barrett: the
table and safety walls are the robot's static environment (``robot.environment``, part of its shipped space),
so its scenes list only the distractors; targets stand on that table (top z = -0.425 m in the base frame).

Development sets (``--targets`` / ``--set``, ``--kinds``, ``--out-name``): any objects of ``objects/`` and two more
kinds of pose besides far/near:

* **border_clutter**: a far pose (as above) with a third distractor, a juice-box-sized box, in front of the target
  on the robot side: its centre 12-16 cm from the target's centre along the direction to the robot base (+-15 deg),
  pushed out to 1 cm clear of the target's footprint where the target is wider than that;
* **flat**: the object lying in its natural resting pose, the mesh's lowest-extent axis pointing up (identity for
  objects already flat in the YCB frame: plate, scissors, hammer, ...), at a far pose computed for that height.

``--set tuning|report`` takes the targets from ``scenes/sets.toml`` after checking that its split is the one its
groups and seed give. The shipped files are the defaults (4 targets, ``--kinds far:5,near:4``).

Usage: ``python scripts/make_scenes.py [--robot fetch|staubli_barrett|all] [--seed 0] [--out scenes]
[--targets id,id,... | --set tuning|report] [--kinds far:4,near:2,border_clutter:2,flat:1] [--out-name {robot}_tuning]``
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TARGETS = ("001_chips_can", "003_cracker_box", "006_mustard_bottle", "021_bleach_cleanser")
N_FAR, N_NEAR = 5, 4
KINDS = ("far", "near", "border_clutter", "flat")
FRONT_DIST = (0.12, 0.16)
"""border_clutter: centre distance (m) of the front distractor from the target's centre, towards the robot."""
FRONT = {"name": "front_box", "type": "box", "size": [0.065, 0.095, 0.16]}
FAR_BAND = (0.04, 0.30)
"""Far poses: grasp score within this fraction of the best score on the table (low but not zero)."""
CLEARANCE = 0.0005
"""Gap (m) between the object's lowest vertex and the table top (no initial contact penetration in simulation)."""
DISTRACTORS = (
    {"name": "can", "type": "cylinder", "radius": 0.034, "length": 0.102},
    {"name": "juice_box", "type": "box", "size": [0.065, 0.095, 0.16]},
)


@dataclass(frozen=True)
class Setup:
    robot: str
    table_top: float
    table_x: tuple[float, float]
    table_y: tuple[float, float]
    reach: float
    """Distance (m) from the end-effector origin along the approach axis to the grasp centre."""
    near_band: tuple[float, float]
    """Near poses: object centre distance (m) from the table's robot-side edge."""
    table_obstacle: dict | None
    """The table as a scene obstacle (None: the table is part of robot.environment)."""
    far_from_robot: float
    """Sign of x pointing away from the robot (+1 Fetch: table at +x; -1 Staubli: table at -x)."""


FETCH = Setup(
    robot="fetch", table_top=0.72, table_x=(0.42, 1.22), table_y=(-0.80, 0.80), reach=0.17,
    near_band=(0.07, 0.13), far_from_robot=+1.0,
    table_obstacle={"name": "table", "type": "box", "size": [0.80, 1.60, 0.04], "pose": [0.82, 0.0, 0.70, 0.0, 0.0, 0.0, 1.0]},
)
STAUBLI = Setup(
    # robot.toml [[environment]] table: size [0.9, 1.6, 0.05] at (-0.75, 0, -0.45) -> top -0.425, x -1.2..-0.3.
    robot="staubli_barrett", table_top=-0.425, table_x=(-1.20, -0.30), table_y=(-0.80, 0.80), reach=0.21,
    near_band=(0.07, 0.13), far_from_robot=-1.0, table_obstacle=None,
)
SETUPS = {"fetch": FETCH, "staubli_barrett": STAUBLI}


def yaw_quat(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_mul(a: list[float], b: list[float]) -> list[float]:
    """Hamilton product a * b of quaternions (x, y, z, w): rotate by b, then by a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]


def quat_matrix(q: list[float]) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def resting_quat(V: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) turning the mesh's lowest-extent axis (of its axis-aligned bbox) to +z."""
    axis = int(np.argmin(V.max(0) - V.min(0)))
    h = math.sqrt(0.5)
    return [[0.0, -h, 0.0, h], [h, 0.0, 0.0, h], [0.0, 0.0, 0.0, 1.0]][axis]  # x -> z, y -> z, identity


def load_vertices(obj_id: str) -> np.ndarray:
    import trimesh

    m = trimesh.load(REPO / "objects" / obj_id / "mesh.obj", force="mesh", process=False)
    return np.asarray(m.vertices, dtype=np.float64)


def grasp_cells(setup: Setup) -> tuple[np.ndarray, np.ndarray]:
    """(hand point, ee position) of every reachable cell of the shipped space whose ee is above the table."""
    from reachgrasp.grasping.hand import Hand
    from reachgrasp.reachability.space import ReachabilitySpace
    from reachgrasp.resources import load_robot
    from reachgrasp.rotations import pose6_to_matrix

    robot = load_robot(setup.robot)
    space = ReachabilitySpace.load(Path(robot.config.root) / "reachability" / "paper.npz")
    hand = Hand.load(robot, with_contacts=False)
    approach_ee = robot.T_ee_palm[:3, :3] @ np.asarray(hand.config.approach_direction, dtype=np.float64)
    T = pose6_to_matrix(space.grid.poses(np.flatnonzero(space.mask.ravel())))
    pos = T[:, :3, 3]
    tip = pos + setup.reach * (T[:, :3, :3] @ approach_ee)
    keep = pos[:, 2] > setup.table_top + 0.02
    return tip[keep], pos[keep]


def grasp_score(tips: np.ndarray, centres: np.ndarray, radius: float = 0.08) -> np.ndarray:
    """Number of reachable cells whose hand point is within ``radius`` of each centre."""
    from scipy.spatial import cKDTree

    tree = cKDTree(tips)
    return np.array([len(v) for v in tree.query_ball_point(centres, radius)], dtype=np.float64)


def far_band(s: np.ndarray, fits: np.ndarray) -> np.ndarray:
    """Grid positions whose grasp score ``s`` is within FAR_BAND of the best fitting one; if none is (scores jump
    from 0 to high, e.g. Staubli-Barrett and objects lower than a few cm), the lowest-scoring fifth of the fitting
    positions with a positive score."""
    smax = s[fits].max()
    ok = fits & (s > FAR_BAND[0] * smax) & (s <= FAR_BAND[1] * smax)
    if not ok.any():
        pos = fits & (s > 0)
        ok = pos & (s <= np.quantile(s[pos], 0.2))
    return ok


def footprint(V: np.ndarray, yaw: float, rest: np.ndarray | None = None) -> tuple[np.ndarray, float, float, float]:
    """Rotated vertices' xy bbox centre, xy radius about it, lowest z and height (rotation rot_z(yaw) @ rest)."""
    W = V @ (rot_z(yaw) if rest is None else rot_z(yaw) @ rest).T
    c = 0.5 * (W[:, :2].min(0) + W[:, :2].max(0))
    r = float(np.max(np.linalg.norm(W[:, :2] - c, axis=1)))
    return c, r, float(W[:, 2].min()), float(W[:, 2].max() - W[:, 2].min())


def on_table(setup: Setup, xy: np.ndarray, r: float, margin: float = 0.01) -> bool:
    (x0, x1), (y0, y1) = setup.table_x, setup.table_y
    return x0 + r + margin <= xy[0] <= x1 - r - margin and y0 + r + margin <= xy[1] <= y1 - r - margin


def pick_spread(rng: np.random.Generator, cand: np.ndarray, n: int, min_dist: float) -> list[int]:
    """n candidate indices, random first, then greedily far from the chosen ones (at least min_dist if possible)."""
    order = rng.permutation(len(cand))
    chosen = [int(order[0])]
    while len(chosen) < n:
        d = np.min(np.linalg.norm(cand[:, None, :] - cand[chosen][None], axis=2), axis=1)
        ok = np.flatnonzero(d >= min_dist)
        if len(ok) == 0:
            ok = np.argsort(-d)[: max(1, len(cand) // 10)]
        chosen.append(int(rng.choice(ok)))
    return chosen


def front_distractor(rng: np.random.Generator, setup: Setup, centre: np.ndarray, r_target: float) -> tuple[dict, float]:
    """The border_clutter box between the target (xy ``centre``, footprint radius ``r_target``) and the robot."""
    r = 0.5 * math.hypot(FRONT["size"][0], FRONT["size"][1])
    to_robot = -centre / np.linalg.norm(centre)
    for _ in range(2000):
        ang = math.atan2(to_robot[1], to_robot[0]) + rng.uniform(-math.pi / 12, math.pi / 12)
        dist = max(rng.uniform(*FRONT_DIST), r_target + r + 0.01)
        xy = centre + dist * np.array([math.cos(ang), math.sin(ang)])
        if on_table(setup, xy, r, margin=0.0):
            break
    else:
        raise RuntimeError(f"cannot place the front distractor near {centre}")
    yaw = rng.uniform(-math.pi, math.pi)
    d = dict(FRONT)
    d["pose"] = [round(float(xy[0]), 4), round(float(xy[1]), 4), round(setup.table_top + FRONT["size"][2] / 2 + CLEARANCE, 4)] + [
        round(v, 6) for v in yaw_quat(yaw)
    ]
    return d, r


def distractors(rng: np.random.Generator, setup: Setup, centre: np.ndarray, r_target: float,
                others: tuple[tuple[np.ndarray, float], ...] = ()) -> list[dict]:
    """The can and the juice box 13-24 cm from the target, clear of it and of ``others`` ((xy, radius) pairs)."""
    out: list[dict] = []
    placed: list[tuple[np.ndarray, float]] = [(centre, r_target), *others]
    for spec in DISTRACTORS:
        if spec["type"] == "cylinder":
            r, h = spec["radius"], spec["length"]
        else:
            r, h = 0.5 * math.hypot(spec["size"][0], spec["size"][1]), spec["size"][2]
        for _ in range(2000):
            ang = rng.uniform(-math.pi, math.pi)
            dist = rng.uniform(0.13, 0.24) + r_target
            xy = centre + dist * np.array([math.cos(ang), math.sin(ang)])
            if not on_table(setup, xy, r):
                continue
            if all(np.linalg.norm(xy - c) >= rc + r + 0.02 for c, rc in placed):
                break
        else:
            raise RuntimeError(f"cannot place distractor {spec['name']} near {centre}")
        placed.append((xy, r))
        yaw = rng.uniform(-math.pi, math.pi)
        d = {k: v for k, v in spec.items()}
        d["pose"] = [round(float(xy[0]), 4), round(float(xy[1]), 4), round(setup.table_top + h / 2 + CLEARANCE, 4)] + [
            round(v, 6) for v in yaw_quat(yaw)
        ]
        out.append(d)
    return out


def make_scenes(setup: Setup, seed: int = 0, targets: tuple[str, ...] = TARGETS,
                kinds: dict[str, int] | None = None) -> list[dict]:
    """Scene dicts for ``targets``, ``kinds[kind]`` poses of each (default: far 5, near 4), seeded."""
    kinds = {"far": N_FAR, "near": N_NEAR} if kinds is None else kinds
    rng = np.random.default_rng(seed)
    tips, _ = grasp_cells(setup)
    scenes: list[dict] = []
    (x0, x1), (y0, y1) = setup.table_x, setup.table_y
    xs = np.arange(x0, x1 + 1e-9, 0.02)
    ys = np.arange(y0, y1 + 1e-9, 0.02)
    G = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    edge = x0 if setup.far_from_robot > 0 else x1  # the table's robot-side edge
    for obj_id in targets:
        V = load_vertices(obj_id)
        # Score at the object's mid-height, for an upright object (yaw does not change the height).
        _, r_fp, zmin, height = footprint(V, 0.0)
        mid = setup.table_top + 0.5 * height
        s = grasp_score(tips, np.c_[G, np.full(len(G), mid)])
        fits = np.array([on_table(setup, p, r_fp) for p in G])
        smax = s[fits].max()
        far_ok = far_band(s, fits)
        # Far = the extent of the workspace: keep the half of the band farther from the robot.
        dist_robot = np.linalg.norm(G, axis=1)
        far_ok &= dist_robot >= np.median(dist_robot[far_ok])
        dx = (G[:, 0] - edge) * setup.far_from_robot
        near_ok = fits & (dx >= setup.near_band[0]) & (dx <= setup.near_band[1]) & (np.abs(G[:, 1]) <= 0.45) & (s > 0)
        if not near_ok.any():  # too wide for the near band: the fitting positions closest to the robot-side edge
            reach_ok = fits & (np.abs(G[:, 1]) <= 0.45) & (s > 0)
            near_ok = reach_ok & (dx <= dx[reach_ok].min() + 0.06)
        far_idx = np.flatnonzero(far_ok)
        near_idx = np.flatnonzero(near_ok)
        picks = [("far", far_idx[i]) for i in pick_spread(rng, G[far_idx], kinds.get("far", 0), 0.25)] if kinds.get("far") else []
        picks += [("near", near_idx[i]) for i in pick_spread(rng, G[near_idx], kinds["near"], 0.20)] if kinds.get("near") else []
        if kinds.get("border_clutter"):
            picks += [("border_clutter", far_idx[i]) for i in pick_spread(rng, G[far_idx], kinds["border_clutter"], 0.25)]
        rest = quat_matrix(resting_quat(V))
        flat_s = s
        if kinds.get("flat"):
            # Far band again, scored at the mid-height of the resting object.
            _, r_flat, _, h_flat = footprint(V, 0.0, rest)
            flat_s = grasp_score(tips, np.c_[G, np.full(len(G), setup.table_top + 0.5 * h_flat)])
            flat_fits = np.array([on_table(setup, p, r_flat) for p in G])
            fmax = flat_s[flat_fits].max()
            flat_ok = far_band(flat_s, flat_fits)
            flat_ok &= dist_robot >= np.median(dist_robot[flat_ok])
            flat_idx = np.flatnonzero(flat_ok)
            picks += [("flat", flat_idx[i]) for i in pick_spread(rng, G[flat_idx], kinds["flat"], 0.25)]
        for k, (kind, gi) in enumerate(picks):
            yaw = float(rng.uniform(-math.pi, math.pi))
            q = yaw_quat(yaw)
            if kind == "flat":
                q = quat_mul(q, resting_quat(V))
                c, r, zlow, _ = footprint(V, yaw, rest)
                score = float(flat_s[gi] / fmax)
            else:
                c, r, zlow, _ = footprint(V, yaw)
                score = float(s[gi] / smax)
            xy = G[gi]
            t = np.r_[xy - c, setup.table_top - zlow + CLEARANCE]
            obstacles = [dict(setup.table_obstacle)] if setup.table_obstacle else []
            others: tuple[tuple[np.ndarray, float], ...] = ()
            if kind == "border_clutter":
                front, r_front = front_distractor(rng, setup, xy, r)
                obstacles.append(front)
                others = ((np.asarray(front["pose"][:2]), r_front),)
            scene = {
                "name": f"{obj_id}_{kind}{k}",
                "kind": kind,
                "robot": setup.robot,
                "object": {"mesh": f"../objects/{obj_id}/mesh.obj", "pose": [round(float(v), 5) for v in t] + [round(v, 6) for v in q]},
                "obstacles": obstacles + distractors(rng, setup, xy, r, others),
                "sdf": "default",
                "_score": score,
            }
            scenes.append(scene)
    return scenes


def _fmt(v: object) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(round(v, 6))
    return str(v)


def to_toml(setup: Setup, scenes: list[dict], seed: int, out_name: str | None = None, extra_args: str = "") -> str:
    out_name = out_name or setup.robot
    lines = [
        f"# Evaluation scenes for {setup.robot} (`reachgrasp eval --robot {setup.robot} --scenes scenes/{out_name}.toml`).",
        f"# Written by scripts/make_scenes.py --robot {setup.robot} --seed {seed}{extra_args}; edit the script, not this file.",
        "# Each [[scenes]] entry is a reachgrasp.scene.Scene dict (robot, object {mesh, pose}, obstacles, sdf) plus",
        "# evaluation metadata: name (unique key of the run records) and kind (far = extent of the workspace, near =",
        "# close to the robot). Frame: the robot base frame, metres; pose = [x, y, z, qx, qy, qz, qw] of the mesh frame",
        "# (objects) or the shape centre (obstacles). Mesh paths are relative to this file.",
    ]
    if any(sc["kind"] in ("border_clutter", "flat") for sc in scenes):
        lines.append("# border_clutter = a far pose with a box 12-16 cm in front of the target on the robot side; flat = the")
        lines.append("# target lying with its lowest-extent axis up, at a far pose (see scripts/make_scenes.py).")
    if setup.table_obstacle is None:
        lines.append("# The table (top z = -0.425 m) and the safety walls are the robot's static environment (robot.toml).")
    for sc in scenes:
        lines += ["", "[[scenes]]", f"name = {_fmt(sc['name'])}", f"kind = {_fmt(sc['kind'])}",
                  f"robot = {_fmt(sc['robot'])}", f"sdf = {_fmt(sc['sdf'])}",
                  f"# grasp score {sc['_score']:.3f} of the best position on the table",
                  f"object = {{ mesh = {_fmt(sc['object']['mesh'])}, pose = {_fmt(sc['object']['pose'])} }}"]
        for ob in sc["obstacles"]:
            lines += ["", "[[scenes.obstacles]]"] + [f"{k} = {_fmt(v)}" for k, v in ob.items()]
    return "\n".join(lines) + "\n"


def split_sets(path: Path) -> dict[str, list[str]]:
    """The sets of ``path`` (scenes/sets.toml), after checking they are its seeded shuffle within its groups."""
    import tomllib

    d = tomllib.loads(path.read_text())
    rng = np.random.default_rng(int(d["seed"]))
    seq: list[str] = []
    for ids in d["groups"].values():
        seq += [ids[i] for i in rng.permutation(len(ids))]
    want = {"tuning": sorted(seq[0::2]), "report": sorted(seq[1::2])}
    got = {k: sorted(v) for k, v in d["sets"].items()}
    if got != want:
        raise SystemExit(f"error: {path}: [sets] {got} differ from the seeded split of [groups] {want}")
    if set(seq) & set(d["seen"]):
        raise SystemExit(f"error: {path}: seen objects in [groups]: {sorted(set(seq) & set(d['seen']))}")
    return got


def parse_kinds(text: str) -> dict[str, int]:
    """``far:4,near:2,...`` -> {kind: count}; kinds from KINDS, counts >= 0."""
    out: dict[str, int] = {}
    for part in text.split(","):
        kind, _, n = part.partition(":")
        if kind not in KINDS or not n.isdigit():
            raise SystemExit(f"error: --kinds: expected kind:count with kind in {KINDS}, got {part!r}")
        out[kind] = int(n)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="all", choices=["all", *SETUPS])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=REPO / "scenes")
    ap.add_argument("--targets", default=None, help="comma-separated object ids of objects/ (default: the 4 paper targets)")
    ap.add_argument("--set", dest="set_name", default=None, help="targets = this set of scenes/sets.toml (tuning, report)")
    ap.add_argument("--kinds", default="far:5,near:4", help="poses per target and kind, e.g. far:4,near:2,border_clutter:2,flat:1")
    ap.add_argument("--out-name", default="{robot}", help="file name (without .toml) in --out; {robot} is replaced")
    a = ap.parse_args()
    if a.targets and a.set_name:
        raise SystemExit("error: --targets and --set: give one of them")
    targets = TARGETS
    extra = ""
    if a.set_name:
        sets = split_sets(REPO / "scenes" / "sets.toml")
        if a.set_name not in sets:
            raise SystemExit(f"error: --set: expected one of {sorted(sets)}, got {a.set_name!r}")
        targets = tuple(sets[a.set_name])
        extra += f" --set {a.set_name}"
    elif a.targets:
        targets = tuple(t.strip() for t in a.targets.split(",") if t.strip())
        extra += f" --targets {','.join(targets)}"
    for t in targets:
        if not (REPO / "objects" / t / "mesh.obj").is_file():
            raise SystemExit(f"error: --targets: no objects/{t}/mesh.obj")
    kinds = parse_kinds(a.kinds)
    if a.kinds != "far:5,near:4":
        extra += f" --kinds {a.kinds}"
    if a.robot == "all" and "{robot}" not in a.out_name:
        raise SystemExit("error: --out-name: must contain {robot} with --robot all (one file per robot)")
    for name in SETUPS if a.robot == "all" else [a.robot]:
        setup = SETUPS[name]
        scenes = make_scenes(setup, a.seed, targets, kinds)
        out_name = a.out_name.replace("{robot}", name)
        path = a.out / f"{out_name}.toml"
        args = extra + (f" --out-name {out_name}" if out_name != name else "")
        path.write_text(to_toml(setup, scenes, a.seed, out_name, args))
        counts = ", ".join(f"{sum(s['kind'] == k for s in scenes)} {k}" for k in KINDS if any(s["kind"] == k for s in scenes))
        print(f"{path}: {len(scenes)} scenes ({counts})")


if __name__ == "__main__":
    main()
