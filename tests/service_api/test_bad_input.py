"""Bad input: each is a 4xx problem naming the field (and the limit), and nothing stored changes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .conftest import OBJECTS, Server, is_problem, upload
from .test_flow import scene_body

MESH = OBJECTS / "001_chips_can" / "mesh.obj"
CUBE_OBJ = b"""v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"""


def stored(data_dir: Path) -> dict[str, list[str]]:
    return {d: sorted(p.name for p in (data_dir / d).iterdir()) for d in ("meshes", "scenes", "jobs", "idempotency")}


@pytest.fixture()
def unchanged(server):
    """Asserts the test left the stored user data as it found it."""
    before = stored(server.data_dir)
    yield
    assert stored(server.data_dir) == before


def _up(client, name: str, data: bytes):
    return client.post("/v1/meshes", files={"file": (name, data, "application/octet-stream")})


@pytest.mark.parametrize("name,data", [
    ("garbage.stl", b"\x00\x01\x02 this is not a mesh" * 10),
    ("empty.obj", b""),
    ("notes.obj", b"Shopping list:\n- milk\n- eggs\n"),
    ("nan.obj", CUBE_OBJ.replace(b"v 0.05 0 0", b"v nan 0 0")),
    ("inf.obj", CUBE_OBJ.replace(b"v 0.05 0 0", b"v inf 0 0")),
    ("flat.obj", b"v 0 0 0\nv 1e-9 0 0\nv 2e-9 0 0\nf 1 2 3\n"),
    ("huge.obj", CUBE_OBJ.replace(b"0.05", b"500")),
    ("cube.txt", CUBE_OBJ),
    ("noextension", CUBE_OBJ),
])
def test_bad_meshes(client, unchanged, name, data):
    is_problem(_up(client, name, data), 422, "file")


def test_bad_scale(client, unchanged):
    r = client.post("/v1/meshes", files={"file": ("c.obj", CUBE_OBJ)}, data={"scale": "-1"})
    is_problem(r, 422, "scale")
    r = client.post("/v1/meshes", files={"file": ("c.obj", CUBE_OBJ)}, data={"scale": "nan"})
    assert r.status_code == 422


def test_missing_file_field(client, unchanged):
    is_problem(client.post("/v1/meshes", data={"scale": "1"}), 422, "file")


@pytest.fixture(scope="module")
def mesh_id(server):
    with server.client() as c:
        return upload(c, MESH).json()["mesh_id"]


@pytest.fixture(scope="module")
def scene_id(server, mesh_id):
    with server.client() as c:
        return c.post("/v1/scenes", json=_scene(mesh_id)).json()["scene_id"]


def _scene(mesh_id: str, **object_changes) -> dict:
    b = scene_body(mesh_id)
    b["object"].update(object_changes)
    return b


@pytest.mark.parametrize("pose,field", [
    ({"position": [0.75, 0, 0.85], "quaternion_xyzw": [0, 0, 0, 2]}, "object.pose.quaternion_xyzw"),
    ({"position": [0.75, 0, 0.85], "quaternion_xyzw": [0, 0, 0, 0]}, "object.pose.quaternion_xyzw"),
    ({"position": [0.75, 0, 0.85], "quaternion_xyzw": [float("nan"), 0, 0, 1]}, "object.pose.quaternion_xyzw"),
    ({"position": [float("inf"), 0, 0.85], "quaternion_xyzw": [0, 0, 0, 1]}, "object.pose.position"),
    ({"position": [0.75, 0, 0.85]}, "object.pose.quaternion_xyzw"),
    ([0.75, 0, 0.85, 0, 0], "object.pose"),
    ({"position": [5.0, 0, 0.85], "quaternion_xyzw": [0, 0, 0, 1]}, "object.pose.position"),
])
def test_bad_object_pose(client, mesh_id, unchanged, pose, field):
    body = json.dumps(_scene(mesh_id, pose=pose))  # NaN / Infinity tokens, as a careless client sends them
    r = client.post("/v1/scenes", content=body, headers={"content-type": "application/json"})
    p = is_problem(r, 422)
    assert p["field"].startswith(field), p


def test_bad_scene_references(client, mesh_id, unchanged):
    is_problem(client.post("/v1/scenes", json={**_scene(mesh_id), "robot": "r2d2"}), 422, "robot")
    is_problem(client.post("/v1/scenes", json=_scene("f" * 64)), 422, "object.mesh")
    is_problem(client.post("/v1/scenes", json=_scene("/etc/passwd")), 422, "object.mesh")
    is_problem(client.post("/v1/scenes", json={**_scene(mesh_id), "sdf": "/tmp/x.npz"}), 422, "sdf")
    bad_ob = _scene(mesh_id)
    bad_ob["obstacles"][1]["size"] = [0.1, -0.1, 0.2]
    p = is_problem(client.post("/v1/scenes", json=bad_ob), 422)
    assert p["field"].startswith("obstacles.1"), p
    is_problem(client.post("/v1/scenes", content=b"{not json", headers={"content-type": "application/json"}), 422)


def test_bad_plans(client, scene_id, unchanged):
    is_problem(client.post("/v1/plans", json={"scene_id": "0" * 64}), 422, "scene_id")
    is_problem(client.post("/v1/plans", json={}), 422)
    p = is_problem(client.post("/v1/plans", json={"scene_id": scene_id, "request": {"steps": 10**9}}), 422)
    assert p["field"] == "request.steps"
    p = is_problem(client.post("/v1/plans", json={"scene_id": scene_id, "request": {"steps": 300000}}), 422,
                   "request.steps")
    assert p["limit"] == "max_steps"
    is_problem(client.post("/v1/plans", json={"scene_id": scene_id, "request": {"n_grasps": 0}}), 422, "request.n_grasps")
    is_problem(client.post("/v1/plans", json={"scene_id": scene_id, "request": {"planner": "magic"}}), 422,
               "request.planner")
    is_problem(client.post("/v1/plans:batch", json={"plans": [{"scene_id": scene_id}] * 17}), 413, "plans")
    p = is_problem(client.post("/v1/plans:batch", json={"plans": [{"scene_id": scene_id}, {"scene_id": "0" * 64}]}),
                   422, "plans[1].scene_id")
    is_problem(client.get("/v1/jobs", params={"cursor": "../x"}), 422, "cursor")
    is_problem(client.get("/v1/jobs", params={"status": "sleeping"}), 422, "status")


def test_rank_limits(client, scene_id, unchanged):
    g = {"pose_in_object": {"position": [0, -0.15, 0], "quaternion_xyzw": [0, 0, 0, 1]}, "dofs": [0.05]}
    p = is_problem(client.post("/v1/rank", json={"scene_id": scene_id, "grasps": [g] * 10001}), 413, "grasps")
    assert p["limit"] == "max_rank_grasps"
    is_problem(client.post("/v1/rank", json={"scene_id": "0" * 64, "grasps": [g]}), 422, "scene_id")
    bad = {"pose_in_object": {"position": [0, 0, 0], "quaternion_xyzw": [0, 0, 0, 3]}, "dofs": [0.05]}
    p = is_problem(client.post("/v1/rank", json={"scene_id": scene_id, "grasps": [g, bad]}), 422)
    assert p["field"].startswith("grasps.1.pose_in_object"), p


@pytest.fixture(scope="module")
def strict_server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("strict") / "data", REACHGRASP_API_KEYS="k-one,k-two",
               REACHGRASP_MAX_UPLOAD_BYTES="4000", REACHGRASP_MAX_FACES="6").start()
    yield s
    s.stop()


def test_api_keys_and_upload_limits(strict_server):
    with strict_server.client() as c:
        assert c.get("/healthz").status_code == 200
        is_problem(c.get("/v1/robots"), 401, "Authorization")
        assert c.get("/v1/robots").headers["www-authenticate"] == "Bearer"
        is_problem(c.get("/v1/robots", headers={"Authorization": "Bearer nope"}), 403, "Authorization")
        is_problem(c.get("/metrics"), 401)
        is_problem(c.get("/openapi.json", headers={"Authorization": "Basic x"}), 401)
    with strict_server.client(headers={"Authorization": "Bearer k-two"}) as c:
        assert c.get("/v1/robots").status_code == 200
        doc = c.get("/openapi.json").json()
        assert doc["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
        before = stored(strict_server.data_dir)
        p = is_problem(upload(c, MESH), 413, "file")  # 5 KB > 4000 bytes
        assert p["limit"] == "max_upload_bytes"
        p = is_problem(_up(c, "big.stl", b"\0" * 200_000), 413, "file")  # refused from its Content-Length
        assert p["limit"] == "max_upload_bytes"
        p = is_problem(_up(c, "cube.obj", CUBE_OBJ.replace(b"f 2 3 4\n", b"f 2 3 4\nf 1 2 3\nf 1 3 4\nf 2 4 3\n")),
                       413, "file")  # 8 faces > 6
        assert p["limit"] == "max_faces"
        assert stored(strict_server.data_dir) == before
        r = _up(c, "cube.obj", CUBE_OBJ)
        assert r.status_code == 201, r.text
