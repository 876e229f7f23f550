"""``/v1/plans`` (submit plan jobs) and ``/v1/jobs`` (status, progress events, results, cancellation)."""

from __future__ import annotations

import asyncio
import hashlib
import json
from typing import Annotated, Any, AsyncIterator

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from ..problems import ApiProblem, problem_responses
from ..scenes import load_scene, register_scene
from ..schemas import FINISHED, Job, JobBatch, JobList, JobStatus, PlanBatch, PlanCreate
from ..state import AppState, get_state
from ..storage import JOB_ID

router = APIRouter(prefix="/v1", tags=["plans"])

_LINKS = {name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
          for name, op in (("GetJob", "getJob"), ("CancelJob", "cancelJob"), ("StreamJobEvents", "streamJobEvents"))}
EVENT_POLL_S = 0.02
HEARTBEAT_S = 15.0


def _check_limits(state: AppState, body: PlanCreate, prefix: str = "request") -> None:
    s, r = state.settings, body.request
    for name, value, limit, setting in (("steps", r.steps, s.max_steps, "max_steps"),
                                        ("n_grasps", r.n_grasps, s.max_n_grasps, "max_n_grasps"),
                                        ("timeout_s", r.timeout_s, s.max_timeout_s, "max_timeout_s")):
        if value is not None and value > limit:
            raise ApiProblem(422, f"{prefix}.{name}: {value} exceeds the limit of {limit:g} (REACHGRASP_{setting.upper()})",
                             f"{prefix}.{name}", limit=setting)


def _resolve(state: AppState, body: PlanCreate, prefix: str = "") -> tuple[str, dict[str, Any]]:
    """The scene of a plan body: stored by id (422 if unknown) or registered inline."""
    p = f"{prefix}." if prefix else ""
    _check_limits(state, body, f"{p}request")
    if body.scene is not None:
        scene_id, _ = register_scene(state, body.scene, f"{p}scene")
        return scene_id, body.scene.model_dump(mode="json")
    _, spec_json = load_scene(state, body.scene_id, f"{p}scene_id", status=422)  # type: ignore[arg-type]
    return body.scene_id, spec_json  # type: ignore[return-value]


def _accepted(state: AppState, response: Response, job: Job) -> Job:
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    response.headers["Retry-After"] = str(state.settings.retry_after_s)
    return job


@router.post("/plans", operation_id="createPlan", response_model=Job, status_code=202, summary="Plan grasps (a job)",
             responses={202: {"links": _LINKS}, **problem_responses(422)})
async def create_plan(
    body: PlanCreate, response: Response, state: AppState = Depends(get_state),
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200,
                                                  description="repeat a request safely: the same key and body return the same job")] = None,
) -> Job:
    """Queue a plan of a stored (``scene_id``) or inline scene. ``202`` with ``Location: /v1/jobs/{id}``; poll it
    (or stream ``/v1/jobs/{id}/events``) for progress and the ranked grasps."""
    scene_id, spec_json = await run_in_threadpool(_resolve, state, body)
    if idempotency_key is None:
        return _accepted(state, response, state.backend.submit(scene_id, spec_json, body.request))
    key_hash = hashlib.sha256(idempotency_key.encode()).hexdigest()
    body_hash = hashlib.sha256(json.dumps({"scene_id": scene_id, "request": body.request.model_dump(mode="json")},
                                          sort_keys=True).encode()).hexdigest()
    with state.idempotency_lock:
        entry = state.storage.idempotency(key_hash)
        if entry is not None:
            if entry["body"] != body_hash:
                raise ApiProblem(422, "Idempotency-Key: this key was used with a different request body",
                                 "Idempotency-Key")
            job = state.backend.get(entry["job_id"])
            if job is not None:
                return _accepted(state, response, job.model_copy(update={"result": None}))
        job = state.backend.submit(scene_id, spec_json, body.request)
        state.storage.put_idempotency(key_hash, {"job_id": job.id, "body": body_hash})
    return _accepted(state, response, job)


@router.post("/plans:batch", operation_id="createPlanBatch", response_model=JobBatch, status_code=202,
             summary="Plan several scenes (one job each)", responses=problem_responses(413, 422))
async def create_plan_batch(body: PlanBatch, state: AppState = Depends(get_state)) -> JobBatch:
    """Queue up to ``REACHGRASP_MAX_BATCH`` plans at once; all are checked before any is queued."""
    limit = state.settings.max_batch
    if len(body.plans) > limit:
        raise ApiProblem(413, f"plans: {len(body.plans)} plans exceed the limit of {limit} (REACHGRASP_MAX_BATCH)",
                         "plans", limit="max_batch")
    resolved = [await run_in_threadpool(_resolve, state, p, f"plans[{i}]") for i, p in enumerate(body.plans)]
    return JobBatch(jobs=[state.backend.submit(sid, sj, p.request) for (sid, sj), p in zip(resolved, body.plans, strict=True)])


def _job_or_404(state: AppState, job_id: str) -> Job:
    job = state.backend.get(job_id) if JOB_ID.match(job_id) else None
    if job is None:
        raise ApiProblem(404, f"job_id: unknown job {job_id!r}", "job_id")
    return job


@router.get("/jobs/{job_id}", operation_id="getJob", response_model=Job, summary="A job's status and result",
            responses=problem_responses(404))
async def get_job(job_id: str, state: AppState = Depends(get_state)) -> Job:
    """Status, progress (phase + fraction), timings, attempts, the error as a problem, the PlanResult when done."""
    return await run_in_threadpool(_job_or_404, state, job_id)


@router.get("/jobs", operation_id="listJobs", response_model=JobList, summary="List jobs (newest first)",
            responses=problem_responses(422))
async def list_jobs(
    state: AppState = Depends(get_state),
    cursor: Annotated[str | None, Query(description="next_cursor of the previous page")] = None,
    limit: Annotated[int | None, Query(ge=1, le=1000, description="page size (default REACHGRASP_PAGE_SIZE)")] = None,
    status: Annotated[JobStatus | None, Query(description="only jobs in this state")] = None,
) -> JobList:
    """Jobs newest first with cursor pagination; results are left out (``getJob`` has them)."""
    if cursor is not None and not JOB_ID.match(cursor):
        raise ApiProblem(422, f"cursor: not a cursor from this API: {cursor!r}", "cursor")
    jobs, nxt = state.backend.list(cursor, limit or state.settings.page_size, status)
    return JobList(jobs=jobs, next_cursor=nxt)


@router.delete("/jobs/{job_id}", operation_id="cancelJob", response_model=Job, status_code=202,
               summary="Cancel a job", responses=problem_responses(404, 409))
async def cancel_job(job_id: str, state: AppState = Depends(get_state)) -> Job:
    """``202``: a queued job is cancelled now, a running one stops at its next check (poll it); ``409`` once
    the job has finished."""
    job = _job_or_404(state, job_id)
    if job.status in FINISHED:
        raise ApiProblem(409, f"job_id: job {job_id} has already finished ({job.status})", "job_id")
    out = state.backend.cancel(job_id)
    assert out is not None
    return out


@router.get("/jobs/{job_id}/events", operation_id="streamJobEvents", summary="Progress as server-sent events",
            response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                             "description": "`progress` events, then one `succeeded`, `failed` or `cancelled`"},
                       **problem_responses(404)})
async def job_events(job_id: str, request: Request, state: AppState = Depends(get_state)) -> StreamingResponse:
    """Server-sent events: ``event: progress`` (the job record without its result) whenever status, phase or
    fraction change, then one final event named after the final status; the stream then ends."""
    _job_or_404(state, job_id)

    async def events() -> AsyncIterator[bytes]:
        last: tuple[Any, ...] | None = None
        quiet = 0.0
        while True:
            job = await run_in_threadpool(state.backend.get, job_id, False)  # events carry no result
            if job is None:
                return
            key = (job.status, job.progress.phase, round(job.progress.fraction, 3))
            data = job.model_dump_json(exclude={"result"})
            if job.status in FINISHED:
                yield f"event: {job.status}\ndata: {data}\n\n".encode()
                return
            if key != last:
                last, quiet = key, 0.0
                yield f"event: progress\ndata: {data}\n\n".encode()
            elif quiet >= HEARTBEAT_S:
                quiet = 0.0
                yield b": keep-alive\n\n"
            if await request.is_disconnected():
                return
            await asyncio.sleep(EVENT_POLL_S)
            quiet += EVENT_POLL_S

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
