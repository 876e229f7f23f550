"""Robots, health, readiness, the OpenAPI document and error shapes, over a real server."""

from __future__ import annotations

from .conftest import is_problem


def test_health_and_ready(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200
    body = r.json()
    assert body["ready"] and body["storage_writable"] and body["backend_reachable"] and body["runners_warm"] >= 1


def test_robots(client):
    robots = client.get("/v1/robots").json()["robots"]
    names = [r["name"] for r in robots]
    assert {"fetch", "staubli_barrett"} <= set(names)
    fetch = client.get("/v1/robots/fetch").json()
    assert fetch["commercial_use"] is False and "non-commercial" in fetch["licence"]
    assert fetch["frames"] == {"base": "base_link", "end_effector": "wrist_roll_link", "palm": "wrist_roll_link"}
    assert fetch["planning_group"]["name"] == "arm" and len(fetch["planning_group"]["joints"]) == 7
    assert fetch["hand"]["type"] == "fetch_gripper" and fetch["hand"]["eigengrasps"] == [[1.0]]
    reach = fetch["reachability"]
    assert reach["reachable"] == 101573 and reach["n_poses"] == 675840 and reach["grid"]["shape"] == [12, 22, 20, 2, 8, 8]


def test_unknown_robot_is_a_problem(client):
    is_problem(client.get("/v1/robots/nope"), 404, "robot")


def test_unknown_ids_are_problems(client):
    is_problem(client.get("/v1/meshes/" + "0" * 64), 404, "mesh_id")
    is_problem(client.get("/v1/meshes/../../etc/passwd"), 404)
    is_problem(client.get("/v1/scenes/" + "0" * 64), 404, "scene_id")
    is_problem(client.get("/v1/jobs/jdeadbeef"), 404, "job_id")
    is_problem(client.delete("/v1/jobs/j00000000000000000000000000"), 404, "job_id")
    is_problem(client.get("/v1/nothing-here"), 404)


def test_openapi_has_operation_ids_and_examples(client):
    doc = client.get("/openapi.json").json()
    assert doc["openapi"].startswith("3.1")
    ops = {op["operationId"] for p in doc["paths"].values() for op in p.values()}
    assert {"listRobots", "getRobot", "uploadMesh", "getMesh", "createScene", "getScene", "createPlan", "getJob",
            "listJobs", "cancelJob", "rankGrasps", "getReachabilitySlice", "createPlanBatch",
            "streamJobEvents"} <= ops
    assert "/metrics" not in doc["paths"]
    schemas = doc["components"]["schemas"]
    for name in ("RobotInfo", "MeshInfo", "SceneInfo", "PlanCreate", "Job", "JobList", "Problem", "RankBody",
                 "SceneSpec", "PlanRequest"):
        assert schemas[name].get("examples"), name
    assert "HTTPValidationError" not in schemas


def test_metrics_exposed(client):
    client.get("/v1/robots")
    text = client.get("/metrics").text
    assert 'reachgrasp_http_request_duration_seconds_count{method="GET",route="/v1/robots",status="200"}' in text
    assert "reachgrasp_queue_depth" in text and "reachgrasp_sdf_cache_total" in text
