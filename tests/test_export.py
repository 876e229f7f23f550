"""Scene export: the GLB holds the robot, the arm at each grasp's IK solution, object, obstacles and coloured hands."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from reachgrasp.cli import app
from reachgrasp.errors import ReachgraspError
from reachgrasp.export import COLOURS, Y_UP, arm_solutions, scene_glb
from reachgrasp.grasping.planner import plan
from reachgrasp.models import PlanRequest
from reachgrasp.scene import Scene

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}


@pytest.fixture(scope="module")
def planned():
    scene = Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]}, "obstacles": [TABLE]})
    res = plan(scene, PlanRequest(planner="sa-ours", steps=400, n_grasps=3, seed=0))  # reachable and unreachable ones
    return scene, res


def _gltf_json(glb: bytes) -> dict:
    assert glb[:4] == b"glTF"
    n = struct.unpack("<I", glb[12:16])[0]
    return json.loads(glb[20:20 + n])


def test_glb_has_every_part_named_and_the_root_turns_z_up_into_y_up(planned):
    scene, res = planned
    sols = arm_solutions(scene, res)
    glb = scene_glb(scene, res, sols)
    doc = _gltf_json(glb)
    names = {n.get("name") for n in doc["nodes"]}
    root = doc["nodes"][doc["scenes"][0]["nodes"][0]]
    assert root["name"] == "base_link"
    assert np.allclose(np.asarray(root["matrix"]).reshape(4, 4).T, Y_UP)
    assert {"robot", "object", "obstacle_00", "environment_00", "grasp_00", "grasp_01", "grasp_02"} <= names
    assert "robot/shoulder_pan_link" in names and "grasp_00/l_gripper_finger_link" in names
    for k, q in enumerate(sols):
        assert (f"arm_{k:02d}" in names) == (q is not None)
    s = trimesh.load(io.BytesIO(glb), file_type="glb")
    T_obj, _ = s.graph.get("object")
    assert np.allclose(T_obj, Y_UP @ scene.T_base_object, atol=1e-6)
    # the hands' colours follow reachability
    mats = {m["name"]: m for m in doc["materials"]}
    for g in res.grasps:
        want = "reachable" if g.reachable else "unreachable"
        node = next(n for n in doc["nodes"] if n.get("name") == f"grasp_{g.rank:02d}/gripper_link")
        mesh = doc["meshes"][node["mesh"]]
        assert doc["materials"][mesh["primitives"][0]["material"]]["name"] == want
        assert np.allclose(np.asarray(mats[want]["pbrMetallicRoughness"]["baseColorFactor"][:3]) * 255, COLOURS[want][:3], atol=1)


def test_the_arm_copy_reaches_its_grasp_and_the_hand_sits_at_the_palm(planned):
    scene, res = planned
    sols = arm_solutions(scene, res)
    assert any(q is not None for q in sols), "a short plan in front of the Fetch should have one IK-reachable grasp"
    s = trimesh.load(io.BytesIO(scene_glb(scene, res, sols)), file_type="glb")
    k = next(i for i, q in enumerate(sols) if q is not None)
    ee = scene.robot.config.ee_frame
    T, _ = s.graph.get(f"arm_{k:02d}/{ee}")
    # the Fetch's ee frame is the palm frame and the link's visual origin is the link frame
    assert np.allclose(T, Y_UP @ res.grasps[k].ee_pose.matrix(), atol=2e-3)


def test_given_arm_solutions_are_used_and_checked(planned):
    scene, res = planned
    doc = _gltf_json(scene_glb(scene, res, [None] * len(res.grasps)))
    assert not any(str(n.get("name", "")).startswith("arm_") for n in doc["nodes"])
    with pytest.raises(ReachgraspError, match="arm_solutions"):
        scene_glb(scene, res, [None])
    with pytest.raises(ReachgraspError, match=r"arm_solutions\[0\]"):
        scene_glb(scene, res, [np.zeros(3)] + [None] * (len(res.grasps) - 1))


def test_plan_cli_writes_the_glb(tmp_path):
    out = tmp_path / "scene.glb"
    r = CliRunner().invoke(app, ["plan", "--robot", "fetch", "--mesh", str(MUSTARD), "--object-pose", "0.75 0 0.8 0 0 0 1",
                                 "--planner", "sa-ours", "--steps", "300", "--n-grasps", "2", "--no-progress", "--glb", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    names = {n.get("name") for n in _gltf_json(out.read_bytes())["nodes"]}
    assert {"grasp_00", "grasp_01", "object"} <= names
    r = CliRunner().invoke(app, ["plan", "--robot", "fetch", "--mesh", str(MUSTARD), "--object-pose", "0.75 0 0.8 0 0 0 1",
                                 "--steps", "10", "--no-progress", "--glb", str(tmp_path / "missing" / "x.glb")])  # fmt: skip
    assert r.exit_code == 2 and "--glb" in r.stderr and "Traceback" not in r.output


def test_a_verified_grasp_keeps_the_planners_arm_solution(planned):
    scene, res = planned
    names = scene.robot.joint_names
    q = np.linspace(-0.3, 0.3, len(names))
    g0 = res.grasps[0].model_copy(update={"arm_joint_values": dict(zip(names, q.tolist()))})
    res2 = res.model_copy(update={"grasps": [g0, *res.grasps[1:]]})
    sols = arm_solutions(scene, res2)
    assert np.array_equal(sols[0], q)  # taken as given, not re-solved
    assert [s is None for s in sols[1:]] == [s is None for s in arm_solutions(scene, res)[1:]]
