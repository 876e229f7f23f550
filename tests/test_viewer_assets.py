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
