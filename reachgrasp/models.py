"""The typed, serialisable face of the core: scene specs, plan and rank requests, and their results.

Pydantic v2 models, JSON-Schema clean (each has an example), shared by the scene-file loader, the CLI, the
evaluation and the HTTP service. Frames: everything is in the robot **base frame** unless a name says otherwise
(``pose_in_object`` = ``T_object_palm``); lengths in metres, angles in radians, quaternions ``(x, y, z, w)``.

A :class:`Pose` is written ``{"position": [x, y, z], "quaternion_xyzw": [qx, qy, qz, qw]}``; on input a 7-list
``[x, y, z, qx, qy, qz, qw]`` or a 6-list ``[x, y, z, roll, pitch, yaw]`` (fixed-axis XYZ, as in ROS) is accepted
too. A quaternion whose norm is within 1e-3 of 1 is normalised; any other is rejected.

Validation errors of these models become :class:`~reachgrasp.errors.ReachgraspError` through
:func:`validate`, with pydantic's location mapped to a dotted field (``obstacles[1].size``).
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Annotated, Any, Literal, TypeVar, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from reachgrasp.errors import ReachgraspError

__all__ = [
    "Pose",
    "ObjectSpec",
    "BoxObstacle",
    "SphereObstacle",
    "CylinderObstacle",
    "MeshObstacle",
    "ObstacleSpec",
    "SceneSpec",
    "EnergyWeights",
    "PlanRequest",
    "Grasp",
    "PlanResult",
    "GraspInput",
    "RankRequest",
    "RankedGrasp",
    "UNITS",
    "EMBEDDINGS",
    "validate",
    "canonical_pose",
]

UNITS = {"length": "m", "angle": "rad", "quaternion": "xyzw"}
"""Units written into every result."""
EMBEDDINGS = ("none", "paper", "hand", "arm")
"""How a scene's obstacles enter the reachability SDF (:func:`reachgrasp.reachability.scene_field.scene_sdf`)."""
QUAT_NORM_TOL = 1e-3
MAX_COORD = 1e3
"""Positions beyond this (m) are rejected: no robot cell is a kilometre wide, and huge values overflow kernels."""
HASH_DECIMALS = 6
"""Floats are rounded to 1e-6 in canonical hashes (below any physical tolerance of a robot cell)."""

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
_M = TypeVar("_M", bound=BaseModel)


def _finite(values: Any, what: str) -> list[float]:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"expected numbers, got {values!r}") from None
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise ValueError(f"expected finite numbers, got {values!r}")
    return [float(v) for v in a]


class Pose(BaseModel):
    """A rigid pose: ``position`` (m) and unit ``quaternion_xyzw`` (scalar last). On input a 7-list
    ``[x, y, z, qx, qy, qz, qw]`` or a 6-list ``[x, y, z, roll, pitch, yaw]`` (rad) is accepted too."""

    model_config = ConfigDict(
        frozen=True,
        extra="forbid",
        json_schema_extra={"examples": [{"position": [0.75, 0.0, 0.8], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}]},
    )

    position: Vec3 = Field(description="x, y, z in metres")
    quaternion_xyzw: Vec4 = Field(description="unit quaternion, scalar last (x, y, z, w)")

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        from reachgrasp.rotations import matrix_to_quat, rpy_to_matrix

        if isinstance(v, dict) and "quaternion" in v and "quaternion_xyzw" not in v:  # older JSON output
            v = {("quaternion_xyzw" if k == "quaternion" else k): x for k, x in v.items()}
        if isinstance(v, str):
            from reachgrasp.numbers import parse_numbers

            try:
                v = parse_numbers(v, "pose")
            except ReachgraspError as e:
                raise ValueError(e.reason) from None
        if isinstance(v, (list, tuple, np.ndarray)):
            a = _finite(list(np.asarray(v, dtype=object).ravel()) if isinstance(v, np.ndarray) else v, "pose")
            if len(a) == 7:
                return {"position": a[:3], "quaternion_xyzw": a[3:]}
            if len(a) == 6:
                q = matrix_to_quat(rpy_to_matrix(np.asarray(a[3:])))
                return {"position": a[:3], "quaternion_xyzw": [float(x) for x in q]}
            raise ValueError(
                f"expected 7 values (x y z qx qy qz qw) or 6 (x y z roll pitch yaw), got {len(a)}"
            )
        return v

    @field_validator("position")
    @classmethod
    def _position(cls, p: Vec3) -> Vec3:
        a = _finite(p, "position")
        if max(abs(x) for x in a) > MAX_COORD:
            raise ValueError(f"must be within +-{MAX_COORD:g} m, got {p}")
        return (a[0], a[1], a[2])

    @field_validator("quaternion_xyzw")
    @classmethod
    def _quaternion(cls, q: Vec4) -> Vec4:
        a = _finite(q, "quaternion_xyzw")
        n = math.sqrt(sum(x * x for x in a))
        if abs(n - 1.0) > QUAT_NORM_TOL:
            raise ValueError(f"must be a unit quaternion (x, y, z, w): norm {n:.6g} is off by more than {QUAT_NORM_TOL:g}")
        if abs(n - 1.0) <= 1e-12:  # already unit: keep the values bit for bit (exact JSON round trips)
            return (a[0], a[1], a[2], a[3])
        return (a[0] / n, a[1] / n, a[2] / n, a[3] / n)

    def matrix(self) -> NDArray[np.float64]:
        """(4, 4) rigid transform."""
        from reachgrasp.rotations import pose7_to_matrix

        return pose7_to_matrix(np.r_[self.position, self.quaternion_xyzw])

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> "Pose":
        """From a (4, 4) rigid transform (not re-validated beyond finiteness)."""
        from reachgrasp.rotations import matrix_to_pose7

        p = matrix_to_pose7(np.asarray(T, dtype=np.float64))
        return cls.model_construct(position=tuple(float(v) for v in p[:3]), quaternion_xyzw=tuple(float(v) for v in p[3:]))

    def as7(self) -> list[float]:
        """``[x, y, z, qx, qy, qz, qw]``."""
        return [*self.position, *self.quaternion_xyzw]


def _round(x: float) -> float:
    v = round(float(x), HASH_DECIMALS)
    return 0.0 if v == 0.0 else v  # -0 -> 0


def canonical_pose(p: Pose) -> list[float]:
    """Rounded 7-vector with the quaternion sign fixed (w > 0, else the first non-zero component > 0)."""
    q = np.asarray(p.quaternion_xyzw, dtype=np.float64)
    for c in (q[3], q[0], q[1], q[2]):
        if abs(c) > 10.0 ** -HASH_DECIMALS:
            if c < 0:
                q = -q
            break
    return [_round(v) for v in (*p.position, *q)]


_MESH_REF = Field(
    min_length=1,
    max_length=4096,
    description="a mesh id (sha256 hex of the mesh file's bytes) or, for local use, a file path",
)


class ObjectSpec(BaseModel):
    """The target object: a mesh reference and its pose ``T_base_object``."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "mesh": "3f2a0c9e7d6b5a4f3e2d1c0b9a8f7e6d5c4b3a2f1e0d9c8b7a6f5e4d3c2b1a0f",
                    "pose": {"position": [0.75, 0.0, 0.8], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]},
                }
            ]
        },
    )

    mesh: str = _MESH_REF
    pose: Pose
    collision_mesh: str | None = Field(
        default=None,
        description="convex decomposition used for collision checks (mesh id or path); default/'none': the object's "
        "own geometry (its hull if convex, else a V-HACD decomposition of large meshes, else the exact surface)",
    )


class _ObstacleBase(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pose: Pose
    name: str | None = Field(default=None, max_length=200, description="free-form label (not part of any hash)")


def _positive_vec(v: Any, what: str, n: int) -> Any:
    a = _finite(v, what)
    if len(a) != n or any(x <= 0 for x in a):
        raise ValueError(f"expected {n} positive numbers (m), got {v}")
    if max(a) > MAX_COORD:
        raise ValueError(f"must be at most {MAX_COORD:g} m, got {v}")
    return tuple(a)


class BoxObstacle(_ObstacleBase):
    """A box centred on its pose; ``size`` = full extents (m)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"type": "box", "size": [0.8, 1.6, 0.04], "pose": {"position": [0.82, 0, 0.7], "quaternion_xyzw": [0, 0, 0, 1]}, "name": "table"}]
        }
    )
    type: Literal["box"]
    size: Vec3

    @field_validator("size", mode="before")
    @classmethod
    def _size(cls, v: Any) -> Any:
        return _positive_vec(v, "size", 3)


class SphereObstacle(_ObstacleBase):
    """A sphere of ``radius`` (m) at its pose."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"type": "sphere", "radius": 0.05, "pose": {"position": [0.7, 0.2, 0.8], "quaternion_xyzw": [0, 0, 0, 1]}}]}
    )
    type: Literal["sphere"]
    radius: float = Field(gt=0, le=MAX_COORD, allow_inf_nan=False)


class CylinderObstacle(_ObstacleBase):
    """A cylinder along its local z: ``radius`` and ``length`` (m), centred on its pose."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"type": "cylinder", "radius": 0.04, "length": 0.2, "pose": {"position": [0.7, -0.2, 0.82], "quaternion_xyzw": [0, 0, 0, 1]}}]
        }
    )
    type: Literal["cylinder"]
    radius: float = Field(gt=0, le=MAX_COORD, allow_inf_nan=False)
    length: float = Field(gt=0, le=MAX_COORD, allow_inf_nan=False)


class MeshObstacle(_ObstacleBase):
    """A triangle mesh (reference as for the object), scaled by ``scale`` then placed at its pose."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"type": "mesh", "mesh": "9b1c" + "0" * 60, "scale": 1.0, "pose": {"position": [0.7, 0, 0.7], "quaternion_xyzw": [0, 0, 0, 1]}}]
        }
    )
    type: Literal["mesh"]
    mesh: str = _MESH_REF
    scale: float = Field(default=1.0, gt=0, le=1e3, allow_inf_nan=False)


ObstacleSpec = Annotated[Union[BoxObstacle, SphereObstacle, CylinderObstacle, MeshObstacle], Field(discriminator="type")]


class SceneSpec(BaseModel):
    """A planning scene: robot, target object, obstacles (base frame) and how obstacles enter the SDF.

    ``embedding``: ``none`` (the robot's reachability SDF as built), ``paper`` (grid positions inside an obstacle
    grown by the hand radius are unreachable, the SDF regenerated), ``hand`` / ``arm`` (orientation-aware: cells
    where the hand / the arm's stored IK solution collide). An embedding that leaves too few approaches to the
    object falls back to a milder one (``paper`` -> ``hand`` -> ``none``; the result's ``embedding`` and
    ``embedding_fallback`` say so). ``sdf``: ``"default"`` (the robot's shipped space),
    ``null`` (no reachability term; SA-C&P only), or a local SDF file path (CLI and scene files only).
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "robot": "fetch",
                    "object": {
                        "mesh": "3f2a0c9e7d6b5a4f3e2d1c0b9a8f7e6d5c4b3a2f1e0d9c8b7a6f5e4d3c2b1a0f",
                        "pose": {"position": [0.75, 0.0, 0.8], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]},
                    },
                    "obstacles": [
                        {"type": "box", "size": [0.8, 1.6, 0.04], "pose": {"position": [0.82, 0.0, 0.7], "quaternion_xyzw": [0, 0, 0, 1]}, "name": "table"}
                    ],
                    "embedding": "paper",
                }
            ]
        },
    )

    robot: str = Field(min_length=1, max_length=200, description="robot name, e.g. 'fetch' or 'staubli_barrett'")
    object: ObjectSpec
    obstacles: list[ObstacleSpec] = Field(default_factory=list, max_length=1000)
    embedding: Literal["none", "paper", "hand", "arm"] = "none"
    sdf: str | None = Field(default="default", description="'default', null, or a local SDF file path")

    def canonical_obstacles(self) -> list[dict[str, Any]]:
        """Obstacles as rounded dicts without names, sorted: the order-independent form hashes use."""
        out = []
        for ob in self.obstacles:
            d = ob.model_dump(exclude={"name", "pose"})
            d = {k: ([_round(x) for x in v] if isinstance(v, (tuple, list)) else (_round(v) if isinstance(v, float) else v)) for k, v in d.items()}
            d["pose"] = canonical_pose(ob.pose)
            out.append(d)
        return sorted(out, key=lambda d: json.dumps(d, sort_keys=True))

    def canonical_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "object": {"mesh": self.object.mesh, "pose": canonical_pose(self.object.pose), "collision_mesh": self.object.collision_mesh},
            "obstacles": self.canonical_obstacles(),
            "embedding": self.embedding,
            "sdf": self.sdf,
        }

    def canonical_hash(self) -> str:
        """sha256 hex of the canonical form: invariant under obstacle order, names, float noise below the
        rounding (1e-6), -0 vs 0 and the quaternion's sign; different for any real change."""
        return hashlib.sha256(json.dumps(self.canonical_dict(), sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    def mesh_refs(self) -> list[str]:
        """Every mesh reference in the scene (object, its collision mesh, mesh obstacles), in order."""
        refs = [self.object.mesh]
        if self.object.collision_mesh not in (None, "none"):
            refs.append(self.object.collision_mesh)  # type: ignore[arg-type]
        refs += [ob.mesh for ob in self.obstacles if isinstance(ob, MeshObstacle)]
        return refs


class EnergyWeights(BaseModel):
    """SA-Ours quadrant weights (the paper's 0.1, 10, 10): reachable + force closure ``E_p - a1 R``, reachable
    without force closure ``E_c - a2 R``, unreachable ``E_c - a3 R``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"alpha1": 0.1, "alpha2": 10.0, "alpha3": 10.0}]})

    alpha1: float = Field(default=0.1, ge=0, le=1e6, allow_inf_nan=False)
    alpha2: float = Field(default=10.0, ge=0, le=1e6, allow_inf_nan=False)
    alpha3: float = Field(default=10.0, ge=0, le=1e6, allow_inf_nan=False)


class PlanRequest(BaseModel):
    """How to plan: planner, annealing steps, grasps wanted, seed, list size and ordering, weights."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"planner": "reachgrasp", "steps": 10000, "n_grasps": 20, "seed": 0}]},
    )

    planner: Literal["reachgrasp", "sa-ours", "sa-cp"] = Field(
        default="reachgrasp",
        description="reachgrasp (the default: SA-Ours + every returned grasp closed and its arm verified by collision-free IK), "
        "sa-ours (the paper's reachability-aware energy) or sa-cp (GraspIt! contacts + potential)",
    )
    steps: int = Field(default=10000, ge=1, le=1_000_000, description="simulated-annealing iterations")
    n_grasps: int = Field(default=20, ge=1, le=200, description="grasps to return")
    seed: int = Field(default=0, ge=0, le=2**63 - 1, description="same scene + request + seed = same grasps")
    candidates: int | None = Field(default=None, ge=1, le=2000, description="best-list size (default 3 x n_grasps; GraspIt!: n_grasps)")
    reachable_first: bool = Field(default=True, description="SA-Ours: grasps the SDF calls reachable lead")
    closure_first: bool = Field(default=True, description="closed grasps with force closure lead inside each group")
    weights: EnergyWeights = Field(default_factory=EnergyWeights)
    pregrasp_distance: float = Field(default=0.10, ge=0, le=1.0, allow_inf_nan=False, description="palm backed off along the approach (m)")
    timeout_s: float | None = Field(default=None, gt=0, le=86400, allow_inf_nan=False, description="time limit enforced by the job runner (s)")
    extra_rounds: int = Field(default=2, ge=0, le=20, description="reachgrasp: further annealing chains when too few verified grasps hold")
    order: Literal["contacts", "search"] = Field(
        default="contacts", description="reachgrasp: order of the returned grasps: 'contacts' (most real contacts of the "
        "closed hand first, ties in search order; chosen on the tuning scenes for lift success) or 'search' (the "
        "SA-Ours order: SDF-reachable first, then energy)")
    rescue_rounds: int = Field(default=16, ge=0, le=50, description="reachgrasp: after those, further chains only while no "
                               "verified grasp holds (bounded by timeout_s where the service runs it)")
    rescue_budget_s: float | None = Field(default=None, gt=0, le=86400, allow_inf_nan=False, description="reachgrasp: no "
                                          "rescue round starts once the search (annealing and closing, from its first "
                                          "round) has run this long (s); the plan returns what it found, with the "
                                          "reason (default: no budget)")
    antipodal_rescue: bool = Field(default=True, description="reachgrasp: when every annealing round came back without "
                                   "a verified grasp that holds, try antipodal pinch candidates sampled on the "
                                   "object's surface (the last resort)")
    antipodal_candidates: int = Field(default=300, ge=1, le=5000, description="reachgrasp: the antipodal candidates "
                                      "closed at most, in SA-Ours order")
    reach_repair: bool = Field(default=True, description="reachgrasp: when neither the annealing nor the antipodal "
                               "pinches gave a verified grasp that holds, turn the closed grasps that have force "
                               "closure but no IK about their contacts (by 0.1-0.4 rad about each palm axis) to "
                               "where the arm reaches, and close and verify them there again")
    require_force_closure: bool = Field(default=True, description="reachgrasp: return only IK-verified grasps whose closed "
                                        "hand has force closure (fewer, with shortfall_reason, when fewer exist); "
                                        "false: fill the list with IK-verified grasps without it")
    gws_volume: bool = Field(default=False, description="also compute each closed grasp's 6-D wrench-space volume (the whole "
                             "6-D hull, several times the cost of epsilon and the force-closure verdict, which do not need it)")
    preshape: Literal["search", "synchronized"] = Field(default="synchronized", description="reachgrasp: the returned "
                                                        "pre-grasp posture: 'synchronized' (every touching finger "
                                                        "started as far from its contact as the nearest one, so they "
                                                        "arrive together; kept only where the hand in it clears the "
                                                        "approach and the grasp it closes to still holds; chosen on the "
                                                        "tuning scenes for lift success) or 'search' (the annealer's)")
    object_mass_kg: float | None = Field(default=None, gt=0, le=1000, allow_inf_nan=False, description="reachgrasp: the "
                                         "object's mass (kg); when given, grasps that hold its weight against gravity "
                                         "with the hand's drive limits (holding_weight_n) count as found and lead, "
                                         "the others follow them (default: not checked)")
    min_epsilon: float = Field(default=0.01, ge=0, le=1.0, allow_inf_nan=False, description="reachgrasp: a verified "
                               "grasp whose closed hand has force closure but a Ferrari-Canny epsilon below this "
                               "(the grasp resists some wrench only weakly, so small errors in where the fingers "
                               "land lose it) is marginal: marginal grasps follow the others, and the search goes "
                               "on (rescue rounds, then the last resorts) while every grasp it found is marginal; "
                               "0 turns the distinction off. Chosen on the tuning scenes for lift success")

    @model_validator(mode="after")
    def _candidates(self) -> "PlanRequest":
        if self.candidates is not None and self.candidates < self.n_grasps:
            raise ValueError(f"candidates ({self.candidates}) must be >= n_grasps ({self.n_grasps})")
        return self

    @property
    def n_candidates(self) -> int:
        return self.candidates if self.candidates is not None else 3 * self.n_grasps


class Grasp(BaseModel):
    """One returned grasp, closed on the object (autograsp) and collision-free."""

    model_config = ConfigDict(extra="forbid")

    rank: int = Field(description="position in the returned list (0 = best)")
    pose_in_object: Pose = Field(description="palm frame in the object frame (T_object_palm)")
    pose_in_base: Pose = Field(description="palm frame in the base frame (T_base_palm)")
    ee_pose: Pose = Field(description="the arm's end-effector link in the base frame (T_base_ee): the IK target")
    pregrasp_pose: Pose = Field(description="palm pose backed off along the approach by pregrasp_distance (base frame)")
    pregrasp_ee_pose: Pose = Field(description="end-effector pose of the pre-grasp (base frame)")
    approach_direction: Vec3 = Field(description="unit approach direction of the palm in the base frame")
    dofs: list[float] = Field(description="hand dofs after closing (rad or m per dof)")
    joint_values: dict[str, float] = Field(description="URDF hand joint values of the closed hand")
    pregrasp_dofs: list[float] = Field(description="hand dofs of the planned (pre-grasp) posture")
    amplitudes: list[float] = Field(description="eigengrasp amplitudes of the planned posture")
    energy: float = Field(description="planner energy of the planned pre-grasp state (lower is better)")
    virtual_force_closure: bool = Field(description="the energy's force-closure test on the pre-grasp's virtual contacts")
    force_closure: bool = Field(description="the closed grasp's real contacts resist every wrench (6-D epsilon > 0)")
    epsilon: float | None = Field(description="Ferrari-Canny epsilon (L1, 6-D) of the closed grasp; null without force closure")
    volume: float | None = Field(description="volume of the closed grasp's 6-D wrench space; null unless the request asked for it (gws_volume)")
    R: float | None = Field(description="reachability SDF value at ee_pose (> 0 reachable); null without an SDF")
    reachable: bool | None = Field(description="reachable by the test named in reachability_test")
    reachability_test: Literal["sdf", "ik"] | None = Field(description="what decided 'reachable'")
    n_contacts: int = Field(description="real contacts after closing")
    contact_energy: float | None = None
    potential_energy: float | None = None
    arm_joint_values: dict[str, float] | None = Field(
        default=None, description="the arm's collision-free IK solution for ee_pose (rad / m by joint), when verified"
    )
    holding_weight_n: float | None = Field(
        default=None, description="largest weight (N) the closed grasp's contacts hold against gravity in the scene, "
        "with the hand's friction and drive limits (self-locking fingers push with at least theirs; 100000 when no "
        "drive limit binds); null unless the request gave object_mass_kg"
    )


class PlanResult(BaseModel):
    """Ranked grasps of one :func:`reachgrasp.plan` call, self-describing (robot, frames, units, request)."""

    model_config = ConfigDict(extra="forbid")

    robot: str
    base_frame: str
    ee_frame: str
    palm_frame: str
    units: dict[str, str] = Field(default_factory=lambda: dict(UNITS))
    object_mesh: str = Field(description="the object's mesh reference (mesh id when planned through the service)")
    object_pose: Pose = Field(description="T_base_object")
    planner: str
    request: PlanRequest
    version: str = Field(description="reachgrasp package version")
    grasps: list[Grasp]
    n_requested: int
    n_returned: int
    shortfall_reason: str | None = Field(default=None, description="why fewer grasps than requested were returned")
    timings: dict[str, float] = Field(default_factory=dict, description="seconds: sdf, annealing, closing, total")
    sdf_cache_key: str | None = None
    embedding: str = Field(default="none", description="the embedding the field was built with (after any fallback)")
    embedding_fallback: str | None = Field(
        default=None, description="why a milder embedding than the scene's was used (it would have left too few "
                                  "reachable cells near the object); null when none was needed")  # fmt: skip
    dropped_in_collision: int = 0
    stats: list[dict[str, Any]] = Field(default_factory=list)

    @property
    def seconds(self) -> float:
        return float(self.timings.get("total", 0.0))


class GraspInput(BaseModel):
    """A grasp to rank: the palm pose in the object frame plus the hand posture (dofs or eigengrasp amplitudes).

    ``pregrasp_dofs`` (as :class:`Grasp` returns them) take precedence over ``dofs`` for the energy, so ranking a
    planned grasp scores the posture the planner scored."""

    model_config = ConfigDict(
        extra="ignore",
        json_schema_extra={
            "examples": [{"pose_in_object": {"position": [0.0, -0.12, 0.05], "quaternion_xyzw": [0.7071068, 0, 0, 0.7071068]}, "dofs": [0.04]}]
        },
    )

    pose_in_object: Pose
    dofs: list[float] | None = Field(default=None, max_length=64)
    pregrasp_dofs: list[float] | None = Field(default=None, max_length=64)
    amplitudes: list[float] | None = Field(default=None, max_length=64)

    @field_validator("dofs", "pregrasp_dofs", "amplitudes")
    @classmethod
    def _finite_list(cls, v: list[float] | None) -> list[float] | None:
        return None if v is None else _finite(v, "values")

    @model_validator(mode="after")
    def _posture(self) -> "GraspInput":
        if self.dofs is None and self.pregrasp_dofs is None and self.amplitudes is None:
            raise ValueError("give 'dofs', 'pregrasp_dofs' or 'amplitudes'")
        return self


class RankRequest(BaseModel):
    """Score and order a grasp list (e.g. MoveIt's candidate grasps) by the planner's energy."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"grasps": [GraspInput.model_config["json_schema_extra"]["examples"][0]], "energy": "sa-ours"}]},  # type: ignore[index]
    )

    grasps: list[GraspInput] = Field(max_length=100_000)
    energy: Literal["sa-ours", "sa-cp"] = "sa-ours"
    reachable_only: bool = False
    close: bool = Field(default=False, description="also close the hand on each grasp and report the closed grasp's force closure (~40 ms per grasp)")
    weights: EnergyWeights = Field(default_factory=EnergyWeights)


class RankedGrasp(BaseModel):
    """A given grasp scored by :func:`reachgrasp.rank`; ``index`` points into the request's list."""

    model_config = ConfigDict(extra="forbid")

    index: int
    rank: int
    energy: float = Field(description="the planner's energy at the given (pre-grasp) posture")
    R: float | None
    reachable: bool | None
    reachability_test: Literal["sdf", "ik"] | None
    virtual_force_closure: bool = Field(description="the energy's force-closure test on the virtual contacts")
    force_closure: bool | None = Field(default=None, description="closed grasp's force closure (close=true only)")
    epsilon: float | None = Field(default=None, description="closed grasp's epsilon (close=true and force closure only)")
    in_collision: bool | None = Field(default=None, description="closed hand collides (close=true only)")
    contact_energy: float
    potential_energy: float | None
    ee_pose: Pose


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("box", "sphere", "cylinder", "mesh") and out.split(".")[-1].startswith("obstacles"):
            continue  # the discriminated union's tag adds nothing for the user
        elif str(part).startswith("function-") or str(part) in ("list[float]", "str", "int"):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def error_from_validation(e: ValidationError, prefix: str = "") -> ReachgraspError:
    """The first error of a pydantic ValidationError as ``ReachgraspError(field, reason)``."""
    err = e.errors(include_url=False)[0]
    field = _loc(tuple(err.get("loc", ())))
    if prefix:
        field = f"{prefix}.{field}" if field else prefix
    msg = str(err.get("msg", "invalid"))
    for p in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(p)
    if err.get("type") in ("literal_error", "enum") and "input" in err:
        msg = f"{msg}, got {str(err['input'])[:100]!r}"
    if err.get("type") == "missing":
        msg = "required field is missing"
    elif err.get("type") == "extra_forbidden":
        field, _, last = field.rpartition(".")
        msg = f"unknown field {last!r}"
        field = field or "scene"
    return ReachgraspError(field, msg)


def validate(model: type[_M], data: Any, prefix: str = "") -> _M:
    """``model.model_validate(data)`` with errors as :class:`ReachgraspError` naming the field."""
    if isinstance(data, model):
        return data
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise error_from_validation(e, prefix) from None
