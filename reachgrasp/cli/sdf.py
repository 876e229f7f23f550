"""CLI commands: ``reachgrasp sdf build | info | plot``.

Heavy modules are imported inside each command. Bad input prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Optional

import typer

sdf_app = typer.Typer(help="Reachability signed distance fields: build from a reachability space, inspect, plot.",
                      no_args_is_help=True)


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code=2)


def _number(text: str, name: str, positive: bool = True) -> float:
    from reachgrasp.grid import _parse_number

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
        from reachgrasp.reachability import ReachabilitySpace
    except ImportError as e:
        _fail(f"cannot load reachability spaces: reachgrasp.reachability is not available ({e})")
    try:
        return ReachabilitySpace.load(path)
    except (ValueError, OSError, KeyError) as e:
        _fail(f"cannot read reachability space {path}: {e}")


def _load_sdf(path: Path) -> Any:
    from reachgrasp.sdf import ReachabilitySDF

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

    from reachgrasp.sdf import ReachabilitySDF, embed_obstacles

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
            sdf = ReachabilitySDF.from_mask(mask, grid, res_lin=rl, res_rot=rr, r=rv, method=method, order=order)  # type: ignore[arg-type]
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
    from reachgrasp.plotting import plot_cross_sections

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


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(sdf_app, name="sdf")
