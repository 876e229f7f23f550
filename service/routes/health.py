"""``/healthz`` (alive), ``/readyz`` (ready for work) and ``/metrics`` (Prometheus, not in the schema)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST

from ..schemas import Health, Ready
from ..state import AppState, get_state

router = APIRouter(tags=["health"])


@router.get("/healthz", operation_id="getHealth", response_model=Health, summary="Liveness")
async def healthz() -> Health:
    """The process answers (no authentication needed)."""
    return Health()


@router.get("/readyz", operation_id="getReadiness", response_model=Ready, summary="Readiness",
            responses={503: {"model": Ready, "description": "Not ready yet"}})
async def readyz(state: AppState = Depends(get_state)) -> JSONResponse:
    """Ready when the data directory is writable, the job backend reachable and at least one runner warmed up
    (kernels compiled, robots loaded); ``503`` with the same body until then."""
    b = state.backend.ready()
    r = Ready(storage_writable=state.storage.writable(), backend_reachable=bool(b["backend_reachable"]),
              runners_warm=int(b["runners_warm"]), ready=False)
    r.ready = r.storage_writable and r.backend_reachable and r.runners_warm > 0
    return JSONResponse(r.model_dump(), status_code=200 if r.ready else 503)


@router.get("/metrics", include_in_schema=False)
async def metrics(state: AppState = Depends(get_state)) -> Response:
    return Response(state.metrics.render(), media_type=CONTENT_TYPE_LATEST)
