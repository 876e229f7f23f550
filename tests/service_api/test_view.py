"""Seeing a plan and moving the robot over HTTP: the finished plan's scene as glTF, the viewer page, base placement."""

from __future__ import annotations

import io

from .conftest import is_problem, upload, wait_job
from .test_flow import MESH, scene_body


def _finished_plan(client) -> dict:
    mesh = upload(client, MESH).json()
    r = client.post("/v1/plans", json={"scene": scene_body(mesh["mesh_id"]), "request": {"steps": 400, "n_grasps": 2, "seed": 3}})
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "succeeded", job
    return job


def test_scene_glb_viewer_and_base_placement(client):
    import trimesh

    job = _finished_plan(client)
    r = client.get(f"/v1/jobs/{job['id']}/scene.glb")
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    scene = trimesh.load(io.BytesIO(r.content), file_type="glb")
    names = set(scene.graph.nodes)
    assert {"object", "grasp_00"} <= names and any(n.startswith("obstacle_") for n in names)

    r = client.get(f"/viewer/{job['id']}", follow_redirects=False)
    assert r.status_code == 307
    page = r.headers["location"]
    assert page.startswith("/viewer/static/index.html?") and "scene.glb" in page and "reachability.png" in page
    html = client.get(page)
    assert html.status_code == 200 and "viewer.js" in html.text
    assert client.get("/viewer/static/vendor/three/build/three.module.js").status_code == 200

    body = {"robot": "fetch", "job_id": job["id"], "radius": 1.0, "step": 0.2, "n_bases": 3,
            "object_pose": {"position": [2.0, 1.0, 0.85], "quaternion_xyzw": [0, 0, 0, 1]},
            "obstacles": [{"type": "box", "size": [0.6, 1.2, 0.04], "pose": [2.1, 1.0, 0.68, 0, 0, 0, 1]}]}
    r = client.post("/v1/base-placement", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["n_grasps"] == len(job["result"]["grasps"]) and 1 <= len(out["bases"]) <= 3
    png = client.post("/v1/base-placement/heatmap.png", json=body)
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"

    # the job's own base placement, in its scene's base frame, and the viewer page that shows it
    r = client.get(f"/v1/jobs/{job['id']}/base-placement")
    assert r.status_code == 200, r.text
    mine = r.json()
    assert mine["n_grasps"] == len(job["result"]["grasps"]) and mine["bases"]
    x0, x1, y0, y1 = mine["heatmap"]["extent"]
    ox, oy = job["result"]["object_pose"]["position"][:2]
    assert x0 < ox < x1 and y0 < oy < y1  # the search is centred on the object, in the base frame
    png = client.get(f"/v1/jobs/{job['id']}/base-placement/heatmap.png?overlay=true")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    page = client.get(f"/viewer/{job['id']}?base_placement=true", follow_redirects=False).headers["location"]
    assert "placement=%2Fv1%2Fjobs%2F" in page and "floor=" in page


def test_view_routes_refuse_unknown_and_unfinished_jobs(client):
    is_problem(client.get("/v1/jobs/" + "0" * 32 + "/scene.glb"), 404, "job_id")
    is_problem(client.get("/viewer/" + "0" * 32), 404, "job_id")
    body = {"robot": "fetch", "object_pose": [2.0, 1.0, 0.85, 0, 0, 0, 1]}
    is_problem(client.post("/v1/base-placement", json=body), 422, "grasps")
    mesh = upload(client, MESH).json()
    r = client.post("/v1/plans", json={"scene": scene_body(mesh["mesh_id"]), "request": {"steps": 200000, "n_grasps": 2}})
    job_id = r.json()["id"]
    try:
        is_problem(client.get(f"/v1/jobs/{job_id}/scene.glb"), 409, "job_id")
    finally:
        client.delete(f"/v1/jobs/{job_id}")
