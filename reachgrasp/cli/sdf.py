"""CLI commands: ``reachgrasp sdf build | info | plot | evaluate | sweep``.

Heavy modules are imported inside each command. Bad input prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Optional

import typer

from reachgrasp.cli._common import fail as _fail

sdf_app = typer.Typer(help="Reachability signed distance fields: build from a reachability space, inspect, plot, evaluate.",
                      no_args_is_help=True)




def _number(text: str, name: str, positive: bool = True) -> float:
    from reachgrasp.reachability.grid import _parse_number

    try:
        value = _parse_number(text, name)
    except ValueError as e:
        _fail(str(e))
    if not math.isfinite(value) or (positive and value <= 0):
        _fail(f"{name} must be a finite number > 0, got {text!r}")
    return value


def _load_space(path: Path) -> Any:
    if not path.is_file():
        _fail(f"reachability space not found: {path}")
    try:
        from reachgrasp.reachability.space import ReachabilitySpace
    except ImportError as e:
        _fail(f"cannot load reachability spaces: reachgrasp.reachability.space is not available ({e})")
    try:
        return ReachabilitySpace.load(path)
    except (ValueError, OSError, KeyError) as e:
        _fail(f"cannot read reachability space {path}: {e}")


def _load_sdf(path: Path) -> Any:
    from reachgrasp.reachability.sdf import ReachabilitySDF

    try:
        return ReachabilitySDF.load(path)
    except (ValueError, OSError, KeyError) as e:
        _fail(str(e))


def _emit(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(data))
        return
    for k, v in data.items():
        typer.echo(f"{k}: {v}")


@sdf_app.command("build")
def build(
    space: Path = typer.Argument(..., help="Reachability space .npz (from `reachgrasp reachability`)."),
    output: Path = typer.Option(..., "--output", "-o", help="SDF .npz to write."),
    res_lin: str = typer.Option("0.10", help="Translational resolution res_lin (m)."),
    res_rot: str = typer.Option("pi/4", help="Rotational resolution res_rot (rad); expressions like pi/4 allowed."),
    r: str = typer.Option("1.0", help="Metric ratio r (weight of the squared angle term)."),
    method: str = typer.Option("edt", help="edt (exact, fast) or fmm (scikit-fmm, the paper's)."),
    order: int = typer.Option(1, help="fmm order (1 or 2)."),
    obstacles: Optional[Path] = typer.Option(None, help="Embed obstacles from a .toml/.json {'obstacles': [...]} file."),
    hand_radius: float = typer.Option(0.0, help="Inflate obstacles by this radius (m) when embedding (paper mode)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Build an SDF from a reachability space (optionally with obstacles embedded, paper mode)."""
    import warnings

    import numpy as np

    from reachgrasp.reachability.sdf import ReachabilitySDF, embed_obstacles

    if method not in ("edt", "fmm"):
        _fail(f"--method must be 'edt' or 'fmm', got {method!r}")
    rl, rr, rv = _number(res_lin, "--res-lin"), _number(res_rot, "--res-rot"), _number(r, "--r")
    sp = _load_space(space)
    mask, grid = np.asarray(sp.mask), sp.grid
    t0 = time.perf_counter()
    n_blocked = 0
    if obstacles is not None:
        from reachgrasp.obstacles import load_obstacles

        try:
            obs = load_obstacles(obstacles)
            new = embed_obstacles(mask, grid, obs, hand_radius, mode="paper")
        except ValueError as e:
            _fail(str(e))
        n_blocked = int(mask.sum() - new.sum())
        mask = new
    t1 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            sdf = ReachabilitySDF.from_mask(
                mask, grid, res_lin=rl, res_rot=rr, r=rv, method=method, order=order,  # type: ignore[arg-type]
                robot_name=getattr(sp, "robot_name", None), robot_hash=getattr(sp, "robot_hash", None),
            )
        except ValueError as e:
            _fail(str(e))
    t2 = time.perf_counter()
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    try:
        out = sdf.save(output)
    except OSError as e:
        _fail(f"cannot write {output}: {e}")
    info = sdf.info()
    _emit(
        {
            "output": str(out),
            "shape": info["shape"],
            "cells": info["cells"],
            "reachable_cells": info["reachable_cells"],
            "cells_blocked_by_obstacles": n_blocked,
            "method": method,
            "embed_seconds": round(t1 - t0, 4),
            "generate_seconds": round(t2 - t1, 4),
            "min": info["min"],
            "max": info["max"],
        },
        as_json,
    )


@sdf_app.command("info")
def info(
    path: Path = typer.Argument(..., help="SDF .npz written by `sdf build`."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Print the grid, metric, generator and value range of an SDF file."""
    _emit(_load_sdf(path).info(), as_json)


@sdf_app.command("plot")
def plot(
    path: Path = typer.Argument(..., help="SDF .npz written by `sdf build`."),
    output: Path = typer.Option(..., "--output", "-o", help="PNG to write."),
    z: float = typer.Option(..., help="Height of the slice (m); the nearest grid layer is used."),
    rpy: list[str] = typer.Option(
        ["0,0,0"], help="Orientation slice 'roll,pitch,yaw' in rad (or 'i:j:k' grid indices); repeat for more columns."
    ),
    approach_axis: int = typer.Option(0, help="End-effector axis drawn as the approach arrow (0=x, 1=y, 2=z)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Cross-section figure: reachable/unreachable approach arrows and the SDF with its zero contour."""
    from reachgrasp.reachability.plotting import plot_cross_sections

    sdf = _load_sdf(path)
    slices: list[tuple[Any, ...]] = []
    for text in rpy:
        try:
            if ":" in text:
                slices.append(tuple(int(v) for v in text.split(":")))
            else:
                slices.append(tuple(_number(v.strip(), "--rpy", positive=False) for v in text.split(",")))
        except ValueError:
            _fail(f"--rpy: expected 'roll,pitch,yaw' or 'i:j:k', got {text!r}")
    try:
        out = plot_cross_sections(sdf.mask, sdf.grid, sdf, z, slices, output, approach_axis=approach_axis)
    except (ValueError, OSError) as e:
        _fail(str(e))
    _emit({"output": str(out), "columns": len(slices)}, as_json)


def _load_robot(name: str) -> Any:
    from reachgrasp.kinematics.robot import RobotConfigError
    from reachgrasp.resources import load_robot

    try:
        return load_robot(name)
    except FileNotFoundError as e:
        _fail(f"--robot: {e}")
    except RobotConfigError as e:
        _fail(f"--robot: {e}")


def _robot_space(rb: Any, path: Optional[Path]) -> Any:
    """The given space file, or the robot's shipped one (``robots/<name>/reachability/<default grid>.npz``); must match
    the robot."""
    from reachgrasp.reachability.space import ReachabilityFileError, ReachabilitySpace
    from reachgrasp.resources import default_resources

    if path is None:
        path = default_resources().space_path(rb)
        if not path.is_file():
            _fail(f"robot {rb.name!r} ships no reachability space ({path}); pass --space")
    if not path.is_file():
        _fail(f"--space: reachability space not found: {path}")
    try:
        return ReachabilitySpace.load(path, robot=rb)
    except (ReachabilityFileError, ValueError, OSError, KeyError) as e:
        _fail(f"--space: {e}")


def _log(quiet: bool) -> Any:
    return (lambda s: None) if quiet else (lambda s: typer.echo(s, err=True))


def _fmt(v: Any) -> str:
    return "n/a" if v is None else f"{v:.4f}"


@sdf_app.command("evaluate")
def evaluate(
    robot: str = typer.Option(..., "--robot", help="Robot name (e.g. fetch) or path to its robot.toml / directory."),
    space: Optional[Path] = typer.Option(None, "--space", help="Reachability space .npz (default: the robot's shipped paper.npz)."),
    n: int = typer.Option(10_000, "--n", help="Number of random poses."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random poses."),
    res_lin: str = typer.Option("0.10", "--res-lin", help="SDF translational resolution res_lin (m)."),
    res_rot: str = typer.Option("pi/4", "--res-rot", help="SDF rotational resolution res_rot (rad), e.g. pi/4."),
    r: str = typer.Option("1.0", "--r", help="Metric ratio r."),
    method: str = typer.Option("edt", "--method", help="edt (exact, fast) or fmm (scikit-fmm, the paper's)."),
    threshold: float = typer.Option(0.0, "--threshold", help="Classify reachable where SDF > threshold (paper: 0)."),
    rotations: str = typer.Option("rpy", "--rotations", help="rpy: roll/pitch/yaw each uniform (default); so3: Haar-uniform."),
    scene: Optional[str] = typer.Option(None, "--scene", help="Evaluate in a shipped scene: 'obstacles' = scenes/sdf_obstacles_<robot>.toml."),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Evaluate with the obstacles of this .toml/.json file."),
    modes: str = typer.Option("none,paper,hand,arm", "--modes", help="Embedding modes with obstacles (comma list of none, paper, hand, arm, arm_ik)."),
    cache_dir: Optional[Path] = typer.Option(None, "--cache-dir", help="Directory to cache the IK ground truth in (.npz)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress lines on stderr."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The paper's SDF test: random poses in the grid box, collision-free IK labels, classified by the SDF's sign."""
    from reachgrasp.evaluation import sdf_eval as ev

    if n < 1:
        _fail(f"--n must be >= 1, got {n}")
    if method not in ("edt", "fmm"):
        _fail(f"--method must be 'edt' or 'fmm', got {method!r}")
    if rotations not in ("rpy", "so3"):
        _fail(f"--rotations must be 'rpy' or 'so3', got {rotations!r}")
    if not math.isfinite(threshold):
        _fail("--threshold must be finite")
    rl, rr, rv = _number(res_lin, "--res-lin"), _number(res_rot, "--res-rot"), _number(r, "--r")
    if scene is not None and obstacles is not None:
        _fail("give --scene or --obstacles, not both")
    mode_list = [m.strip() for m in modes.split(",") if m.strip()]
    bad = [m for m in mode_list if m not in ev.OBSTACLE_MODES]
    if bad or not mode_list:
        _fail(f"--modes: unknown mode(s) {bad}; choose from {list(ev.OBSTACLE_MODES)}")
    rb = _load_robot(robot)
    sp = _robot_space(rb, space)
    log = _log(quiet or as_json)
    obs = None
    if scene is not None or obstacles is not None:
        from reachgrasp.obstacles import load_obstacles

        path = obstacles if obstacles is not None else ev.scene_path(rb.name, scene)  # type: ignore[arg-type]
        if obstacles is None and not path.is_file():
            _fail(f"--scene: no scene {scene!r} for robot {rb.name!r} ({path} not found)")
        try:
            obs = load_obstacles(path)
        except ValueError as e:
            _fail(f"{'--obstacles' if obstacles is not None else '--scene'}: {e}")
        if not obs:
            _fail(f"{path}: no obstacles")
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
    if obs is None:
        res = ev.evaluate(rb, sp, n=n, seed=seed, res_lin=rl, res_rot=rr, r=rv, method=method, threshold=threshold,
                          rotations=rotations, gt_cache=cache_dir / "ground_truth.npz" if cache_dir else None, log=log)  # fmt: skip
        if as_json:
            typer.echo(json.dumps(res))
            return
        gt = res["ground_truth"]
        typer.echo(f"robot: {res['robot']}  grid {res['grid_shape']} ({res['reachable_cells']} / {res['n_cells']} reachable)")
        typer.echo(f"params: res_lin={rl} res_rot={ev.rot_label(rr)} r={rv} method={method} threshold={threshold}")
        typer.echo(f"ground truth: {gt['n_reachable']} / {gt['n']} reachable by IK ({gt['reasons']}; {gt['seconds']:.1f} s)")
        typer.echo(f"accuracy: {_fmt(res['accuracy'])}")
        typer.echo(f"precision: {_fmt(res['precision'])}")
        typer.echo(f"recall: {_fmt(res['recall'])}")
        typer.echo(f"f1: {_fmt(res['f1'])}")
        typer.echo(f"sdf_generation_seconds: {res['sdf_generation_seconds']:.4f}")
        nl = res["nearest_cell_label"]
        typer.echo(f"nearest-cell label (no SDF): accuracy {_fmt(nl['accuracy'])} precision {_fmt(nl['precision'])} "
                   f"recall {_fmt(nl['recall'])}")  # fmt: skip
        for row in res["thresholds"]:
            typer.echo(f"  SDF > {row['threshold']:<5g}: accuracy {_fmt(row['accuracy'])} precision {_fmt(row['precision'])} "
                       f"recall {_fmt(row['recall'])}")  # fmt: skip
        return
    res = ev.evaluate_obstacles(rb, sp, obs, n=n, seed=seed, res_lin=rl, res_rot=rr, r=rv, method=method, modes=mode_list,
                                rotations=rotations, gt_dir=cache_dir, log=log)  # fmt: skip
    if as_json:
        typer.echo(json.dumps(res))
        return
    typer.echo(f"robot: {res['robot']}  {len(obs)} obstacles  hand_radius {res['hand_radius']} m  "
               f"params res_lin={rl} res_rot={ev.rot_label(rr)} r={rv} method={method}")  # fmt: skip
    typer.echo(f"ground truth: {res['ground_truth_free']['n_reachable']} reachable without obstacles, "
               f"{res['ground_truth_obstacles']['n_reachable']} with; {res['affected']} of {n} poses made unreachable")  # fmt: skip
    typer.echo(f"{'mode':>7} {'accuracy':>9} {'precision':>9} {'recall':>7} {'embed s':>8} {'sdf s':>6} {'blocked':>8} {'affected ok':>11}")
    for mode, m in res["modes"].items():
        typer.echo(f"{mode:>7} {_fmt(m['accuracy']):>9} {_fmt(m['precision']):>9} {_fmt(m['recall']):>7} "
                   f"{m['embed_seconds']:8.3f} {m['sdf_seconds']:6.3f} {m['cells_blocked']:8d} "
                   f"{m['affected_correct']:>5d}/{m['affected']:<5d}")  # fmt: skip


@sdf_app.command("sweep")
def sweep(
    robot: str = typer.Option(..., "--robot", help="Robot name (e.g. fetch) or path to its robot.toml / directory."),
    out: Path = typer.Option(Path("results/sdf_sweep"), "--out", "-o", help="Directory for sweep.csv/.md/.json, the ground truth and spaces."),
    full: bool = typer.Option(False, "--full", help="Also the expensive grids (> 1.5 M poses; Fetch: 10 cm/pi/8, 5 cm/pi/4, 5 cm/pi/8, ~30 M poses to build)."),
    space: Optional[Path] = typer.Option(None, "--space", help="Base reachability space (default: the robot's shipped paper.npz); its grid sets the bounds."),
    n: int = typer.Option(10_000, "--n", help="Number of random poses."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random poses."),
    method: str = typer.Option("edt", "--method", help="edt or fmm."),
    workers: int = typer.Option(1, "--workers", "-w", help="Worker processes for reachability builds."),
    cache_dir: Optional[Path] = typer.Option(None, "--cache-dir", help="Reachability chunk cache (default $REACHGRASP_CACHE, else $XDG_CACHE_HOME/reachgrasp, else ~/.cache/reachgrasp)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The paper's parameter sweep: res_lin {5,10,20} cm x res_rot {pi/8,pi/4,pi/2} x r {0.1,1,2,5,10}.

    Default run: the grids of <= 1.5 M poses (Fetch: 20 cm x all three res_rot, 10 cm x {pi/4, pi/2}, 5 cm x pi/2)."""
    from reachgrasp.evaluation import sdf_eval as ev

    if n < 1:
        _fail(f"--n must be >= 1, got {n}")
    if method not in ("edt", "fmm"):
        _fail(f"--method must be 'edt' or 'fmm', got {method!r}")
    if workers < 1:
        _fail(f"--workers must be >= 1, got {workers}")
    rb = _load_robot(robot)
    sp = _robot_space(rb, space)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _fail(f"--out: cannot create {out}: {e}")
    log = _log(quiet or as_json)
    res = ev.sweep(rb, sp, out, full=full, n=n, seed=seed, method=method, workers=workers, cache_dir=cache_dir,
                   progress=not (quiet or as_json), log=log)  # fmt: skip
    if as_json:
        typer.echo(json.dumps(res, default=ev._json_default))
        return
    typer.echo(ev.sweep_markdown(res))
    typer.echo(f"written: {out / 'sweep.md'}, {out / 'sweep.csv'}, {out / 'sweep.json'}, {out / 'ground_truth.npz'}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(sdf_app, name="sdf")
