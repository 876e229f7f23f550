"""``/v1/robots``: the robots this service plans for, and robot packages added over HTTP."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Response, UploadFile
from starlette.concurrency import run_in_threadpool

from ..problems import ApiProblem, problem_responses
from ..robot_upload import build_status, start_build, store_package
from ..robots import robot_info, robot_names
from ..schemas import Job, RobotCreated, RobotInfo, RobotList
from ..state import AppState, get_state

router = APIRouter(prefix="/v1/robots", tags=["robots"])

_CHUNK = 1 << 20
_LINKS = {"GetJob": {"operationId": "getJob", "parameters": {"job_id": "$response.body#/job/id"}},
          "GetRobot": {"operationId": "getRobot", "parameters": {"robot": "$response.body#/robot"}}}


def _info(state: AppState, name: str) -> RobotInfo:
    status, job = build_status(state, name)
    return robot_info(name).model_copy(update={"reachability_status": status, "build_job": job})


@router.get("", operation_id="listRobots", response_model=RobotList, summary="List the robots")
async def list_robots(state: AppState = Depends(get_state)) -> RobotList:
    """Every robot with its licence, frames, planning group, grid, hand and reachability space."""
    return RobotList(robots=[await run_in_threadpool(_info, state, n) for n in robot_names()])


@router.get("/{robot}", operation_id="getRobot", response_model=RobotInfo, summary="Describe a robot",
            responses=problem_responses(404))
async def get_robot(robot: str, state: AppState = Depends(get_state)) -> RobotInfo:
    """One robot: its data licence (the Fetch data are non-commercial), frames, planning group and joints,
    grid, hand (type, dofs, eigengrasps) and reachability space (grid, reachable count, robot hash; for a robot
    added over HTTP, ``reachability_status`` and the ``build_job``)."""
    if robot not in robot_names():
        raise ApiProblem(404, f"robot: unknown robot {robot!r}; known robots: {robot_names()}", "robot")
    return await run_in_threadpool(_info, state, robot)


@router.post("", operation_id="createRobot", response_model=RobotCreated, status_code=202,
             summary="Add a robot package (zip or tar); its reachability space is built as a job",
             responses={202: {"links": _LINKS}, **problem_responses(400, 409, 413, 422)})
async def create_robot(
    response: Response,
    file: Annotated[UploadFile, File(description="a zip or tar(.gz) of one robot package: robot.toml, the URDF, "
                                                 "its meshes, optionally the SRDF (generated when absent)")],
    state: AppState = Depends(get_state),
) -> RobotCreated:
    """Unpack the archive (hostile input: no ``..``, absolute paths, links or devices; member-count, size and
    decompression-ratio limits), validate it as ``reachgrasp robot check`` does (``422`` naming the file and the
    field), store it and queue the build of its reachability space (``202``, ``Location: /v1/jobs/{id}``). The
    robot is listed at once; scenes for it are accepted when ``reachability_status`` is ``ready``. Nothing is
    stored when the package is refused; ``409`` when a robot of that name exists."""
    limit = state.settings.max_robot_upload_bytes
    chunks: list[bytes] = []
    size = 0
    while chunk := await file.read(_CHUNK):
        size += len(chunk)
        if size > limit:
            raise ApiProblem(413, f"file: larger than the robot package limit of {limit} bytes "
                                  "(REACHGRASP_MAX_ROBOT_UPLOAD_BYTES)", "file", limit="max_robot_upload_bytes")
        chunks.append(chunk)
    if not size:
        raise ApiProblem(422, "file: the file is empty", "file")
    name = await run_in_threadpool(store_package, state.settings, b"".join(chunks))
    job = await run_in_threadpool(start_build, state, name)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    response.headers["Retry-After"] = str(state.settings.retry_after_s)
    return RobotCreated(robot=name, job=job)


@router.post("/{robot}/reachability", operation_id="buildRobotReachability", response_model=Job, status_code=202,
             summary="Resume (or redo) the build of a robot's reachability space",
             responses={202: {"links": {"GetJob": _LINKS["GetJob"] | {"parameters": {"job_id": "$response.body#/id"}}}},
                        **problem_responses(404, 409)})
async def build_robot_reachability(robot: str, response: Response, state: AppState = Depends(get_state)) -> Job:
    """For a robot added over HTTP whose build failed or was interrupted: a new build job that reuses every
    chunk already finished. ``409`` while a build runs or once the space is ready."""
    if robot not in robot_names():
        raise ApiProblem(404, f"robot: unknown robot {robot!r}; known robots: {robot_names()}", "robot")
    status, job_id = await run_in_threadpool(build_status, state, robot)
    if job_id is None:
        raise ApiProblem(409, f"robot: {robot!r} was not added over HTTP; build its space with `reachgrasp "
                              "reachability build`", "robot")
    if status in ("ready", "building"):
        raise ApiProblem(409, f"robot: the space of {robot!r} is {status} (job {job_id})", "robot")
    job = await run_in_threadpool(start_build, state, robot)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    response.headers["Retry-After"] = str(state.settings.retry_after_s)
    return job
