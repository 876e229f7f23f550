"""A Python SDK generated from the running service's /openapi.json with openapi-python-client, installed (into a
directory put on sys.path) and used for the end-to-end flow: method names come from the operationIds."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import time
from io import BytesIO
from pathlib import Path

import pytest

from .test_flow import MESH, scene_body

pytest.importorskip("openapi_python_client")


@pytest.fixture(scope="module")
def sdk(server, tmp_path_factory):
    """Generate, install and import ``reachgrasp_client``."""
    import httpx

    d = tmp_path_factory.mktemp("sdk")
    (d / "openapi.json").write_text(httpx.get(server.url + "/openapi.json").text)
    (d / "config.json").write_text(json.dumps({
        "project_name_override": "reachgrasp-client", "package_name_override": "reachgrasp_client",
        "content_type_overrides": {"image/png": "application/octet-stream"}}))
    gen = Path(sys.executable).with_name("openapi-python-client")
    subprocess.run([str(gen), "generate", "--path", str(d / "openapi.json"), "--output-path", str(d / "src"),
                    "--meta", "setup", "--config", str(d / "config.json")], check=True, capture_output=True)
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(d / "site"), str(d / "src")], check=True, capture_output=True)
    sys.path.insert(0, str(d / "site"))
    try:
        yield importlib.import_module("reachgrasp_client")
    finally:
        sys.path.remove(str(d / "site"))
        for name in [m for m in sys.modules if m == "reachgrasp_client" or m.startswith("reachgrasp_client.")]:
            del sys.modules[name]


def test_generated_sdk_end_to_end(server, sdk):
    from reachgrasp_client.api.meshes import get_mesh, upload_mesh
    from reachgrasp_client.api.plans import create_plan, get_job
    from reachgrasp_client.api.rank import rank_grasps
    from reachgrasp_client.api.robots import get_robot, list_robots
    from reachgrasp_client.api.scenes import create_scene, get_reachability_slice
    from reachgrasp_client.models import PlanCreate, Problem, RankBody, SceneSpec, UploadMeshForm
    from reachgrasp_client.types import File

    client = sdk.Client(base_url=server.url, timeout=__import__("httpx").Timeout(60.0))
    robots = list_robots.sync(client=client)
    assert "fetch" in [r.name for r in robots.robots]
    fetch = get_robot.sync("fetch", client=client)
    assert fetch.commercial_use is False and fetch.frames.base == "base_link"
    missing = get_robot.sync("nope", client=client)
    assert isinstance(missing, Problem) and missing.status == 404 and missing.field == "robot"

    up = upload_mesh.sync_detailed(client=client, body=UploadMeshForm(
        file=File(payload=BytesIO(MESH.read_bytes()), file_name="mesh.obj")))
    assert up.status_code in (200, 201)
    mesh_id = up.parsed.mesh_id
    assert get_mesh.sync(mesh_id, client=client).faces > 0

    body = scene_body(mesh_id)
    for ob in body["obstacles"]:  # the schema's pose form (the API also takes 6- and 7-lists)
        if isinstance(ob["pose"], list):
            ob["pose"] = {"position": ob["pose"][:3], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}
    scene = create_scene.sync(client=client, body=SceneSpec.from_dict(body))
    job = create_plan.sync(client=client, body=PlanCreate.from_dict(
        {"scene_id": scene.scene_id, "request": {"steps": 500, "n_grasps": 3, "seed": 2}}))
    deadline = time.monotonic() + 240
    while (j := get_job.sync(job.id, client=client)).status not in ("succeeded", "failed", "cancelled"):
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert j.status == "succeeded", j.error
    grasps = j.result.grasps
    assert 1 <= len(grasps) <= 3 and len(grasps[0].pose_in_base.quaternion_xyzw) == 4

    ranked = rank_grasps.sync(client=client, body=RankBody.from_dict({
        "scene_id": scene.scene_id,
        "grasps": [{"pose_in_object": g.pose_in_object.to_dict(), "pregrasp_dofs": g.pregrasp_dofs} for g in grasps]}))
    assert sorted(r.index for r in ranked.ranked) == list(range(len(grasps)))

    png = get_reachability_slice.sync_detailed(scene.scene_id, client=client, z=0.8)
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
