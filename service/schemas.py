"""The API's own request and response models (the core's models — SceneSpec, PlanRequest, PlanResult,
RankRequest, RankedGrasp — are used as they are). Every model carries an example for the OpenAPI document."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from reachgrasp.models import GraspInput, PlanRequest, PlanResult, RankedGrasp, EnergyWeights, SceneSpec

from .problems import Problem

__all__ = [
    "RobotInfo", "RobotList", "MeshInfo", "SceneInfo", "PlanCreate", "PlanBatch", "JobStatus", "Progress",
    "JobTimings", "Job", "JobList", "JobBatch", "RankBody", "RankResponse", "Health", "Ready", "RobotCreated",
]

_HASH = "3f2a0c9e7d6b5a4f3e2d1c0b9a8f7e6d5c4b3a2f1e0d9c8b7a6f5e4d3c2b1a0f"
_JOB = "j0001868f2b7c9d40a1b2c3d4"
_SCENE_EXAMPLE = SceneSpec.model_config["json_schema_extra"]["examples"][0]  # type: ignore[index]


def _ex(example: dict[str, Any]) -> ConfigDict:
    return ConfigDict(json_schema_extra={"examples": [example]})


# -- robots -----------------------------------------------------------------------------------------------------
class Frames(BaseModel):
    model_config = _ex({"base": "base_link", "end_effector": "wrist_roll_link", "palm": "wrist_roll_link"})
    base: str = Field(description="every pose of the API is in this frame")
    end_effector: str = Field(description="the arm link the reachability space and ee_pose refer to")
    palm: str = Field(description="the hand model's frame (pose_in_object, pose_in_base)")


class PlanningGroup(BaseModel):
    model_config = _ex({"name": "arm", "joints": ["shoulder_pan_joint", "shoulder_lift_joint"]})
    name: str
    joints: list[str]


class Grid(BaseModel):
    model_config = _ex({"axes": ["x", "y", "z", "roll", "pitch", "yaw"], "mins": [0, -1.1, 0, -3.14159, -3.14159, -3.14159],
                        "maxs": [1.2, 1.1, 2.0, 3.14159, 3.14159, 3.14159], "steps": [0.1, 0.1, 0.1, 3.14159, 0.7854, 0.7854],
                        "shape": [12, 22, 20, 2, 8, 8]})
    axes: list[str] = ["x", "y", "z", "roll", "pitch", "yaw"]
    mins: list[float] = Field(description="m / rad, base frame")
    maxs: list[float] = Field(description="excluded, m / rad")
    steps: list[float]
    shape: list[int]


class HandInfo(BaseModel):
    model_config = _ex({"type": "fetch_gripper", "dofs": ["gripper"], "eigengrasps": [[1.0]], "links": ["gripper_link"]})
    type: str = Field(description="the hand model's name")
    dofs: list[str] = Field(description="hand degrees of freedom, in the order of a grasp's `dofs`")
    eigengrasps: list[list[float]] = Field(description="rows = eigengrasps over the dofs (GraspIt! DOF space)")
    links: list[str]


class ReachabilityInfo(BaseModel):
    model_config = _ex({"grid": Grid.model_config["json_schema_extra"]["examples"][0], "n_poses": 675840,  # type: ignore[index]
                        "reachable": 101573, "robot_hash": "5ce7cfb66e16900a"})
    grid: Grid
    n_poses: int
    reachable: int = Field(description="grid poses with a collision-free IK solution")
    robot_hash: str = Field(description="hash of the robot files the space was built from")


class RobotInfo(BaseModel):
    model_config = _ex({"name": "fetch", "licence": "CC BY-NC-SA 4.0 (non-commercial): URDF and meshes",
                        "commercial_use": False,
                        "frames": Frames.model_config["json_schema_extra"]["examples"][0],  # type: ignore[index]
                        "planning_group": PlanningGroup.model_config["json_schema_extra"]["examples"][0],  # type: ignore[index]
                        "grid": Grid.model_config["json_schema_extra"]["examples"][0],  # type: ignore[index]
                        "hand": HandInfo.model_config["json_schema_extra"]["examples"][0],  # type: ignore[index]
                        "reachability": ReachabilityInfo.model_config["json_schema_extra"]["examples"][0]})  # type: ignore[index]
    name: str
    licence: str = Field(description="licence of the robot's data files")
    commercial_use: bool = Field(description="false when the data are licensed for non-commercial use only")
    frames: Frames
    planning_group: PlanningGroup
    grid: Grid
    hand: HandInfo | None = Field(description="the hand model; null for an arm without a [hand] section (no plans)")
    reachability: ReachabilityInfo | None = Field(description="the robot's reachability space; null until built")
    reachability_status: Literal["ready", "building", "failed", "missing"] = Field(
        "ready", description="`ready`: the space exists and scenes for the robot are accepted; `building`: its build "
                             "job runs (`build_job`); `failed`: that job failed; `missing`: no space and no build")
    build_job: str | None = Field(None, description="the job that builds (or built) the space of a robot added "
                                                    "over HTTP (GET /v1/jobs/{id})")


class RobotList(BaseModel):
    model_config = _ex({"robots": [RobotInfo.model_config["json_schema_extra"]["examples"][0]]})  # type: ignore[index]
    robots: list[RobotInfo]


class RobotCreated(BaseModel):
    model_config = _ex({"robot": "myarm", "job": {"id": _JOB, "kind": "robot", "status": "queued", "robot": "myarm",
                                                 "created_at": 1765800000.0}})
    robot: str = Field(description="the stored robot's name (GET /v1/robots/{robot})")
    job: "Job" = Field(description="the job building its reachability space (GET /v1/jobs/{id})")


# -- meshes -----------------------------------------------------------------------------------------------------
class MeshInfo(BaseModel):
    model_config = _ex({"mesh_id": _HASH, "format": "obj", "scale": 1.0, "bytes": 5242, "vertices": 340, "faces": 676,
                        "extents": [0.075, 0.075, 0.25], "watertight": True, "prepared": False})
    mesh_id: str = Field(description="sha256 hex of the file's bytes (scale 1); of the bytes plus the scale otherwise")
    format: Literal["stl", "obj", "ply", "glb"]
    scale: float = Field(description="applied to the file's coordinates to give metres")
    bytes: int
    vertices: int
    faces: int
    extents: tuple[float, float, float] = Field(description="bounding-box size (m), object frame")
    watertight: bool
    prepared: bool = Field(description="the object's distance field is built (a job started on upload)")


# -- scenes -----------------------------------------------------------------------------------------------------
class SceneInfo(BaseModel):
    model_config = _ex({"scene_id": _HASH, "spec": _SCENE_EXAMPLE, "sdf_cache_key": _HASH, "sdf_cached": False})
    scene_id: str = Field(description="the scene's canonical hash")
    spec: SceneSpec
    sdf_cache_key: str = Field(description="key of the (obstacle-embedded) reachability field the scene plans with")
    sdf_cached: bool = Field(description="that field is in the cache (a plan skips building it)")


# -- plans and jobs ---------------------------------------------------------------------------------------------
class PlanCreate(BaseModel):
    """A plan: a stored scene (``scene_id``) or an inline ``scene`` (stored too), plus the planner settings."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"scene_id": _HASH, "request": {"planner": "reachgrasp", "steps": 10000, "n_grasps": 20, "seed": 0, "timeout_s": 60}}]})
    scene_id: str | None = Field(None, description="from POST /v1/scenes")
    scene: SceneSpec | None = Field(None, description="an inline scene instead of scene_id")
    request: PlanRequest = Field(default_factory=PlanRequest)

    @model_validator(mode="after")
    def _one_scene(self) -> "PlanCreate":
        if (self.scene_id is None) == (self.scene is None):
            raise ValueError("give exactly one of 'scene_id' and 'scene'")
        return self


class PlanBatch(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"plans": [PlanCreate.model_config["json_schema_extra"]["examples"][0]]}]})  # type: ignore[index]
    plans: list[PlanCreate] = Field(min_length=1, description="one job per entry (limit: REACHGRASP_MAX_BATCH)")


JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
FINISHED: tuple[str, ...] = ("succeeded", "failed", "cancelled")


class Progress(BaseModel):
    model_config = _ex({"phase": "annealing", "fraction": 0.42})
    phase: Literal["queued", "preparing", "sdf", "annealing", "closing", "reachability", "assembling", "done"] = "queued"
    fraction: float = Field(0.0, ge=0, le=1, description="of the current phase (`reachability`: chunks finished)")


class JobTimings(BaseModel):
    model_config = _ex({"queue_wait": 0.01, "mesh_preparation": 0.2, "sdf": 0.35, "sdf_cache_hit": False,
                        "annealing": 2.1, "closing": 0.4, "plan": 2.9, "total": 3.2})
    queue_wait: float | None = Field(None, description="s from submission to a runner starting the job")
    mesh_preparation: float | None = Field(None, description="s loading meshes and their distance fields")
    sdf: float | None = Field(None, description="s building the scene's field, or loading it on a cache hit")
    sdf_cache_hit: bool | None = None
    annealing: float | None = None
    closing: float | None = None
    plan: float | None = Field(None, description="s inside reachgrasp.plan()")
    reachability: float | None = Field(None, description="s building a robot's space, chunks and assembly (robot jobs)")
    total: float | None = Field(None, description="s from submission to the result")


class Job(BaseModel):
    model_config = _ex({"id": _JOB, "kind": "plan", "status": "succeeded", "scene_id": _HASH,
                        "request": {"planner": "reachgrasp", "steps": 10000, "n_grasps": 20, "seed": 0},
                        "created_at": 1765800000.0, "started_at": 1765800000.1, "finished_at": 1765800003.2,
                        "progress": {"phase": "done", "fraction": 1.0}, "timings": JobTimings.model_config["json_schema_extra"]["examples"][0],  # type: ignore[index]
                        "attempts": 1, "error": None, "result": None})
    id: str
    kind: Literal["plan", "robot"] = Field("plan", description="`plan`: grasps for a scene; `robot`: the "
                                                               "reachability space of a robot added over HTTP")
    status: JobStatus
    scene_id: str | None = Field(None, description="the planned scene (plan jobs)")
    request: PlanRequest | None = Field(None, description="the planner settings (plan jobs)")
    robot: str | None = Field(None, description="the robot whose space is built (robot jobs)")
    created_at: float = Field(description="unix time (s)")
    started_at: float | None = None
    finished_at: float | None = None
    progress: Progress = Field(default_factory=Progress)
    timings: JobTimings = Field(default_factory=JobTimings)
    attempts: int = Field(0, description="runs started (a restart or a runner crash re-runs a job)")
    error: Problem | None = None
    result: PlanResult | None = Field(None, description="the ranked grasps once succeeded")


class JobList(BaseModel):
    model_config = _ex({"jobs": [Job.model_config["json_schema_extra"]["examples"][0]], "next_cursor": None})  # type: ignore[index]
    jobs: list[Job] = Field(description="newest first; results left out (GET /v1/jobs/{id} has them)")
    next_cursor: str | None = Field(description="pass as ?cursor= for the next page; null on the last")


class JobBatch(BaseModel):
    model_config = _ex({"jobs": [Job.model_config["json_schema_extra"]["examples"][0]]})  # type: ignore[index]
    jobs: list[Job]


RobotCreated.model_rebuild()


# -- rank -------------------------------------------------------------------------------------------------------
class RankBody(BaseModel):
    """Grasps to score on a scene (a stored ``scene_id`` or an inline ``scene``)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "scene_id": _HASH, "grasps": [GraspInput.model_config["json_schema_extra"]["examples"][0]],  # type: ignore[index]
        "energy": "sa-ours", "reachable_only": False}]})
    scene_id: str | None = None
    scene: SceneSpec | None = None
    grasps: list[GraspInput] = Field(description="at most REACHGRASP_MAX_RANK_GRASPS (default 10,000); 413 beyond")
    energy: Literal["sa-ours", "sa-cp"] = "sa-ours"
    reachable_only: bool = False
    close: bool = Field(False, description="also close the hand on each grasp (~40 ms per grasp)")
    weights: EnergyWeights = Field(default_factory=EnergyWeights)

    @model_validator(mode="after")
    def _one_scene(self) -> "RankBody":
        if (self.scene_id is None) == (self.scene is None):
            raise ValueError("give exactly one of 'scene_id' and 'scene'")
        return self


class RankResponse(BaseModel):
    model_config = _ex({"scene_id": _HASH, "energy": "sa-ours", "ranked": []})
    scene_id: str
    energy: str
    ranked: list[RankedGrasp]


# -- health -----------------------------------------------------------------------------------------------------
class Health(BaseModel):
    model_config = _ex({"status": "ok"})
    status: Literal["ok"] = "ok"


class Ready(BaseModel):
    model_config = _ex({"ready": True, "storage_writable": True, "backend_reachable": True, "runners_warm": 1})
    ready: bool
    storage_writable: bool
    backend_reachable: bool
    runners_warm: int = Field(description="runner processes that finished warming up (kernels compiled, robots loaded)")
