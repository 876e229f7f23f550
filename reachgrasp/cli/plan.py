"""CLI commands: ``reachgrasp plan`` (SA-Ours / SA-C&P grasp planning) and ``reachgrasp rank`` (score given grasps).

Both build a :class:`~reachgrasp.models.SceneSpec` from the options and go through the same validation as scene
files and the HTTP service. Bad input prints one line on stderr naming the option and exits with code 2.
``--json`` prints one JSON document on stdout; the progress bar goes to stderr.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

import typer

from reachgrasp.cli._common import ENERGIES, fail as _fail, fail_for, progress_bar, read_list_file

EMBEDDINGS = ("none", "paper", "hand", "arm")
HAND_DOCS = "README.md, section 'The [hand] section'"


def _read_obstacles(path: Path) -> list[Any]:
    items = read_list_file(path, "--obstacles", "obstacles")
    out = []
    for ob in items:  # mesh paths relative to the obstacles file
        if isinstance(ob, dict) and ob.get("type") == "mesh":
            ob = dict(ob)
            ref = ob.pop("path", None) or ob.get("mesh")
            if isinstance(ref, str) and not Path(ref).is_absolute():
                ref = str(path.parent / ref)
            ob["mesh"] = ref
        out.append(ob)
    return out


def _scene(robot: str, mesh: Path, object_pose: str, obstacles: Optional[Path], sdf: Optional[Path],
           need_sdf: bool, embedding: str = "none") -> Any:  # fmt: skip
    """Build the Scene through SceneSpec; every failure becomes a one-line error naming the option."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.scene import Scene

    d: dict[str, Any] = {"robot": robot, "object": {"mesh": str(mesh), "pose": object_pose}, "embedding": embedding,
                         "sdf": str(sdf) if sdf is not None else "default"}  # fmt: skip
    if obstacles is not None:
        d["obstacles"] = _read_obstacles(obstacles)
    try:
        try:
            return Scene.from_spec(d)
        except ReachgraspError as e:
            if e.field != "sdf" or sdf is not None or need_sdf:
                raise
            typer.echo(f"warning: {e.reason}; planning without reachability (R is reported as null)", err=True)
            return Scene.from_spec({**d, "sdf": None})
    except ReachgraspError as e:
        fail_for(e)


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
    from reachgrasp.resources import default_resources
    from reachgrasp.scene import SceneError, parse_pose

    if energy != "sa-ours":
        _fail(f"--energy: {energy} needs a hand model (contacts); robot {cfg.name!r} has only a [tcp]: ranked by reachability")
    try:
        T_obj = parse_pose(object_pose, "object.pose")
    except SceneError as e:
        _fail(f"--object-pose: {e.reason}")
    if not mesh.is_file():
        _fail(f"--mesh: file not found: {mesh}")
    from reachgrasp.resources import load_robot

    try:
        rb = load_robot(robot)
    except ReachgraspError as e:
        _fail(f"--robot: {e}")
    try:
        if sdf is not None:
            from reachgrasp.reachability.sdf import ReachabilitySDF

            field = ReachabilitySDF.load(sdf)
        else:
            field = default_resources().base_sdf(rb)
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


def _fmt(x: float | None, spec: str, none: str = "-") -> str:
    return none if x is None else format(x, spec)


def plan_command(
    robot: str = typer.Option(..., "--robot", help="Robot name (robots/<name>) or config path, e.g. fetch."),
    mesh: Path = typer.Option(..., "--mesh", help="Object mesh (STL, OBJ, PLY or GLB), metres."),
    object_pose: str = typer.Option(..., "--object-pose", help='Object pose in the base frame: "x y z qx qy qz qw" (or 6 values x y z roll pitch yaw).'),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Obstacles file (.json / .toml with an 'obstacles' list), base frame."),
    embedding: str = typer.Option("paper", "--embedding", help="How --obstacles enter the reachability SDF: paper (the paper's: grown by the hand radius; the default, best on the tuning scenes), hand, arm or none; one that leaves too few approaches to the object falls back to a milder one (paper -> hand -> none) and the result says so."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="Reachability SDF .npz (default: the robot's shipped reachability space)."),
    planner: str = typer.Option("reachgrasp", "--planner", help="reachgrasp (the default: sa-ours + every grasp closed and its arm verified by collision-free IK), sa-ours (the paper's reachability-aware energy) or sa-cp (GraspIt contacts + potential)."),
    steps: int = typer.Option(10000, "--steps", help="Annealing iterations (the paper: 10000 or 40000)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same inputs + seed = same grasps)."),
    n_grasps: int = typer.Option(20, "--n-grasps", help="Grasps returned (GraspIt: 20)."),
    candidates: Optional[int] = typer.Option(None, "--candidates", help="Best-list size the hand is closed from (default 3 x --n-grasps; GraspIt: = --n-grasps)."),
    reachable_first: bool = typer.Option(True, "--reachable-first/--energy-order", help="Return SDF-reachable candidates (R > 0, sa-ours) and closed force-closure grasps first, or pure annealing-energy order (GraspIt!)."),
    pregrasp_distance: float = typer.Option(0.10, "--pregrasp-distance", help="Pre-grasp: the palm backed off along the approach by this distance (m)."),
    mass: Optional[float] = typer.Option(None, "--mass", help="reachgrasp: the object's mass (kg); grasps that hold its weight against gravity with the hand's drive limits lead (holding_weight_n)."),
    preshape: str = typer.Option("synchronized", "--preshape", help="reachgrasp: pre-grasp posture, synchronized (the touching fingers arrive together) or search (the annealer's)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
    glb: Optional[Path] = typer.Option(None, "--glb", help="Also write the scene as glTF binary: robot, arm per grasp (IK), object, obstacles, hands named grasp_00... (base frame, m; root node turns z-up into glTF's y-up)."),
) -> None:
    """Plan grasps with simulated annealing (GraspIt! eigengrasp planner) and print them in rank order (SDF-reachable first for sa-ours, then closed force closure, then energy)."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.models import PlanRequest, validate

    cfg = _robot_config(robot)
    if not cfg.has_hand:
        _fail(_no_hand(cfg, "plan"))

    try:
        req = validate(PlanRequest, {"planner": planner, "steps": steps, "n_grasps": n_grasps, "seed": seed, "candidates": candidates,
                                     "reachable_first": reachable_first, "closure_first": reachable_first,
                                     "pregrasp_distance": pregrasp_distance, "object_mass_kg": mass,
                                     "preshape": preshape}, "request")  # fmt: skip
    except ReachgraspError as e:
        fail_for(e)
    if glb is not None and not glb.parent.is_dir():
        _fail(f"--glb: directory not found: {glb.parent}")
    scene = _scene(robot, mesh, object_pose, obstacles, sdf, need_sdf=planner in ("sa-ours", "reachgrasp"), embedding=embedding)
    from reachgrasp.grasping.planner import plan

    on_progress, close = progress_bar(progress)
    try:
        res = plan(scene, req, on_progress=on_progress)
    except ReachgraspError as e:
        fail_for(e)
    finally:
        close()
    lines = [f"{res.n_returned} of {res.n_requested} grasps ({planner}, {steps} steps, seed {seed}, embedding {res.embedding}, "
             f"{res.seconds:.2f} s); poses in {res.base_frame}, metres",  # fmt: skip
             "rank  energy      R        fc  epsilon   volume     position_base"]
    for g in res.grasps:
        p = " ".join(f"{v:.3f}" for v in g.pose_in_base.position)
        lines.append(f"{g.rank:4d}  {g.energy:10.4f}  {_fmt(g.R, '7.3f', '   -   ')}  {'y' if g.force_closure else 'n':>2}  "
                     f"{_fmt(g.epsilon, '8.4f', '    -   ')}  {_fmt(g.volume, '9.3e', '    -    ')}  {p}")  # fmt: skip
    if res.shortfall_reason:
        lines.append(f"note: {res.shortfall_reason}")
    if res.embedding_fallback:
        lines.append(f"note: {res.embedding_fallback}")
    if glb is not None:
        _write_glb(glb, scene, res)
    _emit(res.model_dump(mode="json"), as_json, lines)


def _write_glb(path: Path, scene: Any, res: Any) -> None:
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.export import scene_glb

    try:
        path.write_bytes(scene_glb(scene, res))
    except ReachgraspError as e:
        fail_for(e)
    except OSError as e:
        _fail(f"--glb: cannot write {path} ({e.strerror})")


def rank_command(
    robot: str = typer.Option(..., "--robot", help="Robot name or config path."),
    mesh: Path = typer.Option(..., "--mesh", help="Object mesh (STL, OBJ, PLY or GLB), metres."),
    object_pose: str = typer.Option(..., "--object-pose", help='Object pose in the base frame: "x y z qx qy qz qw".'),
    grasps: Path = typer.Option(..., "--grasps", help="JSON list of grasps (pose_in_object + dofs), or a `plan --json` output."),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Obstacles file (.json / .toml)."),
    embedding: str = typer.Option("paper", "--embedding", help="paper, hand, arm or none (as for plan)."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="Reachability SDF .npz (default: the robot's shipped space)."),
    energy: str = typer.Option("sa-ours", "--energy", help="sa-ours or sa-cp."),
    reachable_only: bool = typer.Option(False, "--reachable-only", help="Drop grasps with R <= 0."),
    close: bool = typer.Option(False, "--close", help="Also close the hand on each grasp and report the closed grasp's force closure (~40 ms per grasp)."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranking as JSON."),
) -> None:
    """Rank given grasps by the planner's energy (batched), optionally keeping only reachable ones."""
    from reachgrasp.errors import ReachgraspError

    if energy not in ENERGIES:
        _fail(f"--energy: unknown energy {energy!r}; choose one of {list(ENERGIES)}")
    items = read_list_file(grasps, "--grasps", "grasps")
    cfg = _robot_config(robot)
    if not cfg.has_hand:
        if cfg.T_ee_tcp is None:
            _fail(_no_hand(cfg, "rank") + "; or give the gripper's tool centre point as [tcp] pose (in ee_frame)")
        _rank_tcp(cfg, robot, mesh, object_pose, items, obstacles, sdf, energy, reachable_only, as_json)
        return
    scene = _scene(robot, mesh, object_pose, obstacles, sdf, need_sdf=energy == "sa-ours" or reachable_only, embedding=embedding)
    from reachgrasp.grasping.planner import rank

    try:
        ranked = rank(scene, {"grasps": items, "reachable_only": reachable_only, "energy": energy, "close": close})
    except ReachgraspError as e:
        _fail(f"--grasps: {e}")
    lines = ["rank  index  energy      R        virtual_fc  closed_fc"]
    for r in ranked:
        lines.append(f"{r.rank:4d}  {r.index:5d}  {r.energy:10.4f}  {_fmt(r.R, '7.3f', '   -   ')}  {str(r.virtual_force_closure):>10}  {r.force_closure}")
    _emit({"energy": energy, "reachable_only": reachable_only, "ranked": [r.model_dump(mode="json") for r in ranked]}, as_json, lines)


def warmup_command(
    robot: Optional[list[str]] = typer.Option(None, "--robot", help="Robot to warm up (repeatable; default: every bundled robot)."),
    as_json: bool = typer.Option(False, "--json", help="Print the timings as JSON."),
) -> None:
    """Compile every numba kernel into numba's cache (NUMBA_CACHE_DIR) and load the robots, reporting the time; later processes start planning at full speed."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.warmup import warmup

    try:
        out = warmup(robot or None, log=None if as_json else lambda line: typer.echo(line, err=True))
    except ReachgraspError as e:
        fail_for(e)
    _emit(out, as_json, [f"warm in {out['seconds']:.1f} s (numba cache: {out['numba_cache_dir'] or 'beside the sources / numba default'})"])


def register(app: typer.Typer) -> None:
    """Add ``plan``, ``rank`` and ``warmup`` to the root app."""
    app.command("plan")(plan_command)
    app.command("rank")(rank_command)
    app.command("warmup")(warmup_command)
