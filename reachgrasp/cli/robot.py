"""CLI commands: ``reachgrasp robot init PATH`` (robot.toml skeleton + generated SRDF) and ``robot check PATH``.

``check`` prints one line per finding (``error:`` / ``warning:`` / ``info:``, naming file, field and reason) and
exits with code 2 if any is an error. Heavy modules are imported inside each command.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NoReturn, Optional

import typer

robot_app = typer.Typer(help="Onboard a robot package: generate its config and SRDF, check it.", no_args_is_help=True)


def _fail(msg: str) -> NoReturn:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code=2)


@robot_app.command("init")
def init(
    path: Path = typer.Argument(..., help="Package directory holding the URDF and its meshes (its name = robot name)."),
    urdf: Optional[str] = typer.Option(None, "--urdf", help="URDF file in PATH (default: the only *.urdf there)."),
    samples: int = typer.Option(10000, "--samples", help="Random configurations for the self-collision matrix (MoveIt: 10000)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing robot.toml / SRDF."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Write robot.toml (every guess commented) and an SRDF of disabled self-collision pairs, asking nothing."""
    if samples < 1:
        _fail(f"--samples: must be >= 1, got {samples}")
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot_init import init_robot

    try:
        r = init_robot(path, urdf=urdf, samples=samples, force=force)
    except ReachgraspError as e:
        _fail(str(e))
    data = {
        "config": str(r.config), "srdf": str(r.srdf), "base_frame": r.base_frame, "ee_frame": r.ee_frame,
        "group": list(r.group), "disabled_pairs": r.matrix.counts(), "samples": r.matrix.samples,
    }  # fmt: skip
    if as_json:
        typer.echo(json.dumps(data))
        return
    c = r.matrix.counts()
    typer.echo(f"wrote {r.config} and {r.srdf}")
    typer.echo(f"guessed: base_frame {r.base_frame}, ee_frame {r.ee_frame}, group arm = {list(r.group)}")
    typer.echo(f"self-collision matrix ({r.matrix.samples} samples): {c['Adjacent']} adjacent, {c['Always']} always, "
               f"{c['Never']} never disabled; {c['enabled']} pairs checked")  # fmt: skip
    typer.echo(f"next: review the comments marked CHECK, then `reachgrasp robot check {path}`")


@robot_app.command("check")
def check(
    path: str = typer.Argument(..., help="Package directory, its robot.toml, or a robot name."),
    grid: Optional[str] = typer.Option(None, "--grid", help="Check only this grid (default: all)."),
    workers: int = typer.Option(1, "--workers", "-w", help="Workers assumed for the build-time estimate."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Validate a robot package: config keys, files, frames, SRDF, home collisions, environment, grids and their cost."""
    if workers < 1:
        _fail(f"--workers: must be >= 1, got {workers}")
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.kinematics.robot_check import check_robot

    try:
        problems, robot = check_robot(path, grid_name=grid, workers=workers)
    except ReachgraspError as e:
        _fail(str(e))
    errors = [p for p in problems if p.level == "error"]
    if as_json:
        typer.echo(json.dumps({"ok": not errors, "robot": robot.name if robot else None,
                               "problems": [p.to_dict() for p in problems]}))  # fmt: skip
    else:
        for p in problems:
            typer.echo(p.line(), err=p.level == "error")
        if not errors:
            typer.echo(f"ok: {robot.name} ({robot.n_dof} DOF, {len(robot.collision_model.collisionPairs)} self-collision pairs checked)")
    if errors:
        raise typer.Exit(code=2)


def register(app: typer.Typer) -> None:
    """Add the ``robot`` group to the root app."""
    app.add_typer(robot_app, name="robot")
