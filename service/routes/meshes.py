"""``/v1/meshes``: content-addressed mesh uploads; the object distance field is prepared by a runner."""

from __future__ import annotations

import hashlib
import io
import math
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, Response, UploadFile
from starlette.concurrency import run_in_threadpool

from ..problems import ApiProblem, problem_responses
from ..schemas import MeshInfo
from ..state import AppState, get_state
from ..storage import HEX64, MESH_EXTS

router = APIRouter(prefix="/v1/meshes", tags=["meshes"])

_CHUNK = 1 << 20
_LINKS = {"GetMesh": {"operationId": "getMesh", "parameters": {"mesh_id": "$response.body#/mesh_id"}}}


def mesh_id_of(data: bytes, scale: float) -> str:
    """sha256 hex of the bytes (scale 1, the core's ``mesh_id``), else of the bytes followed by ``\\0scale=<repr>``."""
    from reachgrasp.grasping.objects import mesh_id

    if scale == 1.0:
        return mesh_id(data)
    return hashlib.sha256(data + b"\0scale=" + repr(float(scale)).encode()).hexdigest()


def _raw_vertices_finite(data: bytes, fmt: str) -> bool:
    """trimesh's processing (which the core's reader uses) drops non-finite vertices silently; look first."""
    import numpy as np
    import trimesh

    try:
        raw = trimesh.load(io.BytesIO(data), file_type=fmt, force="mesh", process=False)
    except Exception:  # noqa: BLE001 - unreadable files are reported by the core's reader
        return True
    return not isinstance(raw, trimesh.Trimesh) or bool(np.all(np.isfinite(raw.vertices)))


def _inspect(data: bytes, fmt: str, scale: float, max_faces: int) -> dict[str, Any]:
    """Read and validate with the core (422 naming ``file``); more faces than the limit is a 413."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.grasping.objects import GraspObject, load_mesh

    try:
        if not _raw_vertices_finite(data, fmt):
            raise ReachgraspError("file", "the mesh has non-finite vertex coordinates (NaN or infinity)")
        mesh = load_mesh(data, fmt, scale, field="file")
        if len(mesh.faces) > max_faces:
            raise ApiProblem(413, f"file: {len(mesh.faces)} faces exceed the limit of {max_faces} "
                                  "(REACHGRASP_MAX_FACES)", "file", limit="max_faces")
        GraspObject.from_trimesh(mesh, name="upload", max_faces=max_faces)
    except ReachgraspError as e:
        raise ApiProblem(422, f"file: {e.reason}", "file") from None
    return {"vertices": int(len(mesh.vertices)), "faces": int(len(mesh.faces)),
            "extents": [float(v) for v in mesh.extents], "watertight": bool(mesh.is_watertight)}


def _info(state: AppState, meta: dict[str, Any]) -> MeshInfo:
    prepared = state.storage.object_field_path(meta["mesh_id"]).is_file()
    return MeshInfo.model_validate({**meta, "prepared": prepared})


@router.post("", operation_id="uploadMesh", response_model=MeshInfo, status_code=201,
             summary="Upload a mesh (STL, OBJ, PLY, GLB)",
             responses={201: {"links": _LINKS}, 200: {"model": MeshInfo, "description": "The mesh was already stored",
                                                      "links": _LINKS},
                        **problem_responses(400, 413, 422)})
async def upload_mesh(
    response: Response,
    file: Annotated[UploadFile, File(description="the mesh file; its name's extension gives the format")],
    scale: Annotated[float, Form(gt=0, le=1000, description="multiplies the coordinates to give metres (e.g. 0.001 for mm)")] = 1.0,
    state: AppState = Depends(get_state),
) -> MeshInfo:
    """Store a mesh under ``mesh_id`` = sha256 of its bytes (``201``; ``200`` if already stored) and start
    preparing its distance field (``prepared`` turns true when done, ~5 s of CPU for 16K faces)."""
    if not math.isfinite(scale):
        raise ApiProblem(422, "scale: must be a finite number > 0", "scale")
    name = file.filename or ""
    fmt = name.rsplit(".", 1)[-1].lower() if "." in name else ""
    if fmt not in MESH_EXTS:
        raise ApiProblem(422, f"file: the file name {name!r} must end in one of {['.' + e for e in MESH_EXTS]}",
                         "file")
    limit = state.settings.max_upload_bytes
    chunks: list[bytes] = []
    size = 0
    while chunk := await file.read(_CHUNK):
        size += len(chunk)
        if size > limit:
            raise ApiProblem(413, f"file: larger than the upload limit of {limit} bytes (REACHGRASP_MAX_UPLOAD_BYTES)",
                             "file", limit="max_upload_bytes")
        chunks.append(chunk)
    data = b"".join(chunks)
    if not data:
        raise ApiProblem(422, "file: the file is empty", "file")
    mesh_id = mesh_id_of(data, scale)
    meta = state.storage.mesh_meta(mesh_id)
    if meta is not None:
        response.status_code = 200
    else:
        meta = {"mesh_id": mesh_id, "format": fmt, "scale": float(scale), "bytes": len(data),
                **await run_in_threadpool(_inspect, data, fmt, float(scale), state.settings.max_faces)}
        await run_in_threadpool(state.storage.put_mesh, mesh_id, data, meta)
    if not state.storage.object_field_path(mesh_id).is_file():
        state.backend.prepare_mesh(mesh_id)
    return _info(state, meta)


@router.get("/{mesh_id}", operation_id="getMesh", response_model=MeshInfo, summary="Describe a mesh",
            responses=problem_responses(404))
async def get_mesh(mesh_id: str, state: AppState = Depends(get_state)) -> MeshInfo:
    """A stored mesh: size, extents, watertightness and whether its distance field is prepared."""
    meta = state.storage.mesh_meta(mesh_id) if HEX64.match(mesh_id) else None
    if meta is None:
        raise ApiProblem(404, f"mesh_id: unknown mesh id {mesh_id!r}", "mesh_id")
    return _info(state, meta)
