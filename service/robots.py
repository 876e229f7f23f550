"""Robot descriptions for ``GET /v1/robots``: read from each robot's ``robot.toml`` and shipped space (no
Pinocchio model is built)."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from .schemas import Frames, Grid, HandInfo, PlanningGroup, ReachabilityInfo, RobotInfo

__all__ = ["robot_names", "robot_info", "space_path"]

_NON_COMMERCIAL = ("non-commercial", "noncommercial", "-nc")


def robot_names() -> list[str]:
    """Names of the robots found in the robot directories (``$REACHGRASP_ROBOTS``, then the bundled ones)."""
    from reachgrasp.kinematics.robot import CONFIG_NAME, robots_dirs

    return sorted({c.parent.name for d in robots_dirs() if d.is_dir() for c in d.glob(f"*/{CONFIG_NAME}")})


def _grid(g: object) -> Grid:
    return Grid(mins=list(g.mins), maxs=list(g.maxs), steps=list(g.steps), shape=list(g.shape))  # type: ignore[attr-defined]


def space_path(name: str) -> Path:
    """Where the robot's planning reads its reachability space: ``<package>/reachability/<grid>.npz`` for the
    default grid of its ``robot.toml`` (``[grids] default``; ``paper`` for the bundled robots)."""
    from reachgrasp.kinematics.robot import find_robot_config

    cfg = find_robot_config(name, allow_path=False)
    return cfg.parent / "reachability" / f"{_default_grid(str(cfg), cfg.stat().st_mtime_ns)}.npz"


@lru_cache(maxsize=64)
def _default_grid(config_path: str, mtime_ns: int) -> str:
    from reachgrasp.kinematics.robot import RobotConfig

    return str(RobotConfig.load(config_path).default_grid)


def robot_info(name: str) -> RobotInfo:
    """Everything a client needs to know about a robot; raises KeyError for an unknown name."""
    if name not in robot_names():
        raise KeyError(name)
    p = space_path(name)
    return _robot_info(name, p.stat().st_mtime_ns if p.is_file() else 0)


@lru_cache(maxsize=32)
def _robot_info(name: str, space_mtime_ns: int) -> RobotInfo:
    from reachgrasp.grasping.hand import HandConfig
    from reachgrasp.kinematics.robot import RobotConfig

    cfg = RobotConfig.load(name)
    hand = HandConfig.from_robot_config(cfg) if cfg.has_hand else None
    reach = None
    space = space_path(name)  # the space planning uses
    if space.is_file():
        with np.load(space, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            bits = np.unpackbits(z["mask"])
        from reachgrasp.reachability.grid import GridSpec

        g = GridSpec.from_dict(meta["grid"])
        reach = ReachabilityInfo(grid=_grid(g), n_poses=int(g.n_poses), reachable=int(bits[: g.n_poses].sum()),
                                 robot_hash=str(meta["robot_hash"]))
    lic = cfg.licence
    return RobotInfo(
        name=cfg.name, licence=lic, commercial_use=not any(s in lic.lower() for s in _NON_COMMERCIAL),
        frames=Frames(base=cfg.base_frame, end_effector=cfg.ee_frame, palm=cfg.palm_frame),
        planning_group=PlanningGroup(name=cfg.group, joints=list(cfg.joints)),
        grid=_grid(cfg.grid()),
        hand=None if hand is None else HandInfo(type=hand.name, dofs=[d.name for d in hand.dofs],
                                                eigengrasps=np.asarray(hand.eigengrasps_graspit).tolist(),
                                                links=list(hand.links)),
        reachability=reach, reachability_status="ready" if reach is not None else "missing",
    )
