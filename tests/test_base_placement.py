"""Base placement: candidates scored against the reachability SDF agree with collision-free IK ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr
from typer.testing import CliRunner

from reachgrasp.base_placement import (
    BasePlacementRequest,
    PlacementContext,
    _obstacles,
    _moved,
    base_transform,
    heatmap_png,
    plan_base_placement,
    score_bases,
)
from reachgrasp.cli import app
from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.planner import plan
from reachgrasp.kinematics.ik import IKSettings, solve_ik
from reachgrasp.models import PlanRequest, validate
from reachgrasp.scene import Scene

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
OBJ_WORLD = (2.0, 1.0, 0.8, 0.6)  # x, y, z, yaw of the object in the world


def _table_world() -> list[dict]:
    """The planning scene's table (0.07 m beyond the object, top 8 cm below its origin) moved with the object, plus
    its body down to the floor (the base must stay clear of it)."""
    x, y, z, yaw = OBJ_WORLD
    T = base_transform(x, y, yaw)
    T[2, 3] = z
    out = []
    for size, dz in (((0.8, 1.6, 0.04), -0.10), ((0.7, 1.5, 0.66), -0.45)):
        p = T @ np.array([0.07, 0.0, dz, 1.0])
        out.append({"type": "box", "size": list(size), "pose": [p[0], p[1], p[2], 0.0, 0.0, yaw]})
    return out


def _T_world_object() -> np.ndarray:
    x, y, z, yaw = OBJ_WORLD
    T = base_transform(x, y, yaw)
    T[2, 3] = z
    return T


@pytest.fixture(scope="module")
def ctx():
    return PlacementContext.load("fetch")


@pytest.fixture(scope="module")
def grasps():
    """Ten grasps planned in front of the Fetch (their palm poses in the object frame carry over to any base)."""
    scene = Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]},
                             "obstacles": [{"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}]})  # fmt: skip
    res = plan(scene, PlanRequest(planner="sa-ours", steps=500, n_grasps=10, seed=1))
    GRASPS[:] = res.grasps
    return [{"pose_in_object": g.pose_in_object.model_dump()} for g in res.grasps]


GRASPS: list = []  # the planned Grasp objects (closed dofs), for the whole-robot verification


def _verified_count(ctx, base) -> int:
    """Grasps whose whole-robot collision-free IK (core verification: closed hand, obstacles, arm against the
    object) succeeds from ``base``, the scene rebuilt in that base's frame."""
    from reachgrasp.grasping.verify import verify_grasps
    from reachgrasp.models import Pose

    T_bw = np.linalg.inv(base_transform(*base))
    T_bo = T_bw @ _T_world_object()
    obstacles = []
    for ob in _table_world():
        T = T_bw @ validate(Pose, ob["pose"]).matrix()
        obstacles.append({**ob, "pose": Pose.from_matrix(T).model_dump()})
    scene = Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": Pose.from_matrix(T_bo).model_dump()},
                             "obstacles": obstacles, "sdf": None})  # fmt: skip
    moved = [g.model_copy(update={"ee_pose": Pose.from_matrix(T_bo @ g.pose_in_object.matrix() @ ctx.T_palm_ee)}) for g in GRASPS]
    return sum(r.success for r in verify_grasps(scene, moved))


def _request(grasps, **kw):
    x, y, z, yaw = OBJ_WORLD
    d = {"object_pose": [x, y, z, 0.0, 0.0, yaw], "grasps": grasps, "obstacles": _table_world()}
    d.update(kw)
    return d


def _ik_count(ctx, grasps, base) -> int:
    """Grasps with a collision-free IK solution (core IK; robot environment + the obstacles) from ``base``."""
    robot = ctx.robot
    T_bw = np.linalg.inv(base_transform(*base))
    req = validate(BasePlacementRequest, _request(grasps))
    obs = _moved(_obstacles(req.obstacles, None), T_bw)
    T = np.stack([T_bw @ _T_world_object() @ g.pose_in_object.matrix() @ ctx.T_palm_ee for g in req.grasps])
    r = solve_ik(robot, T, IKSettings(restarts=10, max_iter=100), seeds=robot.home, obstacles=list(robot.environment) + obs,
                 rng=np.random.default_rng(0))  # fmt: skip
    return int(r.success.sum())


def test_top_base_has_a_collision_free_ik_solution_and_a_far_base_has_none(ctx, grasps):
    res = plan_base_placement(_request(grasps), context=ctx)
    top = res.bases[0]
    assert top.n_reachable > 0 and top.embedded
    assert _ik_count(ctx, grasps, (top.x, top.y, top.yaw)) >= 1
    assert _verified_count(ctx, (top.x, top.y, top.yaw)) >= 1
    x, y, _, _ = OBJ_WORLD
    far = (x - 3.0, y, 0.0)  # 3 m from the object, facing it
    assert _ik_count(ctx, grasps, far) == 0
    req = validate(BasePlacementRequest, _request(grasps))
    _, n, _ = score_bases(ctx, _T_world_object(), req.grasps, np.array([far]), _obstacles(req.obstacles, None))
    assert n[0] == 0


def _planned_grasps(seed: int) -> list[dict]:
    """Ten grasps planned in front of the Fetch at ``seed`` (as the ``grasps`` fixture, which is seed 1)."""
    scene = Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]},
                             "obstacles": [{"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}]})  # fmt: skip
    return [{"pose_in_object": g.pose_in_object.model_dump()} for g in plan(scene, PlanRequest(planner="sa-ours", steps=500, n_grasps=10, seed=seed)).grasps]


def test_ranking_agrees_with_ik_ground_truth_over_random_bases(ctx, grasps):
    """50 random bases 0.3-1.3 m from the object, heading within 90 degrees of it (a random heading mostly looks
    away, where both sides say 0), footprint clear of the table: the ranking score (count, then margin) against
    the number of grasps with collision-free IK, for three planned grasp sets (one set's rank correlation varies
    with which ten grasps it holds: 0.63-0.88 over seeds 1-5)."""
    rhos = [_ranking_rho(ctx, g) for g in (grasps, _planned_grasps(2), _planned_grasps(3))]
    assert np.median(rhos) >= 0.7 and min(rhos) >= 0.5, rhos


def _ranking_rho(ctx, grasps) -> float:
    req = validate(BasePlacementRequest, _request(grasps))
    obstacles = _obstacles(req.obstacles, None)
    rng = np.random.default_rng(7)
    x0, y0, _, _ = OBJ_WORLD
    bases = []
    while len(bases) < 50:
        r, phi = rng.uniform(0.3, 1.3), rng.uniform(-math.pi, math.pi)
        bx, by = x0 + r * math.cos(phi), y0 + r * math.sin(phi)
        b = (bx, by, math.atan2(y0 - by, x0 - bx) + rng.uniform(-math.pi / 2, math.pi / 2))
        if any(ob.signed_distance(np.array([[b[0], b[1], 0.3]]))[0] < ctx.footprint_radius for ob in obstacles):
            continue  # the base would stand in the table
        bases.append(b)
    score, _, _ = score_bases(ctx, _T_world_object(), req.grasps, np.array(bases), obstacles)
    truth = [_ik_count(ctx, grasps, b) for b in bases]
    assert len(set(truth)) > 2, f"the random bases should not all agree: {truth}"
    return float(spearmanr(score, truth).statistic)


def test_returned_bases_are_spread_free_of_obstacles_and_inside_the_constraints(ctx, grasps):
    obstacles = _obstacles(validate(BasePlacementRequest, _request(grasps)).obstacles, None)
    x0, y0, _, _ = OBJ_WORLD
    res = plan_base_placement(_request(grasps, n_bases=6, nms_radius=0.4), context=ctx)
    assert len(res.bases) == 6
    xy = np.array([[b.x, b.y] for b in res.bases])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 9
    assert d.min() >= 0.4 - 1e-9
    for b in res.bases:  # footprint disc clear of the table's floor polygon
        for ob in obstacles:
            assert ob.signed_distance(np.array([[b.x, b.y, 0.3]]))[0] >= res.footprint_radius - 1e-6
    scores = [b.score for b in res.bases]
    assert scores == sorted(scores, reverse=True)
    region = {"x": [x0 - 1.2, x0 - 0.3], "y": [y0 - 1.0, y0 + 0.2]}
    res = plan_base_placement(_request(grasps, region=region, yaw_range=[-0.5, 0.5]), context=ctx)
    assert res.bases
    for b in res.bases:
        assert region["x"][0] <= b.x <= region["x"][1] and region["y"][0] <= b.y <= region["y"][1]
        assert -0.5 - 1e-9 <= b.yaw <= 0.5 + 1e-9
    h = res.heatmap
    assert len(h.counts) == h.ny and len(h.counts[0]) == h.nx and max(max(r) for r in h.counts) <= res.n_grasps
    assert heatmap_png(res)[:8] == b"\x89PNG\r\n\x1a\n" and heatmap_png(res, overlay=True)[:8] == b"\x89PNG\r\n\x1a\n"


def test_models_have_json_schemas_and_valid_examples():
    from reachgrasp.base_placement import BasePlacementResult

    for model in (BasePlacementRequest, BasePlacementResult):
        schema = model.model_json_schema()
        assert schema["examples"]
        for ex in schema["examples"]:
            model.model_validate(ex)
    json.dumps(BasePlacementRequest.model_json_schema())


def test_torso_height_only_where_a_space_exists(ctx, grasps):
    assert plan_base_placement(_request(grasps, torso_height=0.0), context=ctx).torso_height == 0.0
    with pytest.raises(ReachgraspError) as e:
        plan_base_placement(_request(grasps, torso_height=0.2), context=ctx)
    assert e.value.field == "torso_height" and "built with torso_lift_joint = 0" in e.value.reason
    with pytest.raises(ReachgraspError) as e:
        plan_base_placement(_request(grasps, region={"x": [1, 0], "y": [0, 1]}))
    assert e.value.field == "region.x"


def test_base_placement_cli(tmp_path, grasps):
    gfile = tmp_path / "grasps.json"
    gfile.write_text(json.dumps({"grasps": grasps}))
    obs = tmp_path / "obstacles.json"
    obs.write_text(json.dumps({"obstacles": _table_world()}))
    x, y, z, yaw = OBJ_WORLD
    args = ["base-placement", "--object-pose", f"{x} {y} {z} 0 0 {yaw}", "--grasps", str(gfile), "--obstacles", str(obs)]
    png = tmp_path / "heat.png"
    r = CliRunner().invoke(app, [*args, "--png", str(png), "--json", "--n-bases", "3"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert len(out["bases"]) == 3 and out["bases"][0]["n_reachable"] >= out["bases"][-1]["n_reachable"]
    assert png.read_bytes()[:4] == b"\x89PNG"
    for bad, opt in ((["--torso-height", "0.3"], "--torso-height"), (["--region", "1 2 3"], "--region"),
                     (["--yaw-step", "zero"], "--yaw-step"), (["--step", "0"], "--step")):  # fmt: skip
        r = CliRunner().invoke(app, [*args, *bad])
        assert r.exit_code == 2 and r.stderr.startswith(f"error: {opt}") and len(r.stderr.strip().splitlines()) == 1, r.stderr
