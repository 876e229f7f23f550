"""``robot init``: a ``robot.toml`` skeleton and a generated SRDF for a directory holding a URDF and its meshes.

Nothing is asked: the planning group is the chain of movable joints from the URDF root up to the first branch
(e.g. the fingers of a hand), the ee frame is the end of that chain (following fixed joints while there is only
one way on, e.g. ``flange`` -> ``tool0``), other movable joints are fixed at 0 (or their nearest limit), home is
all zeros (clamped into the limits), and the grid is suggested from the arm's reach. Every guess carries a
comment saying what to check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reachgrasp.kinematics.package import NAME_RE, RobotConfigError, UrdfInfo, inside, read_urdf
from reachgrasp.kinematics.robot_check import suggest_position_step
from reachgrasp.kinematics.srdf import DEFAULT_SAMPLES, CollisionMatrix, collision_matrix, write_srdf

__all__ = ["InitResult", "init_robot", "guess_arm"]

MOVABLE = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class InitResult:
    """What ``init_robot`` wrote and guessed."""

    config: Path
    srdf: Path
    group: tuple[str, ...]
    base_frame: str
    ee_frame: str
    matrix: CollisionMatrix


def _has_movable(info: UrdfInfo, link: str, kids: dict) -> bool:
    return any(j.type in MOVABLE or _has_movable(info, j.child, kids) for j in kids.get(link, []))


def guess_arm(info: UrdfInfo) -> tuple[str, list[str], str]:
    """(base_frame, planning joints, ee_frame): the movable chain from the root up to the first branch."""
    kids = info.children_of()
    base = info.root_link
    cur, group = base, []
    while True:
        branches = [j for j in kids.get(cur, []) if j.type in MOVABLE or _has_movable(info, j.child, kids)]
        if len(branches) != 1:
            break
        if branches[0].type in MOVABLE:
            group.append(branches[0].name)
        cur = branches[0].child
    ee = next(j for j in info.joints if j.name == group[-1]).child if group else base
    while len(kids.get(ee, [])) == 1 and kids[ee][0].type == "fixed":  # e.g. link_6 -> flange -> tool0
        ee = kids[ee][0].child
    return base, group, ee


def _limits_value(lo: float | None, hi: float | None, v: float = 0.0) -> float:
    if lo is not None and hi is not None and lo <= hi:
        return float(min(max(v, lo), hi))
    return v


def _fmt(v: float) -> str:
    return repr(round(float(v), 6))


def init_robot(directory: Path, urdf: str | None = None, samples: int = DEFAULT_SAMPLES, force: bool = False) -> InitResult:
    """Write ``robot.toml`` and ``<urdf stem>.srdf`` into ``directory`` (which must hold the URDF and its meshes).

    Raises:
        RobotConfigError: no or several URDFs, a bad directory name, files already present (without ``force``).
    """
    directory = Path(directory)
    cfg = directory / "robot.toml"
    if not directory.is_dir():
        raise RobotConfigError(directory, "PATH", "not a directory")
    name = directory.resolve().name
    if not NAME_RE.fullmatch(name):
        raise RobotConfigError(directory, "name", f"directory name {name!r} is not a robot name ([a-z0-9_-]+): rename it")
    if urdf is None:
        found = sorted(p.name for p in directory.glob("*.urdf"))
        if len(found) != 1:
            raise RobotConfigError(directory, "urdf", f"expected one *.urdf in the directory, found {found}; pass --urdf")
        urdf = found[0]
    urdf_path = inside(directory, urdf, directory, "urdf")
    srdf_rel = f"{Path(urdf).stem}.srdf"
    srdf_path = directory / srdf_rel
    for f in (cfg, srdf_path):
        if f.exists() and not force:
            raise RobotConfigError(f, "<file>", "already exists; pass --force to overwrite")
    info = read_urdf(urdf_path, directory)
    base, group, ee = guess_arm(info)
    cm = collision_matrix(urdf_path, directory, samples=samples)
    write_srdf(cm, srdf_path, urdf_path.name)
    joints = {j.name: j for j in info.joints}
    others = [j for j in info.joints if j.type in MOVABLE and j.name not in group and j.mimic is None]
    reach = sum(float(np.linalg.norm(joints[g].origin_xyz)) for g in group[1:])
    step = suggest_position_step(reach, len(group)) if reach > 0 else 0.1
    r = max(0.2, math.ceil((reach + step) / step) * step)
    z0 = float(np.sum([joints[g].origin_xyz for g in group[:2]], axis=0)[2]) if group else 0.0

    def kv(key: str, value: str, comment: str = "") -> str:
        line = f"{key} = {value}"
        return f"{line:<36}# {comment}" if comment else line

    L = [
        f"# Robot package skeleton written by `reachgrasp robot init` from {urdf_path.name}. Every value below is a",
        "# guess: check each one, then run `reachgrasp robot check .` and fix what it reports.",
        "# Units: metres, radians; poses [x, y, z, roll, pitch, yaw] or [x, y, z, qx, qy, qz, qw] in base_frame.",
        kv("name", f'"{name}"', "must equal the directory name; [a-z0-9_-]+"),
        kv("urdf", f'"{urdf_path.name}"', "paths are relative to this directory and stay inside it"),
        kv("srdf", f'"{srdf_rel}"', "generated self-collision matrix: review it (see its header)"),
        kv("licence", '"unknown"', "CHECK: the licence of the URDF and meshes (stored in every built space)"),
        kv("base_frame", f'"{base}"', "CHECK: the frame grids and poses are given in (the URDF root)"),
        kv("ee_frame", f'"{ee}"', "CHECK: the frame whose poses the reachability space stores"),
        kv("palm_frame", f'"{ee}"', "the hand model frame (rigidly attached to ee_frame)"),
        "",
        "[planning]",
        'group = "arm"',
        "",
        "[groups]",
        "# CHECK: the movable chain from the root to the first branch (a hand's fingers are left out).",
        "arm = [" + ", ".join(f'"{g}"' for g in group) + "]",
        "",
        "[fixed_joints]",
        "# Movable joints outside the planning group, held at these values (e.g. the open hand). CHECK them.",
        "# (Joints with a URDF <mimic> follow their driving joint and are not listed.)",
    ]
    L += [f"{j.name} = {_fmt(_limits_value(j.lower, j.upper))}" for j in others]
    L += ["", "[home]", "# CHECK: a collision-free posture (robot check names any pair in collision here)."]
    L += [f"{g} = {_fmt(_limits_value(joints[g].lower, joints[g].upper))}" for g in group]
    L += [
        "",
        "[collision]",
        kv("geometry", '"convex_hull"', 'or "mesh" (exact, much slower); keep_mesh = ["concave_link"]'),
        "",
        "# Static environment in base_frame (box / sphere / cylinder / mesh), e.g. a table:",
        "# [[environment]]",
        '# type = "box"',
        "# size = [1.0, 1.0, 0.05]",
        "# pose = [0.5, 0.0, -0.025, 0, 0, 0]",
        "",
        "# No [hand] section: reachability, ik, sdf and rank work without one; plan needs it (README: 'The [hand]",
        "# section'). For rank with a parallel gripper, give the tool centre point in ee_frame:",
        "# [tcp]",
        "# pose = [0.0, 0.0, 0.15, 0, 0, 0]",
        "",
        "[grids]",
        'default = "paper"',
        "",
        f"# Suggested from the arm's reach (~{reach:.2f} m from the sum of link offsets): position step {step:g} m.",
        "# A smaller arm needs a finer step for the same SDF accuracy; `robot check` estimates build time and disk.",
        "[grids.paper]",
        f"x = [{_fmt(-r)}, {_fmt(r)}, {_fmt(step)}]",
        f"y = [{_fmt(-r)}, {_fmt(r)}, {_fmt(step)}]",
        f"z = [{_fmt(min(0.0, z0 - r))}, {_fmt(z0 + r)}, {_fmt(step)}]",
        'roll = ["-pi", "pi", "pi/2"]',
        'pitch = ["-pi", "pi", "pi/4"]',
        'yaw = ["-pi", "pi", "pi/4"]',
        "",
    ]
    cfg.write_text("\n".join(L))
    return InitResult(cfg, srdf_path, tuple(group), base, ee, cm)
