"""RFC 9457 problem details: every error response is ``application/problem+json`` naming the offending field.

Routes raise :class:`ApiProblem`; the handlers below also turn FastAPI's request validation errors, the core's
``ReachgraspError`` and Starlette's HTTP errors into the same shape, so a client handles one error format.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

__all__ = ["Problem", "ApiProblem", "problem_response", "install_handlers", "PROBLEM_TYPE", "problem_responses"]

log = logging.getLogger("service")

from workers.problems import PROBLEM_TYPE
"""Prefix of the ``type`` URI; the suffix is a short slug (``validation``, ``not-found``, ``limit``, ...)."""

_TITLES = {400: "Bad request", 401: "Unauthorized", 403: "Forbidden", 404: "Not found", 405: "Method not allowed",
           409: "Conflict", 413: "Content too large", 415: "Unsupported media type", 422: "Invalid input",
           500: "Internal server error", 503: "Service unavailable"}


class Problem(BaseModel):
    """An RFC 9457 problem object; ``field`` (dotted path into the request) and ``limit`` are extensions."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "type": PROBLEM_TYPE + "validation", "title": "Invalid input", "status": 422,
        "detail": "quaternion norm 2.0 is not 1 (|norm - 1| > 1e-3)", "field": "object.pose.quaternion_xyzw",
        "instance": "/v1/scenes"}]})

    type: str = Field(PROBLEM_TYPE + "error", description="URI naming the kind of problem.")
    title: str = Field(..., description="Short summary of the kind of problem.")
    status: int = Field(..., description="The HTTP status code.")
    detail: str = Field(..., description="What went wrong, for a person.")
    field: str | None = Field(None, description="Dotted path of the offending input (body, query, header or path).")
    limit: str | None = Field(None, description="The setting (REACHGRASP_<NAME>) whose limit was exceeded.")
    member: str | None = Field(None, description="The file inside an uploaded archive the problem is about.")
    package_field: str | None = Field(None, description="The entry of that file (e.g. a robot.toml key).")
    instance: str | None = Field(None, description="The request path.")
    errors: list[dict[str, Any]] | None = Field(None, description="Every validation error when there are several.")


class ApiProblem(Exception):
    """Raise from a route to answer with a problem response."""

    def __init__(self, status: int, detail: str, field: str | None = None, slug: str | None = None,
                 limit: str | None = None, headers: dict[str, str] | None = None, member: str | None = None,
                 package_field: str | None = None) -> None:
        super().__init__(detail)
        self.status, self.detail, self.field, self.limit, self.headers = status, detail, field, limit, headers
        self.member, self.package_field = member, package_field
        self.slug = slug or {404: "not-found", 409: "conflict", 413: "limit", 401: "unauthorized",
                             403: "forbidden"}.get(status, "validation" if status == 422 else "error")

    def problem(self, instance: str | None = None) -> Problem:
        return Problem(type=PROBLEM_TYPE + self.slug, title=_TITLES.get(self.status, "Error"), status=self.status,
                       detail=self.detail, field=self.field, limit=self.limit, instance=instance,
                       member=self.member, package_field=self.package_field)


def problem_response(p: Problem, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(p.model_dump(mode="json", exclude_none=True), status_code=p.status,
                        media_type="application/problem+json", headers=headers)


def _loc_to_field(loc: tuple[Any, ...] | list[Any]) -> str:
    parts = [str(x) for x in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "cookie"):
        parts = parts[1:]
    # discriminated unions add the tag as a path element (obstacles.0.box.size): keep it, it tells which variant
    return ".".join(parts)


def _validation_problem(exc: RequestValidationError, instance: str) -> Problem:
    errs = exc.errors()
    first = errs[0] if errs else {"loc": (), "msg": "invalid request"}
    field = _loc_to_field(first.get("loc", ()))
    msg = str(first.get("msg", "invalid"))
    detail = f"{field}: {msg}" if field else msg
    clean = [{"field": _loc_to_field(e.get("loc", ())), "detail": str(e.get("msg", "")), "type": str(e.get("type", ""))}
             for e in errs]
    return Problem(type=PROBLEM_TYPE + "validation", title=_TITLES[422], status=422, detail=detail,
                   field=field or None, instance=instance, errors=clean if len(clean) > 1 else None)


def core_error_problem(exc: Exception, instance: str | None = None, prefix: str = "") -> Problem:
    """A core ``ReachgraspError(field, reason)`` as a 422 problem; ``prefix`` roots its field in the request."""
    field = getattr(exc, "field", "") or ""
    reason = getattr(exc, "reason", None) or str(exc)
    full = ".".join(p for p in (prefix, field) if p)
    return Problem(type=PROBLEM_TYPE + "validation", title=_TITLES[422], status=422,
                   detail=f"{full}: {reason}" if full else reason, field=full or None, instance=instance)


def install_handlers(app: FastAPI) -> None:
    """Map every error to problem+json."""
    from reachgrasp.errors import ReachgraspError

    @app.exception_handler(ApiProblem)
    async def _api(request: Request, exc: ApiProblem) -> JSONResponse:
        return problem_response(exc.problem(request.url.path), exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return problem_response(_validation_problem(exc, request.url.path))

    @app.exception_handler(ReachgraspError)
    async def _core(request: Request, exc: ReachgraspError) -> JSONResponse:
        return problem_response(core_error_problem(exc, request.url.path))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        slug = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "error")
        p = Problem(type=PROBLEM_TYPE + slug, title=_TITLES.get(exc.status_code, "Error"), status=exc.status_code,
                    detail=str(exc.detail), instance=request.url.path)
        return problem_response(p, getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        p = Problem(type=PROBLEM_TYPE + "internal", title=_TITLES[500], status=500,
                    detail=f"internal error ({type(exc).__name__}); the server log has the details",
                    instance=request.url.path)
        return problem_response(p)


def problem_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries declaring problem+json bodies for the given status codes."""
    return {c: {"model": Problem, "description": _TITLES.get(c, "Error"),
                "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}}
            for c in codes}
