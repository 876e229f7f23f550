"""The reachability SDF of a scene: the robot's base field with the scene's obstacles embedded, and its cache key.

Embedding modes (:data:`reachgrasp.models.EMBEDDINGS`):

* ``none``: the base field as built (the robot's static environment is already in its space).
* ``paper``: grid positions inside an obstacle grown by ``robot.config.hand_radius`` are unreachable for every
  orientation, then the SDF is regenerated (the paper's embedding; growing keeps the wrist off a table top).
* ``hand``: a cell is unreachable where the open hand, posed at that cell, collides with an obstacle.
* ``arm``: a cell is unreachable where the arm at the cell's stored IK solution collides with an obstacle (needs the
  field to come from the robot's shipped space).

:func:`sdf_cache_key` names a scene field by what decides it: the format version, the base field's digest (mask
bits, grid, SDF parameters), the robot, the embedding and its parameters, and the canonical obstacles. The target
object is not part of it: scenes that differ only in the object share one field.
"""

from __future__ import annotations

import hashlib
import json
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.models import SceneSpec
    from reachgrasp.reachability.sdf import ReachabilitySDF

__all__ = ["scene_sdf", "embed_scene_obstacles", "sdf_cache_key", "field_digest", "hand_geometry_ee", "SDF_KEY_VERSION"]

SDF_KEY_VERSION = 1
"""Bumped whenever the embedding or the field generation changes what a key's field holds."""


def field_digest(sdf: "ReachabilitySDF") -> str:
    """sha256 hex of what decides a field: grid, SDF parameters and the mask bits."""
    h = hashlib.sha256()
    h.update(json.dumps({"grid": sdf.grid.to_dict(), "params": sdf.params.to_dict()}, sort_keys=True).encode())
    h.update(np.packbits(np.ascontiguousarray(sdf.mask, dtype=bool).ravel()).tobytes())
    return h.hexdigest()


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
        return base.with_obstacles(obstacles, mode="hand", hand_geometry=hand_geometry_ee(robot))
    if embedding == "arm":
        from reachgrasp.kinematics.collision import CollisionChecker

        if space is None or space.grid != base.grid:
            raise ReachgraspError("embedding", "'arm' needs the field of the robot's shipped space (sdf = 'default')")
        checker = CollisionChecker(robot, obstacles)

        def arm_collides(idx: Any) -> Any:
            return checker.env_collides(space.solution_of_cells(idx))

        return base.with_obstacles(obstacles, mode="arm", arm_collides=arm_collides)
    raise ReachgraspError("embedding", f"unknown embedding {embedding!r}; choose one of none, paper, hand, arm")


def scene_sdf(scene: Any, embedding: str, resources: Any = None) -> "ReachabilitySDF":
    """The scene's field with its obstacles embedded: ``scene.base_sdf`` (or ``scene.sdf``) + ``scene.obstacles``."""
    base = getattr(scene, "base_sdf", None) or scene.sdf
    if base is None:
        raise ReachgraspError("sdf", "the scene has no reachability SDF to embed obstacles into")
    space = None
    if embedding == "arm":
        from reachgrasp.resources import default_resources

        space = (resources or default_resources()).space(scene.robot)
    return embed_scene_obstacles(base, scene.robot, scene.obstacles, embedding, space)
