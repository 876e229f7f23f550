"""The FastAPI application: ``create_app(settings)`` wires storage, the job backend, metrics, auth and routes."""

from __future__ import annotations

import hmac
import json
import logging
import threading
import time
from contextlib import asynccontextmanager
from typing import Any, AsyncIterator

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi
from starlette.middleware.base import BaseHTTPMiddleware, RequestResponseEndpoint
from starlette.responses import Response

from .problems import Problem, ApiProblem, install_handlers, problem_response
from .settings import Settings

__all__ = ["create_app"]

log = logging.getLogger("service")

API_VERSION = "1.0.0"
OPEN_PATHS = ("/healthz",)
UPLOAD_LIMITS = {"/v1/meshes": "max_upload_bytes", "/v1/robots": "max_robot_upload_bytes"}
"""Upload routes and the setting limiting their file (checked on ``Content-Length`` before the body is read)."""
UPLOAD_SLACK = 64 * 1024
"""Bytes of multipart framing and form fields allowed beyond the mesh upload limit in ``Content-Length``."""


def _warm_api_resources(state: Any) -> None:
    """Load the robots and base fields the API uses for scene cache keys, off the event loop."""
    for name in state.settings.warmup_robots:
        try:
            state.resources.base_sdf(state.resources.robot(name))
        except Exception as e:  # noqa: BLE001 - reported; requests for that robot will report it too
            log.error("could not load robot %s: %r", name, e)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service; ``settings`` default to the environment (``REACHGRASP_*``)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        import reachgrasp

        from .jobs.embedded import EmbeddedBackend
        from .metrics import Metrics
        from .state import AppState
        from .storage import Storage

        from workers.robot_build import use_robots_dir

        use_robots_dir(settings.data_dir)  # robots added over HTTP, for this process and its runners
        storage = Storage(settings.data_dir)
        metrics = Metrics()
        if settings.redis_url:  # Dramatiq workers on Redis (the workers package); else the embedded runners
            from .jobs.redis_backend import RedisJobBackend

            backend: Any = RedisJobBackend(settings, storage, metrics)
        else:
            backend = EmbeddedBackend(settings, storage, metrics)
        state = AppState(settings=settings, storage=storage, backend=backend, metrics=metrics,
                         resources=reachgrasp.Resources())
        app.state.reachgrasp = state
        backend.start()
        threading.Thread(target=_warm_api_resources, args=(state,), name="warm-api", daemon=True).start()
        log.info("reachgrasp service: data in %s, %s", settings.data_dir,
                 "workers on Redis" if settings.redis_url else f"{settings.workers} runner(s)")
        try:
            yield
        finally:
            backend.stop()

    app = FastAPI(
        title="reachgrasp", version=API_VERSION, lifespan=lifespan,
        summary="Workspace-aware grasp planning: upload a mesh, describe the scene, get ranked reachable grasps.",
        description=(
            "All poses are in the robot **base frame**; metres, radians; quaternions are **(x, y, z, w)** "
            "(`quaternion_xyzw`). Errors are RFC 9457 `application/problem+json` with the offending `field`."),
    )
    install_handlers(app)

    from fastapi.staticfiles import StaticFiles

    from reachgrasp.viewer import STATIC_DIR

    from .routes import health, jobs, meshes, rank, robots, scenes, view

    for r in (robots.router, meshes.router, scenes.router, jobs.router, rank.router, view.router, health.router):
        app.include_router(r)
    app.mount(view.VIEWER_STATIC, StaticFiles(directory=STATIC_DIR), name="viewer-static")

    keys = [k.encode() for k in settings.api_keys]

    class AuthAndMetrics(BaseHTTPMiddleware):
        async def dispatch(self, request: Request, call_next: RequestResponseEndpoint) -> Response:
            t = time.perf_counter()
            if keys and request.url.path not in OPEN_PATHS:
                auth = request.headers.get("authorization", "")
                scheme, _, token = auth.partition(" ")
                if scheme.lower() != "bearer" or not token:
                    return problem_response(ApiProblem(401, "Authorization: a bearer API key is required",
                                                       "Authorization").problem(request.url.path),
                                            {"WWW-Authenticate": "Bearer"})
                if not any(hmac.compare_digest(token.encode(), k) for k in keys):
                    return problem_response(ApiProblem(403, "Authorization: the API key is not valid",
                                                       "Authorization").problem(request.url.path))
            upload_limit = UPLOAD_LIMITS.get(request.url.path) if request.method == "POST" else None
            if upload_limit is not None:
                size = request.headers.get("content-length", "")
                lim = getattr(settings, upload_limit)
                if size.isdigit() and int(size) > lim + UPLOAD_SLACK:  # refuse before parsing
                    return problem_response(ApiProblem(
                        413, f"file: larger than the upload limit of {lim} bytes "
                             f"(REACHGRASP_{upload_limit.upper()})", "file", limit=upload_limit).problem(request.url.path))
            response = await call_next(request)
            route = request.scope.get("route")
            st = getattr(request.app.state, "reachgrasp", None)
            if st is not None:
                st.metrics.requests.labels(request.method, getattr(route, "path", "unmatched"),
                                           str(response.status_code)).observe(time.perf_counter() - t)
            return response

    app.add_middleware(AuthAndMetrics)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             description=app.description, routes=app.routes)
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps.setdefault("Problem", Problem.model_json_schema(ref_template="#/components/schemas/{model}"))
        problem = {"description": "Invalid input",
                   "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}}
        for path_item in schema.get("paths", {}).values():
            for op in path_item.values():
                resp = op.get("responses", {})
                if "422" in resp:  # FastAPI's default HTTPValidationError: ours is a problem object
                    resp["422"] = problem
                if "requestBody" in op:  # any body may fail to parse (bad JSON, broken multipart): a 400 problem
                    resp.setdefault("400", {**problem, "description": "Bad request (the body does not parse)"})
                for code, r in resp.items():  # problem bodies only as problem+json
                    if code != "200" and code.startswith(("4", "5")):
                        r.get("content", {}).pop("application/json", None)
                if keys:
                    resp.setdefault("401", {**problem, "description": "No API key"})
                    resp.setdefault("403", {**problem, "description": "Wrong API key"})
        for name in ("HTTPValidationError", "ValidationError"):
            comps.pop(name, None)
        for name in [n for n in comps if n.startswith("Body_")]:  # FastAPI's form bodies: Body_uploadMesh
            new = name[5:6].upper() + name[6:] + "Form"  # -> UploadMeshForm, a clean SDK class name
            comps[new] = comps.pop(name)
            comps[new]["title"] = new
            schema = json.loads(json.dumps(schema).replace(f'"#/components/schemas/{name}"',
                                                           f'"#/components/schemas/{new}"'))
            comps = schema["components"]["schemas"]
        if keys:
            schema["components"]["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            schema["security"] = [{"bearer": []}]
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
