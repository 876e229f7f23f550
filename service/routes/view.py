"""Seeing a plan and moving the robot: the scene as glTF, the browser viewer, base placement for mobile robots."""

from __future__ import annotations

from typing import Any
from urllib.parse import urlencode

from fastapi import APIRouter, Depends
from fastapi.responses import RedirectResponse
from pydantic import Field
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from reachgrasp.base_placement import BasePlacementRequest, BasePlacementResult, PlacementGrasp
from reachgrasp.models import MeshObstacle

from ..problems import ApiProblem, Problem, problem_responses
from ..scenes import load_scene
from ..state import AppState, get_state
from ..storage import JOB_ID

router = APIRouter(tags=["view"])
VIEWER_STATIC = "/viewer/static"
"""Where the app mounts :data:`reachgrasp.viewer.STATIC_DIR`."""


class BasePlacementBody(BasePlacementRequest):
    """A base-placement request; give ``grasps`` or the ``job_id`` of a finished plan whose grasps to use."""

    grasps: list[PlacementGrasp] = Field(default_factory=list, max_length=1000,  # type: ignore[assignment]
                                         description="palm poses in the object frame; or give job_id")
    job_id: str | None = Field(default=None, max_length=64, description="use this finished plan job's grasps")


def _finished_job(state: AppState, job_id: str) -> tuple[Any, dict[str, Any]]:
    job = state.backend.get(job_id) if JOB_ID.match(job_id) else None
    if job is None:
        raise ApiProblem(404, f"job_id: unknown job {job_id!r}", "job_id")
    result = state.backend.result(job_id) if job.status == "succeeded" else None
    if result is None:
        raise ApiProblem(409, f"job_id: job {job_id} is {job.status}; its scene exists once it has succeeded", "job_id")
    return job, result


def _raise(out: dict[str, Any]) -> None:
    if "error" in out:
        p = Problem.model_validate(out["error"])
        raise ApiProblem(p.status, p.detail, p.field)


@router.get("/v1/jobs/{job_id}/scene.glb", operation_id="getJobScene", summary="A finished plan's scene as glTF",
            response_class=Response,
            responses={200: {"content": {"model/gltf-binary": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "glTF binary: robot at home, the arm at each grasp's IK solution, object, "
                                            "obstacles, closed hands green (reachable) / red, nodes named by rank; "
                                            "metres, base frame under a y-up root"},
                       **problem_responses(404, 409)})
async def get_job_scene(job_id: str, state: AppState = Depends(get_state)) -> Response:
    """One GLB any glTF viewer opens; grasp nodes are ``grasp_00``, ``grasp_01``, ... by rank."""
    job, result = await run_in_threadpool(_finished_job, state, job_id)
    _, spec_json = load_scene(state, job.scene_id, status=409)
    out = await state.backend.call("scene_glb", spec_json, result)
    _raise(out)
    return Response(out["glb"], media_type="model/gltf-binary",
                    headers={"Content-Disposition": f'inline; filename="{job_id}.glb"'})


@router.get("/viewer/{job_id}", include_in_schema=False)
async def viewer(job_id: str, base_placement: bool = False, state: AppState = Depends(get_state)) -> RedirectResponse:
    """The 3-D viewer of a finished plan: the static page with its scene, result and cross-section URLs; with
    ``?base_placement=true`` also the job's base-placement heat map on the floor and its bases as arrows."""
    job, result = await run_in_threadpool(_finished_job, state, job_id)
    z = float(result["object_pose"]["position"][2])
    q = {"glb": f"/v1/jobs/{job_id}/scene.glb", "result": f"/v1/jobs/{job_id}",
         "slice": f"/v1/scenes/{job.scene_id}/reachability.png?z={z:g}"}
    if base_placement:
        q |= {"placement": f"/v1/jobs/{job_id}/base-placement",
              "floor": f"/v1/jobs/{job_id}/base-placement/heatmap.png?overlay=true"}
    return RedirectResponse(f"{VIEWER_STATIC}/index.html?{urlencode(q)}", status_code=307)


def _check_meshes(state: AppState, body: BasePlacementRequest) -> None:
    for i, ob in enumerate(body.obstacles):
        if isinstance(ob, MeshObstacle) and state.storage.mesh_meta(ob.mesh) is None:
            raise ApiProblem(422, f"obstacles[{i}].mesh: unknown mesh id {ob.mesh!r}; upload it with POST /v1/meshes",
                             f"obstacles[{i}].mesh")


async def _placement(state: AppState, body: BasePlacementBody, overlay: bool = False) -> dict[str, Any]:
    req = body.model_dump(mode="json", exclude={"job_id"})
    if body.job_id is not None:
        _, result = await run_in_threadpool(_finished_job, state, body.job_id)
        req["grasps"] = [{"pose_in_object": g["pose_in_object"]} for g in result["grasps"]]
    if not req["grasps"]:
        raise ApiProblem(422, "grasps: give at least one grasp, or the job_id of a plan that returned some", "grasps")
    _check_meshes(state, body)
    out = await state.backend.call("base_placement", req, overlay)
    _raise(out)
    return out


async def _job_placement(state: AppState, job_id: str, overlay: bool = False) -> dict[str, Any]:
    """Base placement for a finished plan, in its scene's base frame: where else the robot could stand (the
    current base is the origin) to reach the plan's grasps past the scene's obstacles; defaults otherwise."""
    job, result = await run_in_threadpool(_finished_job, state, job_id)
    spec, _ = load_scene(state, job.scene_id, status=409)
    body = BasePlacementBody(robot=spec.robot, object_pose=result["object_pose"], obstacles=spec.obstacles,
                             job_id=job_id)
    return await _placement(state, body, overlay)


@router.get("/v1/jobs/{job_id}/base-placement", operation_id="getJobBasePlacement",
            response_model=BasePlacementResult, summary="Where else could the robot stand for this plan?",
            responses=problem_responses(404, 409, 422))
async def get_job_base_placement(job_id: str, state: AppState = Depends(get_state)) -> BasePlacementResult:
    """``planBasePlacement`` for a finished plan's grasps, object and obstacles, with the scene's base frame as
    the world frame (the robot's current base is at the origin, yaw 0) and the default search settings."""
    out = await _job_placement(state, job_id)
    return BasePlacementResult.model_validate(out["result"])


@router.get("/v1/jobs/{job_id}/base-placement/heatmap.png", operation_id="getJobBasePlacementHeatmap",
            response_class=Response, summary="A finished plan's base placement as a floor heat map (PNG)",
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "reachable-grasp count per base cell (scene base frame)"},
                       **problem_responses(404, 409, 422)})
async def get_job_base_placement_heatmap(job_id: str, overlay: bool = False,
                                         state: AppState = Depends(get_state)) -> Response:  # fmt: skip
    """``getJobBasePlacement`` drawn; ``overlay=true``: only the coloured cells on a transparent background, exactly
    covering the result's ``heatmap.extent`` (the viewer's floor texture)."""
    out = await _job_placement(state, job_id, overlay)
    return Response(out["png"], media_type="image/png")


@router.post("/v1/base-placement", operation_id="planBasePlacement", response_model=BasePlacementResult,
             summary="Where should a mobile robot stand?", responses=problem_responses(400, 404, 409, 422))
async def plan_base_placement(body: BasePlacementBody, state: AppState = Depends(get_state)) -> BasePlacementResult:
    """Candidate base poses (x, y, yaw on the floor, world frame) whose footprint is free of the obstacles, ranked by
    how many grasps the arm reaches from there and by the mean SDF margin, spread out by ``nms_radius``."""
    out = await _placement(state, body)
    return BasePlacementResult.model_validate(out["result"])


@router.post("/v1/base-placement/heatmap.png", operation_id="planBasePlacementHeatmap", response_class=Response,
             summary="Base placement as a floor heat map (PNG)",
             responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                              "description": "reachable-grasp count per base cell, obstacles drawn"},
                        **problem_responses(400, 404, 409, 422)})
async def plan_base_placement_heatmap(body: BasePlacementBody, state: AppState = Depends(get_state)) -> Response:
    """The same request as ``planBasePlacement``, answered as the floor heat map."""
    out = await _placement(state, body)
    return Response(out["png"], media_type="image/png")
