"""CLI command: ``reachgrasp base-placement`` (where a mobile robot should stand to grasp an object).

Builds a :class:`~reachgrasp.base_placement.BasePlacementRequest` from the options (world frame, floor at z = 0)
and prints the ranked bases; ``--png`` writes the floor heat map, ``--overlay-png`` the same cells on a
transparent background for the viewer's floor. Bad input: one line on stderr naming the option, exit code 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Optional

import typer

from reachgrasp.cli._common import fail as _fail, fail_for, read_list_file

OPTION_OF_FIELD = {
    "robot": "--robot",
    "torso_height": "--torso-height",
    "object_pose": "--object-pose",
    "obstacles": "--obstacles",
    "grasps": "--grasps",
    "radius": "--radius",
    "step": "--step",
    "yaw_step": "--yaw-step",
    "region": "--region",
    "yaw_range": "--yaw-range",
    "n_bases": "--n-bases",
    "nms_radius": "--nms-radius",
    "embed_top": "--embed-top",
    "footprint_radius": "--footprint-radius",
    "sdf": "--robot",
}


def _fail_field(e: Any) -> None:
    field = str(getattr(e, "field", ""))
    head = field.split("[")[0].split(".")[0]
    opt = OPTION_OF_FIELD.get(head, head or "input")
    _fail(f"{opt}{field[len(head):]}: {e.reason}")


def _numbers(text: Optional[str], option: str, count: int) -> Optional[list[float]]:
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.numbers import parse_numbers

    if text is None:
        return None
    try:
        return parse_numbers(text, option, count)
    except ReachgraspError as e:
        _fail(f"{option}: {e.reason}")


def _grasps(path: Path) -> list[Any]:
    return read_list_file(path, "--grasps", "grasps", non_empty=True)


def base_placement_command(
    object_pose: str = typer.Option(..., "--object-pose", help='Object pose in the world frame (floor at z = 0): "x y z qx qy qz qw" (or x y z roll pitch yaw).'),
    grasps: Path = typer.Option(..., "--grasps", help="JSON list of grasps (pose_in_object), or a `plan --json` output (its grasps' pose_in_object)."),
    robot: str = typer.Option("fetch", "--robot", help="Mobile robot name or robot.toml path (its space: robots/<name>/reachability/paper.npz)."),
    torso_height: Optional[float] = typer.Option(None, "--torso-height", help="torso_lift_joint (m); only the value the robot's space was built with (Fetch: 0.0)."),
    obstacles: Optional[Path] = typer.Option(None, "--obstacles", help="Obstacles file (.json / .toml with an 'obstacles' list), world frame."),
    radius: float = typer.Option(1.2, "--radius", help="Candidates within this distance of the object (m)."),
    step: float = typer.Option(0.1, "--step", help="Candidate grid step in x and y (m)."),
    yaw_step: str = typer.Option("pi/8", "--yaw-step", help="Candidate yaw step (rad; pi expressions allowed)."),
    region: Optional[str] = typer.Option(None, "--region", help='Box the base must stand in: "xmin xmax ymin ymax" (m, world).'),
    yaw_range: Optional[str] = typer.Option(None, "--yaw-range", help='Allowed base yaws: "min max" (rad, world; pi expressions allowed).'),
    n_bases: int = typer.Option(5, "--n-bases", help="Bases returned."),
    nms_radius: float = typer.Option(0.3, "--nms-radius", help="Returned bases are at least this far apart (m)."),
    embed_top: int = typer.Option(20, "--embed-top", help="Top candidates re-scored with the obstacles embedded."),
    png: Optional[Path] = typer.Option(None, "--png", help="Write the floor heat map (PNG)."),
    overlay_png: Optional[Path] = typer.Option(None, "--overlay-png", help="Write the heat map cells only, transparent, covering heatmap.extent (viewer floor overlay)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Rank base poses (x, y, yaw) on the floor from which a mobile robot reaches the most grasps of an object (inverse reachability)."""
    from reachgrasp.base_placement import BasePlacementRequest, heatmap_png, plan_base_placement
    from reachgrasp.cli.plan import _read_obstacles
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.models import validate
    from reachgrasp.numbers import parse_number

    for p, opt in ((png, "--png"), (overlay_png, "--overlay-png")):
        if p is not None and not p.parent.is_dir():
            _fail(f"{opt}: directory not found: {p.parent}")
    try:
        ys = parse_number(yaw_step, "--yaw-step")
    except ReachgraspError as e:
        _fail(f"--yaw-step: {e.reason}")
    reg = _numbers(region, "--region", 4)
    yr = _numbers(yaw_range, "--yaw-range", 2)
    d: dict[str, Any] = {
        "robot": robot, "torso_height": torso_height, "object_pose": object_pose, "grasps": _grasps(grasps),
        "radius": radius, "step": step, "yaw_step": ys, "n_bases": n_bases, "nms_radius": nms_radius,
        "embed_top": embed_top,
    }  # fmt: skip
    if reg is not None:
        d["region"] = {"x": reg[:2], "y": reg[2:]}
    if yr is not None:
        d["yaw_range"] = yr
    if obstacles is not None:
        d["obstacles"] = _read_obstacles(obstacles)
    try:
        req = validate(BasePlacementRequest, d)
        res = plan_base_placement(req)
    except ReachgraspError as e:
        _fail_field(e)
    try:
        if png is not None:
            png.write_bytes(heatmap_png(res))
        if overlay_png is not None:
            overlay_png.write_bytes(heatmap_png(res, overlay=True))
    except OSError as e:
        _fail(f"--png: cannot write ({e.strerror})")
    if as_json:
        typer.echo(json.dumps(res.model_dump(mode="json")))
        return
    typer.echo(f"{len(res.bases)} bases of {res.n_free:,} free candidates ({res.n_candidates:,} scored x {res.n_grasps} grasps, "
               f"{res.timings['total'] * 1e3:.0f} ms); world frame, metres, radians")  # fmt: skip
    typer.echo("rank  x       y       yaw(deg)  reachable  free-space  margin  distance")
    for b in res.bases:
        typer.echo(f"{b.rank:4d}  {b.x:6.2f}  {b.y:6.2f}  {math.degrees(b.yaw):8.1f}  {b.n_reachable:9d}  {b.n_reachable_free_space:10d}  "
                   f"{b.mean_margin:6.3f}  {b.distance:8.2f}")  # fmt: skip
    if res.shortfall_reason:
        typer.echo(f"note: {res.shortfall_reason}")


def register(app: typer.Typer) -> None:
    """Add ``base-placement`` to the root app."""
    app.command("base-placement")(base_placement_command)
