"""Checks of a robot package beyond loading it: home collisions, grid size and cost, grid resolution for the arm's
reach, low-reachability diagnosis. Used by ``reachgrasp robot check`` and ``reachgrasp reachability build``.

Each finding is a :class:`Problem` (``error``, ``warning`` or ``info``) naming the file, the field and the reason.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.reachability.grid import GridSpec
    from reachgrasp.reachability.space import ReachabilitySpace

__all__ = [
    "DEFAULT_MAX_POSES",
    "GridEstimate",
    "Problem",
    "arm_reach",
    "check_robot",
    "diagnose_low_reachability",
    "estimate_grid",
    "home_collisions",
    "max_poses",
    "suggest_position_step",
    "MIN_REACHABLE_SHARE",
]

DEFAULT_MAX_POSES = 50_000_000  # over this a build refuses without --force ($REACHGRASP_MAX_POSES)
MIN_REACHABLE_SHARE = 0.001  # a whole-grid build below this share of reachable poses fails
POSES_PER_SECOND = 15_000  # per worker process, measured on the shipped robots (Fetch 675,840 poses in 23 s, 2 workers)
BYTES_PER_POSE = 2.5  # compressed .npz, measured on the shipped spaces (Fetch 1.6 MB, Staubli-Barrett 1.9 MB)
# Grid step per metre of reach of Fetch's paper grid (0.1 m for its 0.94 m reach), whose SDF is accurate (0.986).
STEP_PER_REACH = 0.106
# Non-redundant arms (<= 6 DOF) have a sparser reachable set: the 6-DOF TX60L (0.92 m) at Fetch's ratio gave 0.914.
NON_REDUNDANT_FACTOR = 0.75
# Measured SDF quality (`reachgrasp sdf evaluate`, default 10 cm / pi/4 grid): (robot, reach m, step m, accuracy, precision).
SDF_REFERENCE = (("fetch, 7 DOF", 0.94, 0.1, 0.986, 0.956), ("staubli_tx60l, 6 DOF", 0.92, 0.1, 0.914, 0.850))


@dataclass(frozen=True)
class Problem:
    """One finding: ``level`` "error" | "warning" | "info"; ``file`` the package file; ``field`` the entry."""

    level: str
    file: str
    field: str
    reason: str

    def line(self) -> str:
        where = f"{self.file}: field '{self.field}': " if self.field else (f"{self.file}: " if self.file else "")
        return f"{self.level}: {where}{self.reason}"

    def to_dict(self) -> dict[str, str]:
        return {"level": self.level, "file": self.file, "field": self.field, "reason": self.reason}


def max_poses() -> int:
    """The grid-size cap: ``$REACHGRASP_MAX_POSES`` or :data:`DEFAULT_MAX_POSES`."""
    v = os.environ.get("REACHGRASP_MAX_POSES", "")
    try:
        return int(v) if v.strip() else DEFAULT_MAX_POSES
    except ValueError:
        raise ReachgraspError("REACHGRASP_MAX_POSES", f"expected an integer, got {v!r}") from None


@dataclass(frozen=True)
class GridEstimate:
    """Size and rough cost of building a grid: poses, seconds (for ``workers``), bytes on disk, over the cap."""

    n_poses: int
    seconds: float
    disk_bytes: float
    workers: int
    cap: int

    @property
    def over_cap(self) -> bool:
        return self.n_poses > self.cap

    def text(self) -> str:
        return (f"{self.n_poses:,} poses; about {_duration(self.seconds)} with {self.workers} worker(s) and "
                f"{_size(self.disk_bytes)} on disk")  # fmt: skip


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.0f} days"


def _size(b: float) -> str:
    for unit, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= k:
            return f"{b / k:.1f} {unit}"
    return f"{b:.0f} B"


def estimate_grid(grid: "GridSpec", workers: int = 1) -> GridEstimate:
    """Poses (exact, no overflow), build time and disk of ``grid`` (rough: see the module constants)."""
    n = math.prod(grid.shape)
    w = max(1, workers)
    return GridEstimate(n, n / (POSES_PER_SECOND * w), n * BYTES_PER_POSE, w, max_poses())


def home_collisions(robot: "Robot") -> list[tuple[str, str]]:
    """Link pairs in self-collision at the home configuration (SRDF-filtered pairs, as the build checks them)."""
    import pinocchio as pin

    m, g = robot.model, robot.collision_model
    data, gdata = m.createData(), g.createData()
    pin.computeCollisions(m, data, g, gdata, robot.to_pin_q(robot.home)[0], False)
    out = []
    for k, cp in enumerate(g.collisionPairs):
        if gdata.collisionResults[k].isCollision():
            a, b = (m.frames[g.geometryObjects[i].parentFrame].name for i in (cp.first, cp.second))
            if (a, b) not in out:
                out.append((a, b))
    return out


def arm_reach(robot: "Robot", samples: int = 2000, seed: int = 0) -> tuple[float, np.ndarray, np.ndarray]:
    """(reach m, shoulder (3,) base frame, ee positions (samples, 3) base frame) from random joint values.

    The reach is the largest distance of the ee frame from the first planning joint's axis point.
    """
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    th = rng.uniform(lo, hi, size=(samples, robot.n_dof))
    T = robot.fk(th)
    m = robot.model
    data = m.createData()
    pin.forwardKinematics(m, data, robot.to_pin_q(robot.home)[0])
    shoulder = (robot.T_base_world @ np.append(data.oMi[robot.joint_ids[0]].translation, 1.0))[:3]
    p = T[:, :3, 3]
    return float(np.max(np.linalg.norm(p - shoulder, axis=1))), shoulder, p


def suggest_position_step(reach: float, n_dof: int) -> float:
    """Grid position step (m) for an arm of ``reach`` m and ``n_dof`` joints, to the nearest 5 mm (>= 10 mm).

    ``STEP_PER_REACH * reach`` (Fetch's paper grid ratio), times ``NON_REDUNDANT_FACTOR`` for arms of <= 6 DOF.
    A heuristic from two measured robots (``SDF_REFERENCE``), not a guarantee: evaluate with ``sdf evaluate``.
    """
    s = reach * STEP_PER_REACH * (NON_REDUNDANT_FACTOR if n_dof <= 6 else 1.0)
    return max(0.01, round(s / 0.005) * 0.005)


def _sdf_note(reach: float, step: float, n_dof: int) -> str:
    ref = "; ".join(f"{name} ({r} m reach) at {s:g} m: accuracy {a:.3f} / precision {p:.3f}" for name, r, s, a, p in SDF_REFERENCE)
    return (f"arm reach {reach:.2f} m, {n_dof} DOF: suggested position step {step:g} m (aims at Fetch-like SDF "
            f"accuracy; measured SDF quality at the default 10 cm / pi/4 grid: {ref})")  # fmt: skip


def check_robot(name_or_path: str | Path, grid_name: str | None = None, workers: int = 1) -> tuple[list[Problem], Any]:
    """Load a package and check it; returns (problems, robot or None). Load errors end the check (one problem)."""
    from reachgrasp.kinematics.collision import CollisionChecker
    from reachgrasp.kinematics.robot import CONFIG_NAME, Robot, RobotConfig, bundled_robots_dir, find_robot_config

    try:
        cfg_path = find_robot_config(name_or_path)
        cfg = RobotConfig.load(cfg_path)
        robot = Robot(cfg)
    except ReachgraspError as e:
        return [Problem("error", "", "", str(e))], None
    cfile = str(cfg.path)
    out: list[Problem] = []
    bundled = bundled_robots_dir().resolve() / cfg.name
    if (bundled / CONFIG_NAME).is_file() and bundled != cfg.root.resolve():
        out.append(Problem("error", cfile, "name", f"{cfg.name!r} is the name of a bundled robot: a user package may "
                           "not shadow it; rename the package (its directory and its name field)"))  # fmt: skip
    if cfg.licence == "unknown":
        out.append(Problem("warning", cfile, "licence", "not given: say under which licence the URDF and meshes may be "
                           "used (stored in every built space)"))  # fmt: skip
    for a, b in home_collisions(robot):
        out.append(Problem("error", cfile, "home", f"home configuration in self-collision: {a} / {b} (wrong SRDF, "
                           "overlapping collision meshes, or a home posture that folds the arm)"))  # fmt: skip
    if robot.environment:
        env = CollisionChecker(robot).env_collides(robot.home[None])
        if env[0]:
            out.append(Problem("warning", cfile, "environment", "the arm at home intersects the static environment"))
    ee_joint = robot.model.frames[robot.ee_frame_id].parentJoint
    if ee_joint == 0:
        out.append(Problem("error", cfile, "ee_frame", f"{cfg.ee_frame!r} does not move with the planning joints"))
    reach, shoulder, p = arm_reach(robot)
    step = suggest_position_step(reach, robot.n_dof) if reach > 0 else 0.1
    names = [grid_name] if grid_name else list(cfg.grids)
    for g in names:
        try:
            spec = cfg.grid(g)
        except KeyError as e:
            out.append(Problem("error", cfile, "grids", e.args[0]))
            continue
        est = estimate_grid(spec, workers)
        if est.over_cap:
            out.append(Problem("error", cfile, f"grids.{g}", f"{est.text()}: over the cap of {est.cap:,} poses "
                               "(REACHGRASP_MAX_POSES); coarsen the grid, or build with --force"))  # fmt: skip
        else:
            out.append(Problem("info", cfile, f"grids.{g}", est.text()))
        pos_step = max(spec.steps[:3])
        if reach > 0 and pos_step > 1.1 * step:
            out.append(Problem("warning", cfile, f"grids.{g}", f"position step {pos_step:g} m is coarse for this arm; "
                               + _sdf_note(reach, step, robot.n_dof)))  # fmt: skip
        share = _grid_share_in_reach(spec, shoulder, reach)
        if share < 0.05:
            out.append(Problem("warning", cfile, f"grids.{g}", f"only {100 * share:.1f} % of the grid positions are "
                               f"within the arm's reach ({reach:.2f} m around {np.round(shoulder, 3).tolist()})"))  # fmt: skip
    out.append(Problem("info", cfile, "", _sdf_note(reach, step, robot.n_dof) if reach > 0 else "the ee frame does not move"))
    if cfg.has_hand:
        try:
            from reachgrasp.grasping.hand import Hand

            Hand.load(cfg)
        except ReachgraspError as e:
            out.append(Problem("error", "", "", str(e)))
        except (ValueError, TypeError, KeyError, IndexError) as e:  # a [hand] value of the wrong type
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            out.append(Problem("error", cfile, "hand", f"cannot load the hand model: {first}"))
    else:
        out.append(Problem("info", cfile, "hand", "no [hand] section: reachability, ik, sdf and rank (with a [tcp] "
                           "pose) work; plan needs one (README: 'The [hand] section')"))  # fmt: skip
    return out, robot


def _grid_share_in_reach(spec: "GridSpec", shoulder: np.ndarray, reach: float) -> float:
    """Share of the grid's positions within ``reach`` of the shoulder (positions subsampled to <= 20^3)."""
    axes = []
    for i in range(3):
        a = spec.mins[i] + spec.steps[i] * np.arange(min(spec.shape[i], 10**6))
        axes.append(a[:: max(1, len(a) // 20)])
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return float(np.mean(np.linalg.norm(P - shoulder, axis=1) <= reach))


def diagnose_low_reachability(robot: "Robot", space: "ReachabilitySpace") -> list[str]:
    """Likely causes of an (almost) empty space, most likely first, from the per-cell reasons and the robot."""
    from reachgrasp.kinematics.ik import Reason

    out = []
    pairs = home_collisions(robot)
    if pairs:
        out.append("self-collision at home: " + ", ".join(f"{a}/{b}" for a, b in pairs)
                   + (" (no SRDF: run `reachgrasp robot init` to generate one)" if robot.config.srdf is None else ""))
    if space.reason is not None:
        r = space.reason.reshape(-1)
        n = max(len(r), 1)
        shares = {x.name: float(np.sum(r == int(x))) / n for x in Reason}
        if shares["SELF_COLLISION"] > 0.2:
            out.append(f"{100 * shares['SELF_COLLISION']:.0f} % of the poses end in SELF_COLLISION: check the SRDF "
                       "(adjacent links must be disabled) and the collision meshes")  # fmt: skip
        if shares["OUT_OF_REACH"] > 0.5:
            out.append(f"{100 * shares['OUT_OF_REACH']:.0f} % of the poses are OUT_OF_REACH: the grid lies outside the "
                       "arm's reach, or base_frame is not the frame the grid is meant in")  # fmt: skip
        if shares["ENV_COLLISION"] > 0.2:
            out.append(f"{100 * shares['ENV_COLLISION']:.0f} % of the poses end in ENV_COLLISION: check [[environment]]")
        if shares["NO_IK"] > 0.5:
            out.append(f"{100 * shares['NO_IK']:.0f} % of the poses have NO_IK: check ee_frame ({robot.config.ee_frame!r}) "
                       "and the planning group")  # fmt: skip
    if robot.model.frames[robot.ee_frame_id].parentJoint == 0:
        out.append(f"ee_frame {robot.config.ee_frame!r} does not move with the planning joints")
    if not out:
        out.append("check ee_frame, the planning group, the grid bounds (`reachgrasp robot check`)")
    return out
