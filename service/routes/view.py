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
async def viewer(job_id: str, state: AppState = Depends(get_state)) -> RedirectResponse:
    """The 3-D viewer of a finished plan: the static page with its scene, result and cross-section URLs."""
    job, result = await run_in_threadpool(_finished_job, state, job_id)
    z = float(result["object_pose"]["position"][2])
    q = {"glb": f"/v1/jobs/{job_id}/scene.glb", "result": f"/v1/jobs/{job_id}",
         "slice": f"/v1/scenes/{job.scene_id}/reachability.png?z={z:g}"}
    return RedirectResponse(f"{VIEWER_STATIC}/index.html?{urlencode(q)}", status_code=307)


def _check_meshes(state: AppState, body: BasePlacementRequest) -> None:
    for i, ob in enumerate(body.obstacles):
        if isinstance(ob, MeshObstacle) and state.storage.mesh_meta(ob.mesh) is None:
            raise ApiProblem(422, f"obstacles[{i}].mesh: unknown mesh id {ob.mesh!r}; upload it with POST /v1/meshes",
                             f"obstacles[{i}].mesh")


async def _placement(state: AppState, body: BasePlacementBody) -> dict[str, Any]:
    req = body.model_dump(mode="json", exclude={"job_id"})
    if body.job_id is not None:
        _, result = await run_in_threadpool(_finished_job, state, body.job_id)
        req["grasps"] = [{"pose_in_object": g["pose_in_object"]} for g in result["grasps"]]
    if not req["grasps"]:
        raise ApiProblem(422, "grasps: give at least one grasp, or the job_id of a plan that returned some", "grasps")
    _check_meshes(state, body)
    out = await state.backend.call("base_placement", req)
    _raise(out)
    return out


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
