"""plan() / rank() on a fake scene (parallel-jaw gripper, box object, synthetic half-facing reachability)."""

import json

import numpy as np
import pytest

from planner_fakes import make_scene, pinch_pose
from reachgrasp.obstacles import Box
from reachgrasp.planner import Grasp, Pose, plan, rank
from reachgrasp.rotations import pose6_to_matrix
from reachgrasp.scene import SceneError, parse_pose

STEPS = 1500


@pytest.fixture(scope="module")
def scene():
    table = Box((0.6, 0.8, 0.04), pose6_to_matrix([0.7, 0.0, 0.72, 0, 0, 0]))  # top at z = 0.74 (object base)
    return make_scene(obstacles=[table])


@pytest.fixture(scope="module")
def ours(scene):
    return plan(scene, "sa-ours", steps=STEPS, seed=3)


@pytest.fixture(scope="module")
def cp(scene):
    return plan(scene, "sa-cp", steps=STEPS, seed=3)


def _rigid(T):
    R = T[:3, :3]
    return np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0) and np.allclose(T[3], [0, 0, 0, 1])


def test_plan_is_deterministic(scene, ours):
    again = plan(scene, "sa-ours", steps=STEPS, seed=3)
    assert [g.to_dict() for g in again.grasps] == [g.to_dict() for g in ours.grasps]
    other = plan(scene, "sa-ours", steps=STEPS, seed=4)
    assert [g.to_dict() for g in other.grasps] != [g.to_dict() for g in ours.grasps]


def test_returned_grasps_are_sorted_collision_free_rigid(scene, ours, cp):
    for res in (ours, cp):
        assert 0 < len(res.grasps) <= 20
        E = [g.energy for g in res.grasps]
        assert E == sorted(E)
        assert [g.rank for g in res.grasps] == list(range(len(res.grasps)))
        for g in res.grasps:
            assert g.in_collision is False
            T_bp = g.pose_in_base.matrix()
            T_op = g.pose_in_object.matrix()
            assert _rigid(T_bp) and _rigid(T_op) and _rigid(g.ee_pose.matrix())
            assert np.allclose(scene.T_base_object @ T_op, T_bp, atol=1e-9)
            assert not scene.hand.in_collision(T_bp, np.array(g.dofs), scene.world)  # object, table
            assert not scene.hand.in_collision(T_bp, np.array(g.pregrasp_dofs), scene.world)
            assert np.all(np.array(g.dofs) >= scene.hand.dof_lower) and np.all(np.array(g.dofs) <= scene.hand.dof_upper)


def test_result_serialises_to_json(ours):
    d = json.loads(json.dumps(ours.to_dict()))
    g = d["grasps"][0]
    for k in ("pose_in_object", "pose_in_base", "ee_pose"):
        assert len(g[k]["position"]) == 3 and len(g[k]["quaternion"]) == 4
    for k in ("dofs", "joint_values", "amplitudes", "epsilon", "volume", "R", "energy", "in_collision"):
        assert k in g
    assert Grasp.from_dict(g).pose_in_object == ours.grasps[0].pose_in_object


def test_sa_ours_finds_more_reachable_grasps_than_sa_cp(ours, cp):
    f_ours = np.mean([g.R > 0 for g in ours.grasps])
    f_cp = np.mean([g.R > 0 for g in cp.grasps])
    assert f_ours > f_cp
    assert f_ours >= 0.8


def test_some_planned_grasps_are_force_closure(ours):
    assert any(g.epsilon > 0 for g in ours.grasps)
    assert all(g.volume >= 0 for g in ours.grasps)


def test_rank_order_matches_energies_and_filters(scene, ours):
    r = rank(scene, ours.grasps)
    assert len(r) == len(ours.grasps)
    E = [x.energy for x in r]
    assert E == sorted(E)
    rr = rank(scene, ours.grasps, reachable_only=True)
    assert all(x.R > 0 for x in rr) and len(rr) == sum(g.R > 0 for g in ours.grasps)
    # dict input (database form) gives the same scores
    dicts = [{"pose_in_object": g.pose_in_object.to_dict(), "dofs": g.dofs} for g in ours.grasps]
    assert [x.energy for x in rank(scene, dicts)] == E


def test_rank_is_batched_for_many_grasps(scene):
    rng = np.random.default_rng(0)
    N = 10_000
    T = np.repeat(pinch_pose()[None], N, axis=0)
    T[:, :3, 3] += rng.normal(scale=0.02, size=(N, 3))
    q = rng.uniform(0.0, 0.05, (N, 1))
    r = rank(scene, (T, q))
    assert len(r) == N
    assert [x.energy for x in r] == sorted(x.energy for x in r)
    from reachgrasp.energy import grasp_energy_terms

    t = grasp_energy_terms(T[:5], q[:5], scene)
    by_index = {x.index: x.energy for x in r}
    assert np.allclose([by_index[i] for i in range(5)], t.energy)


def test_parallel_chains_merge_into_one_distinct_list(scene):
    res = plan(scene, "sa-cp", steps=300, seed=1, chains=2, n_grasps=10)
    assert res.chains == 2 and len(res.stats) == 2
    assert len(res.grasps) <= 10
    assert [g.energy for g in res.grasps] == sorted(g.energy for g in res.grasps)
    again = plan(scene, "sa-cp", steps=300, seed=1, chains=2, n_grasps=10)
    assert [g.to_dict() for g in again.grasps] == [g.to_dict() for g in res.grasps]


def test_bad_arguments_are_rejected(scene):
    with pytest.raises(ValueError, match="planner"):
        plan(scene, "sa-foo", steps=10)
    with pytest.raises(ValueError, match="steps"):
        plan(scene, "sa-cp", steps=-1)
    with pytest.raises(ValueError, match="chains"):
        plan(scene, "sa-cp", steps=10, chains=0)
    with pytest.raises(ValueError, match="SDF"):
        plan(make_scene(sdf=None), "sa-ours", steps=10)
    with pytest.raises(ValueError, match=r"grasps\[0\].pose_in_object"):
        rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 0], "dofs": [0.02]}])
    with pytest.raises(ValueError, match="dofs"):
        rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 1]}])


def test_pose_parsing_errors_name_the_field():
    assert np.allclose(parse_pose("0.7 0 0.8 0 0 0 1")[:3, 3], [0.7, 0, 0.8])
    assert np.allclose(parse_pose([1, 2, 3, 0, 0, 0]), pose6_to_matrix([1, 2, 3, 0, 0, 0]))
    for bad in ("1 2 3", [0, 0, 0, 0, 0, 0, 0], [np.nan] * 7, "a b c d e f g", np.eye(4) * 2):
        with pytest.raises(SceneError, match="object.pose"):
            parse_pose(bad, "object.pose")
    assert Pose.from_matrix(parse_pose([1, 2, 3, 0, 0, 1, 1])).quaternion[2] == pytest.approx(np.sqrt(0.5))


# -- CLI: bad input -> one line naming the option, exit code 2, no traceback ------------------------------------------
@pytest.mark.parametrize(
    "args, option",
    [
        (["--robot", "fetch", "--mesh", "/nonexistent/mesh.stl", "--object-pose", "0.7 0 0.8 0 0 0 1"], "--mesh"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8"], "--object-pose"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0 0 0 0 0 0 0"], "--object-pose"),
        (["--robot", "no_such_robot", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1"], "--robot"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1", "--planner", "foo"], "--planner"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1", "--steps", "-5"], "--steps"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1", "--obstacles", "/nope.json"], "--obstacles"),
    ],
)
def test_cli_plan_rejects_bad_input(tmp_path, args, option):
    from typer.testing import CliRunner

    from reachgrasp.cli import app

    mesh = tmp_path / "m.stl"
    mesh.write_text("solid x\nendsolid x\n")
    args = [str(mesh) if a == "MESH" else a for a in args]
    r = CliRunner().invoke(app, ["plan", *args])
    assert r.exit_code == 2
    err = r.stderr if hasattr(r, "stderr") else r.output
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}")
    assert "Traceback" not in r.output


def test_cli_rank_rejects_bad_grasps_file(tmp_path):
    from typer.testing import CliRunner

    from reachgrasp.cli import app

    bad = tmp_path / "g.json"
    bad.write_text("{not json")
    r = CliRunner().invoke(app, ["rank", "--robot", "fetch", "--mesh", "x.stl", "--object-pose", "0 0 0 0 0 0 1", "--grasps", str(bad)])
    assert r.exit_code == 2 and "--grasps" in r.output
