"""CLI command: ``reachgrasp view RESULT.json --glb SCENE.glb``: the browser viewer on 127.0.0.1.

Serves the viewer page (package data, works offline), the scene, the plan result, a reachability cross-section at
the object's height (the robot's shipped SDF) and, with ``--placement``, a base-placement result as the floor
overlay, with :mod:`http.server` until Ctrl-C. Bad input: one line on stderr naming the option, exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from reachgrasp.cli._common import fail as _fail


def view_command(
    result: Path = typer.Argument(..., help="PlanResult JSON (`reachgrasp plan --json` output)."),
    glb: Path = typer.Option(..., "--glb", help="The scene (`reachgrasp plan --glb`)."),
    placement: Optional[Path] = typer.Option(None, "--placement", help="Base-placement result JSON (`reachgrasp base-placement --json`), drawn on the floor (its world frame as the scene's base frame)."),
    slice_: bool = typer.Option(True, "--slice/--no-slice", help="Reachability cross-section at the object's height (the robot's shipped SDF)."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0 = any free port)."),
    open_browser: bool = typer.Option(False, "--open/--no-open", help="Open the page in the default browser."),
) -> None:
    """Show a planned scene in the browser: orbit, click through the grasps, reachability slice, base placement."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.models import PlanResult

    for p, opt in ((result, "RESULT"), (glb, "--glb"), (placement, "--placement")):
        if p is not None and not p.is_file():
            _fail(f"{opt}: file not found: {p}")
    if not 0 <= port <= 65535:
        _fail(f"--port: must be in 0..65535, got {port}")
    try:
        res = PlanResult.model_validate_json(result.read_text())
    except (OSError, ValueError) as e:
        _fail(f"RESULT: not a plan result ({str(e).splitlines()[0][:200]})")
    if glb.read_bytes()[:4] != b"glTF":
        _fail(f"--glb: not a glTF binary: {glb}")
    from reachgrasp.viewer.server import ViewerServer

    files: dict[str, Path | bytes] = {"scene.glb": glb, "result.json": result}
    params: dict[str, object] = {"glb": "/files/scene.glb", "result": "/files/result.json"}
    if slice_:
        from reachgrasp.resources import default_resources
        from reachgrasp.viewer.overlays import reachability_slice_png

        try:
            res_ = default_resources()
            png, ext = reachability_slice_png(res_.base_sdf(res_.robot(res.robot)), float(res.object_pose.position[2]))
        except (ReachgraspError, FileNotFoundError) as e:
            _fail(f"--slice: {getattr(e, 'reason', e)}")
        files["slice.png"] = png
        params.update(slice="/files/slice.png", slice_extent=",".join(f"{v:.4f}" for v in ext), show_slice=1)
    if placement is not None:
        from reachgrasp.base_placement import BasePlacementResult, heatmap_png

        try:
            pl = BasePlacementResult.model_validate_json(placement.read_text())
        except (OSError, ValueError) as e:
            _fail(f"--placement: not a base-placement result ({str(e).splitlines()[0][:200]})")
        files["floor.png"] = heatmap_png(pl, overlay=True)
        files["placement.json"] = placement
        params.update(floor="/files/floor.png", placement="/files/placement.json")
    try:
        srv = ViewerServer(files, port=port)
    except OSError as e:
        _fail(f"--port: cannot listen on 127.0.0.1:{port} ({e.strerror})")
    url = srv.page_url(**params)
    typer.echo(f"viewer: {url}  (Ctrl-C to stop)")
    if open_browser:
        import webbrowser

        webbrowser.open(url)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.close()


def register(app: typer.Typer) -> None:
    """Add ``view`` to the root app."""
    app.command("view")(view_command)
