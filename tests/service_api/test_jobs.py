"""Job control: cancel a running and a queued job, the time limit, and a restarted server's memory."""

from __future__ import annotations

import time

from .conftest import OBJECTS, Backend, Server, is_problem, upload, wait_job
from .test_flow import scene_body

MESH = OBJECTS / "001_chips_can" / "mesh.obj"
LONG = {"steps": 200000, "n_grasps": 3, "seed": 0}


def _scene_id(client) -> str:
    mesh_id = upload(client, MESH).json()["mesh_id"]
    body = scene_body(mesh_id)
    body["embedding"] = "none"
    return client.post("/v1/scenes", json=body).json()["scene_id"]


def _wait_running(client, job_id: str, timeout: float = 120.0, attempts: int | None = None) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = client.get(f"/v1/jobs/{job_id}").json()
        if j["status"] == "running" and j["progress"]["phase"] == "annealing" and attempts in (None, j["attempts"]):
            return j
        assert j["status"] in ("queued", "running"), j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} never started annealing")


def test_cancel_running_and_queued(client):
    scene_id = _scene_id(client)
    running = client.post("/v1/plans", json={"scene_id": scene_id, "request": LONG}).json()
    queued = client.post("/v1/plans", json={"scene_id": scene_id, "request": LONG}).json()
    _wait_running(client, running["id"])
    # one runner: the second job waits; cancelling it is immediate
    r = client.delete(f"/v1/jobs/{queued['id']}")
    assert r.status_code == 202 and r.json()["status"] == "cancelled"
    r = client.delete(f"/v1/jobs/{running['id']}")
    assert r.status_code == 202 and r.json()["status"] in ("running", "cancelled")
    j = wait_job(client, running["id"], timeout=60)
    assert j["status"] == "cancelled" and j["result"] is None
    assert client.get(f"/v1/jobs/{queued['id']}").json()["status"] == "cancelled"
    is_problem(client.delete(f"/v1/jobs/{running['id']}"), 409, "job_id")


def test_time_limit(client):
    scene_id = _scene_id(client)
    job = client.post("/v1/plans", json={"scene_id": scene_id, "request": {**LONG, "timeout_s": 1.0}}).json()
    j = wait_job(client, job["id"], timeout=120)
    assert j["status"] == "failed", j
    err = j["error"]
    assert err["field"] == "request.timeout_s" and "time limit" in err["detail"] and err["status"] == 422
    assert j["result"] is None


def test_restarted_server_keeps_finished_jobs(tmp_path, backend):
    b = Backend(backend, tmp_path).start()
    s = Server(tmp_path / "data", **b.env).start()
    try:
        with s.client() as c:
            scene_id = _scene_id(c)
            job = c.post("/v1/plans", json={"scene_id": scene_id, "request": {"steps": 400, "n_grasps": 3}}).json()
            done = wait_job(c, job["id"])
            assert done["status"] == "succeeded", done
    finally:
        s.stop()
    try:
        s2 = Server(tmp_path / "data", **b.env).start()
        try:
            with s2.client() as c:
                again = c.get(f"/v1/jobs/{job['id']}").json()
                assert again["status"] == "succeeded"
                assert again["result"] == done["result"]
                assert again["timings"] == done["timings"]
                assert c.get(f"/v1/scenes/{scene_id}").status_code == 200
                assert [j["id"] for j in c.get("/v1/jobs").json()["jobs"]] == [job["id"]]
        finally:
            s2.stop()
    finally:
        b.stop()


def test_interrupted_and_crashed_jobs_run_again(tmp_path):
    """A job running when the server stops is run again by the next server; a runner that dies under a job is
    replaced and the job runs again (attempts count the runs, up to REACHGRASP_MAX_ATTEMPTS)."""
    import json
    import os
    import signal

    data = tmp_path / "data"
    s = Server(data, REACHGRASP_MAX_ATTEMPTS="3").start()
    try:
        with s.client() as c:
            scene_id = _scene_id(c)
            job = c.post("/v1/plans", json={"scene_id": scene_id, "request": LONG}).json()
            _wait_running(c, job["id"], attempts=1)
    finally:
        s.stop()  # graceful: the runner stops the plan at its next check, the job stays unfinished on disk
    assert json.loads((data / "jobs" / f"{job['id']}.json").read_text())["status"] in ("queued", "running")
    s2 = Server(data, REACHGRASP_MAX_ATTEMPTS="3").start()
    try:
        with s2.client() as c:
            _wait_running(c, job["id"], attempts=2)
            pid = json.loads((data / "run" / job["id"] / "progress.json").read_text())["pid"]
            os.kill(pid, signal.SIGKILL)
            _wait_running(c, job["id"], attempts=3)
            assert c.get("/readyz").status_code == 200  # the new runner is warm (it is running the job)
            assert c.delete(f"/v1/jobs/{job['id']}").status_code == 202
            assert wait_job(c, job["id"], timeout=60)["status"] == "cancelled"
    finally:
        s2.stop()
