"""Quality of the reachability SDF: classification of random poses against collision-free IK (the paper's sweep).

The paper (Sec. "Reachability Space Representation") draws 10,000 random grasp poses, labels each by whether a
collision-free IK solution exists, and scores an SDF by how many of them the sign of the interpolated field
classifies correctly (positive = reachable). This module does the same:

* :func:`sample_poses`: ``n`` poses, seeded. Positions uniform in the grid's box ``[mins, maxs)`` (the configured
  bounds, e.g. x in [0, 1.2) m for Fetch, so the strip beyond the last sample is included and read by the field's
  outside-the-grid extrapolation). Rotations, by default, **uniform in RPY**: roll, pitch and yaw each uniform in
  the grid's angle range ([-pi, pi) for the paper grids), i.e. uniform in the grid's own parametrisation, as the
  grid itself samples them. This is NOT the uniform (Haar) distribution on SO(3): it over-weights orientations near
  pitch = +-pi/2. ``rotations="so3"`` draws Haar-uniform rotations instead (converted to RPY with pitch in
  [-pi/2, pi/2], so only half of the grid's pitch range is visited).
* :func:`ground_truth`: batched collision-free IK (:class:`reachgrasp.kinematics.ik.IKSolver`) with more effort than the
  offline build (``GT_SETTINGS``: 100 LM iterations per start and 50 random restarts, vs 40 / 6), seeded first by
  the stored joint solutions of the 64 grid cells around each pose (when a space is given) and by caller seeds.
  Seeds only help the solver find solutions; every solution is verified (FK within 1 mm / 0.01 rad, joint limits,
  self-collision, collision with the environment), so the seeds cannot make a pose look reachable. The number of
  poses solved without any seed is recorded too (``n_reachable_unseeded``). With obstacles, the IK's collision
  world is the robot's static environment plus the obstacles, so a converged solution that hits an obstacle is
  rejected and the target is re-solved from further starts (not just post-filtered).
* :func:`evaluate_field`: confusion counts of ``sdf(pose) > threshold`` against the labels (threshold 0 = the
  paper's sign test); :class:`Metrics` gives accuracy, precision, recall and F1 (reachable = positive class).
* :func:`sweep`: the paper's parameter sweep over ``res_lin`` x ``res_rot`` x ``r``; each (res_lin, res_rot) pair
  needs a reachability space on that grid (same bounds as the robot's paper grid, position steps ``res_lin``,
  pitch/yaw steps ``res_rot``, roll step kept from the paper grid: pi for Fetch), built with
  :func:`reachgrasp.reachability.space.build_reachability` (chunk-cached). ``r`` only changes the metric of the field.
* :func:`evaluate_obstacles`: the same test in a scene with obstacles, for no embedding, the paper's embedding
  (grid positions inside obstacles grown by the robot's ``hand_radius``), hand-aware (the hand's collision
  geometry at each cell's pose) and arm-aware (stored joint solutions re-checked against the obstacles).

Times are wall-clock seconds on the current machine (numba kernels are compiled before timing).
"""

from __future__ import annotations

import csv
import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.reachability.grid import GridSpec
from reachgrasp.reachability.scene_field import hand_geometry_ee
from reachgrasp.kinematics.ik import IKSettings, IKSolver, Reason

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.reachability.space import ReachabilitySpace
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.reachability.sdf import ReachabilitySDF

__all__ = [
    "GT_SETTINGS",
    "SWEEP_RES_LIN",
    "SWEEP_RES_ROT",
    "SWEEP_R",
    "DEFAULT_MAX_POSES",
    "PAPER_FIGURES",
    "Metrics",
    "confusion",
    "sample_poses",
    "GroundTruth",
    "ground_truth",
    "corner_seeds",
    "evaluate_field",
    "evaluate",
    "sweep_grid",
    "sweep_cells",
    "sweep",
    "space_for_grid",
    "hand_geometry_ee",
    "evaluate_obstacles",
    "OBSTACLE_MODES",
    "arm_resolver",
    "neighbour_cells",
    "scene_path",
    "rot_label",
]

GT_SETTINGS = IKSettings(max_iter=100, restarts=50)
"""IK effort for ground-truth labels (the offline build uses ``IKSettings()``: 40 iterations, 6 restarts).
On 10,000 random Fetch poses, 50 restarts found the same 1,454 solutions as 200 restarts / 150 iterations."""

SWEEP_RES_LIN = (0.05, 0.10, 0.20)
SWEEP_RES_ROT = (math.pi / 8, math.pi / 4, math.pi / 2)
SWEEP_R = (0.1, 1.0, 2.0, 5.0, 10.0)
DEFAULT_MAX_POSES = 1_500_000
"""Grids of the sweep with more poses than this are built only with ``full=True`` (for Fetch: 10 cm / pi/8,
2.7 M poses; 5 cm / pi/4, 5.4 M; 5 cm / pi/8, 21.6 M). The default sweep has 20 cm x {pi/8, pi/4, pi/2},
10 cm x {pi/4, pi/2} and 5 cm x pi/2 (at most 1.35 M poses each, about a minute to build)."""

PAPER_FIGURES = {
    (0.10, "pi/4", 1.0): {"accuracy": 0.979, "precision": 0.92, "sdf_seconds": "< 3"},
    (0.05, "pi/8", None): {"accuracy": 0.992, "precision": 0.973, "sdf_seconds": 177},
}
"""What the paper reports (Sec. III-A); r is not stated for the 5 cm / pi/8 figures."""

_F = NDArray[np.float64]


# =============================================================================================================
# metrics
# =============================================================================================================
def _ratio(a: int, b: int) -> float:
    return a / b if b else float("nan")


@dataclass(frozen=True)
class Metrics:
    """Confusion counts of a binary classifier, reachable = positive. Undefined ratios are NaN."""

    tp: int
    fp: int
    tn: int
    fn: int

    @property
    def n(self) -> int:
        return self.tp + self.fp + self.tn + self.fn

    @property
    def accuracy(self) -> float:
        return _ratio(self.tp + self.tn, self.n)

    @property
    def precision(self) -> float:
        """Of the poses classified reachable, the fraction that are reachable: TP / (TP + FP)."""
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        """Of the reachable poses, the fraction classified reachable: TP / (TP + FN)."""
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        if math.isnan(p) or math.isnan(r) or p + r == 0:
            return float("nan")
        return 2 * p * r / (p + r)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly (NaN -> None)."""
        out: dict[str, Any] = {"n": self.n, "tp": self.tp, "fp": self.fp, "tn": self.tn, "fn": self.fn}
        for k in ("accuracy", "precision", "recall", "f1"):
            v = getattr(self, k)
            out[k] = None if math.isnan(v) else float(v)
        return out


def confusion(truth: ArrayLike, predicted: ArrayLike) -> Metrics:
    """Metrics of boolean predictions against boolean truth (same length)."""
    t = np.asarray(truth)
    p = np.asarray(predicted)
    if t.dtype != np.bool_ or p.dtype != np.bool_:
        raise ValueError(f"truth and predicted must be boolean arrays, got {t.dtype} and {p.dtype}")
    if t.shape != p.shape or t.ndim != 1:
        raise ValueError(f"truth and predicted must be 1-D of the same length, got {t.shape} and {p.shape}")
    return Metrics(int(np.sum(t & p)), int(np.sum(~t & p)), int(np.sum(~t & ~p)), int(np.sum(t & ~p)))


# =============================================================================================================
# samples and ground truth
# =============================================================================================================
def sample_poses(grid: GridSpec, n: int, seed: int = 0, rotations: str = "rpy") -> _F:
    """(n, 6) random poses in the grid's box (see the module docstring for the distribution). Seeded."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if rotations not in ("rpy", "so3"):
        raise ValueError(f"rotations must be 'rpy' or 'so3', got {rotations!r}")
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(grid.mins), np.asarray(grid.maxs)
    P = lo + (hi - lo) * rng.random((n, 6))
    if rotations == "so3":
        from reachgrasp.rotations import matrix_to_rpy, quat_to_matrix

        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        P[:, 3:] = matrix_to_rpy(quat_to_matrix(q))
    return P


def corner_seeds(space: "ReachabilitySpace", poses6: ArrayLike) -> _F:
    """(64, N, n_dof) stored joint solutions of the 2^6 grid cells around each pose (NaN: unreachable / outside)."""
    g = space.grid
    P = np.atleast_2d(np.asarray(poses6, dtype=np.float64))
    u = g.continuous_index(P)
    f = np.floor(u).astype(np.int64)
    out = np.full((64, len(P), len(space.joint_names)), np.nan)
    for c in range(64):
        idx = f + np.array([(c >> a) & 1 for a in range(6)], dtype=np.int64)
        ok = np.ones(len(P), bool)
        for a, (m, per) in enumerate(zip(g.shape, g.periodic)):
            if per:
                idx[:, a] %= m
            else:
                ok &= (idx[:, a] >= 0) & (idx[:, a] < m)
        flat = np.full(len(P), -1, dtype=np.int64)
        flat[ok] = np.ravel_multi_index(tuple(idx[ok].T), g.shape)
        out[c] = space.solution_of_cells(flat)
    return out


@dataclass
class GroundTruth:
    """IK labels of a pose set. ``q`` holds the verified joint solution (NaN where unreachable)."""

    poses: _F
    reachable: NDArray[np.bool_]
    reason: NDArray[np.int8]
    q: _F
    key: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    n_reachable_unseeded: int = -1

    @property
    def n(self) -> int:
        return len(self.poses)

    @property
    def n_reachable(self) -> int:
        return int(self.reachable.sum())

    def reason_counts(self) -> dict[str, int]:
        return {Reason(int(k)).name: int(v) for k, v in zip(*np.unique(self.reason, return_counts=True))}

    def summary(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "n_reachable": self.n_reachable,
            "n_reachable_unseeded": self.n_reachable_unseeded,
            "reasons": self.reason_counts(),
            "seconds": round(self.seconds, 3),
            "ik_settings": self.key.get("ik_settings"),
            "rotations": self.key.get("rotations"),
            "seed": self.key.get("seed"),
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, poses=self.poses, reachable=self.reachable, reason=self.reason, q=self.q,
                            key=np.array(json.dumps(self.key, sort_keys=True)), seconds=self.seconds,
                            n_reachable_unseeded=self.n_reachable_unseeded)  # fmt: skip
        return path

    @classmethod
    def load(cls, path: str | Path) -> "GroundTruth":
        with np.load(Path(path), allow_pickle=False) as z:
            return cls(z["poses"].copy(), z["reachable"].copy(), z["reason"].copy(), z["q"].copy(),
                       json.loads(str(z["key"])), float(z["seconds"]), int(z["n_reachable_unseeded"]))  # fmt: skip


def gt_key(robot: "Robot", grid: GridSpec, n: int, seed: int, rotations: str, settings: IKSettings,
           obstacles: Sequence[Any] | None, seeded_by: str | None) -> dict[str, Any]:  # fmt: skip
    """What decides a ground-truth set (a cache is reused only if its key is equal)."""
    from reachgrasp.reachability.space import robot_hash

    return {
        "robot": robot.name,
        "robot_hash": robot_hash(robot),
        "bounds": [list(grid.mins), list(grid.maxs)],
        "n": int(n),
        "seed": int(seed),
        "rotations": rotations,
        "ik_settings": settings.to_dict(),
        "obstacles": [o.to_dict() for o in obstacles] if obstacles else [],
        "seeded_by": seeded_by,
    }


def ground_truth(
    robot: "Robot",
    poses: ArrayLike,
    space: "ReachabilitySpace | None" = None,
    obstacles: Sequence[Any] | None = None,
    settings: IKSettings = GT_SETTINGS,
    seeds: ArrayLike | None = None,
    check_unseeded: bool = True,
    key: dict[str, Any] | None = None,
) -> GroundTruth:
    """Collision-free IK labels of ``poses`` (N x 6, base frame).

    ``obstacles``: extra obstacles added to the robot's static environment in the IK's collision world.
    ``seeds``: (K, N, n_dof) starts tried before the space's corner seeds (NaN rows skipped).
    ``check_unseeded``: also solve without any seed and record how many poses that finds.
    """
    P = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    env = list(robot.environment) + list(obstacles) if obstacles else None
    solver = IKSolver(robot, settings, obstacles=env)
    stack = []
    if seeds is not None:
        s = np.asarray(seeds, dtype=np.float64)
        stack.append(s if s.ndim == 3 else s[None])
    if space is not None:
        stack.append(corner_seeds(space, P))
    t0 = time.perf_counter()
    res = solver.solve(P, seeds=np.concatenate(stack) if stack else None, rng=np.random.default_rng(settings.seed))
    seconds = time.perf_counter() - t0
    n_unseeded = -1
    if check_unseeded:
        if stack:
            n_unseeded = int(solver.solve(P, rng=np.random.default_rng(settings.seed)).success.sum())
        else:
            n_unseeded = int(res.success.sum())
    return GroundTruth(P, res.success.copy(), res.reason.copy(), res.q.copy(), dict(key or {}), seconds, n_unseeded)


def cached_ground_truth(path: Path | None, key: dict[str, Any], compute: Callable[[], GroundTruth],
                        log: Callable[[str], None] = lambda s: None) -> GroundTruth:  # fmt: skip
    """Load ``path`` if its key equals ``key``, else compute (and save to ``path``)."""
    if path is not None and path.is_file():
        try:
            gt = GroundTruth.load(path)
            if json.dumps(gt.key, sort_keys=True) == json.dumps(key, sort_keys=True):
                log(f"ground truth: reusing {path}")
                return gt
            log(f"ground truth: {path} was made with other settings; recomputing")
        except (OSError, ValueError, KeyError) as e:
            log(f"ground truth: cannot read {path} ({e}); recomputing")
    gt = compute()
    gt.key = key
    if path is not None:
        gt.save(path)
    return gt


# =============================================================================================================
# evaluation of one field
# =============================================================================================================
def _warm_up() -> None:
    """Compile the numba EDT/lookup kernels once so generation times exclude JIT compilation."""
    from reachgrasp.reachability.sdf import ReachabilitySDF

    g = GridSpec((0, 0, 0, -math.pi, -math.pi, -math.pi), (0.3, 0.3, 0.3, math.pi, math.pi, math.pi),
                 (0.1, 0.1, 0.1, math.pi, math.pi / 2, math.pi / 2))  # fmt: skip
    m = np.zeros(g.shape, bool)
    m[1, 1, 1] = True
    m[0, 0, 0, 0] = True
    for n in (2, 16):  # short (direct) and long (envelope) line routes
        gg = GridSpec(g.mins, (0.1 * n, 0.3, 0.3, math.pi, math.pi, math.pi), g.steps)
        mm = np.zeros(gg.shape, bool)
        mm[0, 1, 1] = True
        ReachabilitySDF.from_mask(mm, gg).query(np.zeros((2, 6)))
    ReachabilitySDF.from_mask(m, g).query(np.zeros((2, 6)))


def timed_sdf(mask: NDArray[np.bool_], grid: GridSpec, **params: Any) -> tuple["ReachabilitySDF", float]:
    """(field, generation seconds) from a boolean mask."""
    from reachgrasp.reachability.sdf import ReachabilitySDF

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate masks warn; the caller sees the result
        sdf = ReachabilitySDF.from_mask(mask, grid, **params)
    return sdf, time.perf_counter() - t0


def evaluate_field(sdf: "ReachabilitySDF", gt: GroundTruth, threshold: float = 0.0) -> Metrics:
    """Metrics of ``sdf(pose) > threshold`` against the labels."""
    return confusion(gt.reachable, np.asarray(sdf.query(gt.poses)) > threshold)


def threshold_table(values: _F, truth: NDArray[np.bool_], thresholds: Iterable[float]) -> list[dict[str, Any]]:
    """Metrics at several thresholds of precomputed field values."""
    return [{"threshold": float(t), **confusion(truth, values > t).to_dict()} for t in thresholds]


def rot_label(angle: float) -> str:
    """pi/8, pi/4, pi/2, pi (else the number)."""
    for d in (1, 2, 4, 8, 16):
        if abs(angle - math.pi / d) < 1e-9:
            return "pi" if d == 1 else f"pi/{d}"
    return f"{angle:.6g}"


def evaluate(
    robot: "Robot",
    space: "ReachabilitySpace",
    n: int = 10_000,
    seed: int = 0,
    res_lin: float = 0.10,
    res_rot: float = math.pi / 4,
    r: float = 1.0,
    method: str = "edt",
    threshold: float = 0.0,
    rotations: str = "rpy",
    gt_cache: Path | None = None,
    settings: IKSettings = GT_SETTINGS,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """The paper's test of one field: ``n`` random poses in the space's grid box, IK labels, SDF sign."""
    key = gt_key(robot, space.grid, n, seed, rotations, settings, None, f"corners of {space.grid.hash}")
    gt = cached_ground_truth(
        gt_cache, key, lambda: ground_truth(robot, sample_poses(space.grid, n, seed, rotations), space, settings=settings), log
    )
    _warm_up()
    sdf, seconds = timed_sdf(np.asarray(space.mask), space.grid, res_lin=res_lin, res_rot=res_rot, r=r, method=method)
    values = np.asarray(sdf.query(gt.poses))
    m = confusion(gt.reachable, values > threshold)
    nearest = confusion(gt.reachable, space.is_reachable(gt.poses))
    return {
        "robot": robot.name,
        "grid_shape": list(space.grid.shape),
        "n_cells": int(space.grid.n_poses),
        "reachable_cells": int(space.n_reachable),
        "params": {"res_lin": res_lin, "res_rot": res_rot, "res_rot_label": rot_label(res_rot), "r": r, "method": method},
        "threshold": threshold,
        **m.to_dict(),
        "sdf_generation_seconds": seconds,
        "ground_truth": gt.summary(),
        "nearest_cell_label": nearest.to_dict(),
        "thresholds": threshold_table(values, gt.reachable, (0.0, 0.05, 0.1, 0.25, 0.5)),
    }


# =============================================================================================================
# the parameter sweep
# =============================================================================================================
def sweep_grid(base: GridSpec, res_lin: float, res_rot: float) -> GridSpec:
    """The sweep's grid for (res_lin, res_rot): ``base`` bounds, position steps ``res_lin``, pitch/yaw steps
    ``res_rot``, roll step kept from ``base`` (pi on Fetch's paper grid)."""
    s = base.steps
    return GridSpec(base.mins, base.maxs, (res_lin, res_lin, res_lin, s[3], res_rot, res_rot))


def sweep_cells(base: GridSpec, full: bool = False, max_poses: int = DEFAULT_MAX_POSES,
                res_lins: Sequence[float] = SWEEP_RES_LIN, res_rots: Sequence[float] = SWEEP_RES_ROT) -> list[tuple[float, float, GridSpec]]:  # fmt: skip
    """(res_lin, res_rot, grid) of the sweep, smallest grid first; without ``full`` only grids of <= max_poses."""
    out = []
    for rl in res_lins:
        for rr in res_rots:
            g = sweep_grid(base, rl, rr)
            if full or g.n_poses <= max_poses:
                out.append((rl, rr, g))
    return sorted(out, key=lambda c: c[2].n_poses)


def space_for_grid(
    robot: "Robot",
    grid: GridSpec,
    known: Sequence["ReachabilitySpace"] = (),
    spaces_dir: Path | None = None,
    workers: int = 1,
    cache_dir: Path | None = None,
    progress: bool = True,
) -> tuple["ReachabilitySpace", str]:
    """A reachability space of ``robot`` on ``grid``: one of ``known`` with that grid, a saved one in
    ``spaces_dir``, or a (chunk-cached) build, saved to ``spaces_dir``. Returns (space, where it came from)."""
    from reachgrasp.reachability.space import ReachabilityFileError, ReachabilitySpace, build_reachability, robot_hash

    for sp in known:
        if sp.grid.hash == grid.hash and sp.robot_hash == robot_hash(robot):
            return sp, "given"
    path = spaces_dir / f"{robot.name}-{grid.hash}.npz" if spaces_dir is not None else None
    if path is not None and path.is_file():
        try:
            return ReachabilitySpace.load(path, robot=robot, grid=grid), f"loaded {path}"
        except (ReachabilityFileError, OSError, ValueError):
            pass
    sp = build_reachability(robot, grid, workers=workers, cache_dir=cache_dir, progress=progress)
    if path is not None:
        sp.save(path)
    return sp, f"build_reachability {sp.build_seconds:.1f} s (chunks cached)"


def sweep(
    robot: "Robot",
    base_space: "ReachabilitySpace",
    out_dir: Path | None,
    full: bool = False,
    n: int = 10_000,
    seed: int = 0,
    r_values: Sequence[float] = SWEEP_R,
    method: str = "edt",
    workers: int = 1,
    cache_dir: Path | None = None,
    progress: bool = True,
    rotations: str = "rpy",
    settings: IKSettings = GT_SETTINGS,
    cells: Sequence[tuple[float, float, GridSpec]] | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """Run the sweep; write ``sweep.csv``, ``sweep.md``, ``sweep.json`` and ``ground_truth.npz`` to ``out_dir``.

    One ground-truth set (``n`` poses in ``base_space``'s grid box, seeded by its stored solutions) serves every
    combination. Returns ``{"rows": [...], "ground_truth": {...}, ...}``.
    """
    base = base_space.grid
    out_dir = Path(out_dir) if out_dir is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    key = gt_key(robot, base, n, seed, rotations, settings, None, f"corners of {base.hash}")
    gt = cached_ground_truth(
        out_dir / "ground_truth.npz" if out_dir else None, key,
        lambda: ground_truth(robot, sample_poses(base, n, seed, rotations), base_space, settings=settings), log,
    )  # fmt: skip
    log(f"ground truth: {gt.n_reachable} / {gt.n} reachable ({gt.seconds:.1f} s)")
    _warm_up()
    cells = list(cells) if cells is not None else sweep_cells(base, full)
    rows = []
    for rl, rr, g in cells:
        sp, source = space_for_grid(robot, g, [base_space], out_dir / "spaces" if out_dir else None, workers, cache_dir, progress)
        log(f"space {rl * 100:g} cm / {rot_label(rr)}: shape {g.shape}, {sp.n_reachable} / {g.n_poses} reachable ({source})")
        nearest = confusion(gt.reachable, sp.is_reachable(gt.poses))
        for r in r_values:
            sdf, sec = timed_sdf(np.asarray(sp.mask), g, res_lin=rl, res_rot=rr, r=r, method=method)
            m = evaluate_field(sdf, gt)
            row = {
                "res_lin_cm": round(rl * 100, 6), "res_rot": rot_label(rr), "r": r, "grid_shape": "x".join(map(str, g.shape)),
                "n_cells": int(g.n_poses), "reachable_cells": int(sp.n_reachable),
                **{k: m.to_dict()[k] for k in ("accuracy", "precision", "recall", "f1", "tp", "fp", "tn", "fn")},
                "sdf_seconds": round(sec, 4), "nearest_accuracy": nearest.accuracy, "nearest_precision": nearest.precision,
                "space_source": source,
            }  # fmt: skip
            rows.append(row)
            log(f"  r={r:g}: accuracy {m.accuracy:.4f} precision {m.precision:.4f} recall {m.recall:.4f} "
                f"sdf {sec:.3f} s")  # fmt: skip
    result = {
        "robot": robot.name,
        "method": method,
        "full": full,
        "n": n,
        "seed": seed,
        "ground_truth": gt.summary(),
        "included": [f"{rl * 100:g} cm / {rot_label(rr)}" for rl, rr, _ in cells],
        "rows": rows,
        "paper": {f"{k[0] * 100:g} cm / {k[1]} / r={k[2]}": v for k, v in PAPER_FIGURES.items()},
    }
    if out_dir is not None:
        write_sweep_tables(result, out_dir)
    return result


_CSV_COLS = ["res_lin_cm", "res_rot", "r", "grid_shape", "n_cells", "reachable_cells", "accuracy", "precision", "recall",
             "f1", "sdf_seconds", "nearest_accuracy", "nearest_precision", "tp", "fp", "tn", "fn"]  # fmt: skip


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def sweep_markdown(result: dict[str, Any]) -> str:
    gt = result["ground_truth"]
    lines = [
        f"# Reachability SDF parameter sweep ({result['robot']}, method {result['method']})",
        "",
        f"{gt['n']} random poses (seed {gt['seed']}, rotations uniform in {gt['rotations'].upper()}), "
        f"{gt['n_reachable']} reachable by collision-free IK ({gt['n_reachable_unseeded']} without seeds from the "
        f"stored solutions). Classified reachable where the interpolated SDF > 0. "
        f"Grids included: {', '.join(result['included'])}" + ("" if result["full"] else " (default run; `--full` adds the rest)") + ".",
        "",
        "Paper (Sec. III-A): 0.979 accuracy / 0.92 precision at 10 cm, pi/4, r = 1 (SDF < 3 s); "
        "0.992 / 0.973 at 5 cm, pi/8 (177 s). Target at 10 cm, pi/4: accuracy >= 0.98, precision >= 0.95.",
        "",
        "`nearest` = the stored label of the nearest grid cell (no SDF), for comparison.",
        "",
        "| res_lin | res_rot | r | cells | accuracy | precision | recall | F1 | SDF time (s) | nearest acc. | nearest prec. |",
        "|---:|:---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]  # fmt: skip
    for row in result["rows"]:
        lines.append(
            f"| {row['res_lin_cm']:g} cm | {row['res_rot']} | {row['r']:g} | {row['n_cells']:,} | {_fmt(row['accuracy'])} | "
            f"{_fmt(row['precision'])} | {_fmt(row['recall'])} | {_fmt(row['f1'])} | {row['sdf_seconds']:.3f} | "
            f"{_fmt(row['nearest_accuracy'])} | {_fmt(row['nearest_precision'])} |"
        )
    return "\n".join(lines) + "\n"


def write_sweep_tables(result: dict[str, Any], out_dir: Path) -> None:
    with open(out_dir / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV_COLS, extrasaction="ignore")
        w.writeheader()
        for row in result["rows"]:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    (out_dir / "sweep.md").write_text(sweep_markdown(result))
    (out_dir / "sweep.json").write_text(json.dumps(result, indent=1, default=_json_default))


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


# =============================================================================================================
# obstacles
# =============================================================================================================
def scene_path(robot_name: str, scene: str) -> Path:
    """``scenes/sdf_<scene>_<robot>.toml`` of the repository (e.g. scene "obstacles")."""
    return Path(__file__).resolve().parents[2] / "scenes" / f"sdf_{scene}_{robot_name}.toml"


OBSTACLE_MODES = ("none", "paper", "hand", "arm", "arm_ik")
"""Embedding modes of :func:`evaluate_obstacles`: ``arm_ik`` (beyond the brief) is ``arm`` plus a re-solve: a cell
whose stored solution hits an obstacle stays reachable if the offline build's IK, with the obstacles in its collision
world and seeded by the neighbouring cells' stored solutions, finds another collision-free solution."""


def neighbour_cells(grid: GridSpec, flat: ArrayLike) -> NDArray[np.int64]:
    """(12, M) flat indices of the +-1 neighbours of cells along each axis (periodic axes wrap; -1 outside)."""
    flat = np.asarray(flat, dtype=np.int64)
    sub = np.stack(np.unravel_index(flat, grid.shape), axis=1)
    out = np.full((12, len(flat)), -1, dtype=np.int64)
    k = 0
    for ax in range(6):
        for d in (-1, 1):
            s = sub.copy()
            s[:, ax] += d
            if grid.periodic[ax]:
                s[:, ax] %= grid.shape[ax]
            ok = (s[:, ax] >= 0) & (s[:, ax] < grid.shape[ax])
            out[k, ok] = np.ravel_multi_index(tuple(s[ok].T), grid.shape)
            k += 1
    return out


def arm_resolver(robot: "Robot", space: "ReachabilitySpace", obstacles: Sequence[Any],
                 settings: IKSettings | None = None) -> Callable[[NDArray[np.int64]], NDArray[np.bool_]]:  # fmt: skip
    """``arm_collides`` callable for :func:`reachgrasp.reachability.sdf.embed_obstacles` (mode "arm") that re-checks each cell's
    stored solution against ``obstacles`` and re-solves the colliding cells (IK with the robot environment plus
    the obstacles; seeds: the 12 neighbouring cells' stored solutions; then the settings' random restarts).
    A cell counts as colliding only if no collision-free solution is found."""
    from reachgrasp.kinematics.collision import CollisionChecker
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS
    from reachgrasp.rotations import as_transforms

    checker = CollisionChecker(robot, obstacles)
    solver = IKSolver(robot, settings or DEFAULT_BUILD_SETTINGS, obstacles=list(robot.environment) + list(obstacles))
    rng = np.random.default_rng(solver.settings.seed)

    def collides(idx: NDArray[np.int64]) -> NDArray[np.bool_]:
        hit = checker.env_collides(space.solution_of_cells(idx))
        h = np.flatnonzero(hit)
        if len(h):
            nb = neighbour_cells(space.grid, idx[h])
            seeds = np.stack([space.solution_of_cells(row) for row in nb])
            res = solver.solve(as_transforms(space.grid.poses(idx[h])), seeds=seeds, rng=rng)
            hit[h[res.success]] = False
        return hit

    return collides


def evaluate_obstacles(
    robot: "Robot",
    space: "ReachabilitySpace",
    obstacles: Sequence[Any],
    n: int = 10_000,
    seed: int = 0,
    res_lin: float = 0.10,
    res_rot: float = math.pi / 4,
    r: float = 1.0,
    method: str = "edt",
    modes: Sequence[str] = OBSTACLE_MODES,
    rotations: str = "rpy",
    settings: IKSettings = GT_SETTINGS,
    gt_dir: Path | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """The SDF test in a scene: labels from IK with ``obstacles`` in the collision world (robot environment +
    obstacles), fields from the space with the obstacles embedded by each of ``modes``.

    Per mode: metrics on all poses and on the poses the obstacles affect (reachable without them, unreachable
    with them), cells blocked, embedding and SDF generation seconds.
    """
    from reachgrasp.kinematics.collision import CollisionChecker
    from reachgrasp.reachability.sdf import embed_obstacles

    obstacles = list(obstacles)
    grid = space.grid
    P = sample_poses(grid, n, seed, rotations)
    k_free = gt_key(robot, grid, n, seed, rotations, settings, None, f"corners of {grid.hash}")
    gt_free = cached_ground_truth(gt_dir / "ground_truth.npz" if gt_dir else None, k_free,
                                  lambda: ground_truth(robot, P, space, settings=settings), log)  # fmt: skip
    k_obs = gt_key(robot, grid, n, seed, rotations, settings, obstacles, f"free solutions + corners of {grid.hash}")
    gt_obs = cached_ground_truth(
        gt_dir / "ground_truth_obstacles.npz" if gt_dir else None, k_obs,
        lambda: ground_truth(robot, P, space, obstacles=obstacles, settings=settings, seeds=gt_free.q[None]), log,
    )  # fmt: skip
    affected = gt_free.reachable & ~gt_obs.reachable
    # Labels can only be lost by adding obstacles; a gain means the IK found a solution it missed without them.
    gained = ~gt_free.reachable & gt_obs.reachable
    log(f"ground truth: {gt_free.n_reachable} reachable without obstacles, {gt_obs.n_reachable} with; "
        f"{int(affected.sum())} poses made unreachable")  # fmt: skip
    _warm_up()
    mask0 = np.asarray(space.mask)
    params = dict(res_lin=res_lin, res_rot=res_rot, r=r, method=method)
    out_modes: dict[str, Any] = {}
    for mode in modes:
        t0 = time.perf_counter()
        if mode == "none":
            mask = mask0
        elif mode == "paper":
            mask = embed_obstacles(mask0, grid, obstacles, robot.config.hand_radius, mode="paper")
        elif mode == "hand":
            mask = embed_obstacles(mask0, grid, obstacles, mode="hand", hand_geometry=hand_geometry_ee(robot))
        elif mode == "arm":
            checker = CollisionChecker(robot, obstacles)

            def arm_collides(idx: NDArray[np.int64]) -> NDArray[np.bool_]:
                return checker.env_collides(space.solution_of_cells(idx))

            mask = embed_obstacles(mask0, grid, obstacles, mode="arm", arm_collides=arm_collides)
        elif mode == "arm_ik":
            mask = embed_obstacles(mask0, grid, obstacles, mode="arm", arm_collides=arm_resolver(robot, space, obstacles))
        else:
            raise ValueError(f"unknown mode {mode!r}; use one of {OBSTACLE_MODES}")
        t_embed = time.perf_counter() - t0
        sdf, t_sdf = timed_sdf(mask, grid, **params)
        pred = np.asarray(sdf.query(P)) > 0.0
        m = confusion(gt_obs.reachable, pred)
        out_modes[mode] = {
            **m.to_dict(),
            "embed_seconds": t_embed if mode != "none" else 0.0,
            "sdf_seconds": t_sdf,
            "cells_blocked": int(mask0.sum() - mask.sum()),
            "affected_correct": int(np.sum(affected & ~pred)),
            "affected": int(affected.sum()),
            "free_reachable_kept": int(np.sum(gt_obs.reachable & pred)),
        }
        log(f"{mode:>5}: accuracy {m.accuracy:.4f} precision {m.precision:.4f} recall {m.recall:.4f} "
            f"embed {t_embed:.3f} s sdf {t_sdf:.3f} s blocked {out_modes[mode]['cells_blocked']} cells")  # fmt: skip
    return {
        "robot": robot.name,
        "n": n,
        "seed": seed,
        "obstacles": [o.to_dict() for o in obstacles],
        "hand_radius": robot.config.hand_radius,
        "params": {"res_lin": res_lin, "res_rot": res_rot, "res_rot_label": rot_label(res_rot), "r": r, "method": method},
        "ground_truth_free": gt_free.summary(),
        "ground_truth_obstacles": gt_obs.summary(),
        "affected": int(affected.sum()),
        "gained": int(gained.sum()),
        "modes": out_modes,
    }
