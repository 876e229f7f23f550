"""plan() / rank() on a fake scene (parallel-jaw gripper, box object, synthetic half-facing reachability)."""

import json

import numpy as np
import pytest

from planner_fakes import make_scene, pinch_pose
from reachgrasp.obstacles import Box
from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.planner import PlanCancelled, merge_best_lists, plan, rank, run_chain
from reachgrasp.models import Grasp, PlanResult, Pose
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
    assert [g.model_dump() for g in again.grasps] == [g.model_dump() for g in ours.grasps]
    other = plan(scene, "sa-ours", steps=STEPS, seed=4)
    assert [g.model_dump() for g in other.grasps] != [g.model_dump() for g in ours.grasps]


def test_returned_grasps_are_sorted_collision_free_rigid(scene, ours, cp):
    for res in (ours, cp):
        assert 0 < len(res.grasps) <= 20
        E = [g.energy for g in res.grasps]
        # SA-Ours: SDF-reachable first; inside that, closed force closure first; then energy. SA-C&P: no R group.
        reach = [res is cp or g.R > 0 for g in res.grasps]
        fc = [g.force_closure for g in res.grasps]
        keys = [(not r, not f) for r, f in zip(reach, fc)]
        assert keys == sorted(keys)
        for k in set(keys):
            Eg = [e for e, kk in zip(E, keys) if kk == k]
            assert Eg == sorted(Eg)
        assert [g.rank for g in res.grasps] == list(range(len(res.grasps)))
        for g in res.grasps:
            assert g.force_closure == (g.epsilon is not None and g.epsilon > 0)
            T_bp = g.pose_in_base.matrix()
            T_op = g.pose_in_object.matrix()
            assert _rigid(T_bp) and _rigid(T_op) and _rigid(g.ee_pose.matrix())
            assert np.allclose(scene.T_base_object @ T_op, T_bp, atol=1e-9)
            assert not scene.hand.in_collision(T_bp, np.array(g.dofs), scene.world)  # object, table
            assert not scene.hand.in_collision(T_bp, np.array(g.pregrasp_dofs), scene.world)
            assert np.all(np.array(g.dofs) >= scene.hand.dof_lower) and np.all(np.array(g.dofs) <= scene.hand.dof_upper)


def test_volume_only_when_asked_and_the_same_grasps(scene, ours):
    assert all(g.volume is None for g in ours.grasps)
    vol = plan(scene, "sa-ours", steps=STEPS, seed=3, gws_volume=True)
    assert any(g.volume is not None and g.volume > 0 for g in vol.grasps)
    keys = ("pose_in_object", "dofs", "force_closure", "energy", "R")
    assert [[g.model_dump()[k] for k in keys] for g in vol.grasps] == [[g.model_dump()[k] for k in keys] for g in ours.grasps]
    for a, b in zip(vol.grasps, ours.grasps):  # the full hull's epsilon and the certified subset's agree
        assert (a.epsilon is None) == (b.epsilon is None) and (a.epsilon is None or a.epsilon == pytest.approx(b.epsilon, rel=1e-6))


def test_result_serialises_to_json(ours):
    d = json.loads(ours.model_dump_json())
    g = d["grasps"][0]
    for k in ("pose_in_object", "pose_in_base", "ee_pose", "pregrasp_pose", "pregrasp_ee_pose"):
        assert len(g[k]["position"]) == 3 and len(g[k]["quaternion_xyzw"]) == 4
    for k in ("dofs", "joint_values", "amplitudes", "epsilon", "volume", "R", "energy", "force_closure", "approach_direction"):
        assert k in g
    assert d["units"] == {"length": "m", "angle": "rad", "quaternion": "xyzw"} and d["n_returned"] == len(d["grasps"])
    back = PlanResult.model_validate_json(ours.model_dump_json())
    assert back == ours and Grasp.model_validate(g) == ours.grasps[0]


def test_pregrasp_is_the_palm_backed_off_along_the_approach(scene, ours):
    for g in ours.grasps:
        a = np.asarray(g.approach_direction)
        assert np.isclose(np.linalg.norm(a), 1.0)
        d = np.asarray(g.pose_in_base.position) - np.asarray(g.pregrasp_pose.position)
        assert np.allclose(d, 0.10 * a, atol=1e-9)
        assert np.allclose(g.pregrasp_pose.quaternion_xyzw, g.pose_in_base.quaternion_xyzw)
    near = plan(scene, "sa-ours", steps=300, seed=3, n_grasps=2, pregrasp_distance=0.05)
    g = near.grasps[0]
    assert np.allclose(np.asarray(g.pose_in_base.position) - g.pregrasp_pose.position, 0.05 * np.asarray(g.approach_direction))


def test_sa_ours_finds_more_reachable_grasps_than_sa_cp(ours, cp):
    f_ours = np.mean([g.R > 0 for g in ours.grasps])
    f_cp = np.mean([g.R > 0 for g in cp.grasps])
    assert f_ours > f_cp
    assert f_ours >= 0.8


def test_some_planned_grasps_are_force_closure(ours):
    assert any(g.force_closure for g in ours.grasps)
    assert all(g.epsilon is None or g.epsilon > 0 for g in ours.grasps)
    assert all(g.volume is None or g.volume >= 0 for g in ours.grasps)


def test_rank_agrees_with_plan_on_its_grasps(scene, ours):
    r = rank(scene, ours.grasps, close=True)
    by_index = {x.index: x for x in r}
    for i, g in enumerate(ours.grasps):
        x = by_index[i]
        assert x.energy == pytest.approx(g.energy, rel=1e-9, abs=1e-9)
        assert x.virtual_force_closure == g.virtual_force_closure
        assert x.force_closure == g.force_closure and x.in_collision is False
        assert (x.epsilon is None) == (g.epsilon is None) and (x.epsilon is None or x.epsilon == pytest.approx(g.epsilon))
        assert x.R == pytest.approx(g.R)


def test_rank_order_matches_energies_and_filters(scene, ours):
    r = rank(scene, ours.grasps)
    assert len(r) == len(ours.grasps)
    E = [x.energy for x in r]
    assert E == sorted(E)
    rr = rank(scene, ours.grasps, reachable_only=True)
    assert all(x.R > 0 for x in rr) and len(rr) == sum(g.R > 0 for g in ours.grasps)
    # dict input (database form) gives the same scores
    dicts = [{"pose_in_object": g.pose_in_object.model_dump(), "pregrasp_dofs": g.pregrasp_dofs} for g in ours.grasps]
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
    from reachgrasp.grasping.energy import grasp_energy_terms

    t = grasp_energy_terms(T[:5], q[:5], scene)
    by_index = {x.index: x.energy for x in r}
    assert np.allclose([by_index[i] for i in range(5)], t.energy)


def test_chains_run_by_the_caller_merge_into_one_distinct_list(scene):
    from concurrent.futures import ThreadPoolExecutor

    from reachgrasp.grasping.energy import GraspEnergy

    en = GraspEnergy.for_planner("sa-cp")
    seeds = np.random.SeedSequence(1).spawn(2)
    with ThreadPoolExecutor(1) as ex:  # the caller owns the executor; one worker: a Scene is used by one chain at a time
        results = list(ex.map(lambda s: run_chain(scene, en, 300, s, 10)[0], seeds))
    X, E = merge_best_lists([(r.states, r.energies) for r in results], results[0].states.shape[1], 60.0, 10)
    assert 0 < len(X) <= 10 and list(E) == sorted(E)
    assert len(X) >= max(len(r.states) for r in results)


def test_should_stop_and_progress(scene):
    calls = []
    res = plan(scene, "sa-cp", steps=1200, seed=0, n_grasps=3, on_progress=lambda ph, f: calls.append((ph, f)))
    phases = [c[0] for c in calls]
    assert phases[0] == "sdf" and "annealing" in phases and "closing" in phases
    ann = [f for ph, f in calls if ph == "annealing"]
    assert ann == sorted(ann) and ann[-1] == 1.0 and all(0 <= f <= 1 for _, f in calls)
    assert [f for ph, f in calls if ph == "closing"][-1] == 1.0 and res.n_returned == 3
    polls = [0]

    def stop():
        polls[0] += 1
        return polls[0] > 2

    with pytest.raises(PlanCancelled, match="stopped after"):
        plan(scene, "sa-cp", steps=5000, seed=0, should_stop=stop)
    assert polls[0] == 3  # polled before annealing and every 500 steps: stopped within 500 steps of asking


def test_candidates_fill_the_list_and_graspit_mode_keeps_energy_order(scene):
    # A best list larger than n_grasps: the hand is closed on candidates until n_grasps are collision-free.
    big = plan(scene, "sa-ours", steps=STEPS, seed=5, n_grasps=8, candidates=40)
    graspit = plan(scene, "sa-ours", steps=STEPS, seed=5, n_grasps=8, candidates=8, reachable_first=False,
                   closure_first=False)
    assert len(big.grasps) == 8
    assert len(graspit.grasps) + graspit.dropped_in_collision <= 8
    assert [g.energy for g in graspit.grasps] == sorted(g.energy for g in graspit.grasps)
    assert sum(g.R > 0 for g in big.grasps) >= sum(g.R > 0 for g in graspit.grasps)
    with pytest.raises(ReachgraspError, match="candidates"):
        plan(scene, "sa-cp", steps=10, n_grasps=5, candidates=4)


def test_bad_arguments_are_rejected(scene):
    def field(call):
        with pytest.raises(ReachgraspError) as e:
            call()
        return e.value.field

    assert field(lambda: plan(scene, "sa-foo", steps=10)) == "request.planner"
    assert field(lambda: plan(scene, "sa-cp", steps=-1)) == "request.steps"
    assert field(lambda: plan(scene, "sa-cp", steps=0)) == "request.steps"
    assert field(lambda: plan(scene, "sa-cp", steps=10, n_grasps=0)) == "request.n_grasps"
    assert field(lambda: plan(scene, "sa-cp", steps=10, chains=2)) == "request"  # parallel chains are the caller's
    assert field(lambda: plan(make_scene(sdf=None), "sa-ours", steps=10)) == "planner"
    assert field(lambda: rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 0], "dofs": [0.02]}])).startswith("grasps[0].pose_in_object")
    assert field(lambda: rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 1]}])) == "grasps[0]"
    assert field(lambda: rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 1], "dofs": [float("nan")]}])) == "grasps[0].dofs"
    assert field(lambda: rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 1], "dofs": [1e300]}])) == "grasps[0].dofs"
    assert field(lambda: rank(scene, [{"pose_in_object": [0, 0, 0, 0, 0, 0, 1], "dofs": [0.01, 0.02]}])) == "grasps[0].dofs"


def test_pose_parsing_errors_name_the_field():
    assert np.allclose(parse_pose("0.7 0 0.8 0 0 0 1")[:3, 3], [0.7, 0, 0.8])
    assert np.allclose(parse_pose([1, 2, 3, 0, 0, 0]), pose6_to_matrix([1, 2, 3, 0, 0, 0]))
    for bad in ("1 2 3", [0, 0, 0, 0, 0, 0, 0], [np.nan] * 7, "a b c d e f g", np.eye(4) * 2):
        with pytest.raises(SceneError, match="object.pose"):
            parse_pose(bad, "object.pose")
    with pytest.raises(SceneError, match="unit quaternion"):
        parse_pose([1, 2, 3, 0, 0, 1, 1], "object.pose")  # far from unit: rejected, not silently normalised
    assert Pose.from_matrix(parse_pose([1, 2, 3, 0, 0, 0.7072, 0.7072])).quaternion_xyzw[2] == pytest.approx(np.sqrt(0.5))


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
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1", "--mass", "-1"], "--mass"),
        (["--robot", "fetch", "--mesh", "MESH", "--object-pose", "0.7 0 0.8 0 0 0 1", "--preshape", "x"], "--preshape"),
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


# -- real robots and hands (Fetch gripper, Barrett hand) --------------------------------------------------------------
REPO = __import__("pathlib").Path(__file__).resolve().parents[1]
MUG = REPO / "objects" / "025_mug" / "mesh.obj"
REAL = {"fetch": [0.7, 0.0, 0.75, 0, 0, 0, 1], "staubli_barrett": [-0.6, 0.0, -0.37, 0, 0, 0, 1]}


@pytest.fixture(scope="module")
def real_scenes():
    from reachgrasp.scene import Scene

    table = {"type": "box", "size": [0.5, 0.8, 0.04], "pose": [0.75, 0.0, 0.729, 0, 0, 0]}  # top 0.02 below the mug
    out = {}
    for robot, pose in REAL.items():
        d = {"robot": robot, "object": {"mesh": str(MUG), "pose": pose}}
        if robot == "fetch":
            d["obstacles"] = [table]
        out[robot] = Scene.from_dict(d)
    return out


@pytest.mark.parametrize("robot", list(REAL))
def test_fast_collider_agrees_with_hand_in_collision(real_scenes, robot):
    from reachgrasp.grasping.hand_collider import HandCollider
    from reachgrasp.grasping.search_space import SearchSpace, states_to_poses

    sc = real_scenes[robot]
    h = sc.hand
    sp = SearchSpace.axis_angle(h.amp_lower, h.amp_upper)
    X = np.random.default_rng(0).uniform(sp.lower, sp.upper, (400, sp.n_vars))
    X[:, :3] *= 0.4  # near the object, where it matters
    T = sc.T_base_object @ states_to_poses(X, h.T_palm_approach)
    D = h.dofs_from_amplitudes(X[:, 6:])
    assert np.all(D >= h.dof_lower) and np.all(D <= h.dof_upper)
    hc = HandCollider.from_scene(sc)
    a = [h.in_collision(T[i], D[i], sc.world) for i in range(len(T))]
    b = [hc.collides(T[i], D[i]) for i in range(len(T))]
    assert a == b and 0 < sum(a) < len(a)


@pytest.mark.parametrize("robot", list(REAL))
def test_real_hand_plan_returns_collision_free_reachability_scored_grasps(real_scenes, robot):
    sc = real_scenes[robot]
    res = plan(sc, "sa-ours", steps=600, seed=1, n_grasps=8)
    again = plan(sc, "sa-ours", steps=600, seed=1, n_grasps=8)
    assert [g.model_dump() for g in res.grasps] == [g.model_dump() for g in again.grasps]
    assert len(res.grasps) > 0
    h = sc.hand
    for g in res.grasps:
        T_bp = g.pose_in_base.matrix()
        assert _rigid(T_bp) and _rigid(g.ee_pose.matrix())
        assert np.allclose(T_bp @ np.linalg.inv(sc.robot.T_ee_palm), g.ee_pose.matrix(), atol=1e-6)
        # the closed fingers rest on the surface (autograsp stops within 0.1 mm of contact); opened by 1 um
        # (far below any physical tolerance, above the rounding of the pose's quaternion) they touch nothing
        q = np.array([g.joint_values[n] for n in h.joint_names])
        J = np.arange(len(q))
        closing = np.sign(h.coupling[J, h.joint_dof] * h.close_velocity[h.joint_dof])
        assert not h.in_collision_joints(T_bp, q - 1e-6 * closing, sc.world)
        assert g.R is not None and np.isfinite(g.R)
        assert set(g.joint_values) == set(h.joint_names)
        assert np.all(np.array(g.dofs) >= h.dof_lower - 1e-9) and np.all(np.array(g.dofs) <= h.dof_upper + 1e-9)
    json.loads(res.model_dump_json())


def test_bad_meshes_are_rejected_with_the_field_named(tmp_path):
    from reachgrasp.scene import Scene

    pose = [0.7, 0, 0.75, 0, 0, 0, 1]
    empty = tmp_path / "empty.stl"
    empty.write_text("solid x\nendsolid x\n")
    huge = tmp_path / "huge.obj"
    huge.write_text("v 0 0 0\nv 1000 0 0\nv 0 1000 0\nv 0 0 1000\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    for bad in (empty, huge, nan, tmp_path / "missing.stl"):
        with pytest.raises(SceneError) as e:
            Scene.from_dict({"robot": "fetch", "object": {"mesh": str(bad), "pose": pose}}, sdf=None)
        assert e.value.field == "object.mesh"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"robot": "fetch", "object": {"mesh": str(MUG), "pose": [1, 2]}}, sdf=None)
    assert e.value.field == "object.pose"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"object": {"mesh": str(MUG), "pose": pose}}, sdf=None)
    assert e.value.field == "robot"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"robot": "fetch", "object": {"mesh": str(MUG), "pose": pose}, "obstacles": [{"type": "cube"}]}, sdf=None)
    assert e.value.field == "obstacles[0]"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"robot": "fetch", "object": {"mesh": str(MUG), "pose": [3.0, 0, 0.75, 0, 0, 0, 1]}})
    assert e.value.field == "object.pose" and "outside the robot's reachability grid" in e.value.reason


def test_cli_plan_and_rank_end_to_end(tmp_path):
    from typer.testing import CliRunner

    from reachgrasp.cli import app

    args = ["--robot", "fetch", "--mesh", str(MUG), "--object-pose", "0.7 0 0.75 0 0 0 1"]
    r = CliRunner().invoke(app, ["plan", *args, "--steps", "300", "--n-grasps", "5", "--json", "--no-progress"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["planner"] == "reachgrasp" and len(out["grasps"]) > 0  # the default
    gfile = tmp_path / "grasps.json"
    gfile.write_text(json.dumps(out))
    r2 = CliRunner().invoke(app, ["rank", *args, "--grasps", str(gfile), "--json"])
    assert r2.exit_code == 0, r2.output
    ranked = json.loads(r2.stdout.strip().splitlines()[-1])["ranked"]
    assert len(ranked) == len(out["grasps"])
    E = [x["energy"] for x in ranked]
    assert E == sorted(E)
