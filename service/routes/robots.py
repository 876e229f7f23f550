"""``/v1/robots``: the robots this service plans for."""

from __future__ import annotations

from fastapi import APIRouter
from starlette.concurrency import run_in_threadpool

from ..problems import ApiProblem, problem_responses
from ..robots import robot_info, robot_names
from ..schemas import RobotInfo, RobotList

router = APIRouter(prefix="/v1/robots", tags=["robots"])


@router.get("", operation_id="listRobots", response_model=RobotList, summary="List the robots")
async def list_robots() -> RobotList:
    """Every robot with its licence, frames, planning group, grid, hand and reachability space."""
    return RobotList(robots=[await run_in_threadpool(robot_info, n) for n in robot_names()])


@router.get("/{robot}", operation_id="getRobot", response_model=RobotInfo, summary="Describe a robot",
            responses=problem_responses(404))
async def get_robot(robot: str) -> RobotInfo:
    """One robot: its data licence (the Fetch data are non-commercial), frames, planning group and joints,
    grid, hand (type, dofs, eigengrasps) and reachability space (grid, reachable count, robot hash)."""
    if robot not in robot_names():
        raise ApiProblem(404, f"robot: unknown robot {robot!r}; known robots: {robot_names()}", "robot")
    return await run_in_threadpool(robot_info, robot)
