"""The end-to-end flow over real HTTP: upload a YCB mesh, a scene with a table and two boxes, plan, follow the
progress events, read the ranked grasps; the same scene again is an SDF cache hit (job timings and /metrics)."""

from __future__ import annotations

import json
import re

from .conftest import OBJECTS, is_problem, upload, wait_job

MESH = OBJECTS / "001_chips_can" / "mesh.obj"


def scene_body(mesh_id: str, x: float = 0.75) -> dict:
    return {
        "robot": "fetch",
        "object": {"mesh": mesh_id, "pose": {"position": [x, 0.0, 0.85], "quaternion_xyzw": [0, 0, 0, 1]}},
        "obstacles": [
            {"type": "box", "name": "table", "size": [0.6, 1.2, 0.04],
             "pose": {"position": [0.85, 0.0, 0.68], "quaternion_xyzw": [0, 0, 0, 1]}},
            {"type": "box", "size": [0.1, 0.1, 0.2], "pose": [0.8, 0.3, 0.8, 0, 0, 0, 1]},
            {"type": "box", "size": [0.1, 0.1, 0.2], "pose": [0.8, -0.3, 0.8, 0, 0, 0]},
        ],
        "embedding": "paper",
    }


def sse_events(client, job_id: str) -> list[tuple[str, dict]]:
    out, event = [], None
    with client.stream("GET", f"/v1/jobs/{job_id}/events", timeout=240) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                out.append((event, json.loads(line[6:])))
    return out


def metric(text: str, name: str, **labels: str) -> float:
    lab = ",".join(f'{k}="{v}"' for k, v in labels.items())
    m = re.search(rf"^{re.escape(name)}\{{{re.escape(lab)}\}} ([0-9.e+-]+)$", text, re.M)
    assert m, f"{name}{{{lab}}} not in /metrics"
    return float(m.group(1))


def test_end_to_end(client):
    r = upload(client, MESH)
    assert r.status_code in (200, 201), r.text
    mesh = r.json()
    assert re.fullmatch(r"[0-9a-f]{64}", mesh["mesh_id"]) and mesh["format"] == "obj" and mesh["faces"] > 0
    again = upload(client, MESH)
    assert again.status_code == 200 and again.json()["mesh_id"] == mesh["mesh_id"]
    assert client.get(f"/v1/meshes/{mesh['mesh_id']}").json()["mesh_id"] == mesh["mesh_id"]

    r = client.post("/v1/scenes", json=scene_body(mesh["mesh_id"]))
    assert r.status_code in (200, 201), r.text
    scene = r.json()
    assert scene["sdf_cached"] is False
    # the same scene with the obstacles reordered and renamed is the same scene
    body2 = scene_body(mesh["mesh_id"])
    body2["obstacles"] = body2["obstacles"][::-1]
    body2["obstacles"][0]["name"] = "other"
    r2 = client.post("/v1/scenes", json=body2)
    assert r2.status_code == 200 and r2.json()["scene_id"] == scene["scene_id"]

    plan = {"scene_id": scene["scene_id"], "request": {"steps": 600, "n_grasps": 3, "seed": 1}}
    r = client.post("/v1/plans", json=plan, headers={"Idempotency-Key": "flow-1"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" and int(r.headers["retry-after"]) >= 0
    assert job["status"] in ("queued", "running")
    same = client.post("/v1/plans", json=plan, headers={"Idempotency-Key": "flow-1"})
    assert same.status_code == 202 and same.json()["id"] == job["id"]

    events = sse_events(client, job["id"])
    assert events[-1][0] == "succeeded"
    order = ["queued", "preparing", "sdf", "annealing", "closing", "done"]
    phases = [e[1]["progress"]["phase"] for e in events if e[0] == "progress"]
    assert phases and phases == sorted(phases, key=order.index), phases  # fast phases may fall between polls
    assert [e[0] for e in events[:-1]] == ["progress"] * (len(events) - 1)

    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded" and done["attempts"] == 1 and done["error"] is None
    res = done["result"]
    assert res["robot"] == "fetch" and res["units"]["quaternion"] == "xyzw" and res["base_frame"] == "base_link"
    assert 1 <= res["n_returned"] <= 3 and len(res["grasps"]) == res["n_returned"]
    g = res["grasps"][0]
    for k in ("pose_in_object", "pose_in_base", "ee_pose", "pregrasp_pose"):
        assert len(g[k]["position"]) == 3 and len(g[k]["quaternion_xyzw"]) == 4
    t = done["timings"]
    assert t["sdf_cache_hit"] is False
    for k in ("queue_wait", "mesh_preparation", "sdf", "annealing", "closing", "plan", "total"):
        assert t[k] is not None and t[k] >= 0, k
    assert client.get(f"/v1/scenes/{scene['scene_id']}").json()["sdf_cached"] is True

    # the same scene and request again: an SDF cache hit, and the same grasps (seeded)
    r = client.post("/v1/plans", json=plan)
    assert r.status_code == 202 and r.json()["id"] != job["id"]
    second = wait_job(client, r.json()["id"])
    assert second["status"] == "succeeded", second
    assert second["timings"]["sdf_cache_hit"] is True
    assert second["result"]["grasps"] == res["grasps"]

    text = client.get("/metrics").text
    assert metric(text, "reachgrasp_sdf_cache_total", outcome="hit") >= 1
    assert metric(text, "reachgrasp_sdf_cache_total", outcome="miss") >= 1
    assert metric(text, "reachgrasp_jobs_finished_total", status="succeeded") >= 2
    assert 'reachgrasp_job_phase_seconds_count{phase="annealing"}' in text

    listed = client.get("/v1/jobs", params={"limit": 1}).json()
    assert len(listed["jobs"]) == 1 and listed["next_cursor"]
    nxt = client.get("/v1/jobs", params={"limit": 1, "cursor": listed["next_cursor"]}).json()
    assert nxt["jobs"][0]["id"] != listed["jobs"][0]["id"]

    # batch: one job per entry (an inline scene is stored as well)
    r = client.post("/v1/plans:batch", json={"plans": [
        {"scene_id": scene["scene_id"], "request": {"steps": 300, "n_grasps": 3, "seed": 5}},
        {"scene": scene_body(mesh["mesh_id"], x=0.7), "request": {"steps": 300, "n_grasps": 3}}]})
    assert r.status_code == 202, r.text
    batch = r.json()["jobs"]
    assert len(batch) == 2 and batch[0]["scene_id"] == scene["scene_id"]
    assert client.get(f"/v1/scenes/{batch[1]['scene_id']}").status_code == 200
    assert [wait_job(client, j["id"])["status"] for j in batch] == ["succeeded", "succeeded"]

    # finished: cancelling is a conflict; the idempotency key with another body is refused
    is_problem(client.delete(f"/v1/jobs/{job['id']}"), 409, "job_id")
    other = {"scene_id": scene["scene_id"], "request": {"steps": 700, "n_grasps": 3, "seed": 1}}
    is_problem(client.post("/v1/plans", json=other, headers={"Idempotency-Key": "flow-1"}), 422, "Idempotency-Key")


def test_rank_and_slice(client):
    mesh_id = upload(client, MESH).json()["mesh_id"]
    scene_id = client.post("/v1/scenes", json=scene_body(mesh_id)).json()["scene_id"]
    grasps = [{"pose_in_object": {"position": [0.0, -0.15, 0.0], "quaternion_xyzw": [0, 0, 0.7071068, 0.7071068]},
               "dofs": [0.05]},
              {"pose_in_object": [0.15, 0.0, 0.0, 0, 0, 1, 0], "dofs": [0.04]}]
    r = client.post("/v1/rank", json={"scene_id": scene_id, "grasps": grasps})
    assert r.status_code == 200, r.text
    ranked = r.json()["ranked"]
    assert sorted(x["index"] for x in ranked) == [0, 1] and [x["rank"] for x in ranked] == [0, 1]
    assert all("energy" in x and "R" in x and "ee_pose" in x for x in ranked)

    png = client.get(f"/v1/scenes/{scene_id}/reachability.png", params={"z": 0.8, "yaw": 0.0})
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
