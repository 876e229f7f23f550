"""``/v1/rank``: score a client's own grasps (MoveIt's candidate grasps) on a scene, synchronously."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from starlette.concurrency import run_in_threadpool

from ..problems import ApiProblem, Problem, problem_responses
from ..scenes import load_scene, register_scene
from ..schemas import RankBody, RankResponse
from ..state import AppState, get_state

router = APIRouter(prefix="/v1", tags=["rank"])


@router.post("/rank", operation_id="rankGrasps", response_model=RankResponse, summary="Rank given grasps",
             responses=problem_responses(404, 413, 422))
async def rank_grasps(body: RankBody, state: AppState = Depends(get_state)) -> RankResponse:
    """Order up to ``REACHGRASP_MAX_RANK_GRASPS`` (default 10,000; ``413`` beyond) grasps by the planner's energy,
    each with its energy terms and reachability; runs on a job runner, answered when done."""
    limit = state.settings.max_rank_grasps
    if len(body.grasps) > limit:
        raise ApiProblem(413, f"grasps: {len(body.grasps)} grasps exceed the limit of {limit} "
                              "(REACHGRASP_MAX_RANK_GRASPS)", "grasps", limit="max_rank_grasps")
    if body.scene is not None:
        scene_id, _ = await run_in_threadpool(register_scene, state, body.scene, "scene")
        spec_json = body.scene.model_dump(mode="json")
    else:
        scene_id = body.scene_id  # type: ignore[assignment]
        _, spec_json = load_scene(state, scene_id, status=422)
    req = body.model_dump(mode="json", exclude={"scene", "scene_id"})
    out = await state.backend.call("rank", spec_json, req)
    if "error" in out:
        p = Problem.model_validate(out["error"])
        raise ApiProblem(p.status, p.detail, p.field)
    return RankResponse(scene_id=scene_id, energy=body.energy, ranked=out["ranked"])
