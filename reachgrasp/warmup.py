"""Compile every numba kernel and load the robots once, so the first real plan starts at full speed.

A fresh process spends ~20 s of CPU compiling kernels on its first plan. The kernels are compiled with
``cache=True``: :func:`warmup` writes them to numba's cache (``$NUMBA_CACHE_DIR``, else ``__pycache__`` beside the
sources, else numba's user cache), so later processes load them in well under a second. Servers and workers call it
once at start, and the container image at build time.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["warmup", "WARMUP_STEPS"]

WARMUP_STEPS = 600
"""Annealing steps of the warm-up plan (enough to pass every code path once)."""


def _reachable_position(sdf: Any) -> list[float]:
    """The median position of the reachable cells: inside the grid and mostly reachable."""
    g = sdf.grid
    idx = np.argwhere(np.asarray(sdf.mask))
    if len(idx) == 0:
        return [float((lo + hi) / 2) for lo, hi in zip(g.mins[:3], g.maxs[:3])]
    med = np.median(idx[:, :3], axis=0).round().astype(int)
    return [float(g.mins[i] + med[i] * g.steps[i]) for i in range(3)]


def warmup(robots: Sequence[str] | None = None, resources: Any = None,
           log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Load ``robots`` (default: every bundled robot that has a hand) and run a short plan, rank and IK on each.

    Args:
        robots: robot names; default all bundled robots.
        resources: the :class:`~reachgrasp.resources.Resources` to fill (default: the process-wide one).
        log: called with one line per robot.

    Returns:
        ``{"seconds": total, "robots": {name: seconds}, "numba_cache_dir": ...}``.
    """
    import os

    import trimesh

    from reachgrasp.grasping.planner import plan, rank
    from reachgrasp.kinematics.ik import solve_ik
    from reachgrasp.resources import default_resources
    from reachgrasp.scene import Scene

    res = resources if resources is not None else default_resources()
    if robots is None:
        from reachgrasp.data import bundled_robots_dir

        robots = sorted(p.parent.name for p in bundled_robots_dir().glob("*/robot.toml"))
    t_all = time.perf_counter()
    per: dict[str, float] = {}
    box = trimesh.creation.box((0.06, 0.06, 0.12))
    for name in robots:
        t0 = time.perf_counter()
        robot = res.robot(name)
        sdf = res.base_sdf(robot)
        pos = _reachable_position(sdf)
        spec = {
            "robot": name,
            "object": {"mesh": "warmup-box", "pose": [*pos, 0, 0, 0, 1]},
            "obstacles": [{"type": "box", "size": [0.2, 0.2, 0.02], "pose": [pos[0], pos[1], pos[2] - 0.08, 0, 0, 0, 1]}],
            "embedding": "paper",
        }
        scene = Scene.from_spec(spec, meshes=lambda ref: box, resources=res)
        result = plan(scene, steps=WARMUP_STEPS, n_grasps=2, seed=0)
        rank(scene, result.grasps, close=True)
        probe = np.array([[*pos, 0.0, 0.0, 0.0]])
        sdf.query(probe)
        sdf.query(probe, return_gradient=True)
        if result.grasps:
            solve_ik(robot, np.array([result.grasps[0].ee_pose.matrix()]))
        per[name] = time.perf_counter() - t0
        if log is not None:
            log(f"{name}: ready in {per[name]:.1f} s")
    return {"seconds": time.perf_counter() - t_all, "robots": per, "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR")}
