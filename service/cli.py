"""``reachgrasp serve``: run the HTTP service; registered on the CLI through the ``reachgrasp.commands`` entry points."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def serve_command(
    host: Optional[str] = typer.Option(None, "--host", help="Bind address (default REACHGRASP_HOST or 127.0.0.1)."),
    port: Optional[int] = typer.Option(None, "--port", help="Port (default REACHGRASP_PORT or 8000)."),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="Data directory (default REACHGRASP_DATA_DIR or ~/.local/share/reachgrasp)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Runner processes (default REACHGRASP_WORKERS or one per core)."),
) -> None:
    """Run the grasp planning HTTP service with the embedded job runner (settings: REACHGRASP_* variables)."""
    try:
        from service import serve
        from service.settings import Settings
    except ImportError as e:
        typer.echo(f"error: the service needs its extra: pip install 'reachgrasp[service]' ({e})", err=True)
        raise typer.Exit(code=2) from None
    from pydantic import ValidationError

    overrides = {k: v for k, v in {"host": host, "port": port, "data_dir": data_dir, "workers": workers}.items()
                 if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as e:
        err = e.errors()[0]
        name = ".".join(str(x) for x in err["loc"])
        typer.echo(f"error: --{name.replace('_', '-')}: {err['msg']}", err=True)
        raise typer.Exit(code=2) from None
    serve(settings)


def register(app: typer.Typer) -> None:
    app.command("serve")(serve_command)
