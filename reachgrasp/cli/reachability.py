"""CLI commands: ``reachgrasp reachability build | info | query`` and ``reachgrasp ik``.

Poses are ``"x y z roll pitch yaw"`` in the robot base frame (m, rad; RPY = Rz(yaw) Ry(pitch) Rx(roll)).
Heavy modules are imported inside each command. Bad input prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Optional

import typer

from reachgrasp.cli._common import fail as _fail

reach_app = typer.Typer(
    help="Offline reachability spaces: build on a pose grid, inspect, query stored labels.", no_args_is_help=True
)




def _emit(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(data))
        return
    for k, v in data.items():
        typer.echo(f"{k}: {v}")


def _parse_pose(text: str, option: str = "--pose") -> list[float]:
    """'x y z roll pitch yaw' (commas allowed; angles may be expressions of pi) -> 6 floats."""
    from reachgrasp.reachability.grid import _parse_number

    parts = text.replace(",", " ").split()
    if len(parts) != 6:
        _fail(f"{option}: expected 6 numbers 'x y z roll pitch yaw', got {len(parts)} in {text!r}")
    try:
        vals = [_parse_number(p, option) for p in parts]
    except ValueError as e:
        _fail(str(e))
    if not all(math.isfinite(v) for v in vals):
        _fail(f"{option}: values must be finite, got {text!r}")
    return vals


POSE_LIMIT = 1e6
"""Largest magnitude (m, rad) accepted in a --poses file; bigger values are garbage, not poses."""
RIGID_TOL = 1e-6
"""Tolerance of the rigidity check of 4x4 poses: |R^T R - I|, |det R - 1|, |last row - [0 0 0 1]|."""


def _check_poses_array(arr: Any, option: str = "--poses") -> Any:
    """A loaded --poses array -> (N, 6) float64 xyz + rpy; anything else is a one-line error naming ``option``.

    Accepts N x 6 (xyz rpy), N x 7 (xyz quat xyzw, non-zero quaternion), N x 4 x 4 or one 4 x 4 rigid transform;
    the dtype must be real (integer or float), every value finite and within +-:data:`POSE_LIMIT`.
    """
    import numpy as np

    from reachgrasp.rotations import as_pose6

    if not isinstance(arr, np.ndarray):
        _fail(f"{option}: expected a .npy array, got {type(arr).__name__} (an .npz archive?)")
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        _fail(f"{option}: dtype must be real (integer or float), got {arr.dtype}")
    if arr.ndim == 1 and arr.shape[0] in (6, 7):
        arr = arr[None]
    elif arr.shape == (4, 4):
        arr = arr[None]
    if not ((arr.ndim == 2 and arr.shape[1] in (6, 7)) or (arr.ndim == 3 and arr.shape[1:] == (4, 4))):
        _fail(f"{option}: expected N x 6 (xyz rpy), N x 7 (xyz quat) or N x 4 x 4 poses, got shape {arr.shape}")
    a = arr.astype(np.float64)
    if not np.all(np.isfinite(a)):
        _fail(f"{option}: values must be finite")
    big = float(np.max(np.abs(a))) if a.size else 0.0
    if big > POSE_LIMIT:
        _fail(f"{option}: values must be within +-{POSE_LIMIT:g}, got {big:.3g}")
    if a.ndim == 2 and a.shape[1] == 7:
        bad = np.flatnonzero(np.linalg.norm(a[:, 3:], axis=1) < 1e-9)
        if len(bad):
            _fail(f"{option}: pose {int(bad[0])} has a zero quaternion")
    if a.ndim == 3 and len(a):
        R = a[:, :3, :3]
        err = np.maximum.reduce([
            np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2)),
            np.abs(np.linalg.det(R) - 1.0),
            np.abs(a[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1),
        ])  # fmt: skip
        bad = np.flatnonzero(err > RIGID_TOL)
        if len(bad):
            _fail(f"{option}: pose {int(bad[0])} is not a rigid transform (rotation orthonormal with det +1 and "
                  f"last row 0 0 0 1, within {RIGID_TOL:g}; off by {err[bad[0]]:.3g})")
    if len(a) == 0:
        return np.zeros((0, 6))
    p = as_pose6(a)
    if not np.all(np.isfinite(p)):
        _fail(f"{option}: values must be finite")
    return p


def _load_robot(robot: str, group: Optional[str]) -> Any:
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot import RobotConfigError
    from reachgrasp.resources import load_robot

    try:
        return load_robot(robot, group=group)
    except FileNotFoundError as e:
        _fail(f"--robot: {e}")
    except RobotConfigError as e:
        _fail(f"{'--group' if e.field == 'planning.group' else '--robot'}: {e}")
    except ReachgraspError as e:
        _fail(f"--robot: {e}")


def _load_space(path: Path) -> Any:
    from reachgrasp.reachability.space import ReachabilitySpace

    try:
        return ReachabilitySpace.load(path)
    except FileNotFoundError as e:
        _fail(str(e))
    except (ValueError, OSError, KeyError) as e:
        _fail(f"cannot read reachability space {path}: {e}")


def _nan_to_none(q: Any) -> Any:
    return [None if not math.isfinite(float(v)) else float(v) for v in q]


@reach_app.command("build")
def build(
    robot: str = typer.Option(..., "--robot", help="Robot name (e.g. fetch) or path to its robot.toml / directory."),
    grid: Optional[str] = typer.Option(None, "--grid", help="Grid name from the robot config (default: its default grid)."),
    out: Path = typer.Option(..., "--out", "-o", help="Reachability space .npz to write."),
    workers: int = typer.Option(1, "--workers", "-w", help="Local worker processes."),
    group: Optional[str] = typer.Option(None, "--group", help="Planning group (e.g. arm_with_torso); default from config."),
    chunk_size: Optional[int] = typer.Option(None, "--chunk-size", help="Cells per chunk (default: whole z columns, ~5000)."),
    cache_dir: Optional[Path] = typer.Option(None, "--cache-dir", help="Chunk cache (default $REACHGRASP_CACHE, else $XDG_CACHE_HOME/reachgrasp, else ~/.cache/reachgrasp)."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Neither read nor write the chunk cache."),
    restarts: Optional[int] = typer.Option(None, "--restarts", help="Random IK restarts per pose (default from IKSettings)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help="Build a grid over the size cap ($REACHGRASP_MAX_POSES, default 50,000,000)."),
    labels_only: bool = typer.Option(False, "--labels-only", help="Write the bit-packed labels only, without joint solutions (all the SDF needs; the 'arm' embedding needs the solutions)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
) -> None:
    """Build (or resume) a reachability space: collision-free IK of every grid pose, cached per chunk.

    A build served entirely from the chunk cache reports from_cache (and no build time or rate). Fails (exit 2,
    the file is still written for inspection) when fewer than 0.1 % of the poses are reachable."""
    if workers < 1:
        _fail(f"--workers must be >= 1, got {workers}")
    if chunk_size is not None and chunk_size < 1:
        _fail(f"--chunk-size must be >= 1, got {chunk_size}")
    if restarts is not None and restarts < 0:
        _fail(f"--restarts must be >= 0, got {restarts}")
    rb = _load_robot(robot, group)
    try:
        g = rb.config.grid(grid)
    except KeyError as e:
        _fail(f"--grid: {e.args[0]}")
    from dataclasses import replace

    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot_check import MIN_REACHABLE_SHARE, diagnose_low_reachability, estimate_grid
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS, build_reachability

    try:
        est = estimate_grid(g, workers)
    except ReachgraspError as e:
        _fail(str(e))
    if est.over_cap and not force:
        _fail(f"--grid: {est.text()}: over the cap of {est.cap:,} poses (REACHGRASP_MAX_POSES); coarsen the grid or "
              "pass --force")  # fmt: skip

    settings = DEFAULT_BUILD_SETTINGS if restarts is None else replace(DEFAULT_BUILD_SETTINGS, restarts=restarts)
    try:
        space = build_reachability(rb, g, workers=workers, chunk_size=chunk_size, cache_dir=cache_dir,
                                   progress=not quiet, settings=settings, use_cache=not no_cache)  # fmt: skip
    except ValueError as e:
        _fail(str(e))
    space.save(out, labels_only=labels_only)
    summary = _build_summary(space, out, cache_dir, use_cache=not no_cache)
    if as_json:
        _emit(summary, True)
    else:
        if summary["from_cache"]:
            typer.echo(f"from the cache: all {summary['chunks']} chunks read from {summary['cache_dir']} (no IK solved)")
        _emit({k: v for k, v in summary.items() if v is not None}, False)
    share = space.n_reachable / max(space.grid.n_poses, 1)
    if share < MIN_REACHABLE_SHARE:
        causes = "; ".join(diagnose_low_reachability(rb, space))
        _fail(f"only {space.n_reachable} of {space.grid.n_poses} poses ({100 * share:.3f} %) are reachable, under "
              f"{100 * MIN_REACHABLE_SHARE:g} %: the space is almost empty. Likely causes: {causes}")  # fmt: skip


def _build_summary(space: Any, out: Path, cache_dir: Optional[Path], use_cache: bool) -> dict[str, Any]:
    """What ``build`` reports. ``build_seconds`` (with the recorded time of reused chunks) and ``poses_per_s``
    (poses solved by this run / its wall time) are None when every chunk came from the cache: that run only
    loaded them, in ``wall_seconds``."""
    from reachgrasp.reachability.space import default_cache_dir

    info, ex = space.info(), space.extra
    from_cache = bool(ex["from_cache"])
    root = cache_dir if cache_dir is not None else default_cache_dir()
    return {
        "path": str(out), "robot": info["robot"], "group": info["group"], "grid_shape": info["grid_shape"],
        "n_poses": info["n_poses"], "n_reachable": info["n_reachable"],
        "from_cache": from_cache, "chunks": ex["chunks_built"], "chunks_from_cache": ex["chunks_from_cache"],
        "chunks_computed": ex["chunks_computed"], "cache_dir": str(root) if use_cache and root is not None else None,
        "build_seconds": None if from_cache else info["build_seconds"],
        "poses_per_s": None if from_cache else ex["poses_computed"] / max(ex["wall_seconds"], 1e-9),
        "wall_seconds": ex["wall_seconds"], "licence": info.get("licence"),
    }  # fmt: skip


@reach_app.command("info")
def info(
    path: Path = typer.Argument(..., help="Reachability space .npz."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Describe a reachability space file (robot, grid, counts, build time, IK settings)."""
    space = _load_space(path)
    _emit(space.info(), as_json)


@reach_app.command("query")
def query(
    path: Path = typer.Argument(..., help="Reachability space .npz."),
    pose: Optional[str] = typer.Option(None, "--pose", help="'x y z roll pitch yaw' in the base frame (m, rad)."),
    poses: Optional[Path] = typer.Option(None, "--poses", help=".npy file of N x 6 poses (or N x 4 x 4)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Stored label (and joint solution) of the grid cell nearest to each pose; outside the grid = unreachable."""
    import numpy as np

    if pose is None and poses is None:
        _fail("give --pose 'x y z roll pitch yaw' or --poses FILE.npy")
    P = []
    if pose is not None:
        P.append(np.asarray([_parse_pose(pose)]))
    if poses is not None:
        if not poses.is_file():
            _fail(f"--poses: file not found: {poses}")
        try:
            arr = np.load(poses, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            _fail(f"--poses: cannot read {poses}: {e}")
        P.append(_check_poses_array(arr))
    space = _load_space(path)
    allp = np.concatenate(P)
    flat, inside = space.cells(allp)
    reach = space.is_reachable(allp)
    q = space.joint_solution(allp)
    from reachgrasp.kinematics.ik import Reason

    out = []
    for i in range(len(allp)):
        reason = None
        if inside[i] and space.reason is not None:
            reason = Reason(int(space.reason.reshape(-1)[flat[i]])).name
        out.append({
            "pose": [float(v) for v in allp[i]],
            "inside_grid": bool(inside[i]),
            "cell": int(flat[i]),
            "cell_pose": [float(v) for v in space.grid.poses([flat[i]])[0]] if inside[i] else None,
            "reachable": bool(reach[i]),
            "reason": reason if inside[i] else "OUTSIDE_GRID",
            "q": _nan_to_none(q[i]) if reach[i] else None,
        })  # fmt: skip
    if as_json:
        typer.echo(json.dumps({"robot": space.robot_name, "joint_names": list(space.joint_names), "results": out}))
    else:
        for r in out:
            typer.echo(f"{r['pose']}: reachable={r['reachable']} reason={r['reason']} q={r['q']}")


def ik(
    robot: str = typer.Option(..., "--robot", help="Robot name (e.g. fetch) or path to its robot.toml / directory."),
    pose: str = typer.Option(..., "--pose", help="'x y z roll pitch yaw' of the ee frame in the base frame (m, rad)."),
    group: Optional[str] = typer.Option(None, "--group", help="Planning group (default from config)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Solve collision-free IK for one pose now, with the failure reason."""
    p = _parse_pose(pose)
    rb = _load_robot(robot, group)
    from reachgrasp.kinematics.ik import ik_one

    r = ik_one(rb, p)
    data = {
        "robot": rb.name,
        "group": rb.config.group,
        "ee_frame": rb.config.ee_frame,
        "base_frame": rb.config.base_frame,
        "pose": p,
        "success": r.success,
        "reason": r.reason.name,
        "joint_names": list(rb.joint_names),
        "q": [float(v) for v in r.q] if r.q is not None else None,
        "pos_err": r.pos_err if r.success else None,
        "rot_err": r.rot_err if r.success else None,
    }
    _emit(data, as_json)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app (``reachability`` group and ``ik``)."""
    app.add_typer(reach_app, name="reachability")
    app.command("ik")(ik)
