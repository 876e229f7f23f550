"""A robot's reachability space built in chunks by any runner: the embedded pool (``service.jobs.runner``) and
the Dramatiq workers (``workers.tasks``) run the same two steps.

* :func:`run_chunk` computes one chunk with the core's deterministic :func:`~reachgrasp.reachability.space.build_chunk`
  unless its file is already in the chunk cache (``<data>/cache/reachability/chunks/<chunk_key>.npz``, on the data
  volume every host shares; written atomically), so a rebuild after runners died resumes from finished chunks.
* :func:`assemble_space` reads every chunk from that cache (computing any that is missing) and writes the space
  where the robot's planning looks for it (``<package>/reachability/paper.npz``, atomically).

The robot's default grid (``[grids] default`` of its ``robot.toml``) and the core's default IK settings are used,
as ``reachgrasp reachability build`` does.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["robots_dir", "chunk_cache_dir", "use_robots_dir", "grid_plan", "run_chunk", "assemble_space"]


def robots_dir(data_root: str | Path) -> Path:
    """Robots added over HTTP: ``<data>/robots/<name>/``."""
    return Path(data_root) / "robots"


def chunk_cache_dir(data_root: str | Path) -> Path:
    """The cache root whose ``chunks/`` holds finished reachability chunks."""
    return Path(data_root) / "cache" / "reachability"


def use_robots_dir(data_root: str | Path) -> None:
    """Put ``<data>/robots`` on the robot search path (``REACHGRASP_ROBOTS``) of this process and its children."""
    d = str(robots_dir(data_root))
    cur = [p for p in os.environ.get("REACHGRASP_ROBOTS", "").split(os.pathsep) if p]
    if d not in cur:
        os.environ["REACHGRASP_ROBOTS"] = os.pathsep.join([*cur, d])


def grid_plan(robot_name: str, chunk_size: int | None = None) -> tuple[int, int]:
    """``(chunk_size, n_chunks)`` of the robot's default grid (``chunk_size`` None or 0: the core's default).

    Reads only ``robot.toml`` (no Pinocchio model), so the API can plan a build."""
    from reachgrasp.kinematics.robot import RobotConfig
    from reachgrasp.reachability.space import default_chunk_size

    grid = RobotConfig.load(robot_name).grid()
    size = int(chunk_size or default_chunk_size(grid))
    return size, -(-grid.n_poses // size)


def _chunk_file(robot: Any, grid: Any, chunk_size: int, index: int, data_root: str | Path) -> Path:
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS, chunk_key

    key = chunk_key(robot, grid, chunk_size, index, DEFAULT_BUILD_SETTINGS)
    return chunk_cache_dir(data_root) / "chunks" / f"{key}.npz"


def run_chunk(resources: Any, data_root: str | Path, robot_name: str, chunk_size: int, index: int,
              on_computed: Callable[[], None] | None = None) -> dict[str, Any]:
    """Make sure chunk ``index`` is in the cache; ``{"computed": bool, "seconds": s, "poses": n}``.

    ``on_computed`` runs after a chunk is computed and before it is stored, so a process killed in between leaves
    a record of the work rather than a stored chunk nobody is known to have computed."""
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS, ChunkResult, build_chunk

    robot = resources.robot(robot_name)
    grid = robot.config.grid()
    path = _chunk_file(robot, grid, chunk_size, index, data_root)
    t = time.perf_counter()
    if path.is_file():
        try:
            r = ChunkResult.load(path)
            return {"computed": False, "seconds": time.perf_counter() - t, "poses": r.stop - r.start}
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)  # damaged: recompute
    r = build_chunk(robot, grid, index, DEFAULT_BUILD_SETTINGS, chunk_size)
    if on_computed is not None:
        on_computed()
    r.save(path)
    return {"computed": True, "seconds": time.perf_counter() - t, "poses": r.stop - r.start}


def assemble_space(resources: Any, data_root: str | Path, robot_name: str, chunk_size: int) -> dict[str, Any]:
    """Assemble the chunks into the robot's space file; ``{"n_poses", "n_reachable", "seconds", "path"}``.

    Raises:
        ReachgraspError: fewer than ``MIN_REACHABLE_SHARE`` of the poses are reachable (field ``reachability``,
            the likely causes listed); no space is written then.
    """
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot_check import MIN_REACHABLE_SHARE, diagnose_low_reachability
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS, ChunkResult, assemble

    robot = resources.robot(robot_name)
    grid = robot.config.grid()
    n_chunks = -(-grid.n_poses // chunk_size)
    t = time.perf_counter()
    results = []
    for i in range(n_chunks):
        run_chunk(resources, data_root, robot_name, chunk_size, i)  # a no-op for a cached chunk
        results.append(ChunkResult.load(_chunk_file(robot, grid, chunk_size, i, data_root)))
    space = assemble(robot, grid, DEFAULT_BUILD_SETTINGS, results, sum(r.seconds for r in results))
    space.extra.update(chunk_size=chunk_size, n_chunks=n_chunks)
    share = space.n_reachable / max(1, grid.n_poses)
    if share < MIN_REACHABLE_SHARE:
        causes = "; ".join(diagnose_low_reachability(robot, space))
        raise ReachgraspError("reachability", f"only {space.n_reachable} of {grid.n_poses} grid poses are reachable "
                              f"(< {100 * MIN_REACHABLE_SHARE:g} %): the space is almost empty. Likely causes: {causes}")
    path = resources.space_path(robot)
    space.save(path)
    return {"n_poses": int(grid.n_poses), "n_reachable": space.n_reachable, "seconds": time.perf_counter() - t,
            "path": str(path)}
