"""The reachgrasp HTTP service: a thin FastAPI shell (routes, settings, storage, job backends) over the core.

``create_app(settings)`` builds the app; ``reachgrasp serve`` (or ``python -m service``) runs it with uvicorn.
The core never imports this package.
"""

from __future__ import annotations

from typing import Any

__all__ = ["create_app", "serve"]


def create_app(settings: Any = None) -> Any:
    from .app import create_app as _create

    return _create(settings)


def serve(settings: Any = None) -> None:
    """Run the service with uvicorn on ``settings.host:settings.port`` (default 127.0.0.1:8000)."""
    import logging

    import uvicorn

    from .settings import Settings

    settings = settings or Settings()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
