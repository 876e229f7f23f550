"""CLI command ``reachgrasp reachability plot``: cross-sections of a reachability space and its SDF (the paper's Fig. 1).

Attached to the ``reachability`` sub-app of :mod:`reachgrasp.cli.reachability` by :func:`register`. Heavy modules
are imported inside the command. Bad input prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Optional

import typer

from reachgrasp.cli._common import fail as _fail




def _parse_rpy(text: str) -> tuple[float, float, float]:
    """'roll pitch yaw' (spaces or commas; expressions of pi allowed) -> 3 floats (rad)."""
    from reachgrasp.reachability.grid import _parse_number

    parts = text.replace(",", " ").split()
    if len(parts) != 3:
        _fail(f"--rpy: expected 3 numbers 'roll pitch yaw', got {len(parts)} in {text!r}")
    try:
        vals = tuple(_parse_number(p, "--rpy") for p in parts)
    except ValueError as e:
        _fail(str(e))
    if not all(math.isfinite(v) for v in vals):
        _fail(f"--rpy: values must be finite, got {text!r}")
    return vals  # type: ignore[return-value]


def approach_axis_of(robot: Any) -> int:
    """The ee-frame axis (0 x, 1 y, 2 z) closest to the hand's approach direction (hand config, palm frame)."""
    import numpy as np

    hand = robot.config.raw.get("hand", {}) if hasattr(robot.config, "raw") else {}
    d = np.asarray(hand.get("approach_direction", [1.0, 0.0, 0.0]), dtype=float)
    if robot.config.palm_frame != robot.config.ee_frame:
        q0 = np.clip(np.zeros((1, robot.n_dof)), robot.lower, robot.upper)
        R_ee_palm = np.linalg.inv(robot.fk(q0)[0])[:3, :3] @ robot.fk(q0, frame=robot.config.palm_frame)[0][:3, :3]
        d = R_ee_palm @ d
    return int(np.argmax(np.abs(d)))


def plot(
    robot: str = typer.Option(..., "--robot", help="Robot name (e.g. fetch) or path to its robot.toml / directory."),
    space: Optional[Path] = typer.Option(None, "--space", help="Reachability space .npz (default: the robot's shipped paper.npz)."),
    z: float = typer.Option(..., "--z", help="Height of the slice (m, base frame); the nearest grid layer is used."),
    rpy: list[str] = typer.Option(["0 0 0"], "--rpy", help="Orientation slice 'roll pitch yaw' (rad; nearest grid values); repeat for more columns."),
    output: Path = typer.Option(..., "--output", "-o", help="PNG to write."),
    res_lin: str = typer.Option("0.10", "--res-lin", help="SDF res_lin (m)."),
    res_rot: str = typer.Option("pi/4", "--res-rot", help="SDF res_rot (rad)."),
    r: str = typer.Option("1.0", "--r", help="SDF metric ratio r."),
    approach_axis: Optional[int] = typer.Option(None, "--approach-axis", help="ee axis drawn as the arrow (0 x, 1 y, 2 z; default: the hand's approach)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """PNG like the paper's Fig. 1: reachable (green) / unreachable (red) approach arrows of one orientation slice at
    one height (top row) and the SDF with its zero contour (bottom row)."""
    import warnings

    import numpy as np

    from reachgrasp.cli.sdf import _load_robot, _number, _robot_space
    from reachgrasp.reachability.plotting import plot_cross_sections
    from reachgrasp.reachability.sdf import ReachabilitySDF

    if not math.isfinite(z):
        _fail("--z must be finite")
    if approach_axis is not None and approach_axis not in (0, 1, 2):
        _fail(f"--approach-axis must be 0, 1 or 2, got {approach_axis}")
    slices = [_parse_rpy(t) for t in rpy]
    rl, rr, rv = _number(res_lin, "--res-lin"), _number(res_rot, "--res-rot"), _number(r, "--r")
    rb = _load_robot(robot)
    sp = _robot_space(rb, space)
    g = sp.grid
    z_axis = g.axes()[2]
    if not (g.mins[2] - g.steps[2] / 2 <= z <= z_axis[-1] + g.steps[2] / 2):
        _fail(f"--z {z} is outside the grid's z range [{g.mins[2]}, {z_axis[-1]:.3g}] m")
    axis = approach_axis if approach_axis is not None else approach_axis_of(rb)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sdf = ReachabilitySDF.from_space(sp, res_lin=rl, res_rot=rr, r=rv)
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    try:
        out = plot_cross_sections(np.asarray(sp.mask), g, sdf, z, slices, output, approach_axis=axis)
    except (ValueError, OSError) as e:
        _fail(str(e))
    data = {"output": str(out), "robot": rb.name, "z": float(z_axis[int(np.argmin(np.abs(z_axis - z)))]),
            "columns": len(slices), "approach_axis": axis}  # fmt: skip
    if as_json:
        typer.echo(json.dumps(data))
    else:
        for k, v in data.items():
            typer.echo(f"{k}: {v}")


def register(app: typer.Typer) -> None:
    """Attach ``plot`` to the existing ``reachability`` sub-app (the root ``app`` is not changed)."""
    from reachgrasp.cli.reachability import reach_app

    reach_app.command("plot")(plot)
