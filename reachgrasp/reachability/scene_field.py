"""The reachability SDF of a scene: the robot's base field with the scene's obstacles embedded, and its cache key.

Embedding modes (:data:`reachgrasp.models.EMBEDDINGS`):

* ``none``: the base field as built (the robot's static environment is already in its space).
* ``paper``: grid positions inside an obstacle grown by ``robot.config.hand_radius`` are unreachable for every
  orientation, then the SDF is regenerated (the paper's embedding; growing keeps the wrist off a table top).
* ``hand``: a cell is unreachable where the open hand, posed at that cell, collides with an obstacle.
* ``arm``: a cell is unreachable where the arm at the cell's stored IK solution collides with an obstacle (needs the
  field to come from the robot's shipped space).

Fallback (:func:`choose_embedding`): an embedding may delete every approach that exists, e.g. the paper's growth of
a box standing just in front of an object at the border of the workspace. The scene's field is therefore checked
at poses of the hand approaching the target from all directions (:func:`approach_poses`): when the embedded field is
positive at fewer than :data:`FALLBACK_MIN_SHARE` of the approaches at which the base field is positive, the next
milder embedding of :data:`FALLBACK_CHAIN` is tried (``paper`` -> ``hand`` -> ``none``), and the scene says which
it used and why (``Scene.embedding_fallback``).

:func:`sdf_cache_key` names a scene field by what decides it: the format version, the base field's digest (mask
bits, grid, SDF parameters), the robot, the embedding and its parameters, the canonical obstacles, and, when an
embedding is applied, the fallback rule and the target (mesh reference and canonical pose: the fallback is decided
at its centre of mass). :func:`field_key` names one embedding's field without any fallback (no object at
all): scenes that differ only in the object share it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:
    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.models import SceneSpec
    from reachgrasp.reachability.sdf import ReachabilitySDF

__all__ = ["scene_sdf", "scene_field", "embed_scene_obstacles", "sdf_cache_key", "field_key", "field_digest",
           "hand_geometry_ee", "hand_points_of", "SDF_KEY_VERSION", "choose_embedding", "EmbeddingChoice",
           "approach_poses", "infer_choice", "target_centre", "FALLBACK_CHAIN", "FALLBACK_MIN_SHARE"]  # fmt: skip

SDF_KEY_VERSION = 2
"""Bumped whenever the embedding or the field generation changes what a key's field holds."""

FALLBACK_CHAIN: dict[str, tuple[str, ...]] = {"paper": ("hand", "none"), "hand": ("none",), "arm": ("none",)}
"""Embedding -> the milder ones tried, in order, when it leaves too few approaches to the target."""
FALLBACK_MIN_SHARE = 0.05
"""An embedding is kept when its field is positive at no fewer than this share of the approach poses at which the
base field is positive. Chosen on the Fetch tuning scenes: behind a box at the border (``border_clutter``) the hand
embedding keeps none of them; at far poses without it, keeping 5 % or more went with as many or more reachable
grasps than no embedding."""
APPROACH_DIRECTIONS = 96
"""Approach directions (a Fibonacci sphere) of the approach poses the fallback counts."""
APPROACH_ROLLS = 4
"""Hand rolls about the approach axis per direction (evenly over pi: a half turn maps a parallel jaw onto itself)."""
APPROACH_STANDOFFS = (0.0, 0.025, 0.05)
"""Metres between the target's position and the hand's approach point, along the approach (object radii)."""


@dataclass(frozen=True)
class EmbeddingChoice:
    """Which embedding a scene plans with, and why.

    Attributes:
        requested: the scene's ``embedding``.
        used: the embedding applied (``requested`` unless it fell back).
        approaches: approach poses to the target at which the base field is positive.
        kept: {embedding tried: those of them at which its field is positive}.
        fallback: None, or a sentence saying what was replaced by what and why.
    """

    requested: str
    used: str
    approaches: int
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
    return {"chain": list(FALLBACK_CHAIN.get(emb, ())), "min_share": FALLBACK_MIN_SHARE,
            "approaches": [APPROACH_DIRECTIONS, APPROACH_ROLLS, list(APPROACH_STANDOFFS)]}  # fmt: skip


def _field_doc(spec: "SceneSpec", base_sdf: "ReachabilitySDF", robot: "Robot", emb: str) -> dict[str, Any]:
    return {
        "v": SDF_KEY_VERSION,
        "base": field_digest(base_sdf),
        "robot": robot.name,
        "embedding": emb,
        "params": _embedding_params(robot, emb),
        "obstacles": spec.canonical_obstacles() if emb != "none" else [],
    }


def _key(doc: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def field_key(spec: "SceneSpec", base_sdf: "ReachabilitySDF", robot: "Robot", embedding: str) -> str:
    """Cache key of the field of ``spec``'s obstacles embedded by ``embedding`` (no fallback; the object is no part
    of it). The key of the base field itself for ``none``."""
    return _key(_field_doc(spec, base_sdf, robot, embedding if spec.obstacles else "none"))


def sdf_cache_key(spec: "SceneSpec", base_sdf: "ReachabilitySDF", robot: "Robot") -> str:
    """Cache key (sha256 hex) of the field a scene plans with (module docstring)."""
    emb = spec.embedding if spec.obstacles else "none"
    doc = _field_doc(spec, base_sdf, robot, emb)
    if emb != "none":  # the fallback is decided at the target
        doc["fallback"] = _fallback_params(emb)
        from reachgrasp.models import canonical_pose

        doc["target"] = {"mesh": spec.object.mesh, "pose": canonical_pose(spec.object.pose)}
        for m in FALLBACK_CHAIN.get(emb, ()):
            doc["params_" + m] = _embedding_params(robot, m)
    return _key(doc)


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


def _rotation_between(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3, 3) rotations taking the unit vector ``u`` (3,) onto each unit row of ``v`` (N, 3) (Rodrigues)."""
    c = v @ u
    k = np.cross(np.broadcast_to(u, v.shape), v)
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    anti = c < -1.0 + 1e-9  # opposite: a half turn about any axis normal to u
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.eye(3) + K + (K @ K) / np.where(anti, 1.0, 1.0 + c)[:, None, None]
    if anti.any():
        n = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        n /= np.linalg.norm(n)
        R[anti] = 2.0 * np.outer(n, n) - np.eye(3)
    return R


def approach_poses(robot: "Robot", target_position: Any) -> NDArray[np.float64]:
    """(N, 4, 4) ``T_base_ee`` of the hand approaching the target position (base frame, m) from every direction.

    :data:`APPROACH_DIRECTIONS` directions x :data:`APPROACH_ROLLS` rolls x :data:`APPROACH_STANDOFFS`: the palm's
    approach direction (``[hand] approach_direction``) points at the target, its approach point (``approach_point``)
    sits the standoff short of it. Deterministic.
    """
    cfg = robot.config
    hand = cfg.raw.get("hand") or {}
    q = np.asarray(hand.get("approach_point", [0.0, 0.0, 0.0]), dtype=np.float64)
    d = np.asarray(hand.get("approach_direction", [0.0, 0.0, 1.0]), dtype=np.float64)
    d = d / np.linalg.norm(d)
    n = APPROACH_DIRECTIONS
    i = np.arange(n) + 0.5
    zc = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    a = np.stack([np.sqrt(1.0 - zc**2) * np.cos(phi), np.sqrt(1.0 - zc**2) * np.sin(phi), zc], axis=1)  # (n, 3)
    R0 = _rotation_between(d, a)  # palm approach direction -> a
    out = []
    for roll in np.arange(APPROACH_ROLLS) * (np.pi / APPROACH_ROLLS):
        Rr = _rotation_between(np.array([0.0, 0.0, 1.0]), a)
        # rotation by `roll` about a: Rr Rz(roll) Rr^T
        cz, sz = np.cos(roll), np.sin(roll)
        Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
        R = Rr @ Rz @ np.transpose(Rr, (0, 2, 1)) @ R0
        for s in APPROACH_STANDOFFS:
            T = np.tile(np.eye(4), (n, 1, 1))
            T[:, :3, :3] = R
            T[:, :3, 3] = np.asarray(target_position, dtype=np.float64)[:3] - a * s - R @ q
            out.append(T)
    T_base_palm = np.concatenate(out)
    return np.asarray(T_base_palm @ np.linalg.inv(_T_ee_palm(robot)), dtype=np.float64)


def _T_ee_palm(robot: "Robot") -> NDArray[np.float64]:
    if robot.config.palm_frame == robot.config.ee_frame:
        return np.eye(4)
    q0 = np.clip(np.zeros((1, robot.n_dof)), robot.lower, robot.upper)
    return np.asarray(np.linalg.inv(robot.fk(q0)[0]) @ robot.fk(q0, frame=robot.config.palm_frame)[0], dtype=np.float64)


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
    space: Any = None, field_of: Callable[[str], "ReachabilitySDF"] | None = None,
) -> EmbeddingChoice:
    """The embedding to plan with: ``embedding`` unless its field is positive at too few approaches to the target.

    The approach poses (:func:`approach_poses`) at which the base field is positive are counted; an embedding is
    kept when its field is positive at no fewer than :data:`FALLBACK_MIN_SHARE` of them, else the milder ones of
    :data:`FALLBACK_CHAIN` are tried in order (``none`` always keeps all). Deterministic.

    Args:
        base: the robot's field without the scene's obstacles.
        robot: its robot.
        obstacles: base-frame shapes.
        embedding: the requested embedding.
        target_position: (3,) the target object's centre (of mass), base frame, metres.
        space: the robot's reachability space (``arm`` only).
        field_of: embedding -> its field (e.g. from a cache); default :func:`embed_scene_obstacles`.
    """
    if embedding == "none" or not obstacles:
        return EmbeddingChoice(embedding, embedding, 0, {})
    if field_of is None:
        field_of = lambda m: embed_scene_obstacles(base, robot, obstacles, m, space)  # noqa: E731
    poses = approach_poses(robot, target_position)
    ok0 = np.asarray(base.query(poses)) > 0
    n0 = int(ok0.sum())
    kept: dict[str, int] = {}
    if n0 == 0:
        return EmbeddingChoice(embedding, embedding, 0, kept)
    mode = embedding
    for mode in (embedding, *FALLBACK_CHAIN.get(embedding, ())):
        if mode == "none":
            kept[mode] = n0
            break
        try:
            f = field_of(mode)
        except ReachgraspError:
            if mode == embedding:
                raise
            continue  # e.g. no joint solutions for 'arm': try the next one
        kept[mode] = int((np.asarray(f.query(poses[ok0])) > 0).sum())
        if kept[mode] >= FALLBACK_MIN_SHARE * n0:
            break
    why = None
    if mode != embedding:
        why = (f"the {embedding} embedding kept {kept[embedding]} of the {n0} reachable approaches to the target "
               f"(< {FALLBACK_MIN_SHARE:g}); planned with {mode} ({kept[mode]} kept)")  # fmt: skip
    return EmbeddingChoice(embedding, mode, n0, kept, why)


def infer_choice(
    field: "ReachabilitySDF", base: "ReachabilitySDF", robot: "Robot", obstacles: Sequence[Any], embedding: str,
    space: Any = None,
) -> EmbeddingChoice:
    """The :class:`EmbeddingChoice` a cached scene field was built by, from the field itself (a cache hit carries
    no choice): the base field's bits mean ``none``; for ``paper``, bits other than the paper embedding's mean
    ``hand``. The approach counts are not known (0, empty)."""
    if embedding == "none" or not obstacles:
        return EmbeddingChoice(embedding, embedding, 0, {})
    chain = (embedding, *FALLBACK_CHAIN.get(embedding, ()))
    if field.digest() == base.digest():
        same = bool(np.array_equal(_embed_mask(base.mask, base.grid, robot, obstacles, embedding, space), base.mask))
        used = embedding if same else "none"
    elif embedding == "paper" and "hand" in chain:
        paper = _embed_mask(base.mask, base.grid, robot, obstacles, "paper", space)
        used = "paper" if np.array_equal(paper, field.mask) else "hand"
    else:
        used = embedding
    why = None
    if used != embedding:
        why = (f"the {embedding} embedding kept fewer than {FALLBACK_MIN_SHARE:g} of the reachable approaches to the "
               f"target; planned with {used}")  # fmt: skip
    return EmbeddingChoice(embedding, used, 0, {}, why)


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


def target_centre(scene: Any) -> NDArray[np.float64]:
    """(3,) the scene's target object's centre of mass in the base frame (m); its frame origin if it has none."""
    T = np.asarray(scene.T_base_object, dtype=np.float64)
    c = getattr(scene.object, "center_of_mass", None)
    return T[:3, 3] if c is None else np.asarray(T[:3, :3] @ np.asarray(c, dtype=np.float64) + T[:3, 3])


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
    fields: dict[str, "ReachabilitySDF"] = {}

    def field_of(mode: str) -> "ReachabilitySDF":
        if mode not in fields:
            fields[mode] = embed_scene_obstacles(base, scene.robot, scene.obstacles, mode, space)
        return fields[mode]

    if fallback:
        choice = choose_embedding(base, scene.robot, scene.obstacles, embedding, target_centre(scene), space, field_of)
    else:
        choice = EmbeddingChoice(embedding, embedding, 0, {})
    field = field_of(choice.used)
    if field is not base:
        field.embedding_choice = choice  # type: ignore[attr-defined]
    return field, choice


def scene_sdf(scene: Any, embedding: str, resources: Any = None, fallback: bool = True) -> "ReachabilitySDF":
    """:func:`scene_field` without the choice."""
    return scene_field(scene, embedding, resources, fallback)[0]
