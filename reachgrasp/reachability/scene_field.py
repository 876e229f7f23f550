"""The reachability SDF of a scene: the robot's base field with the scene's obstacles embedded, and its cache key.

Embedding modes (:data:`reachgrasp.models.EMBEDDINGS`):

* ``none``: the base field as built (the robot's static environment is already in its space).
* ``paper``: grid positions inside an obstacle grown by ``robot.config.hand_radius`` are unreachable for every
  orientation, then the SDF is regenerated (the paper's embedding; growing keeps the wrist off a table top).
* ``hand``: a cell is unreachable where the open hand, posed at that cell, collides with an obstacle.
* ``arm``: a cell is unreachable where the arm at the cell's stored IK solution collides with an obstacle (needs the
  field to come from the robot's shipped space).

Fallback (:func:`choose_embedding`): an embedding may delete every approach that exists, e.g. the paper's growth of
a box standing just in front of an object at the border of the workspace. Before embedding, the reachable cells
near the target (positions within the hand's reach plus :data:`FALLBACK_MARGIN` of the target's nearest grid
position) are counted with and without the embedding; when fewer than :data:`FALLBACK_MIN_SHARE` of them survive,
the next milder embedding of :data:`FALLBACK_CHAIN` is tried (``paper`` -> ``hand`` -> ``none``), and the scene
says which it used and why (``Scene.embedding_fallback``).

:func:`sdf_cache_key` names a scene field by what decides it: the format version, the base field's digest (mask
bits, grid, SDF parameters), the robot, the embedding and its parameters, the canonical obstacles, and, when an
embedding is applied, the fallback rule and the target's nearest grid position (where the fallback is decided).
Otherwise the target object is not part of it: scenes that differ only in the object's pose inside one grid cell,
or in its mesh, share one field.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.models import SceneSpec
    from reachgrasp.reachability.sdf import ReachabilitySDF

__all__ = ["scene_sdf", "embed_scene_obstacles", "sdf_cache_key", "field_digest", "hand_geometry_ee", "SDF_KEY_VERSION",
           "choose_embedding", "EmbeddingChoice", "FALLBACK_CHAIN", "FALLBACK_MIN_SHARE", "FALLBACK_MARGIN",
           "near_target_cells", "hand_points_of", "scene_field", "target_cell"]  # fmt: skip

SDF_KEY_VERSION = 2
"""Bumped whenever the embedding or the field generation changes what a key's field holds."""

FALLBACK_CHAIN: dict[str, tuple[str, ...]] = {"paper": ("hand", "none"), "hand": ("none",), "arm": ("none",)}
"""Embedding -> the milder ones tried, in order, when it leaves too few reachable cells near the target."""
FALLBACK_MIN_SHARE = 0.25
"""An embedding is kept when at least this share of the base field's reachable cells near the target survive it
(chosen on the tuning scenes, where the paper's embedding keeps none at the border behind a distractor)."""
FALLBACK_MARGIN = 0.05
"""Metres added to the hand's reach for the neighbourhood of the target the fallback counts cells in."""


@dataclass(frozen=True)
class EmbeddingChoice:
    """Which embedding a scene plans with, and why.

    Attributes:
        requested: the scene's ``embedding``.
        used: the embedding applied (``requested`` unless it fell back).
        near_cells: reachable cells near the target in the base field.
        kept: {embedding tried: reachable cells near the target it keeps}.
        fallback: None, or a sentence saying what was replaced by what and why.
    """

    requested: str
    used: str
    near_cells: int
    kept: dict[str, int]
    fallback: str | None = None


def field_digest(sdf: "ReachabilitySDF") -> str:
    """sha256 hex of what decides a field (:meth:`ReachabilitySDF.digest`: format version, grid, SDF parameters
    and the mask bits)."""
    return sdf.digest()


def _embedding_params(robot: "Robot", embedding: str) -> dict[str, Any]:
    if embedding == "paper":
        return {"hand_radius": round(float(robot.config.hand_radius), 6)}
    if embedding == "arm":
        return {"robot_hash": robot.hash}
    if embedding == "hand":  # robot.hash covers the URDF, meshes and fixed joints, not the [hand] model or palm
        c = robot.config
        hand = json.dumps({"hand": c.raw.get("hand"), "palm_frame": c.palm_frame}, sort_keys=True, default=str)
        return {"robot_hash": robot.hash, "hand": hashlib.sha256(hand.encode()).hexdigest()[:16]}
    return {}


def _fallback_params(emb: str) -> dict[str, Any]:
    return {"chain": list(FALLBACK_CHAIN.get(emb, ())), "min_share": FALLBACK_MIN_SHARE, "margin": FALLBACK_MARGIN}


def target_cell(grid: Any, position: Any) -> tuple[int, int, int]:
    """Index of the grid position nearest to ``position`` (base frame, m), clipped into the grid."""
    u = np.rint((np.asarray(position, dtype=np.float64)[:3] - np.asarray(grid.mins[:3])) / np.asarray(grid.steps[:3]))
    return tuple(int(np.clip(u[i], 0, grid.shape[i] - 1)) for i in range(3))  # type: ignore[return-value]


def sdf_cache_key(spec: "SceneSpec", base_sdf: "ReachabilitySDF", robot: "Robot") -> str:
    """Cache key (sha256 hex) of the field a scene plans with (module docstring)."""
    emb = spec.embedding if spec.obstacles else "none"
    doc = {
        "v": SDF_KEY_VERSION,
        "base": field_digest(base_sdf),
        "robot": robot.name,
        "embedding": emb,
        "params": _embedding_params(robot, emb),
        "obstacles": spec.canonical_obstacles() if emb != "none" else [],
    }
    if emb != "none":
        doc["fallback"] = _fallback_params(emb)
        doc["target_cell"] = list(target_cell(base_sdf.grid, spec.object.pose.position))
        for m in FALLBACK_CHAIN.get(emb, ()):
            doc["params_" + m] = _embedding_params(robot, m)
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def hand_geometry_ee(robot: "Robot") -> list[tuple[Any, NDArray[np.float64]]]:
    """The hand's collision geometry as [(coal geometry, T_ee_geom)] in the robot's ee frame.

    Convex hulls of the hand links' URDF collision meshes, with the hand open as in the robot's ``fixed_joints``
    (else fully open), moved into the ee frame (the reachability space's frame; identity for the Fetch, where
    palm = ee = wrist_roll_link).
    """
    from reachgrasp.grasping.hand import Hand

    hand = Hand.load(robot.config, with_contacts=False)
    fixed = robot.config.fixed_joints
    dofs = hand.clamp([fixed.get(d.drive, hi) for d, hi in zip(hand.config.dofs, hand.dof_upper)])
    T_ee_palm = np.eye(4)
    if robot.config.palm_frame != robot.config.ee_frame:
        q0 = np.clip(np.zeros((1, robot.n_dof)), robot.lower, robot.upper)
        T_ee = robot.fk(q0)[0]
        T_palm = robot.fk(q0, frame=robot.config.palm_frame)[0]
        T_ee_palm = np.linalg.inv(T_ee) @ T_palm
    return [(g, T_ee_palm @ T) for g, T in hand.collision_objects(dofs)]


@lru_cache(maxsize=8)
def _hand_points_cached(robot_hash: str, hand_json: str, robot: "Robot") -> Any:
    from reachgrasp.reachability.hand_sweep import hand_points_from_geometry

    return hand_points_from_geometry(hand_geometry_ee(robot))


def hand_points_of(robot: "Robot") -> Any:
    """The robot's open hand as :class:`~reachgrasp.reachability.hand_sweep.HandPoints` (ee frame), built once."""
    p = _embedding_params(robot, "hand")
    return _hand_points_cached(p["robot_hash"], p["hand"], robot)


def near_target_cells(grid: Any, position: Any, radius: float) -> NDArray[np.bool_]:
    """(nx, ny, nz) True at grid positions within ``radius`` (m) of the target's nearest grid position."""
    from reachgrasp.reachability.embedding import _grid_positions

    c = np.asarray(grid.mins[:3]) + np.asarray(grid.steps[:3]) * np.asarray(target_cell(grid, position))
    d = np.linalg.norm(_grid_positions(grid) - c, axis=1)
    return (d <= radius + 1e-9).reshape(grid.shape[:3])


def _embed_mask(mask: Any, grid: Any, robot: "Robot", obstacles: Sequence[Any], embedding: str, space: Any) -> Any:
    """``mask`` with ``obstacles`` embedded by ``embedding`` (not regenerating any field)."""
    from reachgrasp.reachability.embedding import embed_obstacles

    if embedding == "none":
        return mask
    if embedding == "paper":
        return embed_obstacles(mask, grid, obstacles, robot.config.hand_radius, mode="paper")
    if embedding == "hand":
        return embed_obstacles(mask, grid, obstacles, mode="hand", **_hand_kwargs(robot))
    if embedding == "arm":
        return embed_obstacles(mask, grid, obstacles, mode="arm", arm_collides=_arm_collides(robot, obstacles, space, grid))
    raise ReachgraspError("embedding", f"unknown embedding {embedding!r}; choose one of none, paper, hand, arm")


def _hand_kwargs(robot: "Robot") -> dict[str, Any]:
    hp = hand_points_of(robot)
    return {"hand_points": hp} if hp is not None else {"hand_geometry": hand_geometry_ee(robot)}


def _arm_collides(robot: "Robot", obstacles: Sequence[Any], space: Any, grid: Any) -> Any:
    from reachgrasp.kinematics.collision import CollisionChecker

    if space is None or space.grid != grid or getattr(space, "solution_q", None) is None or not len(space.solution_q):
        raise ReachgraspError("embedding", "'arm' needs the field of the robot's shipped space with its joint "
                                           "solutions (sdf = 'default', a space that stores them)")  # fmt: skip
    checker = CollisionChecker(robot, list(obstacles))

    def arm_collides(idx: Any) -> Any:
        return checker.env_collides(space.solution_of_cells(idx))

    return arm_collides


def choose_embedding(
    base: "ReachabilitySDF", robot: "Robot", obstacles: Sequence[Any], embedding: str, target_position: Any,
    space: Any = None,
) -> EmbeddingChoice:
    """The embedding to plan with: ``embedding`` unless it keeps too few reachable cells near the target.

    Only the cells near the target are embedded here (module docstring, "Fallback"), so this costs a small part of
    a full embedding. Deterministic.

    Args:
        base: the robot's field without the scene's obstacles.
        robot: its robot.
        obstacles: base-frame shapes.
        embedding: the requested embedding.
        target_position: (3,) the target object's position, base frame, metres.
        space: the robot's reachability space (``arm`` only).
    """
    if embedding == "none" or not obstacles:
        return EmbeddingChoice(embedding, embedding, 0, {})
    hp = hand_points_of(robot)
    reach = hp.reach if hp is not None else float(robot.config.hand_radius)
    near = near_target_cells(base.grid, target_position, reach + FALLBACK_MARGIN)
    local = base.mask & near[:, :, :, None, None, None]
    n0 = int(local.sum())
    kept: dict[str, int] = {}
    if n0 == 0:
        return EmbeddingChoice(embedding, embedding, 0, kept)
    for mode in (embedding, *FALLBACK_CHAIN.get(embedding, ())):
        try:
            kept[mode] = int(_embed_mask(local, base.grid, robot, obstacles, mode, space).sum())
        except ReachgraspError:
            if mode == embedding:
                raise
            continue  # e.g. no joint solutions for 'arm': try the next one
        if kept[mode] >= FALLBACK_MIN_SHARE * n0:
            break
    else:
        mode = "none"
    why = None
    if mode != embedding:
        why = (f"{embedding} embedding kept {kept[embedding]} of the {n0} reachable cells near the target "
               f"(< {FALLBACK_MIN_SHARE:g}); planned with {mode} ({kept.get(mode, n0)} kept)")  # fmt: skip
    return EmbeddingChoice(embedding, mode, n0, kept, why)


def embed_scene_obstacles(
    base: "ReachabilitySDF", robot: "Robot", obstacles: Sequence[Any], embedding: str, space: Any = None
) -> "ReachabilitySDF":
    """``base`` with ``obstacles`` (base frame) embedded by ``embedding`` (module docstring).

    Args:
        base: the robot's field without the scene's obstacles.
        robot: the robot the field belongs to.
        obstacles: :mod:`reachgrasp.obstacles` shapes in the base frame.
        embedding: ``none`` | ``paper`` | ``hand`` | ``arm``.
        space: the robot's reachability space (``arm`` only: its stored IK solutions).
    """
    if embedding == "none" or not obstacles:
        return base
    obstacles = list(obstacles)
    if embedding == "paper":
        return base.with_obstacles(obstacles, robot.config.hand_radius, mode="paper")
    if embedding == "hand":
        return base.with_obstacles(obstacles, mode="hand", **_hand_kwargs(robot))
    if embedding == "arm":
        return base.with_obstacles(obstacles, mode="arm", arm_collides=_arm_collides(robot, obstacles, space, base.grid))
    raise ReachgraspError("embedding", f"unknown embedding {embedding!r}; choose one of none, paper, hand, arm")


def scene_field(scene: Any, embedding: str, resources: Any = None, fallback: bool = True) -> tuple["ReachabilitySDF", EmbeddingChoice]:
    """The scene's field with its obstacles embedded (``scene.base_sdf`` or ``scene.sdf``, ``scene.obstacles``) by
    ``embedding``, or by the milder one :func:`choose_embedding` picks (``fallback=False``: always ``embedding``);
    with the choice."""
    base = getattr(scene, "base_sdf", None) or scene.sdf
    if base is None:
        raise ReachgraspError("sdf", "the scene has no reachability SDF to embed obstacles into")
    space = None
    if embedding == "arm" or (fallback and "arm" in FALLBACK_CHAIN.get(embedding, ())):
        from reachgrasp.resources import default_resources

        space = (resources or default_resources()).space(scene.robot)
    if fallback:
        choice = choose_embedding(base, scene.robot, scene.obstacles, embedding, scene.T_base_object[:3, 3], space)
    else:
        choice = EmbeddingChoice(embedding, embedding, 0, {})
    field = embed_scene_obstacles(base, scene.robot, scene.obstacles, choice.used, space)
    if field is not base:
        field.embedding_choice = choice  # type: ignore[attr-defined]
    return field, choice


def scene_sdf(scene: Any, embedding: str, resources: Any = None, fallback: bool = True) -> "ReachabilitySDF":
    """:func:`scene_field` without the choice."""
    return scene_field(scene, embedding, resources, fallback)[0]
