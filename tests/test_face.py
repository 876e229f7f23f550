"""The core's typed face: one validator for scene files, the CLI and Scene.from_spec; hashes; embedding; threads."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import reachgrasp as rg
from reachgrasp.cli import app
from reachgrasp.errors import ReachgraspError
from reachgrasp.evaluation.scenes import SceneFileError, parse_scene_list
from reachgrasp.models import PlanRequest, SceneSpec, validate
from reachgrasp.reachability.scene_field import sdf_cache_key

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
POSE = [0.75, 0.0, 0.8, 0, 0, 0, 1]
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}


def _spec(**kw):
    d = {"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": POSE}}
    d.update(kw)
    return d


# -- one validator: scene file, CLI and from_spec agree ----------------------------------------------------------
CASES = [
    # (scene-dict change, CLI args change, expected field, reason fragment)
    ({"object": {"mesh": "/nonexistent/m.obj", "pose": POSE}}, {"--mesh": "/nonexistent/m.obj"}, "object.mesh", "file not found"),
    ({"object": {"mesh": str(MUSTARD), "pose": [0.7, 0, 0.8]}}, {"--object-pose": "0.7 0 0.8"}, "object.pose", "expected 7 values"),
    ({"object": {"mesh": str(MUSTARD), "pose": [0.7, 0, 0.8, 0, 0, 0, 2]}}, {"--object-pose": "0.7 0 0.8 0 0 0 2"}, "object.pose", "unit quaternion"),
    ({"object": {"mesh": str(MUSTARD), "pose": [0.7, 0, 0.8, 0, 0, 0, float("nan")]}}, {"--object-pose": "0.7 0 0.8 0 0 0 nan"}, "object.pose", "finite"),
    ({"robot": "no_such_robot"}, {"--robot": "no_such_robot"}, "robot", "no_such_robot"),
    ({"embedding": "sometimes"}, {"--embedding": "sometimes"}, "embedding", "sometimes"),
]


@pytest.mark.parametrize("scene_change, cli_change, field, fragment", CASES)
def test_loader_cli_and_from_spec_reject_alike(tmp_path, scene_change, cli_change, field, fragment):
    d = _spec(**scene_change)
    with pytest.raises(ReachgraspError) as e1:
        rg.Scene.from_spec(d)
    assert e1.value.field.startswith(field) and fragment in e1.value.reason, e1.value
    entry = dict(d, name="s0")
    if field not in ("robot", "object.mesh", "object.pose", "embedding"):
        pytest.fail("table covers only these")
    with pytest.raises(SceneFileError) as e2:
        entries = parse_scene_list({"scenes": [entry]}, tmp_path)
        rg.Scene.from_spec(entries[0].spec)
    assert e2.value.field.startswith(field) and fragment in e2.value.reason, e2.value
    args = {"--robot": "fetch", "--mesh": str(MUSTARD), "--object-pose": " ".join(str(v) for v in POSE)}
    args.update(cli_change)
    r = CliRunner().invoke(app, ["plan", *[x for kv in args.items() for x in kv], "--steps", "10", "--no-progress"])
    assert r.exit_code == 2
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and fragment in line[0] and "Traceback" not in r.output


def test_scene_spec_accepts_the_three_pose_forms_alike():
    a = validate(SceneSpec, _spec())
    b = validate(SceneSpec, _spec(object={"mesh": str(MUSTARD), "pose": {"position": POSE[:3], "quaternion_xyzw": POSE[3:]}}))
    c = validate(SceneSpec, _spec(object={"mesh": str(MUSTARD), "pose": POSE[:3] + [0, 0, 0]}))
    d = validate(SceneSpec, _spec(object={"mesh": str(MUSTARD), "pose": "0.75 0 0.8 0 0 0 1"}))
    assert a.object.pose == b.object.pose == c.object.pose == d.object.pose
    near = validate(SceneSpec, _spec(object={"mesh": str(MUSTARD), "pose": POSE[:6] + [1.0005]}))
    assert math.isclose(np.linalg.norm(near.object.pose.quaternion_xyzw), 1.0, rel_tol=1e-12)


# -- canonical hashes and SDF cache keys --------------------------------------------------------------------------
def test_canonical_hash_invariances():
    obs = [TABLE, {"type": "sphere", "radius": 0.05, "pose": [0.7, 0.3, 0.8, 0, 0, 0, 1], "name": "ball"}]
    h = validate(SceneSpec, _spec(obstacles=obs)).canonical_hash()
    assert validate(SceneSpec, _spec(obstacles=obs[::-1])).canonical_hash() == h  # order
    renamed = [dict(obs[0], name="t2"), dict(obs[1], name=None)]
    assert validate(SceneSpec, _spec(obstacles=renamed)).canonical_hash() == h  # names
    noisy = [dict(TABLE, size=[0.8 + 3e-8, 1.6, 0.04]), obs[1]]
    assert validate(SceneSpec, _spec(obstacles=noisy)).canonical_hash() == h  # float noise below 1e-7
    flipped = _spec(object={"mesh": str(MUSTARD), "pose": POSE[:3] + [-0.0, -0.0, -0.0, -1.0]}, obstacles=obs)
    assert validate(SceneSpec, flipped).canonical_hash() == h  # quaternion sign, -0
    for change in (
        _spec(obstacles=[dict(TABLE, size=[0.81, 1.6, 0.04]), obs[1]]),
        _spec(obstacles=obs[:1]),
        _spec(obstacles=obs, embedding="paper"),
        _spec(obstacles=obs, robot="staubli_barrett"),
        _spec(object={"mesh": str(MUSTARD), "pose": [0.751, 0.0, 0.8, 0, 0, 0, 1]}, obstacles=obs),
    ):
        assert validate(SceneSpec, change).canonical_hash() != h


def test_sdf_cache_key_names_the_target_with_an_embedding_and_ignores_obstacle_order():
    res = rg.default_resources()
    robot = res.robot("fetch")
    base = res.base_sdf(robot)
    ball = {"type": "sphere", "radius": 0.05, "pose": [0.7, 0.3, 0.8, 0, 0, 0, 1]}
    k = sdf_cache_key(validate(SceneSpec, _spec(obstacles=[TABLE, ball], embedding="paper")), base, robot)
    assert sdf_cache_key(validate(SceneSpec, _spec(obstacles=[ball, TABLE], embedding="paper")), base, robot) == k
    other_object = _spec(object={"mesh": "x.obj", "pose": [0.6, 0.1, 0.8, 0, 0, 0, 1]}, obstacles=[TABLE], embedding="paper")
    k1 = sdf_cache_key(validate(SceneSpec, _spec(obstacles=[TABLE], embedding="paper")), base, robot)
    assert sdf_cache_key(validate(SceneSpec, other_object), base, robot) != k1  # the fallback is decided at the target
    assert sdf_cache_key(validate(SceneSpec, _spec(obstacles=[TABLE], embedding="hand")), base, robot) != k1
    none1 = sdf_cache_key(validate(SceneSpec, _spec(obstacles=[TABLE])), base, robot)
    assert none1 == sdf_cache_key(validate(SceneSpec, _spec()), base, robot)  # no embedding: obstacles do not matter


# -- the paper's embedding in plan() is the evaluation's sa-ours-embedded ---------------------------------------------
def test_plan_with_paper_embedding_equals_the_evaluation_planner():
    from reachgrasp.evaluation.harness import Backends, SceneCache, _real_plan
    from reachgrasp.evaluation.scenes import load_scene_file

    entry = next(e for e in load_scene_file(REPO / "scenes" / "fetch.toml") if e.kind == "far")
    scene_e, sdf_e, _ = SceneCache(Backends()).sdf_for(entry, "sa-ours-embedded")
    scene_e.sdf = sdf_e
    ev = _real_plan(scene_e, "sa-ours", 500, 5, 7)
    spec = entry.spec.model_copy(update={"embedding": "paper"})
    scene = rg.Scene.from_spec(spec, base_dir=entry.base_dir)
    assert scene.sdf is not scene.base_sdf and int(scene.sdf.mask.sum()) == int(sdf_e.mask.sum())
    res = rg.plan(scene, "sa-ours", steps=500, n_grasps=5, seed=7)
    assert [g.model_dump() for g in res.grasps] == [g.model_dump() for g in ev.grasps]
    assert res.embedding == scene.embedding and res.sdf_cache_key == scene.sdf_cache_key


# -- threads ------------------------------------------------------------------------------------------------------------
def test_plan_from_several_threads_on_one_scene_is_safe_and_deterministic():
    scene = rg.Scene.from_spec(_spec(obstacles=[TABLE]))
    want = rg.plan(scene, "sa-cp", steps=400, n_grasps=3, seed=1)
    out: dict[int, object] = {}
    errors: list[BaseException] = []

    def run(i: int) -> None:
        try:
            out[i] = rg.plan(scene, "sa-cp", steps=400, n_grasps=3, seed=1)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors and len(out) == 3
    for r in out.values():
        assert [g.model_dump() for g in r.grasps] == [g.model_dump() for g in want.grasps]


def test_an_object_wider_than_the_hand_says_so_when_nothing_holds(tmp_path):
    import trimesh

    trimesh.creation.box((0.12, 0.12, 0.12)).export(tmp_path / "cube.obj")  # the Fetch opens to 9.9 cm
    spec = {"robot": "fetch", "object": {"mesh": str(tmp_path / "cube.obj"), "pose": [0.7, 0.0, 0.781, 0, 0, 0, 1]},
            "obstacles": [TABLE]}
    quick = dict(steps=200, n_grasps=2, seed=0, extra_rounds=0, rescue_rounds=0, antipodal_rescue=False, reach_repair=False)
    res = rg.plan(rg.Scene.from_spec(spec), **quick)
    assert res.n_returned == 0 and "narrowest width (12.0 cm" in res.shortfall_reason
    assert "narrowest width" not in (rg.plan(rg.Scene.from_spec(_spec(obstacles=[TABLE])), **quick).shortfall_reason or "")


def test_result_is_self_describing():
    scene = rg.Scene.from_spec(_spec())
    res = rg.plan(scene, steps=300, n_grasps=2, seed=0)
    d = json.loads(res.model_dump_json())
    assert d["robot"] == "fetch" and d["base_frame"] and d["ee_frame"] and d["palm_frame"]
    assert d["units"]["quaternion"] == "xyzw" and d["version"] == rg.__version__
    assert d["object_pose"]["position"] == POSE[:3] and d["request"]["steps"] == 300
    assert d["n_requested"] == 2 and d["n_returned"] == len(d["grasps"])
    assert d["request"]["planner"] == "reachgrasp"  # the default: every grasp's arm verified by IK
    for g in d["grasps"]:
        assert g["reachability_test"] == "ik" and g["force_closure"] and g["epsilon"] > 0 and g["arm_joint_values"]
    for k in ("annealing", "closing", "total"):  # the split is measured for the verified planner too
        assert 0.0 <= d["timings"][k] <= d["timings"]["total"] + 1e-9, k
    sd = json.loads(rg.plan(scene, "sa-ours", steps=300, n_grasps=2, seed=0).model_dump_json())
    for g in sd["grasps"]:
        assert g["reachability_test"] == "sdf" and (g["epsilon"] is None) == (not g["force_closure"])


def test_plan_request_rejects_what_cannot_succeed():
    for bad, field in (({"steps": 0}, "steps"), ({"n_grasps": 0}, "n_grasps"), ({"candidates": 1, "n_grasps": 5}, "candidates"),
                       ({"planner": "x"}, "planner"), ({"pregrasp_distance": float("inf")}, "pregrasp_distance")):
        with pytest.raises(ReachgraspError) as e:
            validate(PlanRequest, bad)
        assert field in str(e.value)


def test_readme_python_example_runs(monkeypatch):
    import re

    monkeypatch.chdir(REPO)
    text = (REPO / "README.md").read_text()
    code = re.findall(r"## Python\n.*?```python\n(.*?)```", text, re.S)[0].replace("steps=10000", "steps=300")
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the project's own README
    assert ns["result"].n_returned >= 1 and len(ns["ranked"]) == ns["result"].n_returned


def test_reachgrasp_planner_returns_only_ik_verified_grasps():
    from reachgrasp.evaluation.ground_truth import grasp_ik

    scene = rg.Scene.from_spec(_spec(obstacles=[TABLE]))
    res = rg.plan(scene, "reachgrasp", steps=600, n_grasps=4, seed=2, extra_rounds=1, require_force_closure=False)
    assert res.n_returned >= 1
    for g in res.grasps:
        assert g.reachability_test == "ik" and g.reachable is True
        assert set(g.arm_joint_values) == set(scene.robot.joint_names)
    fc = [g.force_closure for g in res.grasps]
    assert fc == sorted(fc, reverse=True)  # holding grasps lead
    truth = grasp_ik(scene, res.grasps)  # the evaluation's ground truth agrees grasp by grasp
    assert all(t.success for t in truth)
    again = rg.plan(scene, "reachgrasp", steps=600, n_grasps=4, seed=2, extra_rounds=1, require_force_closure=False)
    assert [g.model_dump() for g in again.grasps] == [g.model_dump() for g in res.grasps]

    # by default only the holding ones are returned: the same search, the grasps without force closure left out
    held = rg.plan(scene, "reachgrasp", steps=600, n_grasps=4, seed=2, extra_rounds=1)
    assert all(g.force_closure for g in held.grasps)
    strip = lambda gs: [g.model_dump(exclude={"rank"}) for g in gs]  # noqa: E731
    assert strip(held.grasps) == strip([g for g in res.grasps if g.force_closure])
    assert (held.shortfall_reason is not None) == (held.n_returned < 4)


def test_reachgrasp_searches_on_only_while_no_grasp_holds(monkeypatch):
    """Rescue rounds run only when the normal rounds gave no verified grasp that holds, and stop at the first."""
    from reachgrasp.grasping import verify

    scene = rg.Scene.from_spec(_spec(obstacles=[TABLE]))
    weak_ok = {"min_epsilon": 0.0}  # any grasp that holds counts as found (the marginal ones are test_marginal's)
    found = rg.plan(scene, "reachgrasp", steps=600, n_grasps=1, seed=2, extra_rounds=0, rescue_rounds=6, **weak_ok)
    k = len(found.stats)
    assert found.n_returned == 1 and k < 7  # the rounds stop at the first round that found one
    more = rg.plan(scene, "reachgrasp", steps=600, n_grasps=1, seed=2, extra_rounds=0, rescue_rounds=9, **weak_ok)
    assert len(more.stats) == k and [g.model_dump() for g in more.grasps] == [g.model_dump() for g in found.grasps]
    if k > 1:  # the first round alone found none
        assert rg.plan(scene, "reachgrasp", steps=600, n_grasps=1, seed=2, extra_rounds=0, rescue_rounds=0,
                       antipodal_rescue=False, reach_repair=False, **weak_ok).n_returned == 0

    monkeypatch.setattr(verify.GraspVerifier, "verify_pose", lambda self, T, dofs: verify.GraspIK(False, None, "no_ik"))
    none = rg.plan(scene, "reachgrasp", steps=300, n_grasps=1, seed=2, extra_rounds=1, rescue_rounds=3)
    assert none.n_returned == 0 and len(none.stats) == 1 + 1 + 3 and none.shortfall_reason
    # a time budget stops the rescue rounds (never the normal ones) and says so
    capped = rg.plan(scene, "reachgrasp", steps=300, n_grasps=1, seed=2, extra_rounds=1, rescue_rounds=3,
                     rescue_budget_s=1e-6)  # fmt: skip
    assert capped.n_returned == 0 and len(capped.stats) == 1 + 1 and "budget" in capped.shortfall_reason


def test_scene_falls_back_where_the_paper_embedding_leaves_no_approach_and_says_so():
    from reachgrasp.evaluation.scenes import load_scene_file

    entry = next(e for e in load_scene_file(REPO / "scenes" / "fetch_tuning.toml")
                 if e.name == "012_strawberry_border_clutter7")  # fmt: skip
    spec = entry.spec.model_copy(update={"embedding": "paper"})
    res = rg.Resources()
    scene = rg.Scene.from_spec(spec, base_dir=entry.base_dir, resources=res)
    assert scene.embedding == "none" and scene.sdf is scene.base_sdf
    assert scene.embedding_fallback and "paper" in scene.embedding_fallback
    again = rg.Scene.from_spec(spec, base_dir=entry.base_dir, resources=res)  # field from the cache: choice read off it
    assert again.embedding == "none" and again.embedding_fallback and again.sdf_cache_key == scene.sdf_cache_key
    out = rg.plan(scene, steps=200, n_grasps=2, seed=0)
    assert out.embedding == "none"


def test_reachgrasp_with_the_object_mass_counts_only_grasps_that_hold_its_weight():
    """object_mass_kg: every returned grasp carries its holding weight; a light object changes nothing else, an
    object too heavy for every grasp makes the search go on through the rescue rounds and returns the too-weak
    ones strongest first, saying so."""
    scene = rg.Scene.from_spec(_spec(obstacles=[TABLE]))
    kw = dict(steps=600, n_grasps=2, seed=2, extra_rounds=1, rescue_rounds=2)
    base = rg.plan(scene, "reachgrasp", **kw)
    light = rg.plan(scene, "reachgrasp", object_mass_kg=1e-3, **kw)
    assert base.n_returned > 0 and all(g.holding_weight_n is None for g in base.grasps)
    assert all(g.holding_weight_n is not None and g.holding_weight_n >= 1e-3 * 9.81 for g in light.grasps)
    strip = lambda gs: [g.model_dump(exclude={"holding_weight_n"}) for g in gs]  # noqa: E731
    assert strip(light.grasps) == strip(base.grasps)
    heavy = rg.plan(scene, "reachgrasp", object_mass_kg=1000.0, **kw)
    assert len(heavy.stats) == 1 + 1 + 2 and heavy.n_returned > 0
    w = [g.holding_weight_n for g in heavy.grasps]
    assert all(x is not None and x < 1000.0 * 9.81 for x in w) and w == sorted(w, reverse=True)
    assert heavy.shortfall_reason and "weight" in heavy.shortfall_reason
