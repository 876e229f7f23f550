"""Mesh input: unreadable files and degenerate targets are refused with one short MeshError; meshes from bytes
and trimesh objects; the distance field as bytes (round trip, refused when it does not match the mesh)."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
import zstandard
from typer.testing import CliRunner

from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.objects import (
    MAX_EXTENT,
    GraspObject,
    MeshError,
    MeshNotFoundError,
    load_mesh,
    mesh_digest,
    mesh_id,
)

OBJ = Path(__file__).resolve().parents[1] / "objects"


def _random_bytes(n: int = 4000) -> bytes:
    return np.random.default_rng(7).integers(0, 256, n, dtype=np.uint8).tobytes()


def _export(mesh: trimesh.Trimesh, file_type: str) -> bytes:
    return mesh.export(file_type=file_type)


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=2, radius=0.04)


@pytest.fixture(scope="module")
def small_box() -> GraspObject:
    # coarse grid: quick to build, still a real distance field
    return GraspObject(trimesh.creation.box([0.04, 0.05, 0.06]), name="box", sdf_spacing=0.005, sdf_margin=0.02)


# -- unreadable files -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "glb"])
def test_random_bytes_file_is_cannot_read(ext: str, tmp_path: Path) -> None:
    p = tmp_path / f"junk.{ext}"
    p.write_bytes(_random_bytes())
    with pytest.raises(MeshError) as e:
        GraspObject.from_file(p)
    msg = str(e.value)
    assert msg.startswith("cannot read mesh: junk.") and "\n" not in msg and len(msg) < 200, msg
    assert "module" not in msg.lower()  # not a missing optional trimesh dependency
    assert isinstance(e.value, ReachgraspError) and e.value.field == "mesh"


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "glb"])
def test_random_bytes_data_is_cannot_read(ext: str) -> None:
    with pytest.raises(MeshError, match="^cannot read mesh: "):
        GraspObject.from_bytes(_random_bytes(), ext)


def test_unsupported_format_and_missing_file(tmp_path: Path, sphere: trimesh.Trimesh) -> None:
    p = tmp_path / "s.off"
    sphere.export(p)
    with pytest.raises(MeshError, match="unsupported format 'off'"):
        GraspObject.from_file(p)
    with pytest.raises(MeshError, match="unsupported format"):
        GraspObject.from_bytes(b"solid x\nendsolid x\n", "dae")
    with pytest.raises(MeshNotFoundError) as e:
        GraspObject.from_file(tmp_path / "missing.stl")
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, ReachgraspError)
    with pytest.raises(MeshError, match="expected bytes"):
        GraspObject.from_bytes("v 0 0 0", "obj")  # type: ignore[arg-type]
    with pytest.raises(MeshError, match="scale"):
        GraspObject.from_bytes(_export(sphere, "stl"), "stl", scale=float("nan"))


def test_cli_plan_with_random_bytes_mesh(tmp_path: Path) -> None:
    from reachgrasp.cli import app

    p = tmp_path / "junk.obj"
    p.write_bytes(_random_bytes())
    r = CliRunner().invoke(app, ["plan", "--robot", "fetch", "--mesh", str(p), "--object-pose", "0.75 0 0.8 0 0 0 1",
                                 "--steps", "10", "--no-progress"])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip()
    assert err.startswith("error: --mesh:") and "cannot read mesh" in err and len(err.splitlines()) == 1, err


# -- degenerate targets -------------------------------------------------------------------------------------------
def _flat_triangle() -> trimesh.Trimesh:
    return trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]], process=False)


def _tilted_plate() -> trimesh.Trimesh:
    # all its vertices lie in the plane x + y + z = 0.1: every axis extent is large, its hull has no volume
    v = np.array([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1], [0.05, 0.05, 0.0]])
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 3, 1]], process=False)


@pytest.mark.parametrize(
    "make,needle",
    [
        (lambda: trimesh.Trimesh(), "empty"),
        (_flat_triangle, "flat"),
        (lambda: trimesh.creation.box([0.1, 0.1, 0.002]), "flat"),
        (_tilted_plate, "flat"),
        (lambda: trimesh.creation.box([0.001, 0.001, 0.001]), "flat"),
        (lambda: trimesh.creation.box([3.0, 0.1, 0.1]), "extent"),
    ],
)
def test_degenerate_targets_are_refused(make, needle: str) -> None:
    with pytest.raises(MeshError, match=needle):
        GraspObject(make(), name="m")
    with pytest.raises(MeshError, match=needle):
        GraspObject.from_trimesh(make(), name="m")


def test_flat_triangle_file_and_cli(tmp_path: Path) -> None:
    from reachgrasp.cli import app

    p = tmp_path / "tri.obj"
    p.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match="flat"):
        GraspObject.from_file(p)
    r = CliRunner().invoke(app, ["plan", "--robot", "fetch", "--mesh", str(p), "--object-pose", "0.75 0 0.8 0 0 0 1",
                                 "--steps", "10", "--no-progress"])
    assert r.exit_code == 2 and "flat" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.output


def test_non_finite_and_too_many_faces(sphere: trimesh.Trimesh) -> None:
    v = sphere.vertices.copy()
    v[3, 1] = np.inf
    with pytest.raises(MeshError, match="non-finite"):
        GraspObject(trimesh.Trimesh(v, sphere.faces, process=False))
    with pytest.raises(MeshError, match=f"{len(sphere.faces)} faces, more than the limit of 100"):
        GraspObject(sphere, max_faces=100)
    with pytest.raises(MeshError, match="more than the limit"):
        GraspObject.from_bytes(_export(sphere, "stl"), "stl", max_faces=100)
    assert GraspObject(sphere, max_faces=len(sphere.faces)).mesh is sphere
    with pytest.raises(MeshError, match="collision.*more than the limit"):
        GraspObject(trimesh.creation.box([0.05, 0.05, 0.05]), collision_mesh=sphere, max_faces=100)


def test_scale_can_bring_a_mesh_into_range(sphere: trimesh.Trimesh) -> None:
    mm = sphere.copy()
    mm.apply_scale(1000.0)  # 80 mm sphere written in millimetres
    data = _export(mm, "stl")
    with pytest.raises(MeshError, match="extent"):
        GraspObject.from_bytes(data, "stl")
    assert float(np.max(mm.extents)) > MAX_EXTENT
    o = GraspObject.from_bytes(data, "stl", scale=0.001)
    assert np.isclose(o.max_radius, 0.04, atol=1e-4)


# -- from_bytes / from_trimesh / mesh_id ---------------------------------------------------------------------
@pytest.mark.parametrize("ft", ["stl", "obj", "ply", "glb"])
def test_from_bytes_matches_from_file(ft: str, tmp_path: Path, sphere: trimesh.Trimesh) -> None:
    p = tmp_path / f"s.{ft}"
    sphere.export(p)
    a = GraspObject.from_file(p)
    b = GraspObject.from_bytes(p.read_bytes(), ft.upper(), name="s")
    assert b.name == "s" and np.isclose(b.max_radius, 0.04, atol=1e-4)
    assert mesh_digest(a.mesh) == mesh_digest(b.mesh)


def test_from_bytes_ycb_obj() -> None:
    data = (OBJ / "006_mustard_bottle" / "mesh.obj").read_bytes()
    a = GraspObject.from_file(OBJ / "006_mustard_bottle" / "mesh.obj")
    b = GraspObject.from_bytes(data, "obj", T_base_object=np.diag([1.0, 1.0, 1.0, 1.0]))
    assert mesh_digest(a.mesh) == mesh_digest(b.mesh) and np.allclose(a.center_of_mass, b.center_of_mass)


def test_from_trimesh_scene_and_type(sphere: trimesh.Trimesh) -> None:
    s = trimesh.Scene([sphere, trimesh.creation.box([0.02, 0.02, 0.02])])
    o = GraspObject.from_trimesh(s, name="two")
    assert len(o.mesh.faces) == len(sphere.faces) + 12
    with pytest.raises(MeshError, match="empty"):
        GraspObject.from_trimesh(trimesh.Scene())
    with pytest.raises(MeshError, match="expected a triangle mesh"):
        GraspObject.from_trimesh(np.zeros((3, 3)))


def test_load_mesh_paths_and_bytes(tmp_path: Path, sphere: trimesh.Trimesh) -> None:
    p = tmp_path / "s.ply"
    sphere.export(p)
    a = load_mesh(p)
    b = load_mesh(p.read_bytes(), "ply", scale=2.0)
    assert np.allclose(b.vertices, 2.0 * a.vertices)
    q = tmp_path / "s.bin"
    q.write_bytes(p.read_bytes())
    assert len(load_mesh(q, file_type="PLY").faces) == len(a.faces)  # file_type overrides the suffix
    with pytest.raises(MeshError, match="file_type is required"):
        load_mesh(p.read_bytes())
    with pytest.raises(MeshError, match="expected a path or bytes"):
        load_mesh(sphere)  # type: ignore[arg-type]
    with pytest.raises(MeshNotFoundError) as e:
        load_mesh(tmp_path / "gone.obj", field="collision_mesh")
    assert e.value.field == "collision_mesh" and "collision mesh not found" in str(e.value)


def test_mesh_id() -> None:
    data = b"solid x\nendsolid x\n"
    assert mesh_id(data) == hashlib.sha256(data).hexdigest() and len(mesh_id(b"")) == 64


# -- distance field bytes ----------------------------------------------------------------------------------------
def test_distance_field_bytes_round_trip(small_box: GraspObject) -> None:
    data = small_box.distance_field_bytes()
    assert data[:4] == b"RGDF"
    fresh = GraspObject(small_box.mesh.copy(), name="box", sdf_spacing=0.005, sdf_margin=0.02)
    o = fresh.with_distance_field_bytes(data)
    assert "distance_field" not in fresh.__dict__  # the original is untouched
    f0, f1 = small_box.distance_field, o.distance_field
    assert f1.shape == f0.shape and np.array_equal(f1.origin, f0.origin) and f1.spacing == f0.spacing
    assert np.allclose(f1.values, f0.values, atol=1e-7) and np.array_equal(f1.normals, f0.normals)
    assert np.array_equal(f1.offsets, f0.offsets)
    P = np.random.default_rng(0).uniform(-0.04, 0.04, (200, 3))
    for a, b in zip(small_box.closest_points(P), o.closest_points(P)):
        assert np.allclose(a, b, atol=1e-6)


def _header(data: bytes) -> tuple[dict, bytes]:
    n = int.from_bytes(data[4:8], "little")
    return json.loads(data[8:8 + n]), data[8 + n:]


def _with_header(h: dict, body: bytes) -> bytes:
    head = json.dumps(h).encode()
    return b"RGDF" + len(head).to_bytes(4, "little") + head + body


def test_distance_field_bytes_refused_when_not_matching(small_box: GraspObject) -> None:
    data = small_box.distance_field_bytes()
    h, body = _header(data)
    other_mesh = GraspObject(trimesh.creation.box([0.04, 0.05, 0.061]), sdf_spacing=0.005, sdf_margin=0.02)
    with pytest.raises(ReachgraspError, match="different mesh") as e:
        other_mesh.with_distance_field_bytes(data)
    assert e.value.field == "distance_field"
    other_grid = GraspObject(small_box.mesh, sdf_spacing=0.004, sdf_margin=0.02)
    with pytest.raises(ReachgraspError, match="grid"):
        other_grid.with_distance_field_bytes(data)
    zstd = zstandard.ZstdCompressor()
    cases = [
        ("bad magic", b"XXXX" + data[4:]),
        ("truncated", data[:6]),
        ("header", data[:4] + (10**6).to_bytes(4, "little") + data[8:]),
        ("JSON", data[:4] + (5).to_bytes(4, "little") + b"{not json" + data[17:]),
        ("version", _with_header({**h, "version": 99}, body)),
        ("grid", _with_header({**h, "shape": [h["shape"][0] + 1, *h["shape"][1:]]}, body)),
        ("grid", _with_header({**h, "origin": [h["origin"][0] + 1e-3, *h["origin"][1:]]}, body)),
        ("layout", _with_header({**h, "dtype": "<f8"}, body)),
        ("corrupt", _with_header(h, body[: len(body) // 2])),
        ("corrupt", _with_header(h, zstd.compress(b"\0" * 100))),  # too short
        ("corrupt", _with_header(h, body + zstd.compress(b"\0" * 100))),  # trailing data
    ]
    for needle, bad in cases:
        with pytest.raises(ReachgraspError, match=needle):
            small_box.with_distance_field_bytes(bad)
    with pytest.raises(ReachgraspError, match="expected bytes"):
        small_box.with_distance_field_bytes(io.BytesIO(data))  # type: ignore[arg-type]


def test_distance_field_bytes_refuse_non_finite_values(small_box: GraspObject) -> None:
    h, body = _header(small_box.distance_field_bytes())
    raw = bytearray(zstandard.ZstdDecompressor().stream_reader(io.BytesIO(body)).read())
    raw[0:4] = np.array([np.nan], dtype="<f4").tobytes()
    with pytest.raises(ReachgraspError, match="non-finite"):
        small_box.with_distance_field_bytes(_with_header(h, zstandard.ZstdCompressor().compress(bytes(raw))))
