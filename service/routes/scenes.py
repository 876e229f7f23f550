"""``/v1/scenes``: content-addressed scenes (id = the SceneSpec's canonical hash) and their field's slices."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response
from starlette.concurrency import run_in_threadpool

from reachgrasp.models import SceneSpec

from ..problems import ApiProblem, Problem, problem_responses
from ..scenes import load_scene, register_scene, scene_key, sdf_cached
from ..schemas import SceneInfo
from ..state import AppState, get_state

router = APIRouter(prefix="/v1/scenes", tags=["scenes"])
_LINKS = {"GetScene": {"operationId": "getScene", "parameters": {"scene_id": "$response.body#/scene_id"}},
          "GetReachabilitySlice": {"operationId": "getReachabilitySlice",
                                   "parameters": {"scene_id": "$response.body#/scene_id"}}}


async def scene_info(state: AppState, scene_id: str, spec: SceneSpec) -> SceneInfo:
    key = await run_in_threadpool(scene_key, state, spec)
    return SceneInfo(scene_id=scene_id, spec=spec, sdf_cache_key=key, sdf_cached=sdf_cached(state, spec, key))


@router.post("", operation_id="createScene", response_model=SceneInfo, status_code=201, summary="Create a scene",
             responses={201: {"links": _LINKS}, 200: {"model": SceneInfo, "description": "The scene was already stored",
                                                      "links": _LINKS},
                        **problem_responses(422)})
async def create_scene(spec: SceneSpec, response: Response, state: AppState = Depends(get_state)) -> SceneInfo:
    """Store a scene (robot, object mesh id and pose, obstacles, embedding) under its canonical hash: ``201``
    when new, ``200`` when the same scene (up to obstacle order, names, float noise) was stored before."""
    scene_id, created = await run_in_threadpool(register_scene, state, spec)
    response.status_code = 201 if created else 200
    return await scene_info(state, scene_id, spec)


@router.get("/{scene_id}", operation_id="getScene", response_model=SceneInfo, summary="Describe a scene",
            responses=problem_responses(404))
async def get_scene(scene_id: str, state: AppState = Depends(get_state)) -> SceneInfo:
    """A stored scene, its field's cache key and whether that field is cached."""
    spec, _ = load_scene(state, scene_id)
    return await scene_info(state, scene_id, spec)


@router.get("/{scene_id}/reachability.png", operation_id="getReachabilitySlice",
            summary="A cross-section of the scene's reachability field (PNG)",
            response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "PNG image"},
                       **problem_responses(404, 422)})
async def get_reachability_slice(
    scene_id: str,
    z: Annotated[float | None, Query(description="height of the slice (m, base frame); default: the object's")] = None,
    roll: Annotated[float, Query(description="end-effector roll of the slice (rad)")] = 0.0,
    pitch: Annotated[float, Query(description="end-effector pitch (rad)")] = 0.0,
    yaw: Annotated[float, Query(description="end-effector yaw (rad)")] = 0.0,
    state: AppState = Depends(get_state),
) -> Response:
    """The paper's Fig. 1: reachability arrows and the signed distance field of the scene's (obstacle-embedded)
    field at height ``z`` for one end-effector orientation."""
    spec, spec_json = load_scene(state, scene_id)
    zz = spec.object.pose.position[2] if z is None else z
    for name, v in (("z", zz), ("roll", roll), ("pitch", pitch), ("yaw", yaw)):
        if not math.isfinite(v) or abs(v) > 1e3:
            raise ApiProblem(422, f"{name}: must be a finite number (|value| <= 1000), got {v}", name)
    out = await state.backend.call("reachability_png", spec_json, float(zz), roll, pitch, yaw)
    if "error" in out:
        p = Problem.model_validate(out["error"])
        raise ApiProblem(p.status, p.detail, p.field)
    return Response(out["png"], media_type="image/png")
