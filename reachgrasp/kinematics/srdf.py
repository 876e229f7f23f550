"""Self-collision matrix of a URDF, computed as MoveIt's setup assistant does, written as a reviewable SRDF.

A link pair is disabled (not checked for self-collision) when it is

* ``Adjacent``: the two links are joined by one joint (links without collision geometry in between are skipped,
  so a link is adjacent to its nearest ancestor that has geometry);
* ``Always``: in collision in every one of ``samples`` random configurations;
* ``Never``: in collision in none of ``samples`` random configurations.

Configurations are drawn uniformly within the URDF joint limits (continuous joints and joints with no finite
limit in [-pi, pi]) for *every* movable joint, so the matrix holds for any planning group and fixed-joint values.
``DEFAULT_SAMPLES`` = 10000 is MoveIt's default sampling density. Pairs of links on the same rigid body (joined
by fixed joints only) are not listed: they never move relative to each other and are never checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from reachgrasp.kinematics.package import UrdfInfo, read_urdf

__all__ = ["DEFAULT_SAMPLES", "CollisionMatrix", "collision_matrix", "write_srdf"]

DEFAULT_SAMPLES = 10000


@dataclass(frozen=True)
class CollisionMatrix:
    """Disabled pairs ``(link1, link2, reason)`` (reason Adjacent / Always / Never), the pairs left enabled,
    the number of random configurations and the geometry used."""

    robot_name: str
    disabled: tuple[tuple[str, str, str], ...]
    enabled: tuple[tuple[str, str], ...]
    samples: int
    seed: int
    geometry: str

    def counts(self) -> dict[str, int]:
        out = {"Adjacent": 0, "Always": 0, "Never": 0}
        for _, _, r in self.disabled:
            out[r] += 1
        out["enabled"] = len(self.enabled)
        return out


def _sample_q(model: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, model.nq) configurations uniform within the joint limits (angles in [-pi, pi] where unbounded)."""
    import pinocchio as pin

    Q = np.tile(pin.neutral(model), (n, 1))
    for j in range(1, model.njoints):
        k, nq = model.idx_qs[j], model.nqs[j]
        if nq == 1:
            lo, hi = model.lowerPositionLimit[k], model.upperPositionLimit[k]
            lo = lo if math.isfinite(lo) and lo > -1e3 else -math.pi
            hi = hi if math.isfinite(hi) and hi < 1e3 else math.pi
            Q[:, k] = rng.uniform(lo, hi, n)
        elif nq == 2:  # continuous: (cos, sin)
            a = rng.uniform(-math.pi, math.pi, n)
            Q[:, k], Q[:, k + 1] = np.cos(a), np.sin(a)
    return Q


def _adjacent(info: UrdfInfo, with_geometry: set[str]) -> set[frozenset[str]]:
    parent = info.parent_of()
    out = set()
    for link in with_geometry:
        p = parent.get(link)
        while p is not None and p.parent not in with_geometry:
            p = parent.get(p.parent)
        if p is not None:
            out.add(frozenset((link, p.parent)))
    return out


def collision_matrix(
    urdf: Path,
    root: Path,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "convex_hull",
    keep_mesh: Sequence[str] = (),
) -> CollisionMatrix:
    """Sample the self-collision matrix of ``urdf`` (meshes resolved in the package ``root``).

    Args:
        samples: random configurations (>= 1).
        geometry: "convex_hull" (as robot.toml's default) or "mesh"; ``keep_mesh`` links stay meshes.
    """
    import pinocchio as pin

    from reachgrasp.kinematics.robot import _pin_call, _to_convex_hulls

    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    info = read_urdf(urdf, root)
    model = _pin_call(urdf, lambda: pin.buildModelFromUrdf(str(urdf)))
    geom = _pin_call(urdf, lambda: pin.buildGeomFromUrdf(model, str(urdf), pin.COLLISION, package_dirs=[str(root)]), info.meshes)
    if geometry == "convex_hull":
        _to_convex_hulls(geom, keep=set(keep_mesh), frames=model.frames)
    objs = list(geom.geometryObjects)
    link_of = [model.frames[o.parentFrame].name for o in objs]
    with_geometry = set(link_of)
    adjacent = _adjacent(info, with_geometry)
    # Candidate geometry pairs: different links that can move relative to each other, not adjacent.
    pair_of: list[frozenset[str]] = []
    for a in range(len(objs)):
        for b in range(a + 1, len(objs)):
            la, lb = link_of[a], link_of[b]
            if la == lb or objs[a].parentJoint == objs[b].parentJoint:
                continue
            key = frozenset((la, lb))
            if key in adjacent:
                continue
            geom.addCollisionPair(pin.CollisionPair(a, b))
            pair_of.append(key)
    link_pairs = sorted(set(pair_of), key=lambda k: tuple(sorted(k)))
    index = {k: i for i, k in enumerate(link_pairs)}
    pidx = np.array([index[k] for k in pair_of], dtype=np.int64)
    hits = np.zeros(len(link_pairs), dtype=np.int64)
    if len(pair_of):
        data, gdata = model.createData(), geom.createData()
        rng = np.random.default_rng(seed)
        Q = _sample_q(model, samples, rng)
        results = gdata.collisionResults
        for q in Q:
            pin.computeCollisions(model, data, geom, gdata, q, False)
            hit = np.fromiter((r.isCollision() for r in results), dtype=bool, count=len(pair_of))
            if hit.any():
                hits += np.bincount(pidx[hit], minlength=len(link_pairs)) > 0
    order = {link: i for i, link in enumerate(info.links)}

    def named(k: frozenset[str]) -> tuple[str, str]:
        a, b = sorted(k, key=lambda s: order.get(s, 0))
        return a, b

    disabled = [(*named(k), "Adjacent") for k in sorted(adjacent, key=lambda k: named(k))]
    enabled = []
    for k, h in zip(link_pairs, hits):
        if h == samples:
            disabled.append((*named(k), "Always"))
        elif h == 0:
            disabled.append((*named(k), "Never"))
        else:
            enabled.append(named(k))
    return CollisionMatrix(info.name or urdf.stem, tuple(disabled), tuple(enabled), samples, seed, geometry)


def write_srdf(cm: CollisionMatrix, path: Path, urdf_name: str) -> Path:
    """Write the matrix as an SRDF with a header saying how it was made and what to review."""
    c = cm.counts()
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- Generated by `reachgrasp robot init` from {urdf_name}: the self-collision matrix as MoveIt's setup",
        "     assistant computes it. A disable_collisions line means the pair is NOT checked for self-collision.",
        "       Adjacent: joined by one joint (links without collision geometry skipped): always disabled.",
        f"       Always:   in collision in all {cm.samples} random configurations (uniform within the joint limits,",
        f"                 seed {cm.seed}); Never: in collision in none of them.",
        f"     Geometry: {cm.geometry.replace('_', ' ')}s of the URDF collision meshes. Result: {c['Adjacent']} adjacent,",
        f"     {c['Always']} always, {c['Never']} never disabled; {c['enabled']} pairs stay checked.",
        "     REVIEW: a 'Never' pair that can touch in a rare posture (e.g. the wrist and the base) is missed by",
        "     sampling; delete its line to check it. An 'Always' pair usually means overlapping collision meshes.",
        "     Every link named here must exist in the URDF (loading checks it). -->",
        f"<robot name={quoteattr(cm.robot_name)}>",
    ]
    for a, b, r in cm.disabled:
        lines.append(f"  <disable_collisions link1={quoteattr(a)} link2={quoteattr(b)} reason={quoteattr(r)}/>")
    if cm.enabled:
        lines.append("  <!-- checked pairs: " + ", ".join(f"{a}/{b}" for a, b in cm.enabled) + " -->")
    lines.append("</robot>")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
