"""The viewer's static files are complete (every module import resolves inside the package, so the page works
offline), shipped as package data, served safely, and the cross-section overlay is the SDF's slice."""

from __future__ import annotations

import fnmatch
import io
import json
import re
import tomllib
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from reachgrasp.viewer import STATIC_DIR, THREE_VERSION
from reachgrasp.viewer.overlays import reachability_slice_png, slice_values
from reachgrasp.viewer.server import ViewerServer

ROOT = Path(__file__).resolve().parents[1]


def _import_map() -> dict[str, str]:
    html = (STATIC_DIR / "index.html").read_text()
    m = re.search(r'<script type="importmap">(.*?)</script>', html, re.S)
    assert m, "index.html has an import map"
    return json.loads(m.group(1))["imports"]


def _resolve(spec: str, importer: Path, imports: dict[str, str]) -> Path:
    if spec.startswith("."):
        return (importer.parent / spec).resolve()
    for key, target in imports.items():
        if spec == key or (key.endswith("/") and spec.startswith(key)):
            return (STATIC_DIR / (target + spec[len(key):])).resolve()
    raise AssertionError(f"{importer.name}: bare import {spec!r} not in the import map (would need the internet)")


def test_every_module_import_resolves_to_a_shipped_file():
    imports = _import_map()
    todo, seen = [STATIC_DIR / "viewer.js"], set()
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        assert f.is_file() and STATIC_DIR in f.parents, f
        for spec in re.findall(r"""(?:^|\n)\s*(?:import|export)\s[^'"]*?from\s*['"]([^'"]+)['"]""", f.read_text()):
            todo.append(_resolve(spec, f, imports))
    names = {p.name for p in seen}
    assert {"viewer.js", "three.module.js", "three.core.js", "GLTFLoader.js", "OrbitControls.js"} <= names
    assert not re.search(r"https?://(?!127\.0\.0\.1)", (STATIC_DIR / "index.html").read_text()), "no remote URL in the page"
    lic = (STATIC_DIR / "vendor" / "three" / "LICENSE").read_text()
    assert "MIT" in lic and "three.js authors" in lic
    assert f"REVISION = '{THREE_VERSION.split('.')[1]}'" in (STATIC_DIR / "vendor/three/build/three.core.js").read_text()


def test_package_data_covers_every_viewer_file():
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["reachgrasp"]
    files = [p.relative_to(STATIC_DIR.parent).as_posix() for p in STATIC_DIR.rglob("*") if p.is_file()
             and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts]  # fmt: skip
    assert files
    missing = [f for f in files if not any(fnmatch.fnmatch(f, g) for g in globs)]
    assert not missing, missing


def test_server_serves_the_page_and_files_and_nothing_else():
    with ViewerServer({"a.json": b'{"x": 1}'}) as srv:
        def get(path: str) -> tuple[int, str, bytes]:
            try:
                with urllib.request.urlopen(srv.base_url + path, timeout=10) as r:
                    return r.status, r.headers["Content-Type"], r.read()
            except urllib.error.HTTPError as e:
                return e.code, "", b""

        code, ctype, body = get("/viewer/index.html")
        assert code == 200 and ctype.startswith("text/html") and b"viewer.js" in body
        assert get("/viewer/viewer.js")[1].startswith("text/javascript")
        assert get("/files/a.json") == (200, "application/json", b'{"x": 1}')
        for bad in ("/viewer/../export.py", "/viewer/%2e%2e/export.py", "/viewer/__init__.py", "/files/b.json", "/etc/passwd"):
            assert get(bad)[0] == 404, bad
        assert srv.page_url(glb="/files/s.glb", slice_extent="0,1,2,3").endswith("/viewer/index.html?glb=/files/s.glb&slice_extent=0,1,2,3")


def test_slice_is_the_best_orientation_of_the_sdf_at_that_height():
    from reachgrasp.resources import default_resources

    res = default_resources()
    sdf = res.base_sdf(res.robot("fetch"))
    v, ext = slice_values(sdf, 0.8, resolution=0.1)
    g = sdf.grid.axes()
    assert ext == (g[0][0], g[0][-1], g[1][0], g[1][-1])
    j, i = v.shape[0] // 2, v.shape[1] // 2
    x = ext[0] + (i + 0.5) * (ext[1] - ext[0]) / v.shape[1]
    y = ext[2] + (j + 0.5) * (ext[3] - ext[2]) / v.shape[0]
    R, P, Y = np.meshgrid(g[3], g[4], g[5], indexing="ij")
    poses = np.column_stack([np.full(R.size, x), np.full(R.size, y), np.full(R.size, 0.8), R.ravel(), P.ravel(), Y.ravel()])
    assert v[j, i] == pytest.approx(sdf.query(poses).max())
    assert (v > 0).any() and (v <= 0).any()  # in front of the Fetch at table height some pose is reachable
    png, ext2 = reachability_slice_png(sdf, 0.8, resolution=0.1)
    from PIL import Image

    im = Image.open(io.BytesIO(png))
    assert im.mode == "RGBA" and im.size == (v.shape[1], v.shape[0]) and ext2 == ext


def test_view_cli_serves_the_scene_and_its_slice(tmp_path):
    import subprocess
    import sys

    from reachgrasp.base_placement import BasePlacementResult

    result = tmp_path / "result.json"
    glb = tmp_path / "scene.glb"
    # a tiny but valid plan result and GLB (the page is not rendered here; the browser test does that)
    from reachgrasp.models import PlanRequest, PlanResult, Pose

    res = PlanResult(robot="fetch", base_frame="base_link", ee_frame="wrist_roll_link", palm_frame="wrist_roll_link",
                     object_mesh="m.obj", object_pose=Pose.model_validate([0.75, 0, 0.8, 0, 0, 0, 1]), planner="sa-ours",
                     request=PlanRequest(), version="0", grasps=[], n_requested=1, n_returned=0)  # fmt: skip
    result.write_text(res.model_dump_json())
    glb.write_bytes(b"glTF" + b"\0" * 16)
    placement = tmp_path / "placement.json"
    placement.write_text(json.dumps(BasePlacementResult.model_config["json_schema_extra"]["examples"][0]))  # type: ignore[index]
    p = subprocess.Popen([sys.executable, "-m", "reachgrasp", "view", str(result), "--glb", str(glb), "--placement", str(placement), "--port", "0"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = p.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("viewer: http://127.0.0.1:"), (line, p.stderr.read() if p.poll() is not None else "")  # type: ignore[union-attr]
        url = line.split()[1]
        base = url.split("/viewer/")[0]
        for path, ctype in (("/viewer/index.html", "text/html"), ("/files/scene.glb", "model/gltf-binary"),
                            ("/files/slice.png", "image/png"), ("/files/floor.png", "image/png"),
                            ("/files/result.json", "application/json")):  # fmt: skip
            with urllib.request.urlopen(base + path, timeout=10) as r:
                assert r.status == 200 and r.headers["Content-Type"].startswith(ctype), path
        assert "slice_extent=0.0000,1.1000,-1.1000,1.0000" in url and "placement=/files/placement.json" in url
    finally:
        p.terminate()
        p.wait(timeout=10)
    r = subprocess.run([sys.executable, "-m", "reachgrasp", "view", str(tmp_path / "none.json"), "--glb", str(glb)], cwd=ROOT,
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and r.stderr.strip() == f"error: RESULT: file not found: {tmp_path / 'none.json'}"
