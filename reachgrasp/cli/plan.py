"""CLI commands: ``reachgrasp plan`` (SA-Ours / SA-C&P grasp planning) and ``reachgrasp rank`` (score given grasps).

Heavy modules are imported inside each command. Bad input prints one line on stderr naming the option and exits
with code 2. ``--json`` prints one JSON document on stdout; the progress bar goes to stderr.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NoReturn, Optional

import typer

_OPTION_OF_FIELD = {
    "robot": "--robot",
    "object.mesh": "--mesh",
    "object.pose": "--object-pose",
    "obstacles": "--obstacles",
    "sdf": "--sdf",
}
PLANNERS = ("sa-ours", "sa-cp")
HAND_DOCS = "README.md, section 'The [hand] section'"


def _fail(msg: str) -> NoReturn:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code=2)


def _scene(robot: str, mesh: Path, object_pose: str, obstacles: Optional[Path], sdf: Optional[Path], need_sdf: bool) -> Any:
    """Build the Scene; every failure becomes a one-line error naming the option."""
    from reachgrasp.scene import Scene, SceneError, parse_pose

    try:
        parse_pose(object_pose, "object.pose")  # cheap checks before loading anything heavy
        if not mesh.is_file():
            raise SceneError("object.mesh", f"file not found: {mesh}")
        if obstacles is not None and not obstacles.is_file():
            raise SceneError("obstacles", f"file not found: {obstacles}")
        if sdf is not None and not sdf.is_file():
            raise SceneError("sdf", f"file not found: {sdf}")
        d = {"robot": robot, "object": {"mesh": str(mesh), "pose": object_pose}}
        sdf_arg: Any = str(sdf) if sdf is not None else "default"
        try:
            scene = Scene.from_dict(d, sdf=sdf_arg)
        except SceneError as e:
            if e.field != "sdf" or sdf is not None or need_sdf:
                raise
            typer.echo(f"warning: {e.reason}; planning without reachability (R is reported as null)", err=True)
            scene = Scene.from_dict(d, sdf=None)
        if obstacles is not None:
            from reachgrasp.obstacles import load_obstacles

            try:
                scene.obstacles = load_obstacles(obstacles)
            except ValueError as e:
                raise SceneError("obstacles", str(e)) from None
        return scene
    except SceneError as e:
        _fail(f"{_OPTION_OF_FIELD.get(e.field, e.field)}: {e.reason}")


def _robot_config(robot: str) -> Any:
    """The robot's parsed config (cheap: no URDF loading); a bad package is a one-line error."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot import RobotConfig

    try:
        return RobotConfig.load(robot)
    except ReachgraspError as e:
        _fail(f"--robot: {e}")


def _no_hand(cfg: Any, command: str) -> str:
    return (f"--robot: robot {cfg.name!r} has no [hand] section (hand links, DOFs, eigengrasps, virtual contacts, "
            f"approach direction): {command} needs one; see {HAND_DOCS}")  # fmt: skip


def _rank_tcp(cfg: Any, robot: str, mesh: Path, object_pose: str, items: list, obstacles: Optional[Path],
              sdf: Optional[Path], energy: str, reachable_only: bool, as_json: bool) -> None:
    """``rank`` for a hand-less arm: grasps are TCP poses, ranked by the reachability SDF (no contact terms)."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.scene import SceneError, default_sdf, parse_pose

    if energy != "sa-ours":
        _fail(f"--energy: {energy} needs a hand model (contacts); robot {cfg.name!r} has only a [tcp]: ranked by reachability")
    try:
        T_obj = parse_pose(object_pose, "object.pose")
    except SceneError as e:
        _fail(f"--object-pose: {e.reason}")
    if not mesh.is_file():
        _fail(f"--mesh: file not found: {mesh}")
    from reachgrasp.kinematics.robot import load_robot

    try:
        rb = load_robot(robot)
    except ReachgraspError as e:
        _fail(f"--robot: {e}")
    try:
        if sdf is not None:
            from reachgrasp.reachability.sdf import ReachabilitySDF

            field = ReachabilitySDF.load(sdf)
        else:
            field = default_sdf(rb)
        if obstacles is not None:
            from reachgrasp.obstacles import load_obstacles

            field = field.with_obstacles(load_obstacles(obstacles), hand_radius=cfg.hand_radius)
    except SceneError as e:
        _fail(f"--sdf: {e.reason}")
    except ValueError as e:
        _fail(f"{'--obstacles' if obstacles is not None else '--sdf'}: {e}")
    from reachgrasp.grasping.tcp_rank import rank_tcp_grasps

    try:
        ranked = rank_tcp_grasps(field, T_obj, cfg.T_ee_tcp, items, reachable_only=reachable_only)
    except ReachgraspError as e:
        _fail(f"--grasps: {e}")
    lines = ["rank  index  R        reachable"] + [f"{i:4d}  {r.index:5d}  {r.R:7.3f}  {r.reachable}" for i, r in enumerate(ranked)]
    _emit({"energy": "reachability", "reachable_only": reachable_only, "tcp": True,
           "ranked": [r.to_dict() for r in ranked]}, as_json, lines)  # fmt: skip


def _emit(data: Any, as_json: bool, lines: list[str]) -> None:
    if as_json:
        typer.echo(json.dumps(data))
    else:
        for line in lines:
            typer.echo(line)


def plan_command(
    robot: str = typer.Option(..., "--robot", help="Robot name (robots/<name>) or config path, e.g. fetch."),
    mesh: Path = typer.Option(..., "--mesh", help="Object mesh (STL, OBJ, PLY or GLB), metres."),
    object_pose: str = typer.Option(..., "--object-pose", help='Object pose in the base frame: "x y z qx qy qz qw" (or 6 values x y z roll pitch yaw).'),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Obstacles file (.json / .toml with an 'obstacles' list)."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="Reachability SDF .npz (default: the robot's shipped reachability space)."),
    planner: str = typer.Option("sa-ours", "--planner", help="sa-ours (reachability-aware) or sa-cp (GraspIt contacts + potential)."),
    steps: int = typer.Option(10000, "--steps", help="Annealing iterations per chain (the paper: 10000 or 40000)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same inputs + seed = same grasps)."),
    chains: int = typer.Option(1, "--chains", help="Independent annealing chains, run in parallel processes."),
    n_grasps: int = typer.Option(20, "--n-grasps", help="Grasps returned (GraspIt: 20)."),
    candidates: Optional[int] = typer.Option(None, "--candidates", help="Best-list size the hand is closed from (default 3 x --n-grasps; GraspIt: = --n-grasps)."),
    reachable_first: bool = typer.Option(True, "--reachable-first/--energy-order", help="Return SDF-reachable candidates (R > 0, sa-ours) and closed force-closure grasps first, or pure annealing-energy order (GraspIt!)."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranked grasps as JSON on stdout."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
) -> None:
    """Plan grasps with simulated annealing (GraspIt! eigengrasp planner) and print them in rank order (SDF-reachable first for sa-ours, then closed force closure, then energy)."""
    if planner not in PLANNERS:
        _fail(f"--planner: unknown planner {planner!r}; choose one of {list(PLANNERS)}")
    if steps < 0:
        _fail(f"--steps: must be >= 0, got {steps}")
    if chains < 1:
        _fail(f"--chains: must be >= 1, got {chains}")
    if n_grasps < 1:
        _fail(f"--n-grasps: must be >= 1, got {n_grasps}")
    if candidates is not None and candidates < n_grasps:
        _fail(f"--candidates: must be >= --n-grasps ({n_grasps}), got {candidates}")
    cfg = _robot_config(robot)
    if not cfg.has_hand:
        _fail(_no_hand(cfg, "plan"))
    scene = _scene(robot, mesh, object_pose, obstacles, sdf, need_sdf=planner == "sa-ours")
    from reachgrasp.grasping.planner import plan

    try:
        res = plan(scene, planner, steps=steps, n_grasps=n_grasps, seed=seed, chains=chains, progress=progress,
                   candidates=candidates, reachable_first=reachable_first, closure_first=reachable_first)
    except ValueError as e:
        _fail(str(e))
    lines = [f"{len(res.grasps)} grasps ({planner}, {steps} steps, seed {seed}, {res.seconds:.2f} s)",
             "rank  energy      R        epsilon   volume     position_base"]
    for g in res.grasps:
        R = "   -   " if g.R is None else f"{g.R:7.3f}"
        p = " ".join(f"{v:.3f}" for v in g.pose_in_base.position)
        lines.append(f"{g.rank:4d}  {g.energy:10.4f}  {R}  {g.epsilon:8.4f}  {g.volume:9.3e}  {p}")
    _emit(res.to_dict(), as_json, lines)


def rank_command(
    robot: str = typer.Option(..., "--robot", help="Robot name or config path."),
    mesh: Path = typer.Option(..., "--mesh", help="Object mesh (STL, OBJ, PLY or GLB), metres."),
    object_pose: str = typer.Option(..., "--object-pose", help='Object pose in the base frame: "x y z qx qy qz qw".'),
    grasps: Path = typer.Option(..., "--grasps", help="JSON list of grasps (pose_in_object + dofs), or a `plan --json` output."),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Obstacles file (.json / .toml)."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="Reachability SDF .npz (default: the robot's shipped space)."),
    energy: str = typer.Option("sa-ours", "--energy", help="sa-ours or sa-cp."),
    reachable_only: bool = typer.Option(False, "--reachable-only", help="Drop grasps with R <= 0."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranking as JSON."),
) -> None:
    """Rank given grasps by the combined energy (batched), optionally keeping only reachable ones."""
    if energy not in PLANNERS:
        _fail(f"--energy: unknown energy {energy!r}; choose one of {list(PLANNERS)}")
    if not grasps.is_file():
        _fail(f"--grasps: file not found: {grasps}")
    try:
        data = json.loads(grasps.read_text())
    except (OSError, ValueError) as e:
        _fail(f"--grasps: cannot parse JSON ({e})")
    items = data.get("grasps") if isinstance(data, dict) else data
    if not isinstance(items, list):
        _fail("--grasps: expected a JSON list of grasps or an object with a 'grasps' list")
    cfg = _robot_config(robot)
    if not cfg.has_hand:
        if cfg.T_ee_tcp is None:
            _fail(_no_hand(cfg, "rank") + "; or give the gripper's tool centre point as [tcp] pose (in ee_frame)")
        _rank_tcp(cfg, robot, mesh, object_pose, items, obstacles, sdf, energy, reachable_only, as_json)
        return
    scene = _scene(robot, mesh, object_pose, obstacles, sdf, need_sdf=energy == "sa-ours" or reachable_only)
    from reachgrasp.grasping.planner import rank

    try:
        ranked = rank(scene, items, reachable_only=reachable_only, energy=energy)
    except (ValueError, KeyError, TypeError) as e:
        _fail(f"--grasps: {e}")
    lines = ["rank  index  energy      R        force_closure"]
    for i, r in enumerate(ranked):
        R = "   -   " if r.R is None else f"{r.R:7.3f}"
        lines.append(f"{i:4d}  {r.index:5d}  {r.energy:10.4f}  {R}  {r.force_closure}")
    _emit({"energy": energy, "reachable_only": reachable_only, "ranked": [r.to_dict() for r in ranked]}, as_json, lines)


def register(app: typer.Typer) -> None:
    """Add ``plan`` and ``rank`` to the root app."""
    app.command("plan")(plan_command)
    app.command("rank")(rank_command)
