"""``reachgrasp worker``: start background workers on Redis; registered on the CLI through the ``reachgrasp.commands``
entry points.

The same as ``dramatiq workers.actors --processes N --threads 1`` with prefetch 1: one thread per process
(CPU-bound numpy/numba work), each process warmed up once at start and reporting a heartbeat.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from typing import NoReturn, Optional

import typer


def _fail(msg: str) -> NoReturn:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code=2)


def worker_command(
    processes: int = typer.Option(1, "--processes", "-p", help="Worker processes (one thread each)."),
    redis_url: Optional[str] = typer.Option(None, "--redis-url", help="Redis of the queue and caches (default REDIS_URL or redis://127.0.0.1:6379/0)."),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="The API's data directory, shared by every host (default REACHGRASP_DATA_DIR)."),
) -> None:
    """Run plan, mesh and scene-field workers on Redis (settings: REDIS_URL and REACHGRASP_* variables)."""
    if not 1 <= processes <= 256:
        _fail(f"--processes: must be between 1 and 256, got {processes}")
    for mod in ("dramatiq", "redis", "workers"):
        if importlib.util.find_spec(mod) is None:
            _fail(f"the workers need their extra: pip install 'reachgrasp[workers]' (no module {mod!r})")
    if redis_url is not None:
        os.environ["REDIS_URL"] = redis_url
    if data_dir is not None:
        os.environ["REACHGRASP_DATA_DIR"] = str(data_dir)
    from workers.settings import WorkerSettings

    try:
        settings = WorkerSettings()
    except ValueError as e:
        _fail(str(e))
    import redis

    try:
        redis.Redis.from_url(settings.redis_url, socket_connect_timeout=2).ping()
    except (redis.RedisError, ValueError) as e:
        _fail(f"--redis-url: cannot reach Redis at {settings.redis_url} ({e})")
    argv = [sys.executable, "-m", "dramatiq", "workers.actors", "--processes", str(processes), "--threads", "1"]
    os.execv(sys.executable, argv)


def register(app: typer.Typer) -> None:
    app.command("worker")(worker_command)
